"""The controller core: one movement command at a time, a state machine, one step a period.

``Controller.step(readings, dt_s) -> StepResult`` is the navigator task of the paper
(section 4) minus its clock: sensors (eq. 1, the gyro), the estimator (eq. 9-11,
14-17), the move (eq. 8 or 12-13), the track regulators (eq. 6-7) and the valve
curve (Fig. 1), with the safety functions around them: the emergency latch, the
leg interlock and sensor plausibility. Nothing here reads a clock, sleeps, logs or
draws random numbers.

States: ``IDLE`` (ready), ``MOVING`` (a line or turn, including its stop),
``LEGS_MOVING``, ``ESTOPPED`` and ``FAULT`` (both latched until ``Reset``).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from enum import Enum
from typing import NamedTuple

from vehicle.commands import (
    Command,
    EStop,
    Fix,
    LegsDown,
    LegsUp,
    Line,
    Reset,
    SetPose,
    Stop,
    Turn,
)
from vehicle.encoder import EncoderFault, TrackOdometer
from vehicle.estimator import PoseEstimator
from vehicle.fusion import Measurement, PoseFilter, check_measurement
from vehicle.gyro import GyroBiasEstimator, gyro_rate_radps, gyro_saturated
from vehicle.io import Outputs, Readings
from vehicle.kinematics import omega_from_tracks
from vehicle.legs import LegPosition, LegsController, leg_position
from vehicle.motion import CurveMove, LinearMove, TrackOrders
from vehicle.params import ControllerParams
from vehicle.pose import Pose, wrap_angle
from vehicle.regulator import IncrementalPI
from vehicle.slack import SlackModel
from vehicle.valve import speed_to_volts

__all__ = [
    "CommandRefused",
    "Controller",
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
    mode: int  # 0 a line (eq. 9-11), 1 a curve (eq. 14-17), 2 a take-up (gyro heading only)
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


@dataclass(frozen=True, slots=True)
class StepResult:
    """The outputs to write, the status after the step, and its events."""

    outputs: Outputs
    status: Status
    events: tuple[Event, ...]


class CommandRefused(Exception):
    """A command that the controller cannot take in its state; the message says why."""


class Controller:
    """The vehicle controller core."""

    def __init__(self, params: ControllerParams | None = None, pose: Pose | None = None) -> None:
        self.params = p = params or ControllerParams()
        self._odo_left = TrackOdometer(p.geometry.left_diameter_m, p.encoder)
        self._odo_right = TrackOdometer(p.geometry.right_diameter_m, p.encoder)
        self._pose_reset = True  # the estimate was set (not integrated) since the last step
        self._bias_age_s = 0.0  # since the middle of the bias estimate's window
        self._bias = GyroBiasEstimator(p.gyro, p.nominal_period_s)
        self._estimator = PoseEstimator(pose)
        fusion = p.improved.fusion
        self._filter = PoseFilter(fusion, self._estimator.pose) if fusion is not None else None
        self._measurements: list[Measurement] = []
        self._fixes: list[Fix] = []  # Fix commands whose measurements await the next step
        self._time_s = 0.0
        self._slack_left = SlackModel(p.improved.slack_m)
        self._slack_right = SlackModel(p.improved.slack_m)
        # Improved controller: where the tracks' gaps stand is unknown until taken up.
        self._slack_known = p.improved.slack_m <= 0.0
        self._takeup: list[int] = []  # tracks still to take up: 0 left, 1 right
        self._takeup_dir = 1.0
        self._takeup_settling = False
        self._takeup_travel_m = 0.0
        self._takeup_seen = 0
        limit_l = p.valve_left.speed_at_max_mps
        limit_r = p.valve_right.speed_at_max_mps
        self._pi_left = IncrementalPI(p.track_gains, output_limit=limit_l)
        self._pi_right = IncrementalPI(p.track_gains, output_limit=limit_r)
        self._legs = LegsController(p.legs)
        self._state = State.IDLE
        self._faults: list[Fault] = []
        self._command: Command | None = None
        self._move: LinearMove | CurveMove | None = None
        self._stopping = False  # the move has ended its drive and waits for rest
        self._elapsed_s = 0.0
        self._still_s = 0.0
        self._orders = TrackOrders(0.0, 0.0)
        self._pending: list[Event] = []
        # How long each sensor check has seen its symptom without a break, seconds.
        self._persist: dict[str, float] = {}
        self._rate_diffs: deque[float] = deque()
        self._rate_diffs_sq = 0.0  # running sum of the squared differences in the window
        self._last_raw_rate: float | None = None
        self._awaiting_bias = False  # a turn waits for a fresh bias estimate at rest
        self._legs_position = LegPosition.BETWEEN
        self._gyro_rate_radps = 0.0
        self._estop_closed = True
        self._steps = 0

    # --- the operator's side -------------------------------------------------

    @property
    def state(self) -> State:
        """The current state."""
        return self._state

    @property
    def steps(self) -> int:
        """Number of periods stepped so far."""
        return self._steps

    @property
    def pose(self) -> Pose:
        """The current pose estimate."""
        return self._estimator.pose

    def submit(self, command: Command) -> None:
        """Take a command, or raise :class:`CommandRefused` saying why it cannot be taken."""
        reason = self._refusal(command)
        if reason is not None:
            raise CommandRefused(reason)
        self._pending.append(Event(EventKind.ACCEPTED, _describe(command), command))
        match command:
            case EStop():
                self._pending.append(Event(EventKind.ESTOP, "software emergency stop"))
                self._abort(self._pending, "emergency stop")
                self._state = State.ESTOPPED
            case Stop():
                self._request_stop()
            case Reset():
                self._reset()
            case SetPose(pose=pose):
                self._estimator.set_pose(pose)
                self._pose_reset = True
                if self._filter is not None:
                    self._filter.reset(pose, self._time_s)
                self._pending.append(Event(EventKind.DONE, "pose set", command))
            case Fix(measurements=measurements):
                self._measurements.extend(measurements)
                self._fixes.append(command)
            case LegsDown():
                self._begin(command, State.LEGS_MOVING)
                self._legs.start(LegPosition.DOWN)
            case LegsUp():
                self._begin(command, State.LEGS_MOVING)
                self._legs.start(LegPosition.UP)
            case Line(distance_m=d, reference=reference):
                self._begin(command, State.MOVING)
                self._plan_takeup(1.0 if d >= 0.0 else -1.0)
                self._move = LinearMove(
                    d,
                    self._estimator.pose,
                    self.params.linear,
                    self.params.geometry.track_distance_m,
                    cross_track_per_m=self.params.improved.cross_track_per_m,
                    reference=reference,
                )
            case Turn(angle_rad=a, radius_m=radius):
                self._begin(command, State.MOVING)
                self._awaiting_bias = True
                self._plan_takeup(1.0)  # both tracks drive forward in a turn
                self._move = CurveMove(
                    a,
                    radius if radius is not None else self.params.curve.radius_m,
                    self._estimator.heading_unwrapped_rad,
                    self.params.curve,
                    self.params.geometry.track_distance_m,
                )

    def _plan_takeup(self, direction: float) -> None:
        """Before the first move with the gaps unknown: take each track's slack up."""
        if self._slack_known:
            return
        self._takeup = [0, 1]
        self._takeup_dir = direction
        self._takeup_settling = False
        self._takeup_travel_m = 0.0
        self._takeup_seen = 0
        self._awaiting_bias = True  # the pivot is seen against a fresh gyro bias

    def _step_takeup(
        self, left_mps: float, right_mps: float, rate_radps: float, dt_s: float
    ) -> None:
        """Creep one track until the vehicle pivots on it, stop, and go on to the next."""
        p = self.params
        imp = p.improved
        track = self._takeup[0]
        if not self._takeup_settling:
            speed = self._takeup_dir * imp.takeup_speed_mps
            self._orders = TrackOrders(speed, 0.0) if track == 0 else TrackOrders(0.0, speed)
            self._takeup_travel_m += abs(left_mps if track == 0 else right_mps) * dt_s
            self._takeup_seen = (
                self._takeup_seen + 1 if abs(rate_radps) > imp.takeup_pivot_radps else 0
            )
            # Two samples of pivoting, or twice the slack turned without one: it bites.
            if self._takeup_seen >= 2 or self._takeup_travel_m > 2.0 * imp.slack_m:
                self._takeup_settling = True
                self._orders = TrackOrders(0.0, 0.0)
                self._pi_left.reset()
                self._pi_right.reset()
                self._still_s = 0.0
            return
        still = abs(left_mps) < p.stopped_speed_mps and abs(right_mps) < p.stopped_speed_mps
        self._still_s = self._still_s + dt_s if still else 0.0
        if self._still_s < p.stopped_hold_s:
            return
        (self._slack_left if track == 0 else self._slack_right).engage(self._takeup_dir)
        self._takeup.pop(0)
        self._takeup_settling = False
        self._takeup_travel_m = 0.0
        self._takeup_seen = 0
        if not self._takeup:
            self._slack_known = True
            self._elapsed_s = 0.0

    def _refusal(self, command: Command) -> str | None:
        state = self._state
        latched = state in (State.ESTOPPED, State.FAULT)
        if isinstance(command, EStop):
            return None  # always accepted, in every state
        if isinstance(command, Fix):
            if self._filter is None:
                return (
                    "this controller does not fuse external measurements: "
                    "use the improved controller (fusion on)"
                )
            if not command.measurements:
                return "a fix needs at least one measurement"
            for m in command.measurements:
                why = check_measurement(m)
                if why is not None:
                    return why
            return None
        if isinstance(command, Reset):
            if not latched:
                return f"nothing to reset: the controller is {state.value}"
            if not self._estop_closed:
                return "the emergency circuit is still open: close it before resetting"
            return None
        if isinstance(command, Stop):
            return (
                None
                if state is State.MOVING
                else f"nothing to stop: the controller is {state.value}"
            )
        if self._steps == 0:
            return "no readings from the vehicle yet: step the controller at least once"
        if latched:
            what = "emergency stop" if state is State.ESTOPPED else "fault"
            return f"{what} latched: reset first"
        if state is not State.IDLE:
            return f"busy with {_describe(self._command)}: wait for it to finish or stop it"
        if isinstance(command, Line) and not (
            math.isfinite(command.distance_m) and command.distance_m != 0.0
        ):
            return "a line needs a finite, non-zero distance"
        if isinstance(command, Turn):
            radius = command.radius_m
            if not math.isfinite(command.angle_rad) or command.angle_rad == 0.0:
                return "a turn needs a finite, non-zero angle"
            if radius is not None and not (math.isfinite(radius) and radius > 0.0):
                return "a turn radius must be a positive number of metres"
            if radius is not None and radius < 0.5 * self.params.geometry.track_distance_m:
                return "a turn radius below half the track distance would turn a track backwards"
        if isinstance(command, Line | Turn) and self._legs_position is not LegPosition.UP:
            return f"support legs are {self._legs_position.value}, not up: raise them first"
        if isinstance(command, SetPose):
            pose = command.pose
            if not all(math.isfinite(v) for v in (pose.x_m, pose.y_m, pose.heading_rad)):
                return "a pose needs finite coordinates"
        return None

    def _begin(self, command: Command, state: State) -> None:
        self._command = command
        self._state = state
        self._elapsed_s = 0.0
        self._still_s = 0.0
        self._stopping = False
        for check in ("encoder_left", "encoder_right", "gyro_agrees"):
            self._persist.pop(check, None)
        self._pi_left.reset()
        self._pi_right.reset()

    def _request_stop(self) -> None:
        if self._takeup and not self._awaiting_bias:
            # Taking up slack: nothing to ramp down but a creep; stop at once.
            self._takeup = []
            self._stopping = True
            self._orders = TrackOrders(0.0, 0.0)
            self._elapsed_s = 0.0
        elif self._awaiting_bias:
            # The turn (or the take-up) has not started: there is nothing to ramp down.
            self._takeup = []
            self._awaiting_bias = False
            self._stopping = True
            self._elapsed_s = 0.0
        elif self._move is not None and not self._stopping:
            self._move.request_stop(self._elapsed_s)

    def _reset(self) -> None:
        self._faults.clear()
        self._odo_left.reset()
        self._odo_right.reset()
        self._state = State.IDLE
        self._end_command()
        self._pending.append(Event(EventKind.RESET, "reset: ready"))

    def _end_command(self) -> None:
        self._takeup = []  # an unfinished take-up leaves the gaps unknown: done again later
        self._command = None
        self._move = None
        self._stopping = False
        self._awaiting_bias = False
        self._orders = TrackOrders(0.0, 0.0)
        self._pi_left.reset()
        self._pi_right.reset()
        self._legs.stop()

    # --- the navigator's step ------------------------------------------------

    def step(self, readings: Readings, dt_s: float) -> StepResult:
        """One control period: read, estimate, control, and the outputs to write."""
        events = self._pending
        self._pending = []
        self._steps += 1
        p = self.params
        self._estop_closed = readings.estop_closed
        if not (math.isfinite(dt_s) and 0.0 < dt_s <= p.max_period_s):
            self._latch_fault(Fault.BAD_PERIOD, events)
            dt_s = p.nominal_period_s if not (math.isfinite(dt_s) and dt_s > 0.0) else dt_s
        # Emergency first: it must win over everything else in the same step.
        if not readings.estop_closed and self._state is not State.ESTOPPED:
            self._abort(events, "emergency stop")
            self._state = State.ESTOPPED
            events.append(Event(EventKind.ESTOP, "emergency circuit open: orders zeroed"))

        self._legs_position = leg_position(readings.legs_up, readings.legs_down)
        if self._legs_position is LegPosition.INCONSISTENT:
            self._latch_fault(Fault.LEGS_SWITCHES, events)

        left = self._odo_left.step(readings.left_counts, dt_s)
        right = self._odo_right.step(readings.right_counts, dt_s)
        for sample, faults in ((left, _LEFT_ENCODER_FAULTS), (right, _RIGHT_ENCODER_FAULTS)):
            if sample.fault is not None:
                self._latch_fault(faults[sample.fault], events)

        if gyro_saturated(readings.gyro_volts, p.gyro):
            self._latch_fault(Fault.GYRO_SATURATED, events)
        raw_rate = gyro_rate_radps(readings.gyro_volts, p.gyro)
        driving = self._move is not None and not self._stopping and not self._awaiting_bias
        at_rest = (
            not driving
            and abs(left.speed_mps) < p.stopped_speed_mps
            and abs(right.speed_mps) < p.stopped_speed_mps
        )
        self._check_gyro_noise(raw_rate, events)
        bias = self._bias.step(raw_rate, at_rest)
        # The estimate's age: half its window while it is being formed at rest, growing
        # otherwise; the bias drifts on meanwhile (a calibrated drift rate, or none).
        if at_rest and self._bias.samples >= p.gyro.bias_min_samples:
            self._bias_age_s = 0.5 * (self._bias.samples - 1) * p.nominal_period_s
        else:
            self._bias_age_s += dt_s
        bias += p.gyro.drift_radps_per_s * self._bias_age_s
        self._gyro_rate_radps = rate = raw_rate - bias
        self._check_gyro_still(left.speed_mps, right.speed_mps, rate, dt_s, events)

        # The estimate integrates whatever the vehicle did, whatever the state.
        # The tracks' gaps follow the wheels whatever the move (software slack take-up).
        moved_left = self._slack_left.step(left.delta_m)
        moved_right = self._slack_right.step(right.delta_m)
        before_x, before_y, before_heading = self._estimator.state
        radius_m = 0.0
        if self._takeup and not self._awaiting_bias:
            # Taking up slack the vehicle only pivots a little on one track: the gyro
            # sees that; the centre moves by half the bitten travel at most (~1 mm).
            mode = 2
            self._estimator.update_curve(rate, dt_s, 0.0, 0.0)
        elif isinstance(self._move, CurveMove) and not self._awaiting_bias:
            mode = 1
            side = 1 if self._move.angle_rad >= 0.0 else -1
            radius_m = side * self._move.radius_m  # signed in the log: + left, - right
            along, cross = p.geometry.turn_displacement_m(self._move.radius_m, side)
            self._estimator.update_curve(rate, dt_s, along, cross)
        else:
            mode = 0
            self._estimator.update_linear(moved_left, moved_right, p.geometry.track_distance_m)
        odometry = OdometryStep(
            dt_s,
            moved_left,
            moved_right,
            raw_rate * p.gyro.scale,
            bias,
            mode,
            radius_m,
            self._pose_reset,
            before_x,
            before_y,
            wrap_angle(before_heading),
            self._bias_age_s,
        )
        self._pose_reset = False
        self._time_s += dt_s
        if self._filter is not None:
            before = Pose(before_x, before_y, before_heading)
            self._fuse(before, dt_s, readings, events, curve=mode != 0)

        if self._state is State.MOVING:
            self._step_move(left.speed_mps, right.speed_mps, rate, dt_s, events)
        elif self._state is State.LEGS_MOVING:
            self._step_legs(dt_s, events)

        outputs = self._outputs(left.speed_mps, right.speed_mps, dt_s)
        status = Status(
            state=self._state,
            pose=self._estimator.pose,
            left_speed_mps=left.speed_mps,
            right_speed_mps=right.speed_mps,
            gyro_rate_radps=rate,
            gyro_bias_radps=bias,
            left_order_mps=self._orders.left_mps,
            right_order_mps=self._orders.right_mps,
            legs=self._legs_position,
            command=self._command,
            faults=tuple(self._faults),
            position_sigma_m=None if self._filter is None else self._filter.position_sigma_m,
            odometry=odometry,
        )
        return StepResult(outputs, status, tuple(events))

    def _fuse(
        self, before: Pose, dt_s: float, readings: Readings, events: list[Event], *, curve: bool
    ) -> None:
        """The filter follows the dead reckoning and fuses what was measured; the
        estimator then carries the filter's pose (the paper's recalibration, each step).
        ``curve``: the step's heading came from the gyro (a turn or a take-up)."""
        filt = self._filter
        assert filt is not None
        filt.predict(before, self._estimator.pose_unwrapped, dt_s, curve=curve)
        measured = [*readings.fixes, *self._measurements]
        if not measured:
            return
        self._measurements = []
        used = 0
        start = filt.pose
        for result in filt.fuse(measured):
            if result.accepted:
                used += 1
            else:
                events.append(Event(EventKind.FIX_REJECTED, result.detail))
        after = filt.pose
        moved_m = math.hypot(after.x_m - start.x_m, after.y_m - start.y_m)
        self._estimator.set_pose(after)
        self._pose_reset = True
        for fix in self._fixes:
            events.append(
                Event(
                    EventKind.DONE,
                    f"fix: {used} of {len(measured)} measurements used, estimate moved "
                    f"{moved_m * 1000:.1f} mm (±{filt.position_sigma_m * 1000:.1f} mm)",
                    fix,
                )
            )
        self._fixes = []

    def _step_move(
        self,
        left_mps: float,
        right_mps: float,
        rate_radps: float,
        dt_s: float,
        events: list[Event],
    ) -> None:
        p = self.params
        self._elapsed_s += dt_s
        if self._legs_position is not LegPosition.UP:
            self._latch_fault(Fault.LEGS_LEFT_UP, events)
            return
        move = self._move
        assert move is not None
        if self._awaiting_bias:
            # The paper estimates the drift from the samples just before a turn: wait,
            # still, until the bias window since the last stop is long enough.
            if self._bias.samples < max(p.gyro.bias_min_samples, p.improved.turn_bias_samples):
                return
            self._awaiting_bias = False
            self._elapsed_s = 0.0
            if isinstance(move, CurveMove):
                self._estimator.begin_curve()
                move.restart_from(self._estimator.heading_unwrapped_rad)
        if self._takeup:
            self._step_takeup(left_mps, right_mps, rate_radps, dt_s)
            if self._takeup:
                return
            if isinstance(move, CurveMove):
                self._estimator.begin_curve()
                move.restart_from(self._estimator.heading_unwrapped_rad)
            else:
                move.restart_from(self._estimator.pose)
            return
        if not self._stopping:
            if isinstance(move, LinearMove):
                orders = move.step(
                    pose=self._estimator.pose,
                    left_mps=left_mps,
                    right_mps=right_mps,
                    elapsed_s=self._elapsed_s,
                    dt_s=dt_s,
                )
            else:
                orders = move.step(
                    heading_unwrapped_rad=self._estimator.heading_unwrapped_rad,
                    gyro_rate_radps=rate_radps,
                    elapsed_s=self._elapsed_s,
                    dt_s=dt_s,
                )
                self._check_gyro_agrees(left_mps, right_mps, rate_radps, dt_s, events)
            if orders is None:
                self._stopping = True
                self._orders = TrackOrders(0.0, 0.0)
                self._pi_left.reset()
                self._pi_right.reset()
                self._elapsed_s = 0.0
            else:
                self._orders = orders
                self._check_encoder_stuck(left_mps, right_mps, dt_s, events)
            return
        # Stopping: the orders are zero; the move is done once the tracks are still.
        still = abs(left_mps) < p.stopped_speed_mps and abs(right_mps) < p.stopped_speed_mps
        self._still_s = self._still_s + dt_s if still else 0.0
        if self._still_s >= p.stopped_hold_s:
            events.append(Event(EventKind.DONE, _describe(self._command), self._command))
            self._state = State.IDLE
            self._end_command()
        elif self._elapsed_s > p.stop_timeout_s:
            self._latch_fault(Fault.STOP_TIMEOUT, events)

    def _step_legs(self, dt_s: float, events: list[Event]) -> None:
        result = self._legs.step(self._legs_position, dt_s)
        if result.timed_out:
            self._latch_fault(Fault.LEGS_TIMEOUT, events)
        elif result.done:
            events.append(Event(EventKind.DONE, _describe(self._command), self._command))
            self._state = State.IDLE
            self._command = None

    def _outputs(self, left_mps: float, right_mps: float, dt_s: float) -> Outputs:
        """Track regulators (eq. 6-7) and the valve curve; zero unless safe to drive."""
        legs = self._legs
        lower = self._state is State.LEGS_MOVING and legs.target is LegPosition.DOWN
        raise_ = self._state is State.LEGS_MOVING and legs.target is LegPosition.UP
        driving = (
            self._state is State.MOVING
            and not self._stopping
            and not self._awaiting_bias
            and self._legs_position is LegPosition.UP
        )
        if not driving:
            return Outputs(left_volts=0.0, right_volts=0.0, legs_lower=lower, legs_raise=raise_)
        u_left = self._pi_left.step(self._orders.left_mps, left_mps, dt_s)  # eq. (6)-(7)
        u_right = self._pi_right.step(self._orders.right_mps, right_mps, dt_s)
        return Outputs(
            left_volts=speed_to_volts(u_left, self.params.valve_left),
            right_volts=speed_to_volts(u_right, self.params.valve_right),
            legs_lower=False,
            legs_raise=False,
        )

    # --- safety --------------------------------------------------------------

    def _abort(self, events: list[Event], why: str) -> None:
        if self._command is not None:
            events.append(
                Event(EventKind.ABORTED, f"{_describe(self._command)}: {why}", self._command)
            )
        self._end_command()

    def _latch_fault(self, fault: Fault, events: list[Event]) -> None:
        if fault in self._faults:
            return
        self._faults.append(fault)
        events.append(Event(EventKind.FAULT, fault.value))
        if self._state is not State.ESTOPPED:
            self._abort(events, f"fault: {fault.value}")
            self._state = State.FAULT

    def _persisting(
        self, check: str, bad: bool, dt_s: float, after_s: float, fault: Fault, events: list[Event]
    ) -> None:
        """Latch ``fault`` once ``check`` has seen its symptom for more than ``after_s``.

        One good period clears it: a sensor check judges a symptom that persists, so
        that one odd reading does not stop a mission but a failed sensor does.
        """
        held = self._persist.get(check, 0.0) + dt_s if bad else 0.0
        self._persist[check] = held
        if held > after_s:
            self._latch_fault(fault, events)

    def _check_encoder_stuck(
        self, left_mps: float, right_mps: float, dt_s: float, events: list[Event]
    ) -> None:
        """An encoder that shows nothing while its track is ordered to move is stuck."""
        c = self.params.checks
        o = self._orders
        left_idle = abs(o.left_mps) >= c.stuck_order_mps and left_mps == 0.0
        right_idle = abs(o.right_mps) >= c.stuck_order_mps and right_mps == 0.0
        self._persisting(
            "encoder_left", left_idle, dt_s, c.stuck_after_s, Fault.ENCODER_LEFT_STUCK, events
        )
        self._persisting(
            "encoder_right", right_idle, dt_s, c.stuck_after_s, Fault.ENCODER_RIGHT_STUCK, events
        )

    def _check_gyro_agrees(
        self,
        left_mps: float,
        right_mps: float,
        rate_radps: float,
        dt_s: float,
        events: list[Event],
    ) -> None:
        """In a turn, once started, the gyro's rate must be the tracks' rate over χ."""
        c = self.params.checks
        if self._elapsed_s <= c.gyro_check_from_s:
            return
        track_rate = omega_from_tracks(left_mps, right_mps, self.params.geometry.track_distance_m)
        # Too slow a turn says nothing: that clears the symptom like agreement does.
        bad = abs(track_rate) >= c.gyro_check_min_track_radps and not (
            c.gyro_track_min_ratio <= rate_radps / track_rate <= c.gyro_track_max_ratio
        )
        self._persisting(
            "gyro_agrees", bad, dt_s, c.gyro_disagree_after_s, Fault.GYRO_DISAGREES, events
        )

    def _check_gyro_still(
        self,
        left_mps: float,
        right_mps: float,
        rate_radps: float,
        dt_s: float,
        events: list[Event],
    ) -> None:
        """Both encoders still and the gyro turning: the gyro is wrong."""
        c = self.params.checks
        still = left_mps == 0.0 and right_mps == 0.0
        bad = still and abs(rate_radps) > c.gyro_still_limit_radps
        self._persisting(
            "gyro_still", bad, dt_s, c.gyro_still_after_s, Fault.GYRO_DISAGREES, events
        )

    def _check_gyro_noise(self, raw_rate_radps: float, events: list[Event]) -> None:
        """The RMS of consecutive differences is √2 times the gyro's white noise."""
        c = self.params.checks
        last = self._last_raw_rate
        self._last_raw_rate = raw_rate_radps
        if last is None:
            return
        diffs = self._rate_diffs
        d = raw_rate_radps - last
        diffs.append(d)
        self._rate_diffs_sq += d * d
        if len(diffs) > c.gyro_noise_window:
            old = diffs.popleft()
            self._rate_diffs_sq -= old * old
        if len(diffs) < c.gyro_noise_window:
            return
        mean_sq = max(0.0, self._rate_diffs_sq) / len(diffs)
        if mean_sq > 2.0 * c.gyro_noise_limit_radps**2:
            self._latch_fault(Fault.GYRO_NOISY, events)
        # Recompute now and then so that rounding in the running sum cannot accumulate.
        if len(diffs) == c.gyro_noise_window and self._steps % 1024 == 0:
            self._rate_diffs_sq = sum(x * x for x in diffs)


_LEFT_ENCODER_FAULTS = {
    EncoderFault.JUMP: Fault.ENCODER_LEFT_JUMP,
    EncoderFault.NOISY: Fault.ENCODER_LEFT_NOISY,
    EncoderFault.MISSING: Fault.ENCODER_LEFT_MISSING,
}
_RIGHT_ENCODER_FAULTS = {
    EncoderFault.JUMP: Fault.ENCODER_RIGHT_JUMP,
    EncoderFault.NOISY: Fault.ENCODER_RIGHT_NOISY,
    EncoderFault.MISSING: Fault.ENCODER_RIGHT_MISSING,
}


def _describe(command: Command | None) -> str:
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
