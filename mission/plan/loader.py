"""The plan loader: located YAML nodes to a :class:`Plan`, every problem at its line and column.

It does not stop at the first problem: it reports every missing, unknown,
mistyped or out-of-range value it can find, so that an operator fixes a plan in
one pass. A value that is wrong is left out of the model (the plan is then
``None``); the checker runs only on a plan that loaded cleanly.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import TypeVar

from mission.common.findings import Finding, Mark
from mission.common.reader import (
    MAX_COORDINATE_M,
    MAX_POLYGON_POINTS,
    kind_of,
    parse_located,
    shown_value,
    unknown_key,
)
from mission.common.reader import Invalid as _Invalid
from mission.common.reader import Reader as _Reader
from mission.common.reader import Tries as _Tries
from mission.common.units import DRAWING_UNITS
from mission.common.yaml_source import Node, NodeMap, NodeScalar, read_text
from mission.plan.model import (
    CheckItem,
    DrawingRef,
    Landmark,
    LineItem,
    Obstacle,
    Plan,
    RobotSpec,
    RouteItem,
    Site,
    Start,
    StationItem,
    TurnItem,
    VehicleSpec,
    Wall,
    Zone,
)
from vehicle.pose import Pose

__all__ = ["LoadResult", "load_plan", "parse_plan"]

FORMAT_VERSION = 1

T = TypeVar("T")


@dataclass
class LoadResult:
    """The plan (``None`` when it has errors) and every finding about it."""

    plan: Plan | None
    findings: list[Finding] = field(default_factory=list)

    @property
    def errors(self) -> list[Finding]:
        return [f for f in self.findings if f.severity == "error"]


# --- the schema --------------------------------------------------------------


def _read_plan(r: _Reader, root: Node) -> Plan:
    top = r.mapping(
        root,
        "the plan",
        ("plan", "name", "site", "start"),
        ("route", "stations", "vehicle", "tolerance", "robot", "drawing"),
    )
    parts: dict[str, object] = {}
    # Each optional part read on its own: a wrong one is reported, the others still read.
    readers: dict[str, Callable[[Node], object]] = {
        "plan": lambda n: _read_version(r, n),
        "name": lambda n: r.text(n, "name"),
        "site": lambda n: _read_site(r, n),
        "vehicle": lambda n: _read_vehicle(r, n),
        "tolerance": lambda n: r.number(n, "tolerance", low=0.0, low_open=True, high=1.0, unit="m"),
        "start": lambda n: _read_start(r, n),
        "robot": lambda n: _read_robot(r, n),
        "drawing": lambda n: _read_drawing(r, n),
    }
    for key, read in readers.items():
        if key in top:
            with contextlib.suppress(_Invalid):
                parts["version" if key == "plan" else key] = read(top[key][1])

    def attempt(key: str, read: Callable[[], object]) -> None:
        with contextlib.suppress(_Invalid):
            parts[key] = read()

    if "route" in top and "stations" in top:
        r.error(
            top["stations"][0],
            "the plan has both a route and stations: give a route (to run it) or stations "
            "by coordinates (for `trackpilot plan route` to route), not both",
        )
    elif "route" in top:
        attempt("route", lambda: _read_route(r, top["route"][1]))
    elif "stations" in top:
        attempt("targets", lambda: _read_targets(r, top["stations"][1]))
    elif isinstance(root, NodeMap):
        r.error(
            root.mark,
            "the plan is missing the required key 'route' (or 'stations' with coordinates, "
            "for `trackpilot plan route` to route)",
        )
    if r.findings:
        raise _Invalid()
    return Plan(
        version=parts["version"],  # type: ignore[arg-type]
        name=parts["name"],  # type: ignore[arg-type]
        site=parts["site"],  # type: ignore[arg-type]
        start=parts["start"],  # type: ignore[arg-type]
        route=parts.get("route", ()),  # type: ignore[arg-type]
        vehicle=parts.get("vehicle", VehicleSpec()),  # type: ignore[arg-type]
        tolerance_m=parts.get("tolerance", 0.05),  # type: ignore[arg-type]
        targets=parts.get("targets", ()),  # type: ignore[arg-type]
        targets_mark=top["stations"][0] if "stations" in top else None,
        robot=parts.get("robot"),  # type: ignore[arg-type]
        drawing=parts.get("drawing"),  # type: ignore[arg-type]
    )


def _read_drawing(r: _Reader, node: Node) -> DrawingRef:
    """``drawing:``, written by ``plan import``: the drawing's file, hash, units, frame."""
    found = r.mapping(node, "drawing", ("file", "sha256", "units"), ("origin", "rotation"))
    tries = _Tries()
    file = tries(lambda: r.text(found["file"][1], "drawing file"), "")
    digest = tries(lambda: r.text(found["sha256"][1], "drawing sha256"), "")
    units = tries(lambda: r.text(found["units"][1], "drawing units"), "m")
    if units not in DRAWING_UNITS:
        r.error(
            found["units"][1].mark,
            f"drawing units must be one of {', '.join(DRAWING_UNITS)}, not {units!r}",
        )
        tries.failed = True
    origin = tries(
        lambda: r.optional(found, "origin", lambda n: r.point(n, "drawing origin"), (0.0, 0.0)),
        (0.0, 0.0),
    )
    rotation = tries(
        lambda: r.optional(
            found,
            "rotation",
            lambda n: r.number(n, "drawing rotation", low=-360.0, high=360.0, unit="°"),
            0.0,
        ),
        0.0,
    )
    tries.check()
    if "/" in file or "\\" in file or file in (".", ".."):
        raise r.error(found["file"][1].mark, "drawing file must be a file name beside the plan")
    return DrawingRef(file, digest, units, DRAWING_UNITS[units].metres, origin, rotation)


