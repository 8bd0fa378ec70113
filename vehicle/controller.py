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
from vehicle.fixes import FixFusion
from vehicle.gyro import Gyro, GyroReading
from vehicle.io import Outputs, Readings
from vehicle.legs import LegPosition, LegsController, leg_position
from vehicle.motion import CurveMove, TrackOrders
from vehicle.moving import ActiveMove
from vehicle.params import ControllerParams, FusionParams
from vehicle.plausibility import SensorChecks
from vehicle.pose import Pose, PoseCovariance, wrap_angle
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

__all__ = ["Controller"]


class Controller:
    """The vehicle controller core."""

    def __init__(self, params: ControllerParams | None = None, pose: Pose | None = None) -> None:
        self.params = p = params or ControllerParams()
        self._odo_left = TrackOdometer(p.geometry.left_diameter_m, p.encoder)
        self._odo_right = TrackOdometer(p.geometry.right_diameter_m, p.encoder)
        self._pose_reset = True  # the estimate was set (not integrated) since the last step
        self._gyro = Gyro(p.gyro, p.nominal_period_s)
        self._estimator = PoseEstimator(pose)
        # The filter follows the dead reckoning in every controller, for the estimate's
        # covariance; only a controller with fusion configured takes measurements.
        self._fuses = p.improved.fusion is not None
        self._fusion = FixFusion(
            p.improved.fusion or FusionParams(),
            self._estimator.pose,
            known=pose is not None,
            fuses=self._fuses,
        )
        self._time_s = 0.0
        self._takeup = SlackTakeUp(p.improved, p.stopped_speed_mps, p.stopped_hold_s)
        self._absorbed_m = (0.0, 0.0)  # wheel travel the gaps took in the last step
        self._checks = SensorChecks(p.checks, p.geometry.track_distance_m)
        limit_l = p.valve_left.speed_at_max_mps
        limit_r = p.valve_right.speed_at_max_mps
        self._pi_left = IncrementalPI(p.track_gains, output_limit=limit_l)
        self._pi_right = IncrementalPI(p.track_gains, output_limit=limit_r)
        self._legs = LegsController(p.legs)
        self._state = State.IDLE
        self._faults: list[Fault] = []
        self._command: Command | None = None
        self._move: ActiveMove | None = None
        self._orders = TrackOrders(0.0, 0.0)
        self._pending: list[Event] = []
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
    def pose_known(self) -> bool:
        """Whether the estimate is known: set by the operator, or fixed by measurements
        (at power-up the controller does not know where it stands)."""
        return self._fusion.pose_known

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
            fuses=self._fuses,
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
            case SetPose(pose=pose, covariance=cov):
                self._set_pose(pose, cov)
                self._pending.append(Event(EventKind.DONE, "pose set", command))
            case Fix():
                self._fusion.take(command, self._time_s)  # refused without fusion
            case LegsDown() | LegsUp():
                self._begin(command, State.LEGS_MOVING)
                down = isinstance(command, LegsDown)
                self._legs.start(LegPosition.DOWN if down else LegPosition.UP)
            case Line() | Turn():
                self._begin_move(command)

    def _set_pose(self, pose: Pose, covariance: PoseCovariance | None = None) -> None:
        self._estimator.set_pose(pose)
        self._pose_reset = True
        self._fusion.reset(pose, self._time_s, covariance)

    def _begin_move(self, command: Line | Turn) -> None:
        self._begin(command, State.MOVING)
        self._move = ActiveMove(
            command,
            self.params,
            estimator=self._estimator,
            gyro=self._gyro,
            takeup=self._takeup,
            checks=self._checks,
        )

    def _begin(self, command: Command, state: State) -> None:
        self._command = command
        self._state = state
        self._checks.new_command()
        self._pi_left.reset()
        self._pi_right.reset()

    def _request_stop(self) -> None:
        if self._move is not None:
            orders = self._move.request_stop()
            if orders is not None:
                self._orders = orders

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
        gyro = self._read_gyro(readings, left, right, dt_s, events)
        rate, bias = gyro.rate_radps, gyro.bias_radps
        for fault in self._checks.gyro_still(left.speed_mps, right.speed_mps, rate, dt_s):
            self._latch_fault(fault, events)
        before = self._estimator.pose_unwrapped
        odometry = self._dead_reckon(left.delta_m, right.delta_m, gyro, dt_s)
        self._time_s += dt_s
        curve = odometry.mode is not DeadReckoningMode.LINE
        after = self._estimator.pose_unwrapped
        read = readings.fixes if self._fuses else ()
        fused = self._fusion.step(
            before,
            after,
            dt_s,
            read,
            events,
            curve=curve,
            extra_var=slack_variance(self.params, self._absorbed_m),
        )
        if fused is not None:
            self._estimator.set_pose(fused)
            self._pose_reset = True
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
            position_sigma_m=self._fusion.position_sigma_m if self._fuses else None,
            covariance=self._fusion.covariance,
            pose_known=self._fusion.pose_known,
            odometry=odometry,
            fixes_used=self._fusion.offered - self._fusion.refused,
            fixes_refused=self._fusion.refused,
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
    ) -> GyroReading:
        """The gyro's rate, with its bias estimated while the vehicle is at rest."""
        limit = self.params.stopped_speed_mps
        driving = self._move is not None and self._move.driving
        at_rest = not driving and abs(left.speed_mps) < limit and abs(right.speed_mps) < limit
        gyro = self._gyro.step(readings.gyro_volts, at_rest, dt_s)
        if gyro.saturated:
            self._latch_fault(Fault.GYRO_SATURATED, events)
        for fault in self._checks.gyro_noise(gyro.raw_radps):
            self._latch_fault(fault, events)
        return gyro

    def _dead_reckon(
        self,
        left_wheel_m: float,
        right_wheel_m: float,
        gyro: GyroReading,
        dt_s: float,
    ) -> OdometryStep:
        """The estimate integrates whatever the vehicle did, whatever the state, by the
        equations of the step's mode; the record of what it was made of."""
        p = self.params
        # The tracks' gaps follow the wheels whatever the move (software slack take-up).
        moved_left = self._takeup.left.step(left_wheel_m)
        moved_right = self._takeup.right.step(right_wheel_m)
        self._absorbed_m = (left_wheel_m - moved_left, right_wheel_m - moved_right)
        before_x, before_y, before_heading = self._estimator.state
        radius_m = 0.0
        move = self._move
        waiting = move is not None and move.awaiting_bias
        if self._takeup.active and not waiting:
            # Taking up slack the vehicle only pivots a little on one track: the gyro
            # sees that; the centre moves by half the bitten travel at most (~1 mm).
            mode = DeadReckoningMode.TAKEUP
            self._estimator.update_curve(gyro.rate_radps, dt_s, 0.0, 0.0)
        elif move is not None and isinstance(move.move, CurveMove) and not waiting:
            mode = DeadReckoningMode.CURVE
            curve = move.move
            side = 1 if curve.angle_rad >= 0.0 else -1
            radius_m = side * curve.radius_m  # signed in the log: + left, - right
            along, cross = p.geometry.turn_displacement_m(curve.radius_m, side)
            self._estimator.update_curve(gyro.rate_radps, dt_s, along, cross)
        else:
            mode = DeadReckoningMode.LINE
            self._estimator.update_linear(
                moved_left,
                moved_right,
                p.geometry.track_distance_m,
                expansion_per_mps=p.improved.expansion_per_mps,
                expansion_max=p.improved.expansion_max,
                dt_s=dt_s,
                icr_offset_m=p.improved.icr_offset_m,
            )
        reset, self._pose_reset = self._pose_reset, False
        return OdometryStep(
            dt_s,
            moved_left,
            moved_right,
            gyro.raw_radps * p.gyro.scale,
            gyro.bias_radps,
            mode,
            radius_m,
            reset,
            before_x,
            before_y,
            wrap_angle(before_heading),
            self._gyro.bias_age_s,
        )

    def _step_move(
        self,
        left_mps: float,
        right_mps: float,
        rate_radps: float,
        dt_s: float,
        events: list[Event],
    ) -> None:
        move = self._move
        assert move is not None
        if self._legs_position is not LegPosition.UP:
            self._latch_fault(Fault.LEGS_LEFT_UP, events)
            return
        step = move.step(left_mps, right_mps, rate_radps, dt_s)
        if step.orders is not None:
            self._orders = step.orders
        if step.reset_regulators:
            self._pi_left.reset()
            self._pi_right.reset()
        for fault in step.faults:
            self._latch_fault(fault, events)
        if step.done:
            events.append(Event(EventKind.DONE, describe(self._command), self._command))
            self._state = State.IDLE
            self._end_command()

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
            and self._move is not None
            and self._move.driving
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


def slack_variance(p: ControllerParams, absorbed_m: tuple[float, float]) -> tuple[float, float]:
    """What a step's slack adds to the estimate's variance (along, heading): the travel
    each gap absorbed (left, right), uncertain by the slack's spread (FusionParams)."""
    slack = p.improved.slack_m
    left, right = absorbed_m
    if slack <= 0.0 or not (left or right):
        return (0.0, 0.0)
    sigma = (p.improved.fusion or FusionParams()).slack_sigma_m
    # Over a whole gap the absorbed travel's error is sigma: sigma²/slack a metre.
    var = sigma * sigma / slack * (abs(left) + abs(right))
    return (var / 4.0, var / p.geometry.track_distance_m**2)
