"""The vehicle command that carries out a plan's move from where the estimate stands.

Lines are sent as the distance from the estimate to the step's nominal end, along
the step's heading, so that the vehicle's own stop error does not accumulate from
line to line and an interrupted line resumes with what is left; with ``hold_line``
(the improved controller) each line also carries the planned line itself.
"""

from __future__ import annotations

import math

from mission.links.vehicle_link import LinkStatus
from mission.plan.compile import LegsDownStep, LegsUpStep, LineStep, SetPoseStep, TurnStep
from vehicle import Line, Turn
from vehicle.commands import Command
from vehicle.pose import wrap_angle

__all__ = ["MIN_MOVE_M", "MIN_TURN_RAD", "command_for"]

MIN_MOVE_M = 0.0005  # a remaining line shorter than this is not worth a command
MIN_TURN_RAD = math.radians(0.2)


def command_for(
    step: SetPoseStep | LineStep | TurnStep | LegsDownStep | LegsUpStep,
    status: LinkStatus,
    *,
    hold_line: bool,
    resumed: bool,
) -> Command | None:
    """The vehicle command that carries out ``step`` from where the estimate stands
    (None: nothing is left to do). Lines go to the step's nominal end along its
    heading; with ``hold_line``, or resumed, a turn goes to the planned heading."""
    target = step.pose_after
    if isinstance(step, LineStep):
        c, s = math.cos(target.heading_rad), math.sin(target.heading_rad)
        remaining = (target.x_m - status.x_m) * c + (target.y_m - status.y_m) * s
        if abs(remaining) < MIN_MOVE_M:
            return None
        speed = step.command.speed_mps
        return Line(remaining, target if hold_line else None, speed)
    if isinstance(step, TurnStep):
        if not resumed and not hold_line:
            return step.command
        left = wrap_angle(target.heading_rad - status.heading_rad)
        if abs(left) < MIN_TURN_RAD:
            return None
        return Turn(left, step.command.radius_m)
    return step.command
