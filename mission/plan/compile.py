"""Compile a plan into the movement commands the controller core executes, with nominal poses.

The vocabulary is the paper's (sections 1 and 3): set the start pose, lines,
90° turns, and at each station legs down, the robot's work, legs up. ``work``
is not a vehicle command: the executor hands it to the robot.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

import shapely

from mission.plan.geometry import ItemGeometry
from mission.plan.model import CheckItem, LineItem, Plan, RouteItem, StationItem, TurnItem
from vehicle.commands import LegsDown, LegsUp, Line, SetPose, Turn
from vehicle.pose import Pose

__all__ = [
    "CheckStep",
    "LegsDownStep",
    "LegsUpStep",
    "LineStep",
    "SetPoseStep",
    "Step",
    "TurnStep",
    "WorkStep",
    "compile_plan",
]


@dataclass(frozen=True, slots=True)
class _Step:
    """What every step has: its place in the mission and where the plan puts the
    vehicle after it. ``kind`` names the variant in the run log."""

    index: int
    pose_after: Pose

    @property
    def item(self) -> RouteItem | None:
        """The route item the step comes from (None for the opening set pose)."""
        return None


@dataclass(frozen=True, slots=True)
class SetPoseStep(_Step):
    """The operator's start pose, given to the vehicle."""

    command: SetPose
    kind: ClassVar[str] = "set_pose"

    def describe(self) -> str:
        return "set pose (start)"


@dataclass(frozen=True, slots=True)
class LineStep(_Step):
    line: LineItem
    command: Line
    kind: ClassVar[str] = "line"

    @property
    def item(self) -> RouteItem:
        return self.line

    def describe(self) -> str:
        speed = self.command.speed_mps
        slow = "" if speed is None else f" at {speed:g} m/s"
        return f"line {self.line.distance_m:+g} m{slow}"


@dataclass(frozen=True, slots=True)
class TurnStep(_Step):
    turn: TurnItem
    command: Turn  # its radius always given: the item's, or the vehicle's
    kind: ClassVar[str] = "turn"

    @property
    def item(self) -> RouteItem:
        return self.turn

    def describe(self) -> str:
        side = "left" if self.turn.direction > 0 else "right"
        radius = "" if self.turn.radius_m is None else f" at {self.turn.radius_m:g} m"
        return f"turn {side}{radius}"


@dataclass(frozen=True, slots=True)
class _StationStep(_Step):
    station: StationItem

    @property
    def item(self) -> RouteItem:
        return self.station


@dataclass(frozen=True, slots=True)
class LegsDownStep(_StationStep):
    command: LegsDown = field(default_factory=LegsDown)
    kind: ClassVar[str] = "legs_down"

    def describe(self) -> str:
        return f"legs down at {self.station.id}"


@dataclass(frozen=True, slots=True)
class WorkStep(_StationStep):
    """The robot's work at a station: not a vehicle command, the executor hands it on."""

    kind: ClassVar[str] = "work"

    def describe(self) -> str:
        label = self.station.work or "work"
        return f"robot {label} at {self.station.id}, {self.station.duration_s:g} s"


@dataclass(frozen=True, slots=True)
class LegsUpStep(_StationStep):
    command: LegsUp = field(default_factory=LegsUp)
    kind: ClassVar[str] = "legs_up"

    def describe(self) -> str:
        return f"legs up at {self.station.id}"


@dataclass(frozen=True, slots=True)
class CheckStep(_Step):
    """The robot sights landmarks; the vehicle fuses what it measured."""

    check: CheckItem
    kind: ClassVar[str] = "check"

    @property
    def item(self) -> RouteItem:
        return self.check

    def describe(self) -> str:
        return "check " + ", ".join(self.check.landmarks)


Step = SetPoseStep | LineStep | TurnStep | LegsDownStep | WorkStep | LegsUpStep | CheckStep


def compile_plan(plan: Plan, items: list[ItemGeometry]) -> list[Step]:
    """The mission's steps; ``items`` is ``trace_route(plan, ...)``."""
    start = plan.start.pose
    steps: list[Step] = [SetPoseStep(0, start, SetPose(start))]
    slow = [
        (shapely.Polygon(z.polygon), z.speed_mps)
        for z in plan.site.zones
        if z.kind == "slow" and z.speed_mps is not None and len(set(z.polygon)) >= 3
    ]
    for g in items:
        item, at = g.item, g.after
        if isinstance(item, LineItem):
            # A line whose swept footprint enters a slow zone runs at its speed throughout.
            limits = [v for zone, v in slow if any(zone.intersects(h) for h in g.hulls)]
            line = Line(item.distance_m, speed_mps=min(limits) if limits else None)
            steps.append(LineStep(len(steps), at, item, line))
        elif isinstance(item, TurnItem):
            turn = Turn(item.angle_rad, item.radius_m or plan.vehicle.turn_radius_m)
            steps.append(TurnStep(len(steps), at, item, turn))
        elif isinstance(item, CheckItem):
            steps.append(CheckStep(len(steps), at, item))
        else:
            steps.append(LegsDownStep(len(steps), at, item))
            steps.append(WorkStep(len(steps), at, item))
            steps.append(LegsUpStep(len(steps), at, item))
    return steps