def _read_robot(r: _Reader, node: Node) -> RobotSpec:
    found = r.mapping(node, "robot", ("reach",), ("base",))
    tries = _Tries()
    reach = tries(
        lambda: r.number(
            found["reach"][1], "robot reach", low=0.0, low_open=True, high=5.0, unit="m"
        ),
        1.0,
    )
    base = tries(
        partial(r.optional, found, "base", lambda n: r.point(n, "robot base"), (0.0, 0.0)),
        (0.0, 0.0),
    )
    tries.check()
    if math.hypot(*base) > 5.0:
        raise r.error(found["base"][1].mark, "robot base must be within 5 m of the reference point")
    return RobotSpec(reach, base[0], base[1], node.mark)


def _read_version(r: _Reader, node: Node) -> int:
    version = r.integer(node, "plan (the format version)")
    if version != FORMAT_VERSION:
        raise r.error(
            node.mark,
            f"plan format version {version} is not supported; "
            f"this trackpilot reads version {FORMAT_VERSION}",
        )
    return version


def _read_site(r: _Reader, node: Node) -> Site:
    found = r.mapping(
        node,
        "site",
        ("boundary",),
        ("walls", "wall_thickness", "obstacles", "landmarks", "zones"),
    )
    tries = _Tries()
    landmarks: tuple[Landmark, ...] = ()
    if "landmarks" in found:
        landmarks = tries(lambda: _read_landmarks(r, found["landmarks"][1]), ())
    boundary: tuple[tuple[float, float], ...] = ()
    if "boundary" in found:
        node_b = found["boundary"][1]
        boundary = tries(lambda: r.points(node_b, "site boundary", min_points=3), ())
    thickness = tries(
        lambda: r.optional(
            found,
            "wall_thickness",
            lambda n: r.number(n, "wall_thickness", low=0.0, low_open=True, high=2.0, unit="m"),
            0.15,
        ),
        0.15,
    )
    walls: list[Wall] = []
    if "walls" in found:
        wall_nodes: Sequence[Node] = tries(
            lambda: r.sequence(found["walls"][1], "walls", max_items=MAX_POLYGON_POINTS), ()
        )
        walls = tries.each(
            lambda wall, i: Wall(r.points(wall, f"wall {i + 1}", min_points=2), wall.mark),
            wall_nodes,
        )
    obstacles: list[Obstacle] = []
    if "obstacles" in found:
        obstacle_nodes: Sequence[Node] = tries(
            lambda: r.sequence(found["obstacles"][1], "obstacles", max_items=MAX_POLYGON_POINTS),
            (),
        )
        obstacles = tries.each(lambda item, i: _read_obstacle(r, item, i), obstacle_nodes)
    zones: list[Zone] = []
    if "zones" in found:
        zone_nodes: Sequence[Node] = tries(
            lambda: r.sequence(found["zones"][1], "zones", max_items=MAX_POLYGON_POINTS), ()
        )
        zones = tries.each(lambda item, i: _read_zone(r, item, i), zone_nodes)
    tries.check()
    if "boundary" not in found:
        raise _Invalid()
    return Site(
        boundary=boundary,
        boundary_mark=found["boundary"][1].mark,
        walls=tuple(walls),
        wall_thickness_m=thickness,
        obstacles=tuple(obstacles),
        landmarks=landmarks,
        zones=tuple(zones),
    )


