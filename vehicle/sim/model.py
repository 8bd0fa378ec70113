"""The simulated track vehicle: a physical model behind ``VehicleIO``.

Per track: valve volts → dead band → gain (left and right differ) → saturation →
first-order hydraulic lag → wheel speed; the encoder counts the wheel, quantised
to 4096 counts a turn and wrapping; the ground follows the wheel through a
backlash of ``slack_m`` and at the wheel's effective rolling diameter. The body
skid-steers about instantaneous centres of rotation (Martínez, Mandow et al.,
IJRR 2005): ``ω = (v_r - v_l)/(χ·r)``, ``v_x = (v_l + v_r)/2``, ``v_y = -x_icr·ω``,
with the expansion factor χ growing with the tracks' speed difference. The gyro
measures ``(1 + scale)·ω + bias(t) + noise``, through a 12-bit A/D, saturating at
full scale. The truth is integrated at ``internal_step_s``, finer than the loop.
Given the site's solids (``site``), the true footprint is checked after every step
the vehicle moves: a contact is a bumper's, opening the emergency circuit and
holding the vehicle where it touched (``contact`` names what it touched).

Every random quantity comes from the ``np.random.Generator`` it is given: the same
seed gives the same run, bit for bit. The truth (``truth``, ``ground_speeds_mps``)
is for tests, reports and recordings; the controller sees only ``read()``.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from enum import Enum

import numpy as np

from vehicle.io import Outputs, Readings
from vehicle.pose import Pose, wrap_angle
from vehicle.sim.contact import SiteSolids
from vehicle.sim.profile import SlipRegion, VehicleProfile, paper_profile
from vehicle.sim.total_station import TotalStation

__all__ = ["FaultKind", "InjectedFault", "PhysicalVehicle", "turn_on_bias_offset"]


class FaultKind(Enum):
    """Faults the simulated vehicle can inject."""

    ENCODER_STUCK = "encoder-stuck"  # the counts freeze
    ENCODER_NOISY = "encoder-noisy"  # random counts added to each reading
    ENCODER_DROPOUT = "encoder-dropout"  # reads fail (None)
    ENCODER_JUMP = "encoder-jump"  # the counts jump once by ``magnitude``
    GYRO_STUCK = "gyro-stuck"  # the output freezes
    GYRO_SATURATED = "gyro-saturated"  # the output sits at full scale
    GYRO_NOISY = "gyro-noisy"  # white noise of ``magnitude`` rad/s added
    ESTOP_OPEN = "estop-open"  # the emergency circuit opens
    LEG_SWITCH_DEAD = "leg-switch-dead"  # the leg end switch ``track`` never makes
    OVERRUN = "overrun"  # one control period ``magnitude`` seconds long


@dataclass(frozen=True, kw_only=True)
class InjectedFault:
    """A fault that starts at a time or at a travelled distance, whichever is given.

    ``side`` is ``"left"`` or ``"right"`` for encoder faults, ``"down"`` or ``"up"``
    for a dead leg switch. ``magnitude`` is counts for encoder noise and jumps,
    rad/s for gyro noise, seconds for an overrun.
    """

    kind: FaultKind
    at_s: float | None = None
    at_distance_m: float | None = None
    side: str = "left"
    magnitude: float = 0.0


NORMALS_BLOCK = _BLOCK = 4096  # random numbers come in blocks: one numpy call per 4096


def turn_on_bias_offset(profile: VehicleProfile, period_seed: int) -> float:
    """This power-up's deviation of the gyro's turn-on bias from the unit's (a gyro does
    not come up with the same bias twice), from its own stream: drawing it does not
    shift the vehicle's other noise."""
    sigma = profile.gyro_turn_on_bias_radps
    if not sigma:
        return 0.0
    return sigma * float(np.random.default_rng([period_seed, 1]).standard_normal())


