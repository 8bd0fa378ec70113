"""A plan file loaded and checked, for the commands that use one."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from mission.common.errors import TrackpilotError, UsageError
from mission.common.findings import Finding
from mission.plan import CheckResult, LoadResult, Plan, PlanFileError, check_plan, load_plan
from mission.plan.compile import Step, compile_plan
from mission.plan.svg import render_svg
from vehicle.params import CONTROLLERS

__all__ = [
    "PlanInvalid",
    "ShownPlan",
    "checked_plan",
    "load_and_check",
    "show_plan",
    "validate_plan",
]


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


CONTACT_WARNING_SHARE = 0.01  # a leg where 1 % of the simulated units touch is worth a warning


def _use_prediction(p: Plan, checked: CheckResult, runs: int, controller: str) -> None:
    """The stations' accuracy warnings from the Monte Carlo prediction (the check was
    made without the desk estimate's)."""
    from mission.usecases.predict import predict_missions, refuse_unfusable

    refuse_unfusable(p, checked, controller, "use --controller improved", prefix="--predict: ")
    prediction = predict_missions(p, checked, controller=controller, runs=runs)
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