ZONE_KINDS = ("keep-out", "slow", "no-legs")


def _read_zone(r: _Reader, node: Node, i: int) -> Zone:
    what = f"zone {i + 1}"
    found = r.mapping(node, what, ("name", "kind", "polygon"), ("speed",))
    tries = _Tries()
    name = tries(lambda: r.text(found["name"][1], f"{what}: name", allow_numbers=True), "")
    kind = tries(lambda: r.text(found["kind"][1], f"{what}: kind"), "")
    if kind and kind not in ZONE_KINDS:
        tries.failed = True
        r.error(
            found["kind"][1].mark,
            f"{what}: kind must be one of {', '.join(ZONE_KINDS)}, not {kind!r}",
        )
    nothing: tuple[tuple[float, float], ...] = ()
    polygon = tries(
        lambda: r.points(found["polygon"][1], f"{what}: polygon", min_points=3), nothing
    )
    speed = None
    if "speed" in found:
        speed = tries(
            lambda: r.number(
                found["speed"][1], f"{what}: speed", low=0.0, low_open=True, high=0.07, unit="m/s"
            ),
            None,
        )
        if kind and kind != "slow":
            tries.failed = True
            r.error(found["speed"][0], f"{what}: only a slow zone has a speed; this one is {kind}")
    elif kind == "slow":
        tries.failed = True
        r.error(node.mark, f"{what}: a slow zone needs speed, in m/s (at most the cruise 0.07)")
    tries.check()
    return Zone(name, kind, polygon, node.mark, speed)


def _read_landmarks(r: _Reader, node: Node) -> tuple[Landmark, ...]:
    """``site.landmarks``: wall faces (two points) and marks (one point), each with an id."""
    out: list[Landmark] = []
    bad = False
    seen: dict[str, Landmark] = {}
    for i, item in enumerate(r.sequence(node, "landmarks", max_items=MAX_POLYGON_POINTS)):
        what = f"landmark {i + 1}"
        try:
            found = r.mapping(item, what, ("id",), ("face", "mark"))
            landmark_id = r.text(found["id"][1], f"{what}: id", allow_numbers=True, max_len=64)
            if ("face" in found) == ("mark" in found):
                raise r.error(
                    item.mark,
                    f"{what} ('{landmark_id}') needs exactly one of 'face: [[x, y], [x, y]]' "
                    "(two points on a wall face) or 'mark: [x, y]'",
                )
            if "face" in found:
                points = r.points(found["face"][1], f"{what}: face", min_points=2)
                if len(points) != 2:
                    raise r.error(
                        found["face"][1].mark,
                        f"{what}: a face is two points on the wall face, not {len(points)}",
                    )
                if math.dist(points[0], points[1]) < 0.1:
                    raise r.error(
                        found["face"][1].mark,
                        f"{what}: the face's two points are "
                        f"{math.dist(points[0], points[1]) * 1000:.0f} mm apart; give points "
                        "at least 0.1 m apart along the face",
                    )
                landmark = Landmark(landmark_id, "face", points, item.mark)
            else:
                point = r.point(found["mark"][1], f"{what}: mark")
                landmark = Landmark(landmark_id, "mark", (point,), item.mark)
        except _Invalid:
            bad = True
            continue
        if landmark.id in seen:
            bad = True
            r.error(
                item.mark,
                f"landmark id '{landmark.id}' is used twice (first at line "
                f"{seen[landmark.id].mark.line}): give each landmark its own id",
            )
        seen.setdefault(landmark.id, landmark)
        out.append(landmark)
    if bad:
        raise _Invalid()
    return tuple(out)


def _read_obstacle(r: _Reader, node: Node, i: int) -> Obstacle:
    found = r.mapping(node, f"obstacle {i + 1}", ("polygon",), ("name",))
    name = r.optional(
        found,
        "name",
        lambda n: r.text(n, f"name of obstacle {i + 1}", allow_numbers=True),
        f"obstacle {i + 1}",
    )
    if "polygon" not in found:
        raise _Invalid()
    polygon = r.points(found["polygon"][1], f"polygon of obstacle '{name}'", min_points=3)
    return Obstacle(name=name, polygon=polygon, mark=node.mark)


