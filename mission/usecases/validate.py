"""``trackpilot validate``'s job: a plan checked, with its accuracy warnings from the desk
estimate or from simulated missions."""

from __future__ import annotations

from pathlib import Path

from mission.common.errors import UsageError
from mission.common.findings import Finding
from mission.plan import CheckResult, LoadResult, Plan
from mission.usecases.plans import load_and_check
from mission.usecases.predict import refuse_unfusable, run_prediction
from vehicle.params import CONTROLLERS

__all__ = ["validate_plan"]


def validate_plan(
    path: Path, *, predict: int = 0, controller: str = "improved"
) -> tuple[LoadResult, CheckResult | None]:
    """``trackpilot validate``: the plan loaded and checked, its accuracy warnings from
    the desk estimate or, with ``predict``, from that many simulated missions."""
    if controller not in CONTROLLERS:
        raise UsageError(f"--controller must be 'paper' or 'improved', not {controller!r}")
    loaded, checked = load_and_check(path, desk_accuracy=not predict)
    if predict and checked is not None and loaded.plan is not None and checked.valid:
        _use_prediction(loaded.plan, checked, predict, controller)
    return loaded, checked


CONTACT_WARNING_SHARE = 0.01  # a leg where 1 % of the simulated units touch is worth a warning


def _use_prediction(p: Plan, checked: CheckResult, runs: int, controller: str) -> None:
    """The stations' accuracy warnings from the Monte Carlo prediction (the check was
    made without the desk estimate's)."""
    refuse_unfusable(p, checked, controller, "use --controller improved", prefix="--predict: ")
    prediction = run_prediction(p, checked, controller=controller, runs=runs)
    how = (
        "the paper's controller, driving on"
        if controller == "paper"
        else "the improved controller, stopped by its bumper"
    )
    marks = {s.id: s.mark for s in p.stations}
    for s in prediction.stations:
        checked.predicted_error_m[s.id] = s.p95_error_m
        if s.p_within_tolerance < 0.95:
            checked.findings.append(
                Finding.at(
                    marks[s.id],
                    "warning",
                    f"station {s.id} may miss its ±{p.tolerance_m * 1000:.0f} mm tolerance: "
                    f"in {runs} simulated missions {s.p_within_tolerance * 100:.0f} % stood "
                    f"within it, p95 placement {s.placement_p95_m * 1000:.0f} mm; add a "
                    "landmark check or shorten the route to it",
                )
            )
    for leg in prediction.legs:
        if leg.p_contact >= CONTACT_WARNING_SHARE:
            checked.findings.append(
                Finding.at(
                    leg.mark,
                    "warning",
                    f"{leg.what}: in {runs} simulated missions {leg.p_contact * 100:.0f} % of "
                    f"the units that began it touch {leg.touched} in it ({how}); add a "
                    "landmark check before it or route it with more clearance",
                )
            )
    checked.findings.sort(key=lambda f: (f.line, f.column, f.severity))
