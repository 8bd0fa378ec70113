"""Command acceptance: whether the controller can take a command now, and if not, why.

A pure function of the command and what the controller shows of itself
(:class:`ControllerView`), so that every refusal of the state machine can be tested
directly, without stepping a controller into each state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from vehicle.commands import Command, EStop, Fix, Line, Reset, SetPose, Stop, Turn
from vehicle.fusion import check_measurement
from vehicle.legs import LegPosition
from vehicle.pose import Pose
from vehicle.status import State

__all__ = ["MAX_COORDINATE_M", "MAX_LINE_M", "MAX_RADIUS_M", "ControllerView", "refusal"]

# Beyond these a value is a mistake, not a move: one line across a site, one
# revolution, a curve no wider than a hall; coordinates within 10 km of the origin.
MAX_LINE_M = 200.0
MAX_RADIUS_M = 100.0
MAX_COORDINATE_M = 10_000.0


@dataclass(frozen=True, slots=True, kw_only=True)
class ControllerView:
    """What acceptance needs to know of the controller."""

    state: State
    steps: int  # periods stepped so far (0: no reading yet)
    estop_closed: bool  # the emergency circuit at the latest reading
    legs: LegPosition  # from the end switches at the latest reading
    busy_with: str  # the command in progress, as described to the operator
    fuses: bool  # the controller has a filter for external measurements
    track_distance_m: float


def refusal(command: Command, view: ControllerView) -> str | None:
    """Why ``command`` cannot be taken now, or None when it can."""
    match command:
        case EStop():
            return None  # always accepted, in every state
        case Fix():
            return _fix_refusal(command, view)
        case Reset():
            return _reset_refusal(view)
        case Stop():
            if view.state is State.MOVING:
                return None
            return f"nothing to stop: the controller is {view.state.value}"
    busy = _busy_refusal(view)
    if busy is not None:
        return busy
    match command:
        case Line():
            return _line_refusal(command) or _legs_refusal(view)
        case Turn():
            return _turn_refusal(command, view) or _legs_refusal(view)
        case SetPose(pose=pose):
            return _pose_refusal(pose)
    return None


def _line_refusal(line: Line) -> str | None:
    d, ref = line.distance_m, line.reference
    if not (math.isfinite(d) and d != 0.0):
        return "a line needs a finite, non-zero distance"
    if abs(d) > MAX_LINE_M:
        return f"a line of {d:.1f} m is longer than {MAX_LINE_M:.0f} m: split it"
    if ref is not None and (why := _pose_refusal(ref)) is not None:
        return f"the line's reference: {why}"
    return None


def _pose_refusal(pose: Pose) -> str | None:
    if not all(math.isfinite(v) for v in (pose.x_m, pose.y_m, pose.heading_rad)):
        return "a pose needs finite coordinates"
    if max(abs(pose.x_m), abs(pose.y_m)) > MAX_COORDINATE_M:
        return (
            f"a pose more than {MAX_COORDINATE_M / 1000:.0f} km from the site's origin is a mistake"
        )
    if abs(pose.heading_rad) > 2.0 * math.pi:
        return "a heading beyond one revolution is a mistake: give it within ±2π rad"
    return None


def _fix_refusal(fix: Fix, view: ControllerView) -> str | None:
    if not view.fuses:
        return (
            "this controller does not fuse external measurements: "
            "use the improved controller (fusion on)"
        )
    if not fix.measurements:
        return "a fix needs at least one measurement"
    for m in fix.measurements:
        why = check_measurement(m)
        if why is not None:
            return why
    return None


def _reset_refusal(view: ControllerView) -> str | None:
    if view.state not in (State.ESTOPPED, State.FAULT):
        return f"nothing to reset: the controller is {view.state.value}"
    if not view.estop_closed:
        return "the emergency circuit is still open: close it before resetting"
    return None


def _busy_refusal(view: ControllerView) -> str | None:
    """Motion, legs and poses need readings, no latched stop and nothing in progress."""
    if view.steps == 0:
        return "no readings from the vehicle yet: step the controller at least once"
    if view.state is State.ESTOPPED:
        return "emergency stop latched: reset first"
    if view.state is State.FAULT:
        return "fault latched: reset first"
    if view.state is not State.IDLE:
        return f"busy with {view.busy_with}: wait for it to finish or stop it"
    return None


def _turn_refusal(turn: Turn, view: ControllerView) -> str | None:
    radius = turn.radius_m
    if not math.isfinite(turn.angle_rad) or turn.angle_rad == 0.0:
        return "a turn needs a finite, non-zero angle"
    if abs(turn.angle_rad) > 2.0 * math.pi:
        turns = abs(turn.angle_rad) / (2.0 * math.pi)
        return f"a turn of {turns:.1f} revolutions is refused: at most one revolution (2π rad)"
    if radius is not None and not (math.isfinite(radius) and radius > 0.0):
        return "a turn radius must be a positive number of metres"
    if radius is not None and radius > MAX_RADIUS_M:
        return f"a turn radius of {radius:.0f} m is beyond {MAX_RADIUS_M:.0f} m: drive a line"
    if radius is not None and radius < 0.5 * view.track_distance_m:
        return "a turn radius below half the track distance would turn a track backwards"
    return None


def _legs_refusal(view: ControllerView) -> str | None:
    if view.legs is not LegPosition.UP:
        return f"support legs are {view.legs.value}, not up: raise them first"
    return None
