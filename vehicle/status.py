"""What the controller core says: its state, faults, events and status, as types.

Every boundary after the controller (the runtime, the server and its protocol, the
links, the recorder) speaks this vocabulary: enums for states, faults and events,
named tuples and frozen dataclasses for what a step produced.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum, IntEnum
from typing import NamedTuple

from vehicle.commands import Command
from vehicle.errors import ExitCode, TrackpilotError
from vehicle.io import Outputs
from vehicle.legs import LegPosition
from vehicle.pose import Pose, PoseCovariance

__all__ = [
    "CommandRefused",
    "DeadReckoningMode",
    "Event",
    "EventKind",
    "Fault",
    "OdometryStep",
    "State",
    "Status",
    "StepResult",
]


class State(Enum):
    """The controller's state."""

    IDLE = "idle"
    MOVING = "moving"
    LEGS_MOVING = "legs_moving"
    ESTOPPED = "estopped"
    FAULT = "fault"


class Fault(Enum):
    """Why the controller latched a fault."""

    ENCODER_LEFT_JUMP = "left encoder jumped further than the track can move"
    ENCODER_RIGHT_JUMP = "right encoder jumped further than the track can move"
    ENCODER_LEFT_NOISY = "left encoder speed changes faster than the track can"
    ENCODER_RIGHT_NOISY = "right encoder speed changes faster than the track can"
    ENCODER_LEFT_MISSING = "left encoder reads failed repeatedly"
    ENCODER_RIGHT_MISSING = "right encoder reads failed repeatedly"
    ENCODER_LEFT_STUCK = "left encoder shows no motion while the track is driven"
    ENCODER_RIGHT_STUCK = "right encoder shows no motion while the track is driven"
    GYRO_SATURATED = "gyro reading at the end of its range"
    GYRO_DISAGREES = "gyro disagrees with the tracks (stuck or dead)"
    GYRO_NOISY = "gyro noise far above its normal level"
    LEGS_TIMEOUT = "support legs did not reach their end switch in time"
    LEGS_SWITCHES = "both leg end switches are made at once"
    LEGS_LEFT_UP = "support legs left the up position during a move"
    STOP_TIMEOUT = "tracks still moving long after the stop"
    BAD_PERIOD = "control period out of range (loop stalled or clock fault)"


class EventKind(Enum):
    """What the controller reports besides its status."""

    ACCEPTED = "accepted"
    DONE = "done"
    ABORTED = "aborted"
    ESTOP = "estop"
    FAULT = "fault"
    RESET = "reset"
    FIX_REJECTED = "fix_rejected"  # an external measurement the filter did not use


@dataclass(frozen=True, slots=True)
class Event:
    """Something that happened in a step."""

    kind: EventKind
    detail: str
    command: Command | None = None


class DeadReckoningMode(IntEnum):
    """Which equations a step's dead reckoning used (an int in the odometry log)."""

    LINE = 0  # the tracks give speed and heading: eq. (9)-(11)
    CURVE = 1  # the gyro's heading and the curve's constants: eq. (14)-(17)
    TAKEUP = 2  # taking up slack: the gyro's heading only, the centre stays put


class OdometryStep(NamedTuple):
    """What one step's dead reckoning was made of: enough to replay it with other
    parameters (``trackpilot calibrate``). Distances are as the controller's diameters
    counted them (after the slack model); the rate is the gyro's, before its scale
    and bias are taken out. A named tuple: one is made every control step."""

    dt_s: float
    left_m: float
    right_m: float
    gyro_rate_radps: float  # volts times the data sheet's rate per volt
    bias_radps: float  # the bias taken out of it (after the scale, with the drift)
    mode: DeadReckoningMode
    radius_m: float  # the curve's radius, + left and - right (0 outside curves)
    reset: bool  # the estimate was set (start pose, fix) before this step
    before_x_m: float  # the estimate before this step
    before_y_m: float
    before_heading_rad: float  # wrapped to (-π, π]: the replay carries it on
    bias_age_s: float  # how old the estimate at rest is (the drift's lever)


@dataclass(frozen=True, slots=True)
class Status:
    """What the operator can see (the monitor task's position, speed, state)."""

    state: State
    pose: Pose
    left_speed_mps: float
    right_speed_mps: float
    gyro_rate_radps: float  # drift-compensated
    gyro_bias_radps: float
    left_order_mps: float
    right_order_mps: float
    legs: LegPosition
    command: Command | None
    faults: tuple[Fault, ...]
    # 1σ of the position estimate when the controller fuses external measurements.
    position_sigma_m: float | None = None
    odometry: OdometryStep | None = None
    covariance: PoseCovariance | None = None  # of the estimate, in every controller
    pose_known: bool = True  # False until the operator or measurements set the pose
    # External measurements the filter has used so far: it grows with every accepted
    # fix (a check's sightings, a total station's), so that anyone can tell one came.
    fixes_used: int = 0
    fixes_refused: int = 0  # and those its gate refused


@dataclass(frozen=True, slots=True)
class StepResult:
    """The outputs to write, the status after the step, and its events."""

    outputs: Outputs
    status: Status
    events: tuple[Event, ...]


class CommandRefused(TrackpilotError):
    """A command that the controller cannot take in its state; the message says why."""

    exit_code = ExitCode.FAILED
