"""Compile a plan into the movement commands the controller core executes, with nominal poses.

The vocabulary is the paper's (sections 1 and 3): set the start pose, lines,
90° turns, and at each station legs down, the robot's work, legs up. ``work``
is not a vehicle command: the executor hands it to the robot.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from mission.plan.geometry import ItemGeometry
from mission.plan.model import CheckItem, LineItem, Plan, RouteItem, StationItem, TurnItem
from vehicle.commands import Command, LegsDown, LegsUp, Line, SetPose, Turn
from vehicle.pose import Pose

__all__ = ["Step", "StepKind", "compile_plan"]

StepKind = Literal["set_pose", "line", "turn", "legs_down", "work", "legs_up", "check"]


@dataclass(frozen=True, slots=True)
class Step:
    """One step of a mission: a vehicle command, or the robot's work at a station."""

    index: int
    kind: StepKind
    command: Command | None  # None for "work"
    pose_after: Pose
    item: RouteItem | None  # None for the opening set_pose
    station: StationItem | None = None
    check: CheckItem | None = None

    def describe(self) -> str:
        match self.kind:
            case "set_pose":
                return "set pose (start)"
            case "line":
                assert isinstance(self.item, LineItem)
                return f"line {self.item.distance_m:+g} m"
            case "turn":
                assert isinstance(self.item, TurnItem)
                side = "left" if self.item.direction > 0 else "right"
                radius = "" if self.item.radius_m is None else f" at {self.item.radius_m:g} m"
                return f"turn {side}{radius}"
            case "legs_down" | "legs_up":
                assert self.station is not None
                return f"{self.kind.replace('_', ' ')} at {self.station.id}"
            case "check":
                assert self.check is not None
                return "check " + ", ".join(self.check.landmarks)
            case "work":
                assert self.station is not None
                label = self.station.work or "work"
                return f"robot {label} at {self.station.id}, {self.station.duration_s:g} s"


def compile_plan(plan: Plan, items: list[ItemGeometry]) -> list[Step]:
    """The mission's steps; ``items`` is ``trace_route(plan, ...)``."""
    start = plan.start.pose
    steps: list[Step] = [
        Step(0, "set_pose", SetPose(Pose(start.x_m, start.y_m, start.heading_rad)), start, None)
    ]

    def add(
        kind: StepKind, command: Command | None, g: ItemGeometry, station: StationItem | None = None
    ) -> None:
        steps.append(Step(len(steps), kind, command, g.after, g.item, station))

    for g in items:
        item = g.item
        if isinstance(item, LineItem):
            add("line", Line(item.distance_m), g)
        elif isinstance(item, TurnItem):
            add("turn", Turn(item.angle_rad, item.radius_m or plan.vehicle.turn_radius_m), g)
        elif isinstance(item, CheckItem):
            steps.append(Step(len(steps), "check", None, g.after, item, check=item))
        else:
            add("legs_down", LegsDown(), g, item)
            add("work", None, g, item)
            add("legs_up", LegsUp(), g, item)
    return steps
