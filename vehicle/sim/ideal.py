"""An ideal vehicle: no slip, no noise, no slack, no lag; the controller's own valve curves.

It exists to test the controller core in closed loop against a plant that holds no
surprises: whatever error remains is the controller's. The encoders are still
real 12-bit encoders (quantised, wrapping) and the periods are what the loop gives.
"""

from __future__ import annotations

import math

from vehicle.io import Outputs, Readings
from vehicle.params import ControllerParams, GeometryParams
from vehicle.pose import Pose, wrap_angle
from vehicle.valve import volts_to_speed

__all__ = ["IdealVehicle", "ideal_params"]

_SUBSTEPS = 10  # finer internal step than the control period
_LEG_TRAVEL_S = 2.0  # time for the legs to go from one end to the other


def ideal_params() -> ControllerParams:
    """Controller parameters calibrated to the ideal vehicle.

    The ideal vehicle turns on a true circle, so its turn displacement is
    ``(R, R)``, not the paper's measured ``(1.2·R, R)``: this is the calibration a
    user would make for it (the estimator's R_x, R_y are per-vehicle constants).
    """
    return ControllerParams(geometry=GeometryParams(turn_along_ratio=1.0, turn_cross_ratio=1.0))


class IdealVehicle:
    """A perfect plant behind ``VehicleIO`` (see the module docstring)."""

    def __init__(
        self,
        params: ControllerParams | None = None,
        pose: Pose | None = None,
        *,
        initial_counts: tuple[int, int] = (0, 0),
    ) -> None:
        self._p = params or ControllerParams()
        pose = pose or Pose(0.0, 0.0, 0.0)
        self._x, self._y, self._heading = pose.x_m, pose.y_m, pose.heading_rad
        self._wheel_counts = [float(initial_counts[0]), float(initial_counts[1])]
        self._outputs = Outputs.safe()
        self._omega = 0.0
        self._legs_travel = 0.0  # 0 = up, 1 = down
        self.estop_closed = True

    @property
    def truth(self) -> Pose:
        return Pose(self._x, self._y, wrap_angle(self._heading))

    def read(self) -> Readings:
        n = self._p.encoder.counts_per_turn
        g = self._p.gyro
        volts = self._omega * g.full_scale_volts / g.full_scale_rate_radps
        return Readings(
            left_counts=math.floor(self._wheel_counts[0]) % n,
            right_counts=math.floor(self._wheel_counts[1]) % n,
            gyro_volts=max(-g.full_scale_volts, min(g.full_scale_volts, volts)),
            estop_closed=self.estop_closed,
            legs_up=self._legs_travel <= 0.0,
            legs_down=self._legs_travel >= 1.0,
        )

    def write(self, outputs: Outputs) -> None:
        self._outputs = outputs.limited()

    def read_estop(self) -> bool:
        return self.estop_closed

    @property
    def outputs(self) -> Outputs:
        """The outputs last written (what the valves see)."""
        return self._outputs

    def advance(self, dt_s: float) -> None:
        p = self._p
        o = self._outputs
        legs_moving = 0.0
        if o.legs_lower and not o.legs_raise:
            legs_moving = 1.0
        elif o.legs_raise and not o.legs_lower:
            legs_moving = -1.0
        self._legs_travel = min(
            1.0, max(0.0, self._legs_travel + legs_moving * dt_s / _LEG_TRAVEL_S)
        )
        # Legs not fully up: the vehicle stands on them and cannot move.
        free = self._legs_travel <= 0.0
        v_l = volts_to_speed(o.left_volts, p.valve_left) if free else 0.0
        v_r = volts_to_speed(o.right_volts, p.valve_right) if free else 0.0
        r = p.geometry.track_distance_m
        metres_per_count = math.pi * p.geometry.wheel_diameter_m / p.encoder.counts_per_turn
        h = dt_s / _SUBSTEPS
        v = 0.5 * (v_l + v_r)
        self._omega = (v_r - v_l) / r
        for _ in range(_SUBSTEPS):
            # Midpoint rule: exact for straight lines, second order in curves.
            mid = self._heading + 0.5 * self._omega * h
            self._x += v * h * math.cos(mid)
            self._y += v * h * math.sin(mid)
            self._heading += self._omega * h
        self._wheel_counts[0] += v_l * dt_s / metres_per_count
        self._wheel_counts[1] += v_r * dt_s / metres_per_count
