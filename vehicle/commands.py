"""Movement commands: the vocabulary between the operator side and the vehicle (paper 1, 3).

The desired path is sent to the vehicle as movement commands, one at a time.
Distances are metres, angles radians (counter-clockwise positive).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from vehicle.fusion import Measurement
from vehicle.pose import Pose, PoseCovariance

__all__ = [
    "Command",
    "EStop",
    "Fix",
    "LegsDown",
    "LegsUp",
    "Line",
    "Reset",
    "SetPose",
    "Stop",
    "Turn",
    "describe",
]


@dataclass(frozen=True, slots=True)
class Line:
    """Drive straight along the current heading; a negative distance reverses.

    With ``reference`` the line is that one (through its point, along its heading),
    not the one the vehicle happens to stand on: the move holds the reference's
    heading (and, with the improved controller's cross-track term, the line itself),
    and the distance counts from the start's projection onto it. The executor sends
    the planned line so that a corrected estimate steers the vehicle back onto it.
    """

    distance_m: float
    reference: Pose | None = None
    # A lower cruise speed for this line (a plan's slow zone); None: the controller's.
    speed_mps: float | None = None


@dataclass(frozen=True, slots=True)
class Turn:
    """Turn forward on a curve until the heading has changed by ``angle_rad``.

    Positive is left. ``radius_m`` ``None`` takes the controller's default (1.5 m).
    """

    angle_rad: float = math.pi / 2
    radius_m: float | None = None


@dataclass(frozen=True, slots=True)
class LegsDown:
    """Lower the support legs to the floor (the robot may then work)."""


@dataclass(frozen=True, slots=True)
class LegsUp:
    """Raise the support legs (the vehicle may then move)."""


@dataclass(frozen=True, slots=True)
class SetPose:
    """Set the estimated pose: the operator's start pose, or a recalibration; with its
    uncertainty when it is known (a resumed run's), else the start pose's."""

    pose: Pose
    covariance: PoseCovariance | None = None


@dataclass(frozen=True, slots=True)
class Fix:
    """External measurements to fuse with dead reckoning (the robot's landmark sightings).

    Accepted in any state; the filter takes each at its age. Only a controller with
    fusion (the improved one) takes them: the paper's has no filter.
    """

    measurements: tuple[Measurement, ...]


@dataclass(frozen=True, slots=True)
class Stop:
    """Ramp the current move down to a stop; the command ends there (not latched)."""


@dataclass(frozen=True, slots=True)
class EStop:
    """A software emergency stop: zero the orders now and latch, as the circuit does.

    It is part of a category 1 stop at most: the real emergency stop is hard-wired.
    """


@dataclass(frozen=True, slots=True)
class Reset:
    """Clear a latched emergency stop or fault, once its cause is gone."""


Command = Line | Turn | LegsDown | LegsUp | SetPose | Fix | Stop | EStop | Reset


def describe(command: Command | None) -> str:
    """The command as an operator reads it in events and refusals."""
    match command:
        case None:
            return "nothing"
        case Line(distance_m=d):
            return f"line {d:+.3f} m"
        case Turn(angle_rad=a, radius_m=r):
            side = "left" if a > 0 else "right"
            radius = "default radius" if r is None else f"radius {r:.2f} m"
            return f"turn {side} {math.degrees(abs(a)):.1f}° at {radius}"
        case LegsDown():
            return "legs down"
        case LegsUp():
            return "legs up"
        case SetPose(pose=pose):
            return (
                f"set pose ({pose.x_m:.3f} m, {pose.y_m:.3f} m, "
                f"{math.degrees(pose.heading_rad):.1f}°)"
            )
        case Fix(measurements=ms):
            return f"fix of {len(ms)} measurement{'s' if len(ms) != 1 else ''}"
        case Stop():
            return "stop"
        case EStop():
            return "emergency stop"
        case Reset():
            return "reset"
