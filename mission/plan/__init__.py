"""Site plans: the model, the loader, the checker, the compiler and the drawing."""

from mission.common.findings import Finding, PlanFileError
from mission.plan.check import CheckResult, Summary, check_plan
from mission.plan.compile import Step, compile_plan
from mission.plan.loader import LoadResult, load_plan, parse_plan
from mission.plan.model import Plan

__all__ = [
    "CheckResult",
    "Finding",
    "LoadResult",
    "Plan",
    "PlanFileError",
    "Step",
    "Summary",
    "check_plan",
    "compile_plan",
    "load_plan",
    "parse_plan",
]
