"""The plan checker: site geometry, the swept route, stations, warnings, and a summary.

Everything is measured with shapely, vectorised: all swept hulls of the route are
one array, the obstacles and walls one STRtree, and the distances of every nearby
pair one call, so that a plan of hundreds of items against a thousand obstacles
checks in milliseconds (``benchmarks/plan_check.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum

import numpy as np
import shapely

import mission.plan.accuracy as accuracy
from mission.common.findings import Finding, Mark
from mission.plan.geometry import ItemGeometry, footprint, trace_route
from mission.plan.landmarks import SightingParams, sight_problem, unfixed_axis
from mission.plan.model import (
    CheckItem,
    LineItem,
    Plan,
    StationItem,
    TurnItem,
    Zone,
    describe_item,
)
from vehicle.params import ControllerParams
from vehicle.pose import Pose, wrap_angle

__all__ = [
    "CheckResult",
    "EstimateParams",
    "Summary",
    "Thing",
    "check_plan",
    "keep_out_at",
    "site_geometry",
    "zone_polygons",
]

AT_TOLERANCE_M = 0.001  # plan-format.md: the route must reach a station's `at` within 1 mm
MAX_FINDINGS_PER_ITEM = 10


@dataclass(frozen=True, kw_only=True)
class EstimateParams:
    """What the duration estimate and the desk accuracy estimate assume (the latter's
    error sources come from the vehicle profile: ``mission.plan.accuracy``)."""

    turn_error_m: float = 0.030  # paper: ±30 mm after a curve
    legs_travel_s: float = 3.0  # assumption: one leg stroke
    check_error_m: float = 0.002  # after a landmark check: the robot's millimetre sightings
    check_time_s: float = 10.0  # assumption: the robot sights its landmarks
    max_turns_between_stations: int = 2  # more is worth a warning (paper 3.1)


class ThingKind(Enum):
    """What a thing the footprint must keep clear of is."""

    WALL = "wall"
    OBSTACLE = "obstacle"
    KEEP_OUT = "keep-out"  # a zone: kept clear like an obstacle, but nothing to touch

    @property
    def solid(self) -> bool:
        """Something the vehicle would touch (and that blocks a line of sight)."""
        return self is not ThingKind.KEEP_OUT


@dataclass(frozen=True, slots=True)
class Thing:
    """Something the footprint must keep clear of: an obstacle or a wall."""

    name: str
    geometry: shapely.Geometry
    mark: Mark
    kind: ThingKind


@dataclass(frozen=True, slots=True)
class Summary:
    """The mission in numbers."""

    stations: int
    distance_m: float
    turns: int
    duration_s: float
    min_clearance_m: float | None

    def to_json(self) -> dict[str, object]:
        return {
            "stations": self.stations,
            "distance_m": round(self.distance_m, 3),
            "turns": self.turns,
            "duration_s": round(self.duration_s, 1),
            "min_clearance_m": None
            if self.min_clearance_m is None
            else round(self.min_clearance_m, 3),
        }


@dataclass
class CheckResult:
    """Findings, the summary, and what a drawing needs."""

    findings: list[Finding]
    summary: Summary | None
    items: list[ItemGeometry] = field(default_factory=list)
    item_clearance_m: list[float | None] = field(default_factory=list)
    things: list[Thing] = field(default_factory=list)
    boundary: shapely.Polygon | None = None
    violating_hulls: list[shapely.Geometry] = field(default_factory=list)
    predicted_error_m: dict[str, float] = field(default_factory=dict)

    @property
    def valid(self) -> bool:
        return not any(f.severity == "error" for f in self.findings)

    def clearance_by_item(self) -> dict[int, float | None]:
        """Each route item's least clearance, by the item's index (the executor's
        integrity watch, the plan's table)."""
        pairs = zip(self.items, self.item_clearance_m, strict=True)
        return {g.item.index: c for g, c in pairs}


def _polygon_findings(
    coords: tuple[tuple[float, float], ...], mark: Mark, what: str
) -> tuple[shapely.Polygon | None, list[Finding]]:
    no_area = [
        Finding.at(
            mark,
            "error",
            f"{what} encloses no area: give it at least three corners that are not on one line",
        )
    ]
    if len(set(coords)) < 3:
        return None, no_area
    polygon = shapely.Polygon(coords)
    # Validity first: a self-crossing outline (a bow tie) can have a net area of zero.
    reason = shapely.is_valid_reason(polygon)
    if reason != "Valid Geometry":
        where = reason.split("[", 1)[1].rstrip("]") if "[" in reason else ""
        kind = reason.split("[", 1)[0].strip()
        at = f" at ({', '.join(f'{float(v):g}' for v in where.split())})" if where else ""
        message = (
            f"{what} is not a simple polygon: {kind.lower()}{at}; reorder its corners "
            "so that its edges do not cross"
        )
        return None, [Finding.at(mark, "error", message)]
    if polygon.area <= 0.0:
        return None, no_area
    return polygon, []


def site_geometry(plan: Plan) -> tuple[shapely.Polygon | None, list[Thing], list[Finding]]:
    """The free floor and everything the footprint must keep clear of, with findings."""
    site = plan.site
    findings: list[Finding] = []
    boundary, errs = _polygon_findings(site.boundary, site.boundary_mark, "the site boundary")
    findings += errs
    things: list[Thing] = []
    # All obstacles in one vectorised validity test; only the bad ones get a Python look.
    candidates = [o for o in site.obstacles if len(set(o.polygon)) >= 3]
    for obstacle in site.obstacles:
        if len(set(obstacle.polygon)) < 3:
            findings += _polygon_findings(
                obstacle.polygon, obstacle.mark, f"obstacle '{obstacle.name}'"
            )[1]
    if candidates:
        rings = shapely.linearrings(
            np.concatenate([np.asarray(o.polygon) for o in candidates]),
            indices=np.repeat(np.arange(len(candidates)), [len(o.polygon) for o in candidates]),
        )
        polygons = shapely.polygons(rings)
        ok = shapely.is_valid(polygons) & (shapely.area(polygons) > 0.0)
        for obstacle, polygon, good in zip(candidates, polygons, ok.tolist(), strict=True):
            if good:
                things.append(
                    Thing(f"obstacle '{obstacle.name}'", polygon, obstacle.mark, ThingKind.OBSTACLE)
                )
            else:
                findings += _polygon_findings(
                    obstacle.polygon, obstacle.mark, f"obstacle '{obstacle.name}'"
                )[1]
    for k, wall in enumerate(site.walls):
        line = shapely.LineString(wall.points)
        if line.length <= 0.0:
            findings.append(
                Finding.at(
                    wall.mark, "error", f"wall {k + 1} has no length: its points are all the same"
                )
            )
            continue
        body = line.buffer(site.wall_thickness_m / 2, cap_style="flat", join_style="mitre")
        name = f"wall {k + 1} (line {wall.mark.line})"
        things.append(Thing(name, body, wall.mark, ThingKind.WALL))
    for zone in site.zones:
        what = f"{zone.kind} zone '{zone.name}'"
        polygon, errs = _polygon_findings(zone.polygon, zone.mark, what)
        findings += errs
        if polygon is not None and zone.kind == "keep-out":
            things.append(Thing(what, polygon, zone.mark, ThingKind.KEEP_OUT))
    return boundary, things, findings


def zone_polygons(plan: Plan, kind: str) -> list[tuple[Zone, shapely.Polygon]]:
    """The plan's zones of ``kind`` with their polygons (the valid ones)."""
    out = []
    for zone in plan.site.zones:
        if zone.kind == kind:
            polygon = shapely.Polygon(zone.polygon)
            if polygon.is_valid and polygon.area > 0.0:
                out.append((zone, polygon))
    return out


def keep_out_at(plan: Plan, pose: Pose) -> Zone | None:
    """The keep-out zone the vehicle's footprint at ``pose`` stands in, if any."""
    hull = shapely.Polygon(footprint(pose, plan.vehicle.length_m, plan.vehicle.width_m))
    return next(
        (z for z, polygon in zone_polygons(plan, "keep-out") if hull.intersects(polygon)), None
    )


def _zone_findings(plan: Plan, items: list[ItemGeometry], sweep: _Sweep) -> list[Finding]:
    """At each zone's line: the route items that enter a keep-out zone, the stations
    that stand in a no-legs zone."""
    findings: list[Finding] = []
    for zone, polygon in zone_polygons(plan, "keep-out"):
        inside = shapely.intersects(sweep.hulls, polygon)
        overlap: dict[int, float] = {}
        for h in np.flatnonzero(inside):
            k = int(sweep.owner[h])
            area = float(shapely.intersection(sweep.hulls[h], polygon).area)
            overlap[k] = max(overlap.get(k, 0.0), area)
        for k, depth in sorted(overlap.items()):
            who = "the start footprint" if k < 0 else describe_item(items[k].item)
            findings.append(
                Finding.at(
                    zone.mark,
                    "error",
                    f"keep-out zone '{zone.name}' is entered by {who} ({depth:.2f} m² of the "
                    "swept footprint): route around it (trackpilot plan optimise)",
                )
            )
    length, width = plan.vehicle.length_m, plan.vehicle.width_m
    for zone, polygon in zone_polygons(plan, "no-legs"):
        for g in items:
            if isinstance(g.item, StationItem):
                legs = shapely.Polygon(footprint(g.after, length, width))
                if legs.intersects(polygon):
                    findings.append(
                        Finding.at(
                            zone.mark,
                            "error",
                            f"no-legs zone '{zone.name}': station {g.item.id} (line "
                            f"{g.item.mark.line}) would put the legs down in it: move the "
                            "station out of the zone",
                        )
                    )
    return findings


def straight_clearance_m(
    boundary: shapely.Polygon | None,
    things: list[Thing],
    start: Pose,
    end: Pose,
    length_m: float,
    width_m: float,
) -> float:
    """How far the footprint swept straight from ``start`` to ``end`` (the hull of the
    two footprints: exact for a straight move) stays from everything; 0 when it
    touches anything or leaves the boundary."""
    corners = np.vstack([footprint(p, length_m, width_m) for p in (start, end)])
    swept = shapely.convex_hull(shapely.MultiPoint(corners))
    nearest = min((float(t.geometry.distance(swept)) for t in things), default=math.inf)
    if boundary is not None:
        inside = boundary.contains(swept)
        nearest = min(nearest, float(boundary.exterior.distance(swept)) if inside else 0.0)
    return nearest


def _overlap_text(hull: shapely.Geometry, thing: shapely.Geometry) -> str:
    overlap = shapely.intersection(hull, thing)
    if overlap.is_empty or overlap.area <= 0.0:
        return "touches it"
    x0, y0, x1, y1 = overlap.bounds
    return f"overlaps it by {min(x1 - x0, y1 - y0):.2f} m ({overlap.area:.2f} m²)"


def check_plan(
    plan: Plan,
    params: ControllerParams | None = None,
    estimate: EstimateParams | None = None,
    *,
    desk_accuracy: bool = True,
) -> CheckResult:
    """Check a loaded plan; findings are sorted by line. ``desk_accuracy`` False leaves
    the stations' accuracy warnings to the caller (``trackpilot validate --predict``)."""
    params = params or ControllerParams()
    estimate = estimate or EstimateParams()
    boundary, things, findings = site_geometry(plan)
    if not plan.route and plan.targets_mark is not None:
        findings.append(
            Finding.at(
                plan.targets_mark,
                "error",
                f"the plan gives {len(plan.targets)} stations by coordinates but no route: "
                "make one with `trackpilot plan route FILE -o PLAN.yaml`",
            )
        )
    items = trace_route(plan, params.geometry)
    findings += _start_findings(plan, boundary, things)
    sweep = _Sweep.of(plan, items)
    sweep.against_things(things, plan.vehicle.clearance_m)
    sweep.against_boundary(boundary, plan.vehicle.clearance_m)
    findings += _clearance_findings(plan, items, things, sweep)
    findings += _station_findings(plan, items)
    findings += _envelope_findings(plan, items, boundary, things)
    findings += _zone_findings(plan, items, sweep)
    findings += _check_findings(plan, items, things)
    desk = accuracy.desk_accuracy(
        plan,
        items,
        params=params,
        turn_error_m=estimate.turn_error_m,
        check_error_m=estimate.check_error_m,
    )
    predicted = {sid: d.radius95_m for sid, d in desk.items()}
    findings += _warnings(plan, predicted if desk_accuracy else {}, estimate)
    findings.sort(key=lambda f: (f.line, f.column, f.severity))
    return CheckResult(
        findings=findings,
        summary=_summary(plan, items, sweep, params, estimate),
        items=items,
        item_clearance_m=sweep.item_clearance(len(items)),
        things=things,
        boundary=boundary,
        violating_hulls=[sweep.hulls[h] for h in sorted(sweep.violating)],
        predicted_error_m=predicted,
    )


def _start_findings(
    plan: Plan, boundary: shapely.Polygon | None, things: list[Thing]
) -> list[Finding]:
    """The start pose must be on the free floor."""
    start = plan.start.pose
    where = f"the start ({start.x_m:g}, {start.y_m:g})"
    point = shapely.Point(start.x_m, start.y_m)
    findings = []
    if boundary is not None and not boundary.covers(point):
        findings.append(
            Finding.at(plan.start.mark, "error", f"{where} is outside the site boundary")
        )
    for thing in things:
        if thing.geometry.covers(point):
            findings.append(Finding.at(plan.start.mark, "error", f"{where} is inside {thing.name}"))
    return findings


@dataclass
class _Sweep:
    """Every swept hull, with the route item it belongs to (-1: the start footprint),
    and what the clearance checks found of them."""

    hulls: np.ndarray
    owner: np.ndarray
    sag: np.ndarray  # how far a curve's chords cut inside the true arc, per hull
    nearest: np.ndarray  # each hull's clearance to the nearest thing or edge
    violating: set[int] = field(default_factory=set)
    # The closest approach per (item, thing) pair (thing -1: the boundary), with its hull.
    per_pair: dict[tuple[int, int], tuple[float, int]] = field(default_factory=dict)
    boundary_out: dict[int, float] = field(default_factory=dict)  # per item, metres

    @staticmethod
    def of(plan: Plan, items: list[ItemGeometry]) -> _Sweep:
        start = footprint(plan.start.pose, plan.vehicle.length_m, plan.vehicle.width_m)
        hulls = np.concatenate([[shapely.Polygon(start)], *[g.hulls for g in items]])
        per_item = np.array([len(g.hulls) for g in items], dtype=int)
        owner = np.concatenate([[-1], np.repeat(np.arange(len(items)), per_item)])
        sag = np.concatenate([[0.0], np.repeat([g.sag_m for g in items], per_item)])
        return _Sweep(hulls, owner, sag, np.full(len(hulls), np.inf))

    def _too_close(self, h: int, thing: int, distance_m: float) -> None:
        self.violating.add(h)
        key = (int(self.owner[h]), thing)
        if key not in self.per_pair or distance_m < self.per_pair[key][0]:
            self.per_pair[key] = (distance_m, h)

    def against_things(self, things: list[Thing], clearance_m: float) -> None:
        if not things:
            return
        geoms = np.asarray([t.geometry for t in things])
        tree = shapely.STRtree(geoms)
        idx, dist = tree.query_nearest(self.hulls, return_distance=True, all_matches=False)
        self.nearest[idx[0]] = dist - self.sag[idx[0]]
        reach = clearance_m + float(self.sag.max())
        pairs = tree.query(self.hulls, predicate="dwithin", distance=reach)
        if not pairs.size:
            return
        dist = shapely.distance(self.hulls[pairs[0]], geoms[pairs[1]]) - self.sag[pairs[0]]
        for h, t, d in zip(pairs[0].tolist(), pairs[1].tolist(), dist.tolist(), strict=True):
            if d < clearance_m - 1e-9:
                self._too_close(h, t, d)

    def against_boundary(self, boundary: shapely.Polygon | None, clearance_m: float) -> None:
        if boundary is None:
            return
        shapely.prepare(boundary)
        hulls = self.hulls
        bdist = shapely.distance(hulls, boundary.exterior) - self.sag
        inside = shapely.within(hulls, boundary)
        self.nearest = np.minimum(self.nearest, np.where(inside, bdist, -1.0))
        coords, index = shapely.get_coordinates(hulls, return_index=True)
        vertex_out = shapely.distance(shapely.points(coords), boundary)
        out_by = np.zeros(len(hulls))
        np.maximum.at(out_by, index, vertex_out)
        # Only the few hulls outside or too near the edge need a Python look.
        for h in np.flatnonzero(~inside).tolist():
            o = int(self.owner[h])
            self.violating.add(h)
            self.boundary_out[o] = max(self.boundary_out.get(o, 0.0), float(out_by[h]), 1e-3)
        for h in np.flatnonzero(inside & (bdist < clearance_m - 1e-9)).tolist():
            self._too_close(h, -1, float(bdist[h]))

    def item_clearance(self, items: int) -> list[float | None]:
        """Each route item's least clearance (None: nothing near)."""
        out: list[float | None] = []
        for i in range(items):
            values = self.nearest[self.owner == i]
            finite = values[np.isfinite(values)]
            out.append(float(finite.min()) if finite.size else None)
        return out


def _clearance_findings(
    plan: Plan, items: list[ItemGeometry], things: list[Thing], sweep: _Sweep
) -> list[Finding]:
    """Each item that leaves the boundary, hits a thing or comes too near one: at most
    ``MAX_FINDINGS_PER_ITEM`` of them per item, then how many more."""
    clearance = plan.vehicle.clearance_m

    def where(o: int) -> tuple[Mark, str]:
        if o < 0:
            return plan.start.mark, "the vehicle at its start pose"
        item = items[o].item
        return item.mark, describe_item(item)

    findings: list[Finding] = []
    counts: dict[int, int] = {}
    for o, out in sorted(sweep.boundary_out.items()):
        mark, who = where(o)
        findings.append(Finding.at(mark, "error", f"{who} leaves the site boundary by {out:.2f} m"))
        counts[o] = counts.get(o, 0) + 1
    for (o, t), (d, h) in sorted(sweep.per_pair.items(), key=lambda kv: (kv[0][0], kv[1][0])):
        if o in sweep.boundary_out and t == -1:
            continue
        counts[o] = counts.get(o, 0) + 1
        if counts[o] > MAX_FINDINGS_PER_ITEM:
            continue
        mark, who = where(o)
        name = "the site boundary" if t == -1 else things[t].name
        if d <= 0.0 and t >= 0:
            overlap = _overlap_text(sweep.hulls[h], things[t].geometry)
            message = f"{who} hits {name}: the swept footprint {overlap}"
        else:
            message = (
                f"{who} comes {max(d, 0.0):.2f} m from {name}; the vehicle needs "
                f"{clearance:.2f} m ({clearance - max(d, 0.0):.2f} m short)"
            )
        findings.append(Finding.at(mark, "error", message))
    for o, n in counts.items():
        if n > MAX_FINDINGS_PER_ITEM:
            mark, who = where(o)
            more = f"{who}: {n - MAX_FINDINGS_PER_ITEM} more collisions not listed"
            findings.append(Finding.at(mark, "error", more))
    return findings


def _summary(
    plan: Plan,
    items: list[ItemGeometry],
    sweep: _Sweep,
    params: ControllerParams,
    estimate: EstimateParams,
) -> Summary:
    finite = sweep.nearest[np.isfinite(sweep.nearest)]
    return Summary(
        stations=len(plan.stations),
        distance_m=sum(g.length_m for g in items),
        turns=sum(1 for i in plan.route if isinstance(i, TurnItem)),
        duration_s=_duration(plan, params, estimate),
        min_clearance_m=float(max(finite.min(), 0.0)) if finite.size else None,
    )


def _station_findings(plan: Plan, items: list[ItemGeometry]) -> list[Finding]:
    findings: list[Finding] = []
    seen: dict[str, StationItem] = {}
    for g in items:
        item = g.item
        if not isinstance(item, StationItem):
            continue
        if item.id in seen:
            first = seen[item.id]
            findings.append(
                Finding.at(
                    item.mark,
                    "error",
                    f"station id '{item.id}' is used twice (first at line "
                    f"{first.mark.line}): give each station its own id",
                )
            )
        else:
            seen[item.id] = item
        pose = g.after
        if item.at is not None and item.at_mark is not None:
            dx, dy = item.at[0] - pose.x_m, item.at[1] - pose.y_m
            off = math.hypot(dx, dy)
            if off > AT_TOLERANCE_M:
                findings.append(
                    Finding.at(
                        item.at_mark,
                        "error",
                        f"station {item.id}: the route reaches "
                        f"({pose.x_m:.3f}, {pose.y_m:.3f}), {off * 1000:.0f} mm "
                        f"from at [{item.at[0]:g}, {item.at[1]:g}] (off by "
                        f"{dx:+.3f} m in x, {dy:+.3f} m in y): change the "
                        "lines before it or the station's at",
                    )
                )
        if item.heading_rad is not None and item.heading_mark is not None:
            diff = abs(wrap_angle(item.heading_rad - pose.heading_rad))
            if diff > 1e-6:
                findings.append(
                    Finding.at(
                        item.heading_mark,
                        "error",
                        f"station {item.id}: the route arrives heading "
                        f"{math.degrees(wrap_angle(pose.heading_rad)):.0f}°, not "
                        f"{math.degrees(wrap_angle(item.heading_rad)):.0f}°",
                    )
                )
    return findings


def _envelope_findings(
    plan: Plan, items: list[ItemGeometry], boundary: shapely.Polygon | None, things: list[Thing]
) -> list[Finding]:
    """Each station's robot work envelope (the plan's ``robot``: a reach around its
    base) must keep clear of the walls, the obstacles and the boundary."""
    robot = plan.robot
    if robot is None:
        return []
    findings: list[Finding] = []
    for g in items:
        if not isinstance(g.item, StationItem):
            continue
        pose = g.after
        c, s = math.cos(pose.heading_rad), math.sin(pose.heading_rad)
        cx = pose.x_m + c * robot.base_forward_m - s * robot.base_left_m
        cy = pose.y_m + s * robot.base_forward_m + c * robot.base_left_m
        base = shapely.Point(cx, cy)
        envelope = base.buffer(robot.reach_m, quad_segs=32)
        what = (
            f"station {g.item.id}: the robot's work envelope ({robot.reach_m:g} m around its "
            f"base at ({cx:.2f}, {cy:.2f}))"
        )
        for thing in things:
            if envelope.intersects(thing.geometry):
                depth = robot.reach_m - base.distance(thing.geometry)
                findings.append(
                    Finding.at(
                        g.item.mark,
                        "error",
                        f"{what} reaches {depth:.2f} m into {thing.name}: move the station, "
                        "or give the robot's true reach",
                    )
                )
        if boundary is not None and not boundary.covers(envelope):
            depth = robot.reach_m - boundary.exterior.distance(base)
            findings.append(
                Finding.at(
                    g.item.mark,
                    "error",
                    f"{what} reaches {max(depth, 0.0):.2f} m beyond the site boundary: move "
                    "the station, or give the robot's true reach",
                )
            )
    return findings


def _check_findings(plan: Plan, items: list[ItemGeometry], things: list[Thing]) -> list[Finding]:
    """Each check names landmarks the site has, that the robot can measure from there,
    and that fix the position in both axes."""
    findings: list[Finding] = []
    known = [lm.id for lm in plan.site.landmarks]
    blockers = [(t.name, t.geometry) for t in things if t.kind.solid]
    params = SightingParams()
    for g in items:
        item = g.item
        if not isinstance(item, CheckItem):
            continue
        found = []
        for landmark_id, mark in zip(item.landmarks, item.landmark_marks, strict=True):
            landmark = plan.site.landmark(landmark_id)
            if landmark is None:
                hint = (
                    f"the site's landmarks are {', '.join(known)}"
                    if known
                    else "the site has no landmarks: add them under site.landmarks"
                )
                findings.append(
                    Finding.at(
                        mark,
                        "error",
                        f"{describe_item(item)}: no landmark '{landmark_id}'; {hint}",
                    )
                )
                continue
            found.append(landmark)
            problem = sight_problem(landmark, g.after.x_m, g.after.y_m, blockers, params)
            if problem is not None:
                findings.append(
                    Finding.at(
                        mark,
                        "error",
                        f"{describe_item(item)}: the robot cannot measure '{landmark_id}' from "
                        f"({g.after.x_m:.2f}, {g.after.y_m:.2f}): {problem}",
                    )
                )
        if found and len(found) == len(item.landmarks):
            axis = unfixed_axis(found)
            if axis is not None:
                findings.append(
                    Finding.at(
                        item.mark,
                        "warning",
                        f"{describe_item(item)} measures no landmark across {axis}: the "
                        f"position along {axis} stays as dead reckoning left it; add a face "
                        "at right angles or a mark",
                    )
                )
    return findings


def _warnings(plan: Plan, predicted: dict[str, float], e: EstimateParams) -> list[Finding]:
    findings: list[Finding] = []
    last_direction = 0.0
    turns_since = 0
    for item in plan.route:
        if isinstance(item, LineItem):
            direction = math.copysign(1.0, item.distance_m)
            if last_direction and direction != last_direction:
                findings.append(
                    Finding.at(
                        item.mark,
                        "warning",
                        f"{describe_item(item)} reverses: the slack in the "
                        "tracks makes the next moves about three times less "
                        "accurate; take it up with a short move",
                    )
                )
            last_direction = direction
        elif isinstance(item, TurnItem):
            turns_since += 1
            if last_direction < 0:
                findings.append(
                    Finding.at(
                        item.mark,
                        "warning",
                        f"{describe_item(item)} drives forward after a "
                        "reverse: the slack in the tracks makes it about "
                        "three times less accurate; take it up with a short "
                        "forward move first",
                    )
                )
            last_direction = 1.0
        elif isinstance(item, StationItem):
            if turns_since > e.max_turns_between_stations:
                findings.append(
                    Finding.at(
                        item.mark,
                        "warning",
                        f"station {item.id} comes after {turns_since} turns; "
                        "each turn costs about ±30 mm (paper 3.5): fewer "
                        "turns between stations keep it accurate",
                    )
                )
            turns_since = 0
            error = predicted.get(item.id, 0.0)
            if error > plan.tolerance_m:
                findings.append(
                    Finding.at(
                        item.mark,
                        "warning",
                        f"station {item.id} may miss its ±{plan.tolerance_m * 1000:.0f} "
                        f"mm tolerance: dead reckoning may leave it up to "
                        f"{error * 1000:.0f} mm off (95 %); add a landmark check "
                        "or shorten the route to it",
                    )
                )
    return findings


def _duration(plan: Plan, params: ControllerParams, e: EstimateParams) -> float:
    lin, cur = params.linear, params.curve
    hold = params.stopped_hold_s
    total = 0.0
    for item in plan.route:
        if isinstance(item, LineItem):
            # Cruise, plus half the ramp up and down each, plus the creep at the end.
            total += (
                abs(item.distance_m) / lin.cruise_speed_mps
                + lin.ramp_time_s
                + lin.creep_distance_m / lin.creep_speed_mps
                + hold
            )
        elif isinstance(item, TurnItem):
            bias_wait = (
                params.gyro.rest_settle_s + params.gyro.bias_min_samples * params.nominal_period_s
            )
            total += (
                (math.pi / 2) / cur.cruise_rate_radps
                + cur.ramp_time_s
                + cur.closing_angle_rad / cur.closing_rate_radps
                + bias_wait
                + hold
            )
        elif isinstance(item, CheckItem):
            total += e.check_time_s
        else:
            total += 2 * e.legs_travel_s + item.duration_s
    return total
