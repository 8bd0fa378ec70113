"""The site plan, version 1 (``docs/plans.md``): immutable, SI units.

Lengths are metres and angles radians inside; the YAML's degrees are converted once,
in the loader. Every element keeps the :class:`Mark` of the YAML node it came from,
so that the checker can put each finding on its line.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from mission.common.findings import Mark
from vehicle.pose import Pose

__all__ = [
    "CheckItem",
    "Landmark",
    "LineItem",
    "Obstacle",
    "Plan",
    "RouteItem",
    "Site",
    "Start",
    "StationItem",
    "TurnItem",
    "VehicleSpec",
    "Wall",
    "Zone",
]

Point = tuple[float, float]


@dataclass(frozen=True, slots=True)
class Wall:
    """An interior wall: a polyline of its centre line."""

    points: tuple[Point, ...]
    mark: Mark


@dataclass(frozen=True, slots=True)
class Obstacle:
    """A column, stacked material, an opening: a polygon the footprint must keep clear of."""

    name: str
    polygon: tuple[Point, ...]
    mark: Mark


@dataclass(frozen=True, slots=True)
class Zone:
    """An area with a rule: ``keep-out`` (the footprint never enters), ``slow`` (lines
    that enter it run at ``speed_mps`` at most), ``no-legs`` (no station in it)."""

    name: str
    kind: str  # "keep-out", "slow" or "no-legs"
    polygon: tuple[Point, ...]
    mark: Mark
    speed_mps: float | None = None  # slow zones only


@dataclass(frozen=True, slots=True)
class Landmark:
    """Something with known coordinates that the robot can measure from the vehicle.

    A ``face`` is a wall face: the segment ``points[0]`` to ``points[1]`` on it (the
    robot measures its distance and angle to the face's line). A ``mark`` is a point
    (a plumb mark, a target plate): the robot measures where it is from the vehicle.
    """

    id: str
    kind: str  # "face" or "mark"
    points: tuple[Point, ...]
    mark: Mark

    @property
    def face_angle_rad(self) -> float:
        """A face's direction, from its first point to its second (its normal, the
        direction its distance is measured along, is this plus 90°)."""
        (ax, ay), (bx, by) = self.points
        return math.atan2(by - ay, bx - ax)


@dataclass(frozen=True, slots=True)
class Site:
    """Where the vehicle may drive."""

    boundary: tuple[Point, ...]
    boundary_mark: Mark
    walls: tuple[Wall, ...] = ()
    wall_thickness_m: float = 0.15
    obstacles: tuple[Obstacle, ...] = ()
    landmarks: tuple[Landmark, ...] = ()
    zones: tuple[Zone, ...] = ()

    def landmark(self, landmark_id: str) -> Landmark | None:
        return next((lm for lm in self.landmarks if lm.id == landmark_id), None)


@dataclass(frozen=True, slots=True)
class VehicleSpec:
    """The vehicle as the plan sees it: footprint, turn radius, required clearance."""

    length_m: float = 2.2
    width_m: float = 1.3
    turn_radius_m: float = 1.5  # the paper's curve radius
    clearance_m: float = 0.20


@dataclass(frozen=True, slots=True)
class RobotSpec:
    """The robot's work envelope: a reach around its base, which stands ``base`` from
    the vehicle's reference point (forward, left). Each station's envelope must keep
    clear of walls, obstacles and the boundary, like the footprint."""

    reach_m: float
    base_forward_m: float = 0.0
    base_left_m: float = 0.0
    mark: Mark | None = None


@dataclass(frozen=True, slots=True)
class Start:
    """Where the vehicle starts (its heading a multiple of 90°), and where the plan says so."""

    pose: Pose
    mark: Mark


@dataclass(frozen=True, slots=True)
class LineItem:
    """Straight along the heading; negative reverses."""

    distance_m: float
    mark: Mark
    index: int


@dataclass(frozen=True, slots=True)
class TurnItem:
    """A 90° curve, left (+1) or right (-1), at a radius (``None``: the vehicle's)."""

    direction: int
    radius_m: float | None
    mark: Mark
    index: int

    @property
    def angle_rad(self) -> float:
        return self.direction * math.pi / 2


@dataclass(frozen=True, slots=True)
class StationItem:
    """A processing position: legs down, the robot works, legs up."""

    id: str
    mark: Mark
    index: int
    at: Point | None = None
    at_mark: Mark | None = None
    heading_rad: float | None = None
    heading_mark: Mark | None = None
    work: str = ""
    duration_s: float = 0.0


@dataclass(frozen=True, slots=True)
class CheckItem:
    """The vehicle stops here and the robot measures the landmarks; the estimate is
    corrected from them (with the improved controller's filter)."""

    landmarks: tuple[str, ...]
    landmark_marks: tuple[Mark, ...]
    mark: Mark
    index: int


RouteItem = LineItem | TurnItem | StationItem | CheckItem


@dataclass(frozen=True, slots=True)
class DrawingRef:
    """The drawing a site was imported from (``drawing:``): its file beside the plan, its
    SHA-256, its units, and where the site's frame lies in it: the site's origin at
    ``origin`` (drawing units) and its x axis along ``rotation_deg``. A point of the site
    at ``s`` metres is at ``origin + R(rotation) s / metres_per_unit`` in the drawing."""

    file: str
    sha256: str
    units: str
    metres_per_unit: float
    origin: tuple[float, float] = (0.0, 0.0)
    rotation_deg: float = 0.0

    def to_drawing(self, x_m: float, y_m: float) -> tuple[float, float]:
        """A site point in the drawing's own coordinates and units."""
        turn = math.radians(self.rotation_deg)
        c, s = math.cos(turn), math.sin(turn)
        k = 1.0 / self.metres_per_unit
        return (
            self.origin[0] + k * (c * x_m - s * y_m),
            self.origin[1] + k * (s * x_m + c * y_m),
        )


@dataclass(frozen=True, slots=True)
class Plan:
    """A whole site plan."""

    version: int
    name: str
    site: Site
    start: Start
    route: tuple[RouteItem, ...]
    vehicle: VehicleSpec = field(default_factory=VehicleSpec)
    tolerance_m: float = 0.05
    # A plan for the router gives its stations by coordinates in place of a route
    # (``stations:``); ``route`` is then empty until ``trackpilot plan route`` makes one.
    targets: tuple[StationItem, ...] = ()
    targets_mark: Mark | None = None
    robot: RobotSpec | None = None  # its work envelope, checked at each station
    drawing: DrawingRef | None = None  # the drawing it was imported from, if any

    @property
    def stations(self) -> tuple[StationItem, ...]:
        return tuple(item for item in self.route if isinstance(item, StationItem))


def describe_item(item: RouteItem) -> str:
    """A route item as an operator reads it: ``route item 3 (line 6.0 m, line 14)``."""
    match item:
        case LineItem(distance_m=d):
            what = f"line {d:g} m"
        case TurnItem(direction=direction, radius_m=radius):
            side = "left" if direction > 0 else "right"
            what = f"turn {side}" + ("" if radius is None else f" at {radius:g} m")
        case StationItem(id=station_id):
            what = f"station {station_id}"
        case CheckItem(landmarks=ids):
            what = "check " + ", ".join(ids)
    return f"route item {item.index + 1} ({what}, line {item.mark.line})"
