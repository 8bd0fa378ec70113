"""Planning whole routes: optimise an operator's route, or route between stations.

Both work leg by leg, a leg being the moves from one stop to the next station.
A leg's shape (its turns) comes from the operator or from the wavefront search
(:mod:`mission.planner.search`, fewest turns, no local minima); its lengths are
then relaxed in the clearance potential (:mod:`mission.planner.relax`). The plan
that comes out is written in the operator's file and checked by the same checker
as ``trackpilot validate``; a leg that the exact check still faults is planned
again with more margin than the grid's error, and what cannot be fixed is said.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
import shapely

from mission.common.findings import Finding
from mission.plan.check import CheckResult, check_plan, site_geometry, zone_polygons
from mission.plan.geometry import trace_route
from mission.plan.loader import parse_plan
from mission.plan.model import CheckItem, LineItem, Plan, StationItem, TurnItem, describe_item
from mission.planner.field import HEADING_UNITS, SiteField, heading_index
from mission.planner.leg import MIN_LINE_M, Leg, count_reversals
from mission.planner.params import PlannerParams
from mission.planner.relax import LegCost, relax_leg
from mission.planner.search import Masks, SearchFailure, search_leg
from mission.planner.writer import (
    RouteEntry,
    RouteLine,
    RouteStation,
    RouteTurn,
    render_route,
    splice_route,
)
from vehicle.errors import ExitCode, TrackpilotError
from vehicle.params import GeometryParams, LinearMoveParams

__all__ = ["Outcome", "PlanningError", "Target", "optimise_plan", "route_plan"]

RETRIES = 3
RELAXED_SEEDS = 2


class PlanningError(TrackpilotError):
    """The planner cannot make a valid plan; the message says what and why."""

    exit_code = ExitCode.FAILED


@dataclass(frozen=True)
class Target:
    """Where a leg must end: a station (or the route's own end), and how it may face."""

    station: StationItem | None
    xy: tuple[float, float]
    headings: tuple[int, ...]
    # Landmark checks made at the station before its work (each a list of landmark ids).
    checks: tuple[tuple[str, ...], ...] = ()

    @property
    def name(self) -> str:
        return f"station {self.station.id}" if self.station is not None else "the route's end"


@dataclass
class LegPlan:
    leg: Leg
    target: Target
    action: str


@dataclass
class Outcome:
    """The new plan, its check, and the numbers before and after."""

    text: str
    plan: Plan
    checked: CheckResult
    legs: list[LegPlan]
    before: dict[str, object]
    after: dict[str, object]
    order: list[str] = field(default_factory=list)

    def report(self) -> dict[str, object]:
        return {
            "before": self.before,
            "after": self.after,
            "order": self.order,
            "legs": [
                {
                    "to": lp.target.name,
                    "turns": lp.leg.turn_count,
                    "length_m": round(lp.leg.length_m(), 3),
                    "action": lp.action,
                }
                for lp in self.legs
            ],
        }


def route_stats(plan: Plan, checked: CheckResult | None) -> dict[str, object]:
    """Clearance, length, turns and reversals of a plan's route."""
    reversals = 0
    direction = 0.0
    for item in plan.route:
        if isinstance(item, LineItem):
            d = math.copysign(1.0, item.distance_m)
            reversals += int(bool(direction) and d != direction)
            direction = d
        elif isinstance(item, TurnItem):
            reversals += int(direction < 0)
            direction = 1.0
    summary = checked.summary if checked is not None else None
    errors = sum(1 for f in checked.findings if f.severity == "error") if checked else 0
    return {
        "valid": checked is not None and checked.valid,
        "errors": errors,
        "min_clearance_m": None
        if summary is None or summary.min_clearance_m is None
        else round(summary.min_clearance_m, 3),
        "length_m": None if summary is None else round(summary.distance_m, 3),
        "turns": sum(1 for i in plan.route if isinstance(i, TurnItem)),
        "reversals": reversals,
    }


class _Planner:
    def __init__(self, plan: Plan, params: PlannerParams, geometry: GeometryParams) -> None:
        self.plan = plan
        self.params = params
        self.geometry = geometry
        boundary, things, findings = site_geometry(plan)
        errors = [f for f in findings if f.severity == "error"]
        if boundary is None or errors:
            raise PlanningError(
                "the site itself has errors; fix them first (trackpilot validate):\n"
                + "\n".join(f"  line {f.line}: {f.message}" for f in errors)
            )
        try:
            self.field = SiteField(
                boundary, [t.geometry for t in things], plan.vehicle, geometry, params
            )
        except ValueError as exc:
            raise PlanningError(str(exc)) from None
        self._masks: dict[tuple[float, float], Masks] = {}
        cruise = LinearMoveParams().cruise_speed_mps
        # Slow zones as a cost: a line that enters one runs at its speed all along, the
        # time lost counted as metres at cruise (mission/plan/compile.py).
        self._slow = [
            (polygon, cruise / zone.speed_mps - 1.0)
            for zone, polygon in zone_polygons(plan, "slow")
            if zone.speed_mps is not None and zone.speed_mps < cruise
        ]
        self._reach_m = 0.5 * math.hypot(plan.vehicle.length_m, plan.vehicle.width_m)

    def slow_cost_m(self, leg: Leg) -> float:
        """The time the leg's lines lose in slow zones, as metres at cruise speed."""
        if not self._slow:
            return 0.0
        cost = 0.0
        for (a, b), length in zip(leg.vertices(self.field), leg.lengths_m, strict=True):
            swept = shapely.LineString([a, b]).buffer(self._reach_m)
            penalties = [extra for zone, extra in self._slow if swept.intersects(zone)]
            if penalties:
                cost += abs(float(length)) * max(penalties)
        return cost

    def need_m(self, extra_m: float) -> float:
        return self.plan.vehicle.clearance_m + self.params.margin_m + extra_m

    def masks(self, need_m: float) -> Masks:
        key = (round(need_m, 6), self.plan.vehicle.turn_radius_m)
        if key not in self._masks:
            self._masks[key] = Masks(self.field, need_m, self.plan.vehicle.turn_radius_m)
        return self._masks[key]

    def score(self, leg: Leg, last_direction: float, need_m: float) -> float:
        reversals, _ = count_reversals(leg, last_direction)
        potential = float(LegCost(leg, self.field, self.params, need_m)(leg.lengths_m[None])[0])
        return (
            potential
            + self.params.turn_weight_m * leg.turn_count
            + self.params.reversal_weight_m * reversals
            + self.slow_cost_m(leg)
        )

    def search(
        self,
        start_xy: tuple[float, float],
        start_heading: int,
        target: Target,
        last_direction: float,
        extra_m: float = 0.0,
    ) -> Leg | str:
        """The best searched leg to ``target``, or why there is none."""
        need = self.need_m(extra_m)
        masks = self.masks(need)
        best: tuple[float, Leg] | None = None
        found = search_leg(
            masks,
            start_xy,
            start_heading,
            target.xy,
            target.headings,
            self.params.max_turns_per_leg,
        )
        if isinstance(found, SearchFailure):
            return found.reason
        # Relax the few most promising seeds only: relaxing is the costly part.
        seeds = sorted(found, key=lambda leg: self.score(leg, last_direction, need))
        for seed in seeds[:RELAXED_SEEDS]:
            relaxed = relax_leg(seed, self.field, self.params, need)
            score = self.score(relaxed, last_direction, need)
            if best is None or score < best[0]:
                best = (score, relaxed)
        assert best is not None
        return best[1]


def _entries(legs: list[LegPlan]) -> tuple[list[RouteEntry], list[int]]:
    """Route entries of all legs, and which leg each entry belongs to."""
    entries: list[RouteEntry] = []
    owner: list[int] = []
    # Lengths are written to 0.1 mm; the rounding error is carried into the next line
    # on the same axis, so that it does not add up over a long route.
    debt = np.zeros(2)
    for k, lp in enumerate(legs):
        leg = lp.leg
        units = HEADING_UNITS[list(leg.headings)]
        for i, length in enumerate(leg.lengths_m):
            wanted = float(length) + float(debt @ units[i])
            if abs(wanted) >= MIN_LINE_M:
                written = round(wanted, 4)
                debt += (length - written) * units[i]
                entries.append(RouteLine(written))
                owner.append(k)
            else:
                debt += length * units[i]  # too short to write: the next line takes it
            if i < len(leg.turns) and leg.turns[i]:
                radius = leg.radii_m[i] if leg.explicit_radius[i] else None
                entries.append(RouteTurn(leg.turns[i], radius))
                owner.append(k)
        if lp.target.station is not None:
            entries.append(
                RouteStation(
                    lp.target.station,
                    lp.target.xy[0],
                    lp.target.xy[1],
                    leg.end_heading * math.pi / 2,
                    lp.target.checks,
                )
            )
            owner.append(k)
    return entries, owner


def _assemble(
    source: str, key: str, legs: list[LegPlan], comment: str
) -> tuple[str, Plan | None, list[Finding], CheckResult | None, list[int]]:
    entries, owner = _entries(legs)
    text = splice_route(source, render_route(entries, comment), key)
    loaded = parse_plan(text)
    if loaded.plan is None:
        return text, None, loaded.findings, None, owner
    checked = check_plan(loaded.plan)
    return text, loaded.plan, checked.findings, checked, owner


def _faults_by_leg(text: str, findings: list[Finding], owner: list[int]) -> dict[int, list[str]]:
    """The exact check's errors by leg (-1: not on a route line, nothing to re-plan)."""
    lines = text.splitlines()
    route_line = next(i for i, line in enumerate(lines) if line.startswith("route:")) + 1
    faults: dict[int, list[str]] = {}
    for f in findings:
        if f.severity == "error":
            k = f.line - route_line - 1
            faults.setdefault(owner[k] if 0 <= k < len(owner) else -1, []).append(f.message)
    return faults


def _finish(
    planner: _Planner,
    source: str,
    key: str,
    legs: list[LegPlan],
    comment: str,
    action: str,
) -> tuple[str, Plan, CheckResult]:
    """Assemble, check exactly, and search faulted legs again with more margin.

    A leg searched again keeps its start and the heading it arrived with, so that
    the legs after it still start where they were planned from.
    """
    r = planner.params.resolution_m
    extra = [0.0] * len(legs)
    for attempt in range(RETRIES + 1):
        text, plan, findings, checked, owner = _assemble(source, key, legs, comment)
        faults = _faults_by_leg(text, findings, owner)
        if not faults and plan is not None and checked is not None:
            return text, plan, checked
        if -1 in faults or attempt == RETRIES:
            shown = "\n".join(f"  {f.format('plan')}" for f in findings if f.severity == "error")
            raise PlanningError(f"the planned route still fails the check:\n{shown}")
        for k, messages in sorted(faults.items()):
            extra[k] += r / 2
            leg, target = legs[k].leg, legs[k].target
            again = planner.search(
                leg.start_xy,
                leg.start_heading,
                replace(target, headings=(leg.end_heading,)),
                _last_direction(legs, k),
                extra[k],
            )
            if isinstance(again, str):
                raise PlanningError(
                    f"{target.name}: the way the grid found comes too close to something "
                    f"({'; '.join(messages)}), and with {extra[k]:.2f} m more margin {again}; "
                    "a finer --resolution may find a way"
                )
            legs[k] = LegPlan(again, target, action)
    raise AssertionError("unreachable")


def _last_direction(legs: list[LegPlan], k: int) -> float:
    """The driving direction the vehicle has when leg ``k`` begins."""
    direction = 0.0
    for lp in legs[:k]:
        _, direction = count_reversals(lp.leg, direction)
    return direction


# --- plan route -----------------------------------------------------------------------


def _targets_of(plan: Plan) -> list[Target]:
    out = []
    for s in plan.targets:
        assert s.at is not None
        headings = (heading_index(s.heading_rad),) if s.heading_rad is not None else (0, 1, 2, 3)
        out.append(Target(s, (float(s.at[0]), float(s.at[1])), headings))
    return out


def _heuristic_order(
    start: tuple[float, float, int], targets: list[Target], w_turn: float
) -> list[Target]:
    """Nearest neighbour, then 2-opt, on route length plus an estimate of the turns."""
    pts = np.array([start[:2]] + [t.xy for t in targets])
    n = len(targets)
    dx = np.abs(pts[:, None, 0] - pts[None, :, 0])
    dy = np.abs(pts[:, None, 1] - pts[None, :, 1])
    aligned = (dx < MIN_LINE_M) | (dy < MIN_LINE_M)
    cost = dx + dy + w_turn * np.where(aligned, 0.0, 2.0)
    order = [0]
    left = set(range(1, n + 1))
    while left:
        nxt = min(left, key=lambda j: cost[order[-1], j])
        order.append(nxt)
        left.remove(nxt)
    improved = True
    while improved:
        improved = False
        for i in range(1, n):
            for j in range(i + 1, n + 1):
                a, b = order[i - 1], order[i]
                c = order[j]
                d = order[j + 1] if j + 1 <= n else None
                old = cost[a, b] + (cost[c, d] if d is not None else 0.0)
                new = cost[a, c] + (cost[b, d] if d is not None else 0.0)
                if new < old - 1e-9:
                    order[i : j + 1] = order[i : j + 1][::-1]
                    improved = True
    return [targets[k - 1] for k in order[1:]]


def route_plan(
    plan: Plan,
    source: str,
    *,
    order: str = "given",
    params: PlannerParams | None = None,
    geometry: GeometryParams | None = None,
) -> Outcome:
    """A route of lines and 90° turns through a stations-only plan's stations."""
    if not plan.targets:
        raise PlanningError(
            "the plan has a route already; `trackpilot plan route` routes a plan that gives "
            "`stations:` by coordinates (use `trackpilot plan optimise` to improve a route)"
        )
    params = params or PlannerParams()
    planner = _Planner(plan, params, geometry or GeometryParams())
    start = (plan.start.pose.x_m, plan.start.pose.y_m, heading_index(plan.start.pose.heading_rad))
    given = _targets_of(plan)
    orders = [given]
    if order == "best":
        best = _heuristic_order(start, given, params.turn_weight_m)
        if [t.station for t in best] != [t.station for t in given]:
            orders.append(best)

    def plan_order(targets: list[Target]) -> tuple[list[LegPlan], float]:
        legs: list[LegPlan] = []
        total = 0.0
        pos, heading = (start[0], start[1]), start[2]
        direction = 0.0
        for target in targets:
            leg = planner.search(pos, heading, target, direction)
            if isinstance(leg, str):
                raise PlanningError(
                    f"{target.name} (line {target.station.mark.line}) cannot be reached: {leg}"
                    if target.station is not None
                    else f"{target.name} cannot be reached: {leg}"
                )
            total += planner.score(leg, direction, planner.need_m(0.0))
            _, direction = count_reversals(leg, direction)
            legs.append(LegPlan(leg, target, "routed"))
            end = leg.end_xy(planner.field)
            pos, heading = (float(end[0]), float(end[1])), leg.end_heading
        return legs, total

    # The better of the orders that can be routed; if none can, the given order's reason.
    results = []
    failures = []
    for targets in orders:
        try:
            results.append(plan_order(targets))
        except PlanningError as exc:
            failures.append(exc)
    if not results:
        raise failures[0]
    legs, _ = min(results, key=lambda lt: lt[1])

    comment = "route: made by `trackpilot plan route` (lines and 90° turns between the stations)"
    text, new_plan, checked = _finish(planner, source, "stations", legs, comment, "routed")
    return Outcome(
        text,
        new_plan,
        checked,
        legs,
        before={"stations": len(plan.targets)},
        after=route_stats(new_plan, checked),
        order=[lp.target.station.id for lp in legs if lp.target.station is not None],
    )


# --- plan optimise ----------------------------------------------------------------------


def _operator_legs(plan: Plan, field: SiteField) -> list[tuple[Leg, Target]]:
    """The plan's route cut at its stations, each leg with its fixed target."""
    items = trace_route(plan, field.geometry)
    out: list[tuple[Leg, Target]] = []
    start = (plan.start.pose.x_m, plan.start.pose.y_m)
    heading = heading_index(plan.start.pose.heading_rad)
    lengths: list[float] = [0.0]
    turns: list[int] = []
    radii: list[float] = []
    explicit: list[bool] = []
    open_line = False  # whether the current line slot already holds a line
    checks: list[CheckItem] = []  # checks since the last move: they go with the station
    for g in items:
        item = g.item
        if isinstance(item, CheckItem):
            checks.append(item)
            continue
        if checks and not isinstance(item, StationItem):
            raise PlanningError(
                f"{describe_item(checks[0])} is not right before a station: the planner "
                "changes the route between stations, so it keeps a check only where a "
                "station follows it; move the check before a station or remove it"
            )
        if isinstance(item, LineItem):
            if open_line:  # two moves in a row on one heading: keep both (a 0 "turn")
                turns.append(0)
                radii.append(0.0)
                explicit.append(False)
                lengths.append(0.0)
            lengths[-1] = item.distance_m
            open_line = True
        elif isinstance(item, TurnItem):
            turns.append(item.direction)
            radii.append(item.radius_m or plan.vehicle.turn_radius_m)
            explicit.append(item.radius_m is not None)
            lengths.append(0.0)
            open_line = False
        else:
            at = item.at if item.at is not None else (g.after.x_m, g.after.y_m)
            h = heading_index(
                item.heading_rad if item.heading_rad is not None else g.after.heading_rad
            )
            leg = Leg(
                start, heading, tuple(turns), tuple(radii), tuple(explicit), np.array(lengths)
            )
            target = Target(
                item, (float(at[0]), float(at[1])), (h,), tuple(c.landmarks for c in checks)
            )
            out.append((leg, target))
            checks = []
            start, heading = (float(at[0]), float(at[1])), h
            lengths, turns, radii, explicit, open_line = [0.0], [], [], [], False
    if checks:
        raise PlanningError(
            f"{describe_item(checks[0])} ends the route after the last station: the "
            "planner keeps a check only right before a station; remove it or move it"
        )
    if turns or any(lengths):
        end = items[-1].after
        leg = Leg(start, heading, tuple(turns), tuple(radii), tuple(explicit), np.array(lengths))
        out.append((leg, Target(None, (end.x_m, end.y_m), (heading_index(end.heading_rad),))))
    return out


def optimise_plan(
    plan: Plan,
    source: str,
    *,
    fewer_turns: bool = False,
    params: PlannerParams | None = None,
    geometry: GeometryParams | None = None,
) -> Outcome:
    """The operator's route with collisions removed and clearance raised; stations kept."""
    if not plan.route:
        raise PlanningError(
            "the plan has no route to optimise; route its stations with `trackpilot plan route`"
        )
    params = params or PlannerParams()
    planner = _Planner(plan, params, geometry or GeometryParams())
    before_check = check_plan(plan)
    f = planner.field
    legs: list[LegPlan] = []
    direction = 0.0
    need = planner.need_m(0.0)
    for leg, target in _operator_legs(plan, f):
        # A shape whose turns cannot face the station as fixed is searched anew.
        shape = leg.snapped(f, target.xy) if leg.end_heading in target.headings else None
        action = "kept"
        chosen: Leg | None = None
        if shape is not None:
            relaxed = relax_leg(shape, f, params, need)
            moved = float(np.max(np.abs(relaxed.lengths_m - leg.lengths_m)))
            chosen = relaxed
            action = "relaxed" if moved >= 5e-4 else "kept"
            if LegCost(relaxed, f, params, need).clearance_short_m(relaxed.lengths_m) > 0.02:
                chosen = None  # its shape cannot keep clear: the search finds one that does
        if chosen is None or (fewer_turns and chosen.turn_count > 0):
            found = planner.search(leg.start_xy, leg.start_heading, target, direction)
            if isinstance(found, Leg) and (
                chosen is None
                or (
                    found.turn_count < chosen.turn_count
                    and planner.score(found, direction, need)
                    < planner.score(chosen, direction, need)
                )
            ):
                action = "re-routed" if chosen is None else "fewer turns"
                chosen = found
            elif chosen is None:
                raise PlanningError(f"{target.name} cannot be reached: {found}")
        assert chosen is not None
        _, direction = count_reversals(chosen, direction)
        legs.append(LegPlan(chosen, target, action))

    comment = "route: improved by `trackpilot plan optimise` (stations and their order kept)"
    text, new_plan, checked = _finish(planner, source, "route", legs, comment, "re-routed")
    return Outcome(
        text,
        new_plan,
        checked,
        legs,
        before=route_stats(plan, before_check),
        after=route_stats(new_plan, checked),
        order=[s.id for s in plan.stations],
    )
