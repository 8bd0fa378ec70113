"""A plan file loaded and checked, for the commands that use one."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from mission.common.errors import TrackpilotError, UsageError
from mission.plan import CheckResult, LoadResult, Plan, PlanFileError, check_plan, load_plan
from mission.plan.compile import Step, compile_plan
from mission.plan.svg import render_svg

__all__ = ["PlanInvalid", "ShownPlan", "checked_plan", "load_and_check", "show_plan"]


class PlanInvalid(TrackpilotError):
    """The plan has errors: each at its file:line:column in ``details``; exit 1."""


def load_and_check(
    path: Path, *, desk_accuracy: bool = True
) -> tuple[LoadResult, CheckResult | None]:
    """Load and check a plan; UsageError (exit 2) when the file cannot be read at all."""
    try:
        loaded = load_plan(path)
    except PlanFileError as exc:
        raise UsageError(str(exc)) from None
    if loaded.plan is None:
        return loaded, None
    return loaded, check_plan(loaded.plan, desk_accuracy=desk_accuracy)


def checked_plan(path: Path, refused: str) -> tuple[Plan, CheckResult]:
    """The plan at ``path``, loaded and checked; :class:`PlanInvalid` with its errors as
    ``path:line:col: error: ...`` and the message ``<path> <refused>`` when it is not
    valid."""
    loaded, checked = load_and_check(path)
    if checked is None or not checked.valid or loaded.plan is None:
        findings = checked.findings if checked is not None else loaded.findings
        errors = tuple(f.format(str(path)) for f in findings if f.severity == "error")
        raise PlanInvalid(f"{path} {refused}", details=errors)
    return loaded.plan, checked


@dataclass
class ShownPlan:
    """A plan as ``plan show`` shows it: checked, and compiled to its steps."""

    plan: Plan
    checked: CheckResult
    steps: list[Step]


def show_plan(path: Path, svg: Path | None = None, predict: int = 0) -> ShownPlan:
    """``trackpilot plan show``: the plan compiled; drawn into ``svg`` when given, with
    each station's predicted ellipse from ``predict`` simulated missions."""
    loaded, checked = load_and_check(path)
    if checked is None or loaded.plan is None:
        raise PlanInvalid(
            f"{path} does not load; fix the errors above (trackpilot validate)",
            details=tuple(f.format(str(path)) for f in loaded.findings),
        )
    p = loaded.plan
    if svg is not None:
        ellipses = None
        if predict and checked.valid:
            from mission.analysis.predict import predict_plan

            stations = predict_plan(p, checked, runs=predict).stations
            ellipses = {s.id: s.ellipse() for s in stations}
            # The stations' colours then say what the prediction says.
            checked.predicted_error_m.update({s.id: s.p95_error_m for s in stations})
        try:
            svg.write_text(render_svg(p, checked, ellipses=ellipses), encoding="utf-8")
        except OSError as exc:
            raise UsageError(f"cannot write {svg}: {exc.strerror or exc}") from None
    return ShownPlan(p, checked, compile_plan(p, checked.items))
