"""The two kinds of movement (paper section 3): linear moves and curved moves.

A move turns the estimate and the sensors into the speed orders of the two tracks
each period; the track PI regulators (eq. 6-7) and the valve curve do the rest.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from vehicle.kinematics import omega_from_tracks, track_orders, track_orders_for_radius
from vehicle.params import CurveMoveParams, LinearMoveParams
from vehicle.pose import Pose, wrap_angle
from vehicle.profile import profile_speed, should_stop
from vehicle.regulator import IncrementalPI

__all__ = ["CurveMove", "LinearMove", "TrackOrders", "heading_hold"]


@dataclass(frozen=True, slots=True)
class TrackOrders:
    """Speed orders of the two tracks, m/s."""

    left_mps: float
    right_mps: float


def heading_hold(
    *,
    omega_est_radps: float,
    heading_start_rad: float,
    heading_est_rad: float,
    params: LinearMoveParams,
    cross_track_m: float = 0.0,
    cross_track_per_m: float = 0.0,
    direction: float = 1.0,
) -> float:
    """Angular speed order of a linear move, eq. (8), with ω_set = 0.

    ``ω_order = ω_set + K_ω·(ω_set - ω_est) + K_Ω·(Ω_start - Ω_est)``, limited to
    ``±max_omega_radps``. ``ω_est`` is eq. (3) from the tracks: the gyro is too noisy
    at the low rates of a straight line (paper 3.3). Beyond the paper, the improved
    controller adds ``-K_y·y·direction`` for a lateral offset ``y`` (left positive)
    from the line, so that the move holds the line and not only its heading.
    """
    omega_set = 0.0
    order = (
        omega_set
        + params.k_omega * (omega_set - omega_est_radps)
        + params.k_heading_per_s * wrap_angle(heading_start_rad - heading_est_rad)
        - cross_track_per_m * cross_track_m * direction
    )
    return max(-params.max_omega_radps, min(params.max_omega_radps, order))


class _RampDown:
    """The speed limit of a move asked to stop early: the profile's deceleration to zero."""

    def __init__(self, speed: float, at_s: float, decel: float) -> None:
        self._speed = abs(speed)
        self._at_s = at_s
        self._decel = decel

    def limit(self, elapsed_s: float) -> float:
        return max(0.0, self._speed - self._decel * (elapsed_s - self._at_s))


class LinearMove:
    """A straight move of ``distance_m`` along the heading at its start (paper 3.3)."""

    def __init__(
        self,
        distance_m: float,
        start: Pose,
        params: LinearMoveParams,
        track_distance_m: float,
        *,
        cross_track_per_m: float = 0.0,
        reference: Pose | None = None,
        speed_limit_mps: float | None = None,
    ) -> None:
        self.distance_m = distance_m
        # A slow zone's limit lowers the cruise speed; the ramp keeps its time.
        self._cruise_mps = (
            params.cruise_speed_mps
            if speed_limit_mps is None
            else min(params.cruise_speed_mps, speed_limit_mps)
        )
        self._cross_track_per_m = cross_track_per_m
        self._reference = reference
        self._start = self._on_reference(start)
        self._params = params
        self._r_m = track_distance_m
        self._direction = 1.0 if distance_m >= 0.0 else -1.0
        self._ramp_down: _RampDown | None = None
        self._last_speed = 0.0

    def restart_from(self, start: Pose) -> None:
        """Count the line from ``start`` (where the vehicle stands when it really starts),
        with what was left of it then."""
        start = self._on_reference(start)
        self.distance_m = self._direction * self.remaining_m(start)
        self._start = start

    def _on_reference(self, pose: Pose) -> Pose:
        """``pose`` projected onto the reference line, with its heading (or ``pose``)."""
        ref = self._reference
        if ref is None:
            return pose
        c, s = math.cos(ref.heading_rad), math.sin(ref.heading_rad)
        along = (pose.x_m - ref.x_m) * c + (pose.y_m - ref.y_m) * s
        # The reference's heading unwrapped next to the vehicle's, so that eq. (8)'s
        # heading error is the small difference, whatever turns came before.
        heading = pose.heading_rad + wrap_angle(ref.heading_rad - pose.heading_rad)
        return Pose(ref.x_m + along * c, ref.y_m + along * s, heading)

    def travelled_m(self, pose: Pose) -> float:
        """Signed distance travelled along the start heading."""
        c, s = math.cos(self._start.heading_rad), math.sin(self._start.heading_rad)
        return (pose.x_m - self._start.x_m) * c + (pose.y_m - self._start.y_m) * s

    def remaining_m(self, pose: Pose) -> float:
        """Distance still to go (negative once past the goal)."""
        return abs(self.distance_m) - self._direction * self.travelled_m(pose)

    def request_stop(self, elapsed_s: float) -> None:
        """Ramp down from the current order instead of going on to the goal."""
        if self._ramp_down is None:
            decel = self._cruise_mps / self._params.ramp_time_s
            self._ramp_down = _RampDown(self._last_speed, elapsed_s, decel)

    def step(
        self,
        *,
        pose: Pose,
        left_mps: float,
        right_mps: float,
        elapsed_s: float,
        dt_s: float,
    ) -> TrackOrders | None:
        """Track orders for this period, or ``None`` when the move should stop now."""
        p = self._params
        remaining = self.remaining_m(pose)
        speed = profile_speed(
            elapsed_s=elapsed_s,
            remaining=remaining,
            cruise=self._cruise_mps,
            ramp_time_s=p.ramp_time_s,
            creep=p.creep_speed_mps,
            creep_distance=p.creep_distance_m,
        )
        if self._ramp_down is not None:
            speed = min(speed, self._ramp_down.limit(elapsed_s))
            if speed <= 0.0:
                return None
        measured = 0.5 * (left_mps + right_mps)
        if should_stop(remaining, measured, dt_s):
            return None
        self._last_speed = speed
        c, s = math.cos(self._start.heading_rad), math.sin(self._start.heading_rad)
        lateral = -(pose.x_m - self._start.x_m) * s + (pose.y_m - self._start.y_m) * c
        omega = heading_hold(
            omega_est_radps=omega_from_tracks(left_mps, right_mps, self._r_m),  # eq. (3)
            heading_start_rad=self._start.heading_rad,
            heading_est_rad=pose.heading_rad,
            params=p,
            cross_track_m=lateral,
            cross_track_per_m=self._cross_track_per_m,
            direction=self._direction,
        )
        left, right = track_orders(self._direction * speed, omega, self._r_m)  # eq. (4)
        return TrackOrders(left, right)