def _read_vehicle(r: _Reader, node: Node) -> VehicleSpec:
    found = r.mapping(node, "vehicle", (), ("length", "width", "turn_radius", "clearance"))
    d = VehicleSpec()
    tries = _Tries()
    values: dict[str, float] = {}
    for key, low, high, default in (
        ("length", 0.5, 10.0, d.length_m),
        ("width", 0.3, 5.0, d.width_m),
        ("turn_radius", 0.5, 20.0, d.turn_radius_m),
        ("clearance", 0.0, 2.0, d.clearance_m),
    ):

        def metres(n: Node, k: str = key, lo: float = low, hi: float = high) -> float:
            return r.number(n, f"vehicle {k}", low=lo, high=hi, unit="m")

        values[key] = tries(partial(r.optional, found, key, metres, default), default)
    tries.check()
    return VehicleSpec(
        length_m=values["length"],
        width_m=values["width"],
        turn_radius_m=values["turn_radius"],
        clearance_m=values["clearance"],
    )


def _read_heading(r: _Reader, node: Node, what: str) -> float:
    degrees = r.number(node, what, low=-360.0, high=360.0, unit="°")
    if abs(degrees / 90.0 - round(degrees / 90.0)) > 1e-9:
        raise r.error(
            node.mark,
            f"{what} must be a multiple of 90° (the route is wall-aligned), got {degrees:g}°",
        )
    return math.radians(round(degrees / 90.0) * 90.0)


def _read_start(r: _Reader, node: Node) -> Start:
    found = r.mapping(node, "start", ("x", "y", "heading"), ())
    lim = MAX_COORDINATE_M
    values: dict[str, float] = {}
    for key in ("x", "y"):
        if key in found:
            with contextlib.suppress(_Invalid):
                values[key] = r.number(found[key][1], f"start {key}", low=-lim, high=lim, unit="m")
    if "heading" in found:
        with contextlib.suppress(_Invalid):
            values["heading"] = _read_heading(r, found["heading"][1], "start heading")
    if len(values) != 3:
        raise _Invalid()
    return Start(Pose(values["x"], values["y"], values["heading"]), node.mark)


_ROUTE_KINDS = ("line", "turn", "station", "check")


def _read_route(r: _Reader, node: Node) -> tuple[RouteItem, ...]:
    items = r.sequence(node, "route", min_items=1)
    tries = _Tries()
    route = tries.each(lambda item, i: _read_route_item(r, item, i), items)
    tries.check()
    return tuple(route)


def _read_route_item(r: _Reader, node: Node, i: int) -> RouteItem:
    what = f"route item {i + 1}"
    if not isinstance(node, NodeMap):
        raise r.error(
            node.mark,
            f"{what} must be one of 'line: ...', 'turn: ...', 'station: ...' or 'check: ...', "
            f"not {kind_of(node)}",
        )
    if len(node.items) != 1:
        keys = ", ".join(f"'{k}'" for k, _, _ in node.items) or "none"
        raise r.error(
            node.mark,
            f"{what} must have exactly one of 'line', 'turn', 'station', 'check'; "
            f"it has {keys} (start each item with its own '- ')",
        )
    key, key_mark, value = node.items[0]
    if key not in _ROUTE_KINDS:
        raise r.error(key_mark, unknown_key(key, what, _ROUTE_KINDS))
    if key == "line":
        distance = r.number(value, f"{what}: line", low=-1000.0, high=1000.0, unit="m")
        if distance == 0.0:
            raise r.error(
                value.mark, f"{what}: a line of 0 m does nothing; remove it or give it a length"
            )
        return LineItem(distance, key_mark, i)
    if key == "turn":
        return _read_turn(r, value, key_mark, i, what)
    if key == "check":
        return _read_check(r, value, key_mark, i, what)
    return _read_station(r, value, key_mark, i, what)


def _read_check(r: _Reader, node: Node, key_mark: Mark, i: int, what: str) -> CheckItem:
    """``check: {landmarks: [A, B]}``: stop, measure the landmarks, correct the estimate."""
    found = r.mapping(node, f"{what}: check", ("landmarks",), ())
    if "landmarks" not in found:
        raise _Invalid()
    seq = r.sequence(found["landmarks"][1], f"{what}: check landmarks", min_items=1)
    ids: list[str] = []
    marks: list[Mark] = []
    for k, item in enumerate(seq):
        ids.append(r.text(item, f"{what}: check landmark {k + 1}", allow_numbers=True, max_len=64))
        marks.append(item.mark)
    return CheckItem(tuple(ids), tuple(marks), key_mark, i)


