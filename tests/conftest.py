"""Shared test settings: hypothesis is deterministic (derandomised) and bounded in time."""

from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings

from mission.analysis.predict import Prediction, predict_plan
from mission.plan import CheckResult, Plan, check_plan, load_plan

settings.register_profile(
    "trackpilot",
    derandomize=True,
    deadline=None,
    max_examples=100,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.load_profile("trackpilot")


@pytest.fixture(scope="session")
def office_floor_prediction() -> tuple[Plan, CheckResult, Prediction]:
    """``predict plans/office-floor.yaml --runs 200`` (seed 1), for the tests that hold
    the desk estimate and the run's verdicts against it."""
    plan = load_plan(Path(__file__).parents[1] / "plans" / "office-floor.yaml").plan
    assert plan is not None
    checked = check_plan(plan)
    return plan, checked, predict_plan(plan, checked, runs=200, seed=1)