class _Draws:
    """Random numbers from a generator, drawn in blocks (one numpy call per block)."""

    def __init__(self, rng: np.random.Generator, uniform: bool = False) -> None:
        self._rng = rng
        self._uniform = uniform
        self._block = self._draw()
        self._i = 0

    def _draw(self) -> list[float]:
        values = self._rng.random(_BLOCK) if self._uniform else self._rng.standard_normal(_BLOCK)
        return values.tolist()  # type: ignore[no-any-return]

    def next(self) -> float:
        """The next number: standard normal, or uniform on [0, 1)."""
        if self._i == _BLOCK:
            self._block = self._draw()
            self._i = 0
        value: float = self._block[self._i]
        self._i += 1
        return value


class PhysicalVehicle:
    """The simulated track vehicle (see the module docstring)."""

    def __init__(
        self,
        profile: VehicleProfile | None = None,
        rng: np.random.Generator | None = None,
        *,
        pose: Pose | None = None,
        slack_engagement: tuple[float, float] | None = None,
        faults: Sequence[InjectedFault] = (),
        total_station: TotalStation | None = None,
        site: SiteSolids | None = None,
    ) -> None:
        """``slack_engagement`` per track in [-1, 1]: +1 is taken up forward, -1 backward.

        When it is not given it is drawn uniformly: a vehicle found on site has its
        slack anywhere.
        """
        self.profile = p = profile or paper_profile()
        self._rng = rng if rng is not None else np.random.default_rng(0)
        self._normals = _Draws(self._rng)
        pose = pose or Pose(0.0, 0.0, 0.0)
        self._x, self._y, self._heading = pose.x_m, pose.y_m, pose.heading_rad
        self._time_s = 0.0
        self._distance_m = 0.0
        # Wheel travel in nominal metres (what the encoder counts), per track.
        self._wheel = [0.0, 0.0]
        self._wheel_speed = [0.0, 0.0]
        engagement = (
            slack_engagement
            if slack_engagement is not None
            else tuple(float(v) for v in self._rng.uniform(-1.0, 1.0, 2))
        )
        slack = (p.left_slack_m, p.right_slack_m)
        # Ground contact lags the wheel by wheel - ground, within ±slack/2.
        self._ground = [-engagement[i] * slack[i] / 2 for i in range(2)]
        self._ground_speed = [0.0, 0.0]
        self._omega = 0.0
        self._phase_counts = [float(v) for v in self._rng.integers(0, p.counts_per_turn, 2)]
        self._period_seed = int(self._rng.integers(0, 2**63))
        self._bias = p.gyro_bias_radps + turn_on_bias_offset(p, self._period_seed)
        self._outputs = Outputs.safe()
        self._legs_travel = 0.0  # 0 up, 1 down
        self.estop_closed = True
        self._faults = list(faults)
        self.total_station = total_station
        self.site = site
        self.contact: str | None = None  # what the bumper touched; latched until placed
        # Where the footprint was last found clear, and by how much (see _bump).
        self._clear_at: tuple[SiteSolids, float, float, float, float] | None = None
        self._active: set[FaultKind] = set()
        self._frozen_counts: dict[str, int] = {}
        self._frozen_gyro: float | None = None
        self._metres_per_count = math.pi * p.nominal_wheel_diameter_m / p.counts_per_turn
        # Constants of the integration, computed once.
        self._half_slack = (p.left_slack_m / 2, p.right_slack_m / 2)
        self._diameter_scale = (
            p.left_effective_diameter_m / p.nominal_wheel_diameter_m,
            p.right_effective_diameter_m / p.nominal_wheel_diameter_m,
        )
        self._chi_per_dv = (p.expansion_ref - 1.0) / p.expansion_ref_dv_mps
        self._volts_to_rate = p.gyro_full_scale_rate_radps / p.gyro_full_scale_volts

    # --- truth --------------------------------------------------------------

    @property
    def truth(self) -> Pose:
        """Where the vehicle really is."""
        return Pose(self._x, self._y, wrap_angle(self._heading))

    @property
    def ground_speeds_mps(self) -> tuple[float, float]:
        """The tracks' true speeds over the floor (left, right)."""
        return (self._ground_speed[0], self._ground_speed[1])

    @property
    def omega_radps(self) -> float:
        """The true angular speed."""
        return self._omega

    @property
    def time_s(self) -> float:
        """Simulated time since the start."""
        return self._time_s

    @property
    def distance_m(self) -> float:
        """Distance travelled by the vehicle's centre."""
        return self._distance_m

    def active_faults(self) -> frozenset[FaultKind]:
        """The injected faults that have started."""
        return frozenset(self._active)

    # --- the loop -----------------------------------------------------------

    def periods(self) -> Iterator[float]:
        """The control periods this vehicle's computer gives: 50 ± 5 ms, and injected overruns."""
        p = self.profile
        overruns = [f for f in self._faults if f.kind is FaultKind.OVERRUN]
        # Its own stream, so that asking for periods does not shift the sensor noise.
        jitter = _Draws(np.random.default_rng(self._period_seed), uniform=True)
        width = 2.0 * p.period_jitter_s
        low = p.period_s - p.period_jitter_s
        while True:
            late = next((f for f in overruns if self._started(f)), None)
            if late is not None:
                overruns.remove(late)
                self._active.add(FaultKind.OVERRUN)
                yield late.magnitude
            else:
                yield low + width * jitter.next() if width else p.period_s

    # --- VehicleIO ----------------------------------------------------------

    def read(self) -> Readings:
        """Sample the encoders, the gyro, the emergency circuit and the leg switches."""
        p = self.profile
        n = p.counts_per_turn
        mpc = self._metres_per_count
        raw = (
            math.floor(self._wheel[0] / mpc + self._phase_counts[0]) % n,
            math.floor(self._wheel[1] / mpc + self._phase_counts[1]) % n,
        )
        counts: tuple[int | None, int | None] = raw
        rate = (1.0 + p.gyro_scale_error) * self._omega + self._bias
        rate += p.gyro_noise_radps * self._normals.next()
        full = p.gyro_full_scale_volts
        if self._faults:
            self._update_faults()
            counts = (
                self._encoder_reading("left", raw[0]),
                self._encoder_reading("right", raw[1]),
            )
            if FaultKind.GYRO_NOISY in self._active:
                rate += self._fault_magnitude(FaultKind.GYRO_NOISY) * self._normals.next()
        volts = max(-full, min(full, rate / self._volts_to_rate))
        volts = round(volts / p.adc_volts_per_count) * p.adc_volts_per_count
        up = self._legs_travel <= 0.0
        down = self._legs_travel >= 1.0
        if self._faults:
            volts, up, down = self._faulty_gyro_and_legs(volts, up, down)
        station = self.total_station
        return Readings(
            left_counts=counts[0],
            right_counts=counts[1],
            gyro_volts=volts,
            estop_closed=self._circuit_closed(),
            legs_up=up,
            legs_down=down,
            fixes=() if station is None else station.read(self._time_s, self._x, self._y),
        )

    def _faulty_gyro_and_legs(self, volts: float, up: bool, down: bool) -> tuple[float, bool, bool]:
        active = self._active
        full = self.profile.gyro_full_scale_volts
        if FaultKind.GYRO_SATURATED in active:
            volts = full
        if FaultKind.GYRO_STUCK in active:
            if self._frozen_gyro is None:
                self._frozen_gyro = volts
            volts = self._frozen_gyro
        if self._leg_switch_dead("up"):
            up = False
        if self._leg_switch_dead("down"):
            down = False
        return volts, up, down

    def write(self, outputs: Outputs) -> None:
        """Set the valve volts and the leg outputs until the next write (as the drivers
        put them out: within ±5 V)."""
        self._outputs = outputs.limited()

    def read_estop(self) -> bool:
        """The emergency circuit alone."""
        if self._faults:
            self._update_faults()
        return self._circuit_closed()

    def _circuit_closed(self) -> bool:
        # The bumper is in the circuit: pressed, it opens it as the e-stop does.
        return (
            self.estop_closed and self.contact is None and FaultKind.ESTOP_OPEN not in self._active
        )

    @property
    def outputs(self) -> Outputs:
        """The outputs last written (what the valves see)."""
        return self._outputs

    @property
    def legs_travel(self) -> float:
        """0 with the legs up, 1 down (for restoring a simulated vehicle)."""
        return self._legs_travel

    def place(self, pose: Pose, legs_down: bool) -> None:
        """Put the vehicle at rest at ``pose`` (a simulated vehicle restored on resume)."""
        self._x, self._y, self._heading = pose.x_m, pose.y_m, pose.heading_rad
        self._legs_travel = 1.0 if legs_down else 0.0
        self.contact = None

    def advance(self, dt_s: float) -> None:
        """Integrate the physics over ``dt_s`` with the last outputs."""
        p = self.profile
        o = self._outputs
        self._advance_legs(o, dt_s)
        free = self._legs_travel <= 0.0  # on its legs the vehicle cannot move
        if free:
            target_l = _valve_speed(
                o.left_volts, p.left_dead_band_volts, p.left_speed_at_max_mps, p.max_volts
            )
            target_r = _valve_speed(
                o.right_volts, p.right_dead_band_volts, p.right_speed_at_max_mps, p.max_volts
            )
        else:
            target_l = target_r = 0.0
        speed_l, speed_r = self._wheel_speed
        if target_l == target_r == 0.0 and abs(speed_l) + abs(speed_r) < 1e-9:
            # At rest: nothing moves (the hot path of a vehicle standing at a station).
            self._wheel_speed = [0.0, 0.0]
            self._ground_speed = [0.0, 0.0]
            self._omega = 0.0
        elif self.contact is None:
            self._integrate(target_l, target_r, dt_s)
            if self.site is not None:
                self._bump()
        # The gyro's bias drifts: a steady rate plus a random walk.
        self._bias += p.gyro_drift_radps_per_s * dt_s
        if p.gyro_bias_walk_radps_per_sqrt_s:
            self._bias += p.gyro_bias_walk_radps_per_sqrt_s * math.sqrt(dt_s) * self._normals.next()
        self._time_s += dt_s

    def _integrate(self, target_l: float, target_r: float, dt_s: float) -> None:
        """The drives, the backlash and the skid-steering body, at the internal step."""
        p = self.profile
        n = max(1, math.ceil(dt_s / p.internal_step_s - 1e-9))
        h = dt_s / n
        decay = math.exp(-h / p.lag_s) if p.lag_s > 0 else 0.0
        half_l, half_r = self._half_slack
        scale_l, scale_r = self._diameter_scale
        region = self._region()
        chi_gain = self._chi_per_dv * (region.expansion_scale if region else 1.0)
        keep = 1.0 - (region.longitudinal_slip if region else 0.0)
        inv_r = 1.0 / p.track_distance_m
        chi_max = p.expansion_max
        x_icr = p.icr_offset_m
        speed_l, speed_r = self._wheel_speed
        wheel_l, wheel_r = self._wheel
        ground_l, ground_r = self._ground
        x, y, heading = self._x, self._y, self._heading
        distance = self._distance_m
        v_l = v_r = omega = 0.0
        inv_h = 1.0 / h
        for _ in range(n):
            # Exact first-order lag over the sub-step.
            speed_l = target_l + (speed_l - target_l) * decay
            speed_r = target_r + (speed_r - target_r) * decay
            wheel_l += speed_l * h
            wheel_r += speed_r * h
            # Backlash: the ground moves only once the wheel has crossed the gap.
            before_l, before_r = ground_l, ground_r
            if wheel_l - ground_l > half_l:
                ground_l = wheel_l - half_l
            elif wheel_l - ground_l < -half_l:
                ground_l = wheel_l + half_l
            if wheel_r - ground_r > half_r:
                ground_r = wheel_r - half_r
            elif wheel_r - ground_r < -half_r:
                ground_r = wheel_r + half_r
            v_l = (ground_l - before_l) * scale_l * keep * inv_h
            v_r = (ground_r - before_r) * scale_r * keep * inv_h
            dv = v_r - v_l
            chi = 1.0 + chi_gain * abs(dv)
            if chi > chi_max:
                chi = chi_max
            omega = dv * inv_r / chi
            v_x = 0.5 * (v_l + v_r)
            v_y = -x_icr * omega
            mid = heading + 0.5 * omega * h
            c, s = math.cos(mid), math.sin(mid)
            x += (v_x * c - v_y * s) * h
            y += (v_x * s + v_y * c) * h
            heading += omega * h
            distance += math.hypot(v_x, v_y) * h
        self._wheel_speed = [speed_l, speed_r]
        self._wheel = [wheel_l, wheel_r]
        self._ground = [ground_l, ground_r]
        self._x, self._y, self._heading = x, y, heading
        self._distance_m = distance
        self._ground_speed = [v_l, v_r]
        self._omega = omega

    def _bump(self) -> None:
        """A contact stops the vehicle where it touched (the bumper opens the circuit,
        the drives lose pressure): it moves no further until placed again."""
        site = self.site
        assert site is not None
        if self._clear_at is not None and self._clear_at[0] is site:
            # A point of the body moves at most the centre's displacement plus the
            # half diagonal times the turn: until that reaches the clearance last
            # found, nothing can be touched (the same answer, without the query).
            _, x0, y0, h0, clear = self._clear_at
            moved = math.hypot(self._x - x0, self._y - y0)
            if moved + site.half_diagonal_m * abs(self._heading - h0) < clear:
                return
        touched = site.touching(self._x, self._y, self._heading)
        if touched is None:
            clear = site.clear_m(self._x, self._y, self._heading)
            self._clear_at = (site, self._x, self._y, self._heading, clear)
        else:
            self.contact = touched
            self._wheel_speed = [0.0, 0.0]
            self._ground_speed = [0.0, 0.0]
            self._omega = 0.0

    # --- internals ----------------------------------------------------------

    def _advance_legs(self, o: Outputs, dt_s: float) -> None:
        direction = 0.0
        if o.legs_lower and not o.legs_raise:
            direction = 1.0
        elif o.legs_raise and not o.legs_lower:
            direction = -1.0
        travel = self._legs_travel + direction * dt_s / self.profile.leg_travel_s
        self._legs_travel = min(1.0, max(0.0, travel))

    def _region(self) -> SlipRegion | None:
        for region in self.profile.slip_regions:
            if region.contains(self._x, self._y):
                return region
        return None

    def _started(self, fault: InjectedFault) -> bool:
        if fault.at_s is not None and self._time_s >= fault.at_s:
            return True
        return fault.at_distance_m is not None and self._distance_m >= fault.at_distance_m

    def _update_faults(self) -> None:
        for fault in self._faults:
            if fault.kind is not FaultKind.OVERRUN and self._started(fault):
                self._active.add(fault.kind)

    def _fault_magnitude(self, kind: FaultKind, side: str | None = None) -> float:
        for fault in self._faults:
            if fault.kind is kind and (side is None or fault.side == side) and self._started(fault):
                return fault.magnitude
        return 0.0

    def _has(self, kind: FaultKind, side: str) -> bool:
        return any(f.kind is kind and f.side == side and self._started(f) for f in self._faults)

    def _leg_switch_dead(self, which: str) -> bool:
        return self._has(FaultKind.LEG_SWITCH_DEAD, which)

    def _encoder_reading(self, side: str, counts: int) -> int | None:
        n = self.profile.counts_per_turn
        if self._has(FaultKind.ENCODER_DROPOUT, side):
            return None
        if self._has(FaultKind.ENCODER_STUCK, side):
            return self._frozen_counts.setdefault(side, counts)
        if self._has(FaultKind.ENCODER_JUMP, side):
            # The jump is a shift of the reading from then on (a slipped coupling).
            counts = (counts + int(self._fault_magnitude(FaultKind.ENCODER_JUMP, side))) % n
        if self._has(FaultKind.ENCODER_NOISY, side):
            noise = self._fault_magnitude(FaultKind.ENCODER_NOISY, side) * self._normals.next()
            counts = (counts + round(noise)) % n
        return counts


def _valve_speed(volts: float, dead_band: float, speed_at_max: float, max_volts: float) -> float:
    """The drive's steady speed for ``volts``: dead band, linear gain, saturation."""
    clipped = max(-max_volts, min(max_volts, volts))
    magnitude = abs(clipped) - dead_band
    if magnitude <= 0.0:
        return 0.0
    return math.copysign(magnitude * speed_at_max / (max_volts - dead_band), clipped)
