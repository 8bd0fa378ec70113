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

from vehicle.acceptance import ControllerView, refusal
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
    describe,
)
from vehicle.encoder import EncoderFault, EncoderSample, TrackOdometer
from vehicle.estimator import PoseEstimator
from vehicle.fusion import Measurement, PoseFilter
from vehicle.gyro import GyroBiasEstimator, gyro_rate_radps, gyro_saturated
from vehicle.io import Outputs, Readings
from vehicle.legs import LegPosition, LegsController, leg_position
from vehicle.motion import CurveMove, LinearMove, TrackOrders
from vehicle.params import ControllerParams
from vehicle.plausibility import SensorChecks
from vehicle.pose import Pose, wrap_angle
from vehicle.regulator import IncrementalPI
from vehicle.slack import SlackTakeUp
from vehicle.status import (
    CommandRefused,
    DeadReckoningMode,
    Event,
    EventKind,
    Fault,
    OdometryStep,
    State,
    Status,
    StepResult,
)
from vehicle.valve import speed_to_volts

__all__ = [
    "CommandRefused",
    "Controller",
    "DeadReckoningMode",
    "Event",
    "EventKind",
    "Fault",
    "OdometryStep",
    "State",
    "Status",
    "StepResult",
]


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
        self._takeup = SlackTakeUp(p.improved, p.stopped_speed_mps, p.stopped_hold_s)
        self._checks = SensorChecks(p.checks, p.geometry.track_distance_m)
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
        self._awaiting_bias = False  # a turn waits for a fresh bias estimate at rest
        self._legs_position = LegPosition.BETWEEN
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

    @property
    def slack_known(self) -> bool:
        """Whether the tracks' gaps are known (taken up, or no slack configured)."""
        return self._takeup.known

    @property
    def taking_up_slack(self) -> bool:
        """Whether a slack take-up is planned or under way."""
        return self._takeup.active

    def view(self) -> ControllerView:
        """What command acceptance judges by."""
        return ControllerView(
            state=self._state,
            steps=self._steps,
            estop_closed=self._estop_closed,
            legs=self._legs_position,
            busy_with=describe(self._command),
            fuses=self._filter is not None,
            track_distance_m=self.params.geometry.track_distance_m,
        )

    def submit(self, command: Command) -> None:
        """Take a command, or raise :class:`CommandRefused` saying why it cannot be taken."""
        reason = refusal(command, self.view())
        if reason is not None:
            raise CommandRefused(reason)
        self._pending.append(Event(EventKind.ACCEPTED, describe(command), command))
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
                self._set_pose(pose)
                self._pending.append(Event(EventKind.DONE, "pose set", command))
            case Fix(measurements=measurements):
                self._measurements.extend(measurements)
                self._fixes.append(command)
            case LegsDown() | LegsUp():
                self._begin(command, State.LEGS_MOVING)
                down = isinstance(command, LegsDown)
                self._legs.start(LegPosition.DOWN if down else LegPosition.UP)
            case Line() | Turn():
                self._begin_move(command)

    def _set_pose(self, pose: Pose) -> None:
        self._estimator.set_pose(pose)
        self._pose_reset = True
        if self._filter is not None:
            self._filter.reset(pose, self._time_s)

    def _begin_move(self, command: Line | Turn) -> None:
        self._begin(command, State.MOVING)
        p = self.params
        if isinstance(command, Line):
            direction = 1.0 if command.distance_m >= 0.0 else -1.0
            self._awaiting_bias = self._takeup.plan(direction) or self._awaiting_bias
            self._move = LinearMove(
                command.distance_m,
                self._estimator.pose,
                p.linear,
                p.geometry.track_distance_m,
                cross_track_per_m=p.improved.cross_track_per_m,
                reference=command.reference,
            )
            return
        self._awaiting_bias = True  # the paper's bias estimate just before a turn
        self._takeup.plan(1.0)  # both tracks drive forward in a turn
        radius = command.radius_m if command.radius_m is not None else p.curve.radius_m
        self._move = CurveMove(
            command.angle_rad,
            radius,
            self._estimator.heading_unwrapped_rad,
            p.curve,
            p.geometry.track_distance_m,
        )

    def _begin(self, command: Command, state: State) -> None:
        self._command = command
        self._state = state
        self._elapsed_s = 0.0
        self._still_s = 0.0
        self._stopping = False
        self._checks.new_command()
        self._pi_left.reset()
        self._pi_right.reset()

    def _request_stop(self) -> None:
        if self._takeup.active and not self._awaiting_bias:
            # Taking up slack: nothing to ramp down but a creep; stop at once.
            self._takeup.cancel()
            self._stopping = True
            self._orders = TrackOrders(0.0, 0.0)
            self._elapsed_s = 0.0
        elif self._awaiting_bias:
            # The turn (or the take-up) has not started: there is nothing to ramp down.
            self._takeup.cancel()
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
        self._takeup.cancel()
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
        dt_s = self._read_safety(readings, dt_s, events)
        left, right = self._read_encoders(readings, dt_s, events)
        raw_rate, rate, bias = self._read_gyro(readings, left, right, dt_s, events)
        for fault in self._checks.gyro_still(left.speed_mps, right.speed_mps, rate, dt_s):
            self._latch_fault(fault, events)
        before = self._estimator.pose_unwrapped
        odometry = self._dead_reckon(left.delta_m, right.delta_m, raw_rate, rate, bias, dt_s)
        self._time_s += dt_s
        if self._filter is not None:
            curve = odometry.mode is not DeadReckoningMode.LINE
            self._fuse(before, dt_s, readings, events, curve=curve)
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

    def _read_safety(self, readings: Readings, dt_s: float, events: list[Event]) -> float:
        """The period's plausibility, the emergency circuit and the legs' switches; the
        period to integrate with."""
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
        return dt_s

    def _read_encoders(
        self, readings: Readings, dt_s: float, events: list[Event]
    ) -> tuple[EncoderSample, EncoderSample]:
        """Track distances and speeds from the counts (eq. 1), with their own checks."""
        left = self._odo_left.step(readings.left_counts, dt_s)
        right = self._odo_right.step(readings.right_counts, dt_s)
        for sample, faults in ((left, _LEFT_ENCODER_FAULTS), (right, _RIGHT_ENCODER_FAULTS)):
            if sample.fault is not None:
                self._latch_fault(faults[sample.fault], events)
        return left, right

    def _read_gyro(
        self,
        readings: Readings,
        left: EncoderSample,
        right: EncoderSample,
        dt_s: float,
        events: list[Event],
    ) -> tuple[float, float, float]:
        """The gyro's raw rate, its drift-compensated rate and the bias taken out."""
        p = self.params
        if gyro_saturated(readings.gyro_volts, p.gyro):
            self._latch_fault(Fault.GYRO_SATURATED, events)
        raw_rate = gyro_rate_radps(readings.gyro_volts, p.gyro)
        driving = self._move is not None and not self._stopping and not self._awaiting_bias
        limit = p.stopped_speed_mps
        at_rest = not driving and abs(left.speed_mps) < limit and abs(right.speed_mps) < limit
        for fault in self._checks.gyro_noise(raw_rate):
            self._latch_fault(fault, events)
        bias = self._bias.step(raw_rate, at_rest)
        # The estimate's age: half its window while it is being formed at rest, growing
        # otherwise; the bias drifts on meanwhile (a calibrated drift rate, or none).
        if at_rest and self._bias.samples >= p.gyro.bias_min_samples:
            self._bias_age_s = 0.5 * (self._bias.samples - 1) * p.nominal_period_s
        else:
            self._bias_age_s += dt_s
        bias += p.gyro.drift_radps_per_s * self._bias_age_s
        return raw_rate, raw_rate - bias, bias

    def _dead_reckon(
        self,
        left_wheel_m: float,
        right_wheel_m: float,
        raw_rate_radps: float,
        rate_radps: float,
        bias_radps: float,
        dt_s: float,
    ) -> OdometryStep:
        """The estimate integrates whatever the vehicle did, whatever the state, by the
        equations of the step's mode; the record of what it was made of."""
        p = self.params
        # The tracks' gaps follow the wheels whatever the move (software slack take-up).
        moved_left = self._takeup.left.step(left_wheel_m)
        moved_right = self._takeup.right.step(right_wheel_m)
        before_x, before_y, before_heading = self._estimator.state
        radius_m = 0.0
        if self._takeup.active and not self._awaiting_bias:
            # Taking up slack the vehicle only pivots a little on one track: the gyro
            # sees that; the centre moves by half the bitten travel at most (~1 mm).
            mode = DeadReckoningMode.TAKEUP
            self._estimator.update_curve(rate_radps, dt_s, 0.0, 0.0)
        elif isinstance(self._move, CurveMove) and not self._awaiting_bias:
            mode = DeadReckoningMode.CURVE
            side = 1 if self._move.angle_rad >= 0.0 else -1
            radius_m = side * self._move.radius_m  # signed in the log: + left, - right
            along, cross = p.geometry.turn_displacement_m(self._move.radius_m, side)
            self._estimator.update_curve(rate_radps, dt_s, along, cross)
        else:
            mode = DeadReckoningMode.LINE
            self._estimator.update_linear(moved_left, moved_right, p.geometry.track_distance_m)
        reset, self._pose_reset = self._pose_reset, False
        return OdometryStep(
            dt_s,
            moved_left,
            moved_right,
            raw_rate_radps * p.gyro.scale,
            bias_radps,
            mode,
            radius_m,
            reset,
            before_x,
            before_y,
            wrap_angle(before_heading),
            self._bias_age_s,
        )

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
        if self._takeup.active:
            self._step_takeup(move, left_mps, right_mps, rate_radps, dt_s)
        elif not self._stopping:
            self._drive(move, left_mps, right_mps, rate_radps, dt_s, events)
        else:
            self._step_stopping(left_mps, right_mps, dt_s, events)

    def _step_takeup(
        self,
        move: LinearMove | CurveMove,
        left_mps: float,
        right_mps: float,
        rate_radps: float,
        dt_s: float,
    ) -> None:
        """Take the slack up; once both gaps are known, start the move from here."""
        step = self._takeup.step(left_mps, right_mps, rate_radps, dt_s)
        self._orders = step.orders
        if step.bit:
            self._pi_left.reset()
            self._pi_right.reset()
        if not step.finished:
            return
        self._still_s = self._takeup.still_s
        self._elapsed_s = 0.0
        if isinstance(move, CurveMove):
            self._estimator.begin_curve()
            move.restart_from(self._estimator.heading_unwrapped_rad)
        else:
            move.restart_from(self._estimator.pose)

    def _drive(
        self,
        move: LinearMove | CurveMove,
        left_mps: float,
        right_mps: float,
        rate_radps: float,
        dt_s: float,
        events: list[Event],
    ) -> None:
        """The move's orders for this period (eq. 8, or 12-13), until it ends its drive."""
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
            for fault in self._checks.gyro_agrees(
                self._elapsed_s, left_mps, right_mps, rate_radps, dt_s
            ):
                self._latch_fault(fault, events)
        if orders is None:
            self._stopping = True
            self._orders = TrackOrders(0.0, 0.0)
            self._pi_left.reset()
            self._pi_right.reset()
            self._elapsed_s = 0.0
            return
        self._orders = orders
        for fault in self._checks.encoders_stuck(orders, left_mps, right_mps, dt_s):
            self._latch_fault(fault, events)

    def _step_stopping(
        self, left_mps: float, right_mps: float, dt_s: float, events: list[Event]
    ) -> None:
        """The orders are zero; the move is done once the tracks are still."""
        p = self.params
        still = abs(left_mps) < p.stopped_speed_mps and abs(right_mps) < p.stopped_speed_mps
        self._still_s = self._still_s + dt_s if still else 0.0
        if self._still_s >= p.stopped_hold_s:
            events.append(Event(EventKind.DONE, describe(self._command), self._command))
            self._state = State.IDLE
            self._end_command()
        elif self._elapsed_s > p.stop_timeout_s:
            self._latch_fault(Fault.STOP_TIMEOUT, events)

    def _step_legs(self, dt_s: float, events: list[Event]) -> None:
        result = self._legs.step(self._legs_position, dt_s)
        if result.timed_out:
            self._latch_fault(Fault.LEGS_TIMEOUT, events)
        elif result.done:
            events.append(Event(EventKind.DONE, describe(self._command), self._command))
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
                Event(EventKind.ABORTED, f"{describe(self._command)}: {why}", self._command)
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
