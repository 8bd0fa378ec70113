"""``plan optimise --accuracy``: landmark checks where the prediction misses the tolerance.

The plan's moves are kept. Its stations are predicted (``mission.analysis.predict``, Monte
Carlo over simulated units); before each station whose predicted p95 error is
above the goal, and that no check precedes yet, a ``check`` item is inserted that
names the fewest landmarks in sight that fix the position and the heading
(``choose_landmarks``). The check stands at the station itself: the vehicle has
stopped there anyway, and no dead reckoning is left between the measurement and
the work. The new plan is predicted again, so that the report says what the
checks bought. The operator's file is kept as written; only the check lines are
added, each with a comment that says why it is there.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

from mission.analysis.predict import Prediction, predict_plan
from mission.plan import CheckResult, Plan, check_plan, parse_plan
from mission.plan.landmarks import (
    SightingParams,
    check_covariance,
    choose_landmarks,
    position_sigma_m,
    unfixed_axis,
)
from mission.plan.model import CheckItem, Landmark, StationItem
from mission.planner.planner import PlanningError
from vehicle.pose import Pose

__all__ = ["AccuracyOutcome", "insert_checks"]

P95_PER_SIGMA = 2.45  # √χ²₂(95 %): a 2D error's p95 radius in σ of a round spread
_STATION_LINE = re.compile(r"^(\s*)-\s+station\s*:")


@dataclass
class AccuracyOutcome:
    text: str
    plan: Plan
    checked: CheckResult
    before: Prediction
    after: Prediction
    added: dict[str, list[str]]  # station id -> landmark ids of its new check
    within_m: float
    notes: list[str] = field(default_factory=list)  # stations that a check cannot help

    def report(self) -> dict[str, object]:
        after = {s.id: s for s in self.after.stations}
        return {
            "within_m": self.within_m,
            "runs": self.before.runs,
            "stations": [
                {
                    "id": s.id,
                    "p95_before_m": round(s.p95_error_m, 4),
                    "p95_after_m": round(after[s.id].p95_error_m, 4),
                    "check": self.added.get(s.id),
                }
                for s in self.before.stations
            ],
            "checks_added": len(self.added),
            "notes": self.notes,
        }


def _checked_stations(plan: Plan) -> set[str]:
    """Stations that a check already precedes, with nothing moving in between."""
    out: set[str] = set()
    pending = False
    for item in plan.route:
        if isinstance(item, CheckItem):
            pending = True
        elif isinstance(item, StationItem):
            if pending:
                out.add(item.id)
        else:
            pending = False
    return out


def insert_checks(
    plan: Plan, source: str, *, within_m: float | None = None, runs: int = 300, seed: int = 1
) -> AccuracyOutcome:
    """Insert a landmark check before each station predicted to miss ``within_m``
    (default: the plan's tolerance); see the module docstring."""
    checked = check_plan(plan, desk_accuracy=False)
    if not checked.valid:
        raise PlanningError(
            "the plan has errors (trackpilot validate shows them): repair the route first, "
            "for example with `trackpilot plan optimise` without --accuracy"
        )
    if not plan.route:
        raise PlanningError("the plan has no route yet: route it with `trackpilot plan route`")
    goal = plan.tolerance_m if within_m is None else within_m
    before = predict_plan(plan, checked, runs=runs, seed=seed)
    poses = {g.item.id: g.after for g in checked.items if isinstance(g.item, StationItem)}
    blockers = [(t.name, t.geometry) for t in checked.things if t.kind.solid]
    sighting = SightingParams()
    lines = source.splitlines(keepends=True)
    already = _checked_stations(plan)
    stations = {s.id: s for s in plan.stations}
    added: dict[str, list[str]] = {}
    notes: list[str] = []
    inserts: list[tuple[int, str]] = []
    for s in before.stations:
        if s.p95_error_m <= goal or s.id in already:
            continue
        pose = poses[s.id]
        # A 2D error's p95 is about 2.45 σ along its worst axis: half the goal's worth.
        chosen = choose_landmarks(
            plan.site.landmarks,
            pose.x_m,
            pose.y_m,
            pose.heading_rad,
            blockers,
            sighting,
            enough_sigma_m=goal / (2.0 * P95_PER_SIGMA),
        )
        if not chosen:
            notes.append(
                f"station {s.id}: predicted p95 {s.p95_error_m * 1000:.0f} mm, but no landmark "
                "is in sight of it: add one under site.landmarks (a wall face in front of it "
                "or a mark within reach)"
            )
            continue
        note = _shortfall(s.id, chosen, pose, sighting, goal)
        if note is not None:
            notes.append(note)
        ids = [lm.id for lm in chosen]
        inserts.append(_check_line(stations[s.id], lines, ids, s.p95_error_m, goal))
        added[s.id] = ids
    for row, text in sorted(inserts, reverse=True):
        lines.insert(row, text)
    text = "".join(lines)
    new_plan, new_checked = _reload(text)
    after = predict_plan(new_plan, new_checked, runs=runs, seed=seed) if added else before
    return AccuracyOutcome(text, new_plan, new_checked, before, after, added, goal, notes)


def _shortfall(
    station_id: str, chosen: list[Landmark], pose: Pose, sighting: SightingParams, goal_m: float
) -> str | None:
    """What the chosen landmarks cannot do for the station, or None."""
    axis = unfixed_axis(chosen)
    names = ", ".join(lm.id for lm in chosen)
    if axis is not None:
        return (
            f"station {station_id}: the landmarks in sight ({names}) "
            f"measure nothing across {axis}; a face at right angles or a mark would"
        )
    reach_m = P95_PER_SIGMA * position_sigma_m(
        check_covariance(chosen, pose.x_m, pose.y_m, pose.heading_rad, sighting)
    )
    if reach_m > goal_m:
        return (
            f"station {station_id}: the landmarks in sight ({names}) "
            f"fix it to about ±{reach_m * 1000:.1f} mm (p95), not ±{goal_m * 1000:g} mm: "
            "add a mark nearer to it (within a few metres, in another direction)"
        )
    return None


def _check_line(
    station: StationItem, lines: list[str], ids: list[str], p95_m: float, goal_m: float
) -> tuple[int, str]:
    """The check to insert before the station's line: its row and its text."""
    row = station.mark.line - 1
    match = _STATION_LINE.match(lines[row]) if row < len(lines) else None
    if match is None:
        raise PlanningError(
            f"station {station.id} (line {station.mark.line}) is not written as "
            "'- station: ...' on a line of its own: write the route one item per line to "
            "insert checks"
        )
    comment = (
        f"  # plan optimise --accuracy: predicted p95 {p95_m * 1000:.0f} mm > {goal_m * 1000:g} mm"
    )
    newline = "\r\n" if lines[row].endswith("\r\n") else "\n"
    names = ", ".join(ids)
    return row, f"{match.group(1)}- check: {{landmarks: [{names}]}}{comment}{newline}"


def _reload(text: str) -> tuple[Plan, CheckResult]:
    """The plan with its checks, loaded and checked again: it must still be valid."""
    loaded = parse_plan(text)
    if loaded.plan is None:
        shown = "; ".join(f.message for f in loaded.findings[:3])
        raise PlanningError(f"the plan with its checks does not load: {shown}")
    checked = check_plan(loaded.plan, desk_accuracy=False)
    if not checked.valid:
        shown = "; ".join(f.message for f in checked.findings if f.severity == "error")
        raise PlanningError(f"the plan with its checks fails the check: {shown}")
    return loaded.plan, checked
