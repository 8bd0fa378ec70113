"""A line or a turn in progress, from its start to rest: the MOVING state's inside.

A move waits (still) for a fresh gyro bias before a turn or a take-up, takes the
tracks' slack up when the improved controller does not know it yet, drives (eq. 8
for a line, eq. 12-13 for a curve) until its profile ends, and then waits for the
tracks to stand still. The controller steps it each period and applies what it
says; the move never writes an output itself.
"""

from __future__ import annotations

from dataclasses import dataclass

from vehicle.commands import Line, Turn
from vehicle.estimator import PoseEstimator
from vehicle.gyro import Gyro
from vehicle.motion import CurveMove, LinearMove, TrackOrders
from vehicle.params import ControllerParams
from vehicle.plausibility import SensorChecks
from vehicle.slack import SlackTakeUp
from vehicle.status import Fault

__all__ = ["ActiveMove", "MoveStep"]

_ZERO = TrackOrders(0.0, 0.0)


@dataclass(frozen=True, slots=True)
class MoveStep:
    """What one period of the move asks of the controller."""

    orders: TrackOrders | None  # the tracks' speed orders; None leaves them as they are
    reset_regulators: bool = False  # the track regulators start over (a new phase)
    faults: tuple[Fault, ...] = ()
    done: bool = False  # at rest after the move: the command is done


class ActiveMove:
    """One line or turn, as the controller carries it out."""

    def __init__(
        self,
        command: Line | Turn,
        params: ControllerParams,
        *,
        estimator: PoseEstimator,
        gyro: Gyro,
        takeup: SlackTakeUp,
        checks: SensorChecks,
    ) -> None:
        self._p = p = params
        self._estimator = estimator
        self._gyro = gyro
        self._takeup = takeup
        self._checks = checks
        self.elapsed_s = 0.0
        self._still_s = 0.0
        self._stopping = False  # the drive has ended; waiting for rest
        self.move: LinearMove | CurveMove
        if isinstance(command, Line):
            direction = 1.0 if command.distance_m >= 0.0 else -1.0
            self.awaiting_bias = takeup.plan(direction)  # the pivot is seen against it
            self.move = LinearMove(
                command.distance_m,
                estimator.pose,
                p.linear,
                p.geometry.track_distance_m,
                cross_track_per_m=p.improved.cross_track_per_m,
                reference=command.reference,
                speed_limit_mps=command.speed_mps,
            )
            return
        self.awaiting_bias = True  # the paper's bias estimate just before a turn
        takeup.plan(1.0)  # both tracks drive forward in a turn
        radius = command.radius_m if command.radius_m is not None else p.curve.radius_m
        self.move = CurveMove(
            command.angle_rad,
            radius,
            estimator.heading_unwrapped_rad,
            p.curve,
            p.geometry.track_distance_m,
        )

    @property
    def driving(self) -> bool:
        """Whether the tracks are being driven (not waiting for the bias, not stopping)."""
        return not self._stopping and not self.awaiting_bias

    def request_stop(self) -> TrackOrders | None:
        """The operator's stop: ramp down, or end at once when nothing drives yet; the
        orders to apply at once, if any."""
        if self._takeup.active and not self.awaiting_bias:
            # Taking up slack: nothing to ramp down but a creep; stop at once.
            self._takeup.cancel()
            self._stopping = True
            self.elapsed_s = 0.0
            return _ZERO
        if self.awaiting_bias:
            # The turn (or the take-up) has not started: there is nothing to ramp down.
            self._takeup.cancel()
            self.awaiting_bias = False
            self._stopping = True
            self.elapsed_s = 0.0
        elif not self._stopping:
            self.move.request_stop(self.elapsed_s)
        return None

    def step(self, left_mps: float, right_mps: float, rate_radps: float, dt_s: float) -> MoveStep:
        """One period of the move (the legs are known to be up)."""
        self.elapsed_s += dt_s
        if self.awaiting_bias:
            # The paper estimates the drift from the samples just before a turn: wait,
            # still, until the bias window since the last stop is long enough.
            p = self._p
            if self._gyro.samples < max(p.gyro.bias_min_samples, p.improved.turn_bias_samples):
                return MoveStep(None)
            self.awaiting_bias = False
            self.elapsed_s = 0.0
            if isinstance(self.move, CurveMove):
                self._restart()
        if self._takeup.active:
            return self._step_takeup(left_mps, right_mps, rate_radps, dt_s)
        if not self._stopping:
            return self._drive(left_mps, right_mps, rate_radps, dt_s)
        return self._step_stopping(left_mps, right_mps, dt_s)

    def _restart(self) -> None:
        """Start the move's profile from where the vehicle is now."""
        if isinstance(self.move, CurveMove):
            self._estimator.begin_curve()
            self.move.restart_from(self._estimator.heading_unwrapped_rad)
        else:
            self.move.restart_from(self._estimator.pose)

    def _step_takeup(
        self, left_mps: float, right_mps: float, rate_radps: float, dt_s: float
    ) -> MoveStep:
        """Take the slack up; once both gaps are known, start the move from here."""
        step = self._takeup.step(left_mps, right_mps, rate_radps, dt_s)
        if step.finished:
            self._still_s = self._takeup.still_s
            self.elapsed_s = 0.0
            self._restart()
        return MoveStep(step.orders, reset_regulators=step.bit)

    def _drive(self, left_mps: float, right_mps: float, rate_radps: float, dt_s: float) -> MoveStep:
        """The move's orders for this period (eq. 8, or 12-13), until it ends its drive."""
        move = self.move
        faults: list[Fault] = []
        if isinstance(move, LinearMove):
            orders = move.step(
                pose=self._estimator.pose,
                left_mps=left_mps,
                right_mps=right_mps,
                elapsed_s=self.elapsed_s,
                dt_s=dt_s,
            )
        else:
            orders = move.step(
                heading_unwrapped_rad=self._estimator.heading_unwrapped_rad,
                gyro_rate_radps=rate_radps,
                elapsed_s=self.elapsed_s,
                dt_s=dt_s,
            )
            faults += self._checks.gyro_agrees(
                self.elapsed_s, left_mps, right_mps, rate_radps, dt_s
            )
        if orders is None:
            self._stopping = True
            self.elapsed_s = 0.0
            return MoveStep(_ZERO, reset_regulators=True, faults=tuple(faults))
        faults += self._checks.encoders_stuck(orders, left_mps, right_mps, dt_s)
        return MoveStep(orders, faults=tuple(faults))

    def _step_stopping(self, left_mps: float, right_mps: float, dt_s: float) -> MoveStep:
        """The orders are zero; the move is done once the tracks are still."""
        p = self._p
        still = abs(left_mps) < p.stopped_speed_mps and abs(right_mps) < p.stopped_speed_mps
        self._still_s = self._still_s + dt_s if still else 0.0
        if self._still_s >= p.stopped_hold_s:
            return MoveStep(None, done=True)
        if self.elapsed_s > p.stop_timeout_s:
            return MoveStep(None, faults=(Fault.STOP_TIMEOUT,))
        return MoveStep(None)