def _read_direction(r: _Reader, node: Node, what: str) -> int:
    value = node.value if isinstance(node, NodeScalar) else None
    if value == "left":
        return 1
    if value == "right":
        return -1
    raise r.error(node.mark, f"{what} must be 'left' or 'right', not {shown_value(node)}")


def _read_turn(r: _Reader, node: Node, key_mark: Mark, i: int, what: str) -> TurnItem:
    if isinstance(node, NodeScalar):
        return TurnItem(_read_direction(r, node, f"{what}: turn"), None, key_mark, i)
    found = r.mapping(node, f"{what}: turn", ("direction",), ("radius",))
    tries = _Tries()
    direction = None
    if "direction" in found:
        node_d = found["direction"][1]
        direction = tries(lambda: _read_direction(r, node_d, f"{what}: turn direction"), None)
    radius = tries(
        lambda: r.optional(
            found,
            "radius",
            lambda n: r.number(n, f"{what}: turn radius", low=0.5, high=20.0, unit="m"),
            None,
        ),
        None,
    )
    tries.check()
    if direction is None:
        raise _Invalid()
    return TurnItem(direction, radius, key_mark, i)


def _read_targets(r: _Reader, node: Node) -> tuple[StationItem, ...]:
    """``stations:``: stations by coordinates, in the order the mission visits them."""
    items = r.sequence(node, "stations", min_items=1, noun="station")
    tries = _Tries()
    targets = tries.each(
        lambda item, i: _read_station(
            r, item, item.mark, i, f"stations item {i + 1}", need_at=True
        ),
        items,
    )
    seen: dict[str, StationItem] = {}
    for target in targets:
        if target.id in seen:
            tries.failed = True
            r.error(
                target.mark,
                f"station id '{target.id}' is used twice (first at line "
                f"{seen[target.id].mark.line}): give each station its own id",
            )
        seen.setdefault(target.id, target)
    tries.check()
    return tuple(targets)


def _read_station(
    r: _Reader, node: Node, key_mark: Mark, i: int, what: str, *, need_at: bool = False
) -> StationItem:
    found = r.mapping(
        node,
        what if need_at else f"{what}: station",
        ("id", "at") if need_at else ("id",),
        ("heading", "work", "duration") if need_at else ("at", "heading", "work", "duration"),
    )
    bad = False
    values: dict[str, object] = {}
    readers: dict[str, Callable[[Node], object]] = {
        "id": lambda n: r.text(n, f"{what}: station id", allow_numbers=True, max_len=64),
        "at": lambda n: r.point(n, f"{what}: station at"),
        "heading": lambda n: _read_heading(r, n, f"{what}: station heading"),
        "work": lambda n: r.text(n, f"{what}: station work", allow_numbers=True),
        "duration": lambda n: r.number(
            n, f"{what}: station duration", low=0.0, high=24 * 3600.0, unit="s"
        ),
    }
    for key, read in readers.items():
        if key in found:
            try:
                values[key] = read(found[key][1])
            except _Invalid:
                bad = True
    if bad or "id" not in values or (need_at and "at" not in values):
        raise _Invalid()
    return StationItem(
        id=values["id"],  # type: ignore[arg-type]
        mark=key_mark,
        index=i,
        at=values.get("at"),  # type: ignore[arg-type]
        at_mark=found["at"][1].mark if "at" in found else None,
        heading_rad=values.get("heading"),  # type: ignore[arg-type]
        heading_mark=found["heading"][1].mark if "heading" in found else None,
        work=values.get("work", ""),  # type: ignore[arg-type]
        duration_s=values.get("duration", 0.0),  # type: ignore[arg-type]
    )


def parse_plan(text: str) -> LoadResult:
    """Load a plan from YAML text."""
    plan, findings = parse_located(text, _Reader(), _read_plan)
    return LoadResult(plan, findings)


def load_plan(path: Path) -> LoadResult:
    """Load a plan file; :class:`PlanFileError` when the file cannot be read at all."""
    return parse_plan(read_text(path))