class CurveMove:
    """A forward curve that turns by ``angle_rad`` at ``radius_m`` (paper 3.4).

    The angular speed order follows the profile (ramp, cruise 0.045 rad/s, closing
    speed near the final heading); the measured rate is the drift-compensated gyro;
    eq. (12)-(13) holds it, and eq. (5) gives the tracks' orders.
    """

    def __init__(
        self,
        angle_rad: float,
        radius_m: float,
        start_heading_rad: float,
        params: CurveMoveParams,
        track_distance_m: float,
    ) -> None:
        self.angle_rad = angle_rad
        self.radius_m = radius_m
        self._start_heading_rad = start_heading_rad
        self._params = params
        self._r_m = track_distance_m
        self._direction = 1.0 if angle_rad >= 0.0 else -1.0
        # The output limit: the valve's top speed on the outer track bounds |ω_u|.
        self._pi = IncrementalPI(params.gains, output_limit=4.0 * params.cruise_rate_radps)
        self._ramp_down: _RampDown | None = None
        self._last_rate = 0.0

    def restart_from(self, start_heading_rad: float) -> None:
        """Count the turn from ``start_heading_rad`` (the heading when it really starts)."""
        self._start_heading_rad = start_heading_rad

    def remaining_rad(self, heading_unwrapped_rad: float) -> float:
        """Angle still to turn (negative once past the target heading)."""
        turned = self._direction * (heading_unwrapped_rad - self._start_heading_rad)
        return abs(self.angle_rad) - turned

    def request_stop(self, elapsed_s: float) -> None:
        """Ramp the angular speed down from the current order instead of finishing."""
        if self._ramp_down is None:
            decel = self._params.cruise_rate_radps / self._params.ramp_time_s
            self._ramp_down = _RampDown(self._last_rate, elapsed_s, decel)

    def step(
        self,
        *,
        heading_unwrapped_rad: float,
        gyro_rate_radps: float,
        elapsed_s: float,
        dt_s: float,
    ) -> TrackOrders | None:
        """Track orders for this period, or ``None`` when the move should stop now."""
        p = self._params
        remaining = self.remaining_rad(heading_unwrapped_rad)
        rate = profile_speed(
            elapsed_s=elapsed_s,
            remaining=remaining,
            cruise=p.cruise_rate_radps,
            ramp_time_s=p.ramp_time_s,
            creep=p.closing_rate_radps,
            creep_distance=p.closing_angle_rad,
        )
        if self._ramp_down is not None:
            rate = min(rate, self._ramp_down.limit(elapsed_s))
            if rate <= 0.0:
                return None
        if should_stop(remaining, gyro_rate_radps, dt_s):
            return None
        self._last_rate = rate
        omega_order = self._direction * rate
        omega_u = self._pi.step(omega_order, gyro_rate_radps, dt_s)  # eq. (12)-(13)
        left, right = track_orders_for_radius(omega_u, self.radius_m, self._r_m)  # eq. (5)
        return TrackOrders(left, right)
