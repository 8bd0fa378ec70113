"""Many simulated vehicles at once: the controller core and the physical model over (N,) arrays.

The Monte Carlo prediction of a mission's accuracy needs hundreds of runs. Running
``Controller`` and ``PhysicalVehicle`` once per unit costs a Python loop per control
step per unit; here the same laws run on arrays of shape (N,), one numpy operation
for all N units, so that a thousand units cost little more than a few. It is the
same model and the same control laws, written again in array form:

- the plant of ``vehicle/sim/model.py``: valve dead band, gain and saturation, the
  first-order drive lag, the slack (backlash), skid steering with the expansion
  factor and the ICR offset, the encoders' quantisation, the gyro's scale error,
  bias, drift, random walk, noise and 12-bit A/D; each unit's systematic parameters
  drawn from the profile's tolerances as ``VehicleProfile.sample_unit`` draws them;
- the controller of ``vehicle/controller.py``: eq. (1) track speeds with each track's
  diameter, the gyro's scale, the bias at rest (and the wait for it before a turn)
  carried forward at the drift rate by its age, eq. (9)-(11) and (14)-(17) for the
  estimate, eq. (8) linear moves and eq. (12)-(13) curves with their profiles,
  eq. (6)-(7) track regulators and the valve curve; with a unit's calibration
  (``vehicle.calibration.apply_calibration``) as with the drawing's values.

Given a contact probe (the site's walls, obstacles and boundary, from the mission
side), the true footprints are checked every ``contact_every`` steps of every move,
and the result says, per move, what each unit touched first (``BatchResult.contacts``):
the units drive on through it, so this is the chance of contact of a vehicle that
does not stop for it. Left out, because a prediction of a fault-free mission does
not need them: faults, sensor checks, e-stops, slip regions. The random streams
differ from the scalar simulator's, so single runs differ; the distributions are the
same (``tests/vehicle/test_batch.py`` compares them).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from vehicle.params import ControllerParams
from vehicle.pose import wrap_angles
from vehicle.sim.profile import VehicleProfile

__all__ = [
    "BatchCheck",
    "BatchLine",
    "BatchRest",
    "BatchResult",
    "BatchTurn",
    "ContactProbe",
    "UnitArrays",
    "draw_units",
    "simulate_batch",
    "units_from_seeds",
    "units_of",
]

SUBSTEPS = 3  # the plant's internal step, dt/3: the statistics match the scalar model's 10 ms
MAX_STEPS_PER_MOVE = 20_000  # 1000 s: far beyond any line or turn
REST_BLOCK_SAMPLES = 4_000_000  # gyro samples drawn at once for a station's rest (32 MB)


@dataclass(frozen=True, slots=True)
class BatchLine:
    """A line to the nominal point ``end_xy`` along ``heading_rad``: each unit is sent the
    distance from its own estimate, as the executor sends lines."""

    end_xy: tuple[float, float]
    heading_rad: float


@dataclass(frozen=True, slots=True)
class BatchTurn:
    angle_rad: float
    radius_m: float


@dataclass(frozen=True, slots=True)
class BatchRest:
    """Standing still for ``duration_s`` (a station: legs down, work, legs up); ``mark``
    records every unit's true and estimated pose at its start."""

    duration_s: float
    mark: str | None = None


@dataclass(frozen=True, slots=True)
class BatchCheck:
    """A landmark check at rest: each unit's estimate error in (x, y, Ω) becomes a draw
    from ``covariance`` (3x3, row-major), the filter's posterior after the sightings.

    This is the filter's update in the limit of a measurement much better than dead
    reckoning, which the robot's millimetre sightings are.
    """

    covariance: tuple[float, ...]


BatchOp = BatchLine | BatchTurn | BatchRest | BatchCheck

# True poses (x, y, heading: (N,) each) to the index of what each footprint touches
# (-1: nothing); the mission side builds it from the site.
ContactProbe = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]


@dataclass
class BatchResult:
    """True and estimated poses (N, 3) at each marked rest, and the work done."""

    truth: dict[str, np.ndarray]
    estimate: dict[str, np.ndarray]
    vehicle_steps: int
    units: int
    # Per move (line or turn, in order): what each unit touched first, -1 nothing
    # (only with a contact probe).
    contacts: list[np.ndarray] = field(default_factory=list)


def _profile_speed(
    elapsed: np.ndarray,
    remaining: np.ndarray,
    cruise: float,
    ramp_s: float,
    creep: float,
    creep_distance: float,
) -> np.ndarray:
    """``vehicle.profile.profile_speed`` on arrays."""
    accel = cruise / ramp_s
    slow = np.sqrt(creep * creep + 2.0 * accel * np.maximum(0.0, remaining - creep_distance))
    speed: np.ndarray = np.maximum(0.0, np.minimum(np.minimum(accel * elapsed, cruise), slow))
    return speed


@dataclass(frozen=True)
class UnitArrays:
    """Each unit's systematic parameters and initial state, as arrays of shape (N,)."""

    scale_l: np.ndarray  # effective / nominal wheel diameter
    scale_r: np.ndarray
    vmax_l: np.ndarray  # valve: speed at full volts
    vmax_r: np.ndarray
    db_l: np.ndarray  # valve dead band, volts
    db_r: np.ndarray
    chi_per_dv: np.ndarray  # skid: growth of the expansion factor with |v_r - v_l|
    x_icr: np.ndarray
    gyro_scale: np.ndarray
    bias: np.ndarray  # gyro bias at power-up, rad/s
    drift: np.ndarray  # its drift, rad/s per s
    half_slack_l: np.ndarray
    half_slack_r: np.ndarray
    engagement_l: np.ndarray  # where the slack stands at power-up, -1..1
    engagement_r: np.ndarray
    phase_l: np.ndarray  # encoder counts at power-up
    phase_r: np.ndarray


def draw_units(profile: VehicleProfile, n: int, rng: np.random.Generator) -> UnitArrays:
    """N units of ``profile``'s design, drawn as ``VehicleProfile.sample_unit`` draws one."""
    p, t = profile, profile.tolerances
    z = rng.standard_normal((13, n))
    common = 1.0 + t.wheel_diameter_frac * z[0]
    diff = t.wheel_diameter_diff_frac * z[1]
    nominal_d = p.nominal_wheel_diameter_m
    chi_ref = np.maximum(1.0, p.expansion_ref + t.expansion * z[6])
    engagement = rng.uniform(-1.0, 1.0, (2, n))
    phases = rng.integers(0, p.counts_per_turn, (2, n)).astype(float)
    return UnitArrays(
        scale_l=p.left_effective_diameter_m * common * (1 - diff / 2) / nominal_d,
        scale_r=p.right_effective_diameter_m * common * (1 + diff / 2) / nominal_d,
        vmax_l=p.left_speed_at_max_mps * (1 + t.valve_gain_frac * z[2]),
        vmax_r=p.right_speed_at_max_mps * (1 + t.valve_gain_frac * z[3]),
        db_l=np.maximum(0.0, p.left_dead_band_volts + t.dead_band_volts * z[4]),
        db_r=np.maximum(0.0, p.right_dead_band_volts + t.dead_band_volts * z[5]),
        chi_per_dv=(chi_ref - 1.0) / p.expansion_ref_dv_mps,
        x_icr=p.icr_offset_m + t.icr_offset_m * z[7],
        gyro_scale=p.gyro_scale_error + t.gyro_scale_frac * z[8],
        bias=p.gyro_bias_radps
        + t.gyro_bias_radps * z[9]
        + p.gyro_turn_on_bias_radps * rng.standard_normal(n),
        drift=p.gyro_drift_radps_per_s + t.gyro_drift_radps_per_s * z[10],
        half_slack_l=np.maximum(0.0, p.left_slack_m * (1 + t.slack_frac * z[11])) / 2,
        half_slack_r=np.maximum(0.0, p.right_slack_m * (1 + t.slack_frac * z[12])) / 2,
        engagement_l=engagement[0],
        engagement_r=engagement[1],
        phase_l=phases[0],
        phase_r=phases[1],
    )


def units_of(
    profiles: list[VehicleProfile], engagements: np.ndarray, phases: np.ndarray
) -> UnitArrays:
    """Units given one by one: each a sampled profile (``sample_unit``), with where its
    slack stands (N, 2) and its encoders' counts (N, 2) at power-up."""
    nominal = np.array([u.nominal_wheel_diameter_m for u in profiles])

    def col(name: str) -> np.ndarray:
        return np.array([getattr(u, name) for u in profiles], dtype=float)

    return UnitArrays(
        scale_l=col("left_effective_diameter_m") / nominal,
        scale_r=col("right_effective_diameter_m") / nominal,
        vmax_l=col("left_speed_at_max_mps"),
        vmax_r=col("right_speed_at_max_mps"),
        db_l=col("left_dead_band_volts"),
        db_r=col("right_dead_band_volts"),
        chi_per_dv=(col("expansion_ref") - 1.0) / col("expansion_ref_dv_mps"),
        x_icr=col("icr_offset_m"),
        gyro_scale=col("gyro_scale_error"),
        bias=col("gyro_bias_radps"),
        drift=col("gyro_drift_radps_per_s"),
        half_slack_l=col("left_slack_m") / 2,
        half_slack_r=col("right_slack_m") / 2,
        engagement_l=engagements[:, 0].astype(float),
        engagement_r=engagements[:, 1].astype(float),
        phase_l=phases[:, 0].astype(float),
        phase_r=phases[:, 1].astype(float),
    )


def units_from_seeds(seeds: range | list[int], profile: VehicleProfile) -> UnitArrays:
    """The units of ``trackpilot run --seed k`` for each k: the same parameters and the
    same slack and encoder counts at power-up (``PhysicalVehicle`` draws a block of
    normals, then the slack, then the counts, from the run's generator)."""
    from vehicle.sim.experiments import seeded_unit
    from vehicle.sim.model import NORMALS_BLOCK, turn_on_bias_offset

    profiles = []
    engagements = np.empty((len(seeds), 2))
    phases = np.empty((len(seeds), 2))
    for k, seed in enumerate(seeds):
        unit, rng = seeded_unit(seed, profile)
        rng.standard_normal(NORMALS_BLOCK)
        engagements[k] = rng.uniform(-1.0, 1.0, 2)
        phases[k] = rng.integers(0, unit.counts_per_turn, 2)
        period_seed = int(rng.integers(0, 2**63))
        offset = turn_on_bias_offset(unit, period_seed)
        profiles.append(replace(unit, gyro_bias_radps=unit.gyro_bias_radps + offset))
    return units_of(profiles, engagements, phases)


class _Units:
    """N simulated vehicles and their controllers."""

    def __init__(
        self,
        n: int,
        profile: VehicleProfile,
        params: ControllerParams,
        rng: np.random.Generator,
        start: tuple[float, float, float],
        units: UnitArrays | None = None,
    ) -> None:
        self.n, self.rng, self.params, self.profile = n, rng, params, profile
        units = units if units is not None else draw_units(profile, n, rng)
        self.scale_l = units.scale_l
        self.scale_r = units.scale_r
        self.vmax_l = units.vmax_l
        self.vmax_r = units.vmax_r
        self.db_l = units.db_l
        self.db_r = units.db_r
        self.chi_per_dv = units.chi_per_dv
        self.x_icr = units.x_icr
        self.gyro_scale = units.gyro_scale
        self.bias = units.bias
        self.drift = units.drift
        self.half_slack_l = units.half_slack_l
        self.half_slack_r = units.half_slack_r
        self.phase_l, self.phase_r = units.phase_l, units.phase_r
        zeros = np.zeros(n)
        p = profile
        # Plant.
        self.wheel_l, self.wheel_r = zeros.copy(), zeros.copy()
        self.ground_l = -units.engagement_l * self.half_slack_l
        self.ground_r = -units.engagement_r * self.half_slack_r
        self.speed_l, self.speed_r = zeros.copy(), zeros.copy()
        self.x = np.full(n, start[0])
        self.y = np.full(n, start[1])
        self.th = np.full(n, start[2])
        self.omega = zeros.copy()
        self.volts_l, self.volts_r = zeros.copy(), zeros.copy()
        self.mpc = math.pi * p.nominal_wheel_diameter_m / p.counts_per_turn
        self.vtr = p.gyro_full_scale_rate_radps / p.gyro_full_scale_volts
        # Controller.
        g = params.geometry
        self.ctrl_mpc_l = math.pi * g.left_diameter_m / params.encoder.counts_per_turn
        self.ctrl_mpc_r = math.pi * g.right_diameter_m / params.encoder.counts_per_turn
        self.counts_l, self.counts_r = self._counts()
        self.odo_l, self.odo_r = zeros.copy(), zeros.copy()
        self.ex = np.full(n, start[0])
        self.ey = np.full(n, start[1])
        self.eth = np.full(n, start[2])
        self.bias_est = zeros.copy()
        self.bias_age = zeros.copy()  # the drift's lever (Controller._bias_age_s)
        self.rest_periods = np.zeros(n, dtype=int)
        self.win_sum = zeros.copy()
        self.win_count = np.zeros(n, dtype=int)
        self.settle = round(params.gyro.rest_settle_s / params.nominal_period_s)
        self.steps = 0

    def check(self, op: BatchCheck) -> None:
        """The estimate after a landmark check (see :class:`BatchCheck`)."""
        cov = np.array(op.covariance, dtype=float).reshape(3, 3)
        root = np.linalg.cholesky(cov + 1e-18 * np.eye(3))
        error = root @ self.rng.standard_normal((3, self.n))
        self.ex = self.x + error[0]
        self.ey = self.y + error[1]
        self.eth = self.th + error[2]

    # --- the plant -------------------------------------------------------------------

    def _valve(self, volts: np.ndarray, db: np.ndarray, vmax: np.ndarray) -> np.ndarray:
        mv = self.profile.max_volts
        clipped = np.clip(volts, -mv, mv)
        magnitude = np.maximum(np.abs(clipped) - db, 0.0)
        return np.asarray(np.sign(clipped) * magnitude * vmax / (mv - db))

    def advance(self, dt: np.ndarray) -> None:
        p = self.profile
        target_l = self._valve(self.volts_l, self.db_l, self.vmax_l)
        target_r = self._valve(self.volts_r, self.db_r, self.vmax_r)
        h = dt / SUBSTEPS
        decay = np.exp(-h / p.lag_s)
        inv_r = 1.0 / p.track_distance_m
        for _ in range(SUBSTEPS):
            self.speed_l = target_l + (self.speed_l - target_l) * decay
            self.speed_r = target_r + (self.speed_r - target_r) * decay
            self.wheel_l = self.wheel_l + self.speed_l * h
            self.wheel_r = self.wheel_r + self.speed_r * h
            before_l, before_r = self.ground_l, self.ground_r
            self.ground_l = np.clip(
                self.ground_l, self.wheel_l - self.half_slack_l, self.wheel_l + self.half_slack_l
            )
            self.ground_r = np.clip(
                self.ground_r, self.wheel_r - self.half_slack_r, self.wheel_r + self.half_slack_r
            )
            v_l = (self.ground_l - before_l) * self.scale_l / h
            v_r = (self.ground_r - before_r) * self.scale_r / h
            dv = v_r - v_l
            chi = np.minimum(1.0 + self.chi_per_dv * np.abs(dv), p.expansion_max)
            omega = dv * inv_r / chi
            v_x = 0.5 * (v_l + v_r)
            v_y = -self.x_icr * omega
            mid = self.th + 0.5 * omega * h
            c, s = np.cos(mid), np.sin(mid)
            self.x = self.x + (v_x * c - v_y * s) * h
            self.y = self.y + (v_x * s + v_y * c) * h
            self.th = self.th + omega * h
        self.omega = omega
        self.bias = self.bias + self.drift * dt
        walk = p.gyro_bias_walk_radps_per_sqrt_s
        if walk:
            self.bias = self.bias + walk * np.sqrt(dt) * self.rng.standard_normal(self.n)

    def _counts(self) -> tuple[np.ndarray, np.ndarray]:
        n = self.profile.counts_per_turn
        left = np.floor(self.wheel_l / self.mpc + self.phase_l) % n
        right = np.floor(self.wheel_r / self.mpc + self.phase_r) % n
        return left, right

    def _read_gyro(self, rate: np.ndarray) -> np.ndarray:
        """What the controller reads of a gyro signal ``rate`` (any shape): the
        saturation and the 12-bit A/D, in rad/s."""
        p = self.profile
        full = p.gyro_full_scale_volts
        volts = np.clip(rate / self.vtr, -full, full)
        volts = np.round(volts / p.adc_volts_per_count) * p.adc_volts_per_count
        gp = self.params.gyro
        return np.asarray(volts * gp.full_scale_rate_radps / gp.full_scale_volts / gp.scale)

    def _gyro_rate(self, omega: np.ndarray, bias: np.ndarray, noise: np.ndarray) -> np.ndarray:
        """The reading while moving: scale error, bias and noise on the true rate."""
        noise_radps = self.profile.gyro_noise_radps
        return self._read_gyro((1.0 + self.gyro_scale) * omega + bias + noise_radps * noise)

    # --- the controller ----------------------------------------------------------------

    def sense(
        self, dt: np.ndarray, driving: np.ndarray, frozen: np.ndarray
    ) -> tuple[np.ndarray, ...]:
        """Read and process the sensors: track distances and speeds (eq. 1), the gyro
        rate less the bias estimated at rest.

        ``frozen`` units have finished the command and only wait for the others: a
        single vehicle would have gone on to its next command, so their bias
        estimate must not gain the samples of that wait.
        """
        cl, cr = self._counts()
        half = self.params.encoder.counts_per_turn // 2
        n = self.params.encoder.counts_per_turn
        dl = ((cl - self.counts_l + half) % n - half) * self.ctrl_mpc_l
        dr = ((cr - self.counts_r + half) % n - half) * self.ctrl_mpc_r
        self.counts_l, self.counts_r = cl, cr
        self.odo_l, self.odo_r = dl / dt, dr / dt
        raw = self._gyro_rate(self.omega, self.bias, self.rng.standard_normal(self.n))
        still = self.params.stopped_speed_mps
        at_rest = ~driving & (np.abs(self.odo_l) < still) & (np.abs(self.odo_r) < still)
        live = ~frozen
        rest_periods = np.where(at_rest, self.rest_periods + 1, 0)
        sample = at_rest & (rest_periods > self.settle)
        win_sum = np.where(at_rest, self.win_sum + np.where(sample, raw, 0.0), 0.0)
        win_count = np.where(at_rest, self.win_count + sample, 0)
        self.rest_periods = np.where(live, rest_periods, self.rest_periods)
        self.win_sum = np.where(live, win_sum, self.win_sum)
        self.win_count = np.where(live, win_count, self.win_count)
        gp = self.params.gyro
        ready = self.win_count >= gp.bias_min_samples
        self.bias_est = np.where(ready, self.win_sum / np.maximum(self.win_count, 1), self.bias_est)
        formed = at_rest & ready
        age = np.where(formed, 0.5 * (self.win_count - 1) * self.params.nominal_period_s, 0.0)
        self.bias_age = np.where(live, np.where(formed, age, self.bias_age + dt), self.bias_age)
        return dl, dr, raw - (self.bias_est + gp.drift_radps_per_s * self.bias_age)

    def update_linear(self, dl: np.ndarray, dr: np.ndarray, mask: np.ndarray) -> None:
        """Eq. (9)-(11) for the units in ``mask``."""
        r = self.params.geometry.track_distance_m
        th = self.eth + (dr - dl) / r
        ds = 0.5 * (dl + dr)
        self.eth = np.where(mask, th, self.eth)
        self.ex = np.where(mask, self.ex + ds * np.cos(th), self.ex)
        self.ey = np.where(mask, self.ey + ds * np.sin(th), self.ey)

    def update_curve(
        self,
        rate: np.ndarray,
        dt: np.ndarray,
        start_th: np.ndarray,
        along: float,
        cross: float,
        mask: np.ndarray,
    ) -> None:
        """Eq. (15)-(17) in the frame of the turn's start, for the units in ``mask``."""
        dtheta = rate * dt
        th = self.eth + dtheta
        phi = th - start_th
        step = np.abs(dtheta)
        da = step * along * np.cos(phi)
        dc = step * cross * np.sin(phi)
        c0, s0 = np.cos(start_th), np.sin(start_th)
        self.eth = np.where(mask, th, self.eth)
        self.ex = np.where(mask, self.ex + c0 * da - s0 * dc, self.ex)
        self.ey = np.where(mask, self.ey + s0 * da + c0 * dc, self.ey)

    def outputs(
        self,
        order_l: np.ndarray,
        order_r: np.ndarray,
        pi: list[np.ndarray],
        driving: np.ndarray,
        dt: np.ndarray,
    ) -> None:
        """Track regulators, eq. (6)-(7), and the nominal valve curve; zero when not driving."""
        p = self.params
        gains = p.track_gains
        for k, (order, measured, curve) in enumerate(
            ((order_l, self.odo_l, p.valve_left), (order_r, self.odo_r, p.valve_right))
        ):
            out, last = pi[2 * k], pi[2 * k + 1]
            error = order - measured
            u = np.clip(
                out + gains.kp * (error - last) + gains.ki_per_s * dt * error,
                -curve.speed_at_max_mps,
                curve.speed_at_max_mps,
            )
            pi[2 * k] = np.where(driving, u, 0.0)
            pi[2 * k + 1] = np.where(driving, error, 0.0)
            volts = np.where(
                np.abs(u) < curve.min_speed_mps,
                0.0,
                np.sign(u)
                * np.minimum(
                    curve.dead_band_volts + np.abs(u) / curve.gain_mps_per_volt, curve.max_volts
                ),
            )
            volts = np.where(driving, volts, 0.0)
            if k == 0:
                self.volts_l = volts
            else:
                self.volts_r = volts

    def periods(self) -> np.ndarray:
        p = self.profile
        if not p.period_jitter_s:
            return np.full(self.n, p.period_s)
        return p.period_s + p.period_jitter_s * self.rng.uniform(-1.0, 1.0, self.n)

    # --- one command for all units ----------------------------------------------------

    def run_move(
        self, op: BatchLine | BatchTurn, probe: ContactProbe | None = None, every: int = 20
    ) -> np.ndarray:
        """Every unit carries out the move; the ones done first stand still meanwhile.
        What each unit touched first (with a probe; -1 nothing)."""
        touched = np.full(self.n, -1)

        def look() -> None:
            if probe is not None:
                hits = probe(self.x, self.y, self.th)
                touched[:] = np.where(touched < 0, hits, touched)

        p = self.params
        n = self.n
        move: _BatchLineMove | _BatchTurnMove = (
            _BatchLineMove(self, op) if isinstance(op, BatchLine) else _BatchTurnMove(self, op)
        )
        turn = isinstance(move, _BatchTurnMove)
        # Phases: 0 waiting for the gyro bias (turns), 1 driving, 2 stopping, 3 done.
        ready = self.win_count >= p.gyro.bias_min_samples
        phase = np.where(ready, 1, 0) if turn else np.ones(n, dtype=int)
        elapsed = np.zeros(n)
        still_s = np.zeros(n)
        pi = [np.zeros(n) for _ in range(4)]
        for step in range(MAX_STEPS_PER_MOVE):
            if (phase == 3).all():
                look()
                return touched
            if step % every == 0:
                look()
            dt = self.periods()
            self.advance(dt)
            dl, dr, rate = self.sense(dt, phase == 1, phase == 3)
            in_curve = (phase > 0) & (phase < 3) if turn else np.zeros(n, dtype=bool)
            if isinstance(move, _BatchTurnMove):
                self.update_curve(rate, dt, move.start_th, move.along, move.cross, in_curve)
            self.update_linear(dl, dr, ~in_curve)
            elapsed = elapsed + dt
            if isinstance(move, _BatchTurnMove):
                # The bias wait ends once enough samples were taken at rest.
                go = (phase == 0) & (self.win_count >= p.gyro.bias_min_samples)
                move.start_th = np.where(go, self.eth, move.start_th)
                elapsed = np.where(go, 0.0, elapsed)
                phase = np.where(go, 1, phase)
            driving = phase == 1
            new_l, new_r, stop = move.orders(self, elapsed, driving, rate, dt)
            act = driving & ~stop
            order_l = np.where(act, new_l, 0.0)
            order_r = np.where(act, new_r, 0.0)
            # Stopping: orders zero and the regulators reset; done once still long enough.
            stopping = phase == 2
            still = (np.abs(self.odo_l) < p.stopped_speed_mps) & (
                np.abs(self.odo_r) < p.stopped_speed_mps
            )
            still_s = np.where(stopping & still, still_s + dt, np.where(stopping, 0.0, still_s))
            finished = stopping & (still_s >= p.stopped_hold_s)
            phase = np.where(finished, 3, phase)
            phase = np.where(stop, 2, phase)
            elapsed = np.where(stop, 0.0, elapsed)
            for k in range(4):
                pi[k] = np.where(stop, 0.0, pi[k])
            self.outputs(order_l, order_r, pi, act, dt)
            self.steps += 1
        raise RuntimeError("a simulated move did not end: the batch simulation diverged")

    def rest(self, duration_s: float) -> None:
        """Stand still for ``duration_s``: the gyro bias drifts and walks, and the bias
        estimate is the average of the last window at rest (``bias_max_samples``), all
        in closed form but for the window's own samples."""
        p, gp = self.profile, self.params.gyro
        period = p.period_s
        periods = max(0, round(duration_s / period))
        if periods == 0:
            return
        window = min(max(periods - self.settle, 0), gp.bias_max_samples)
        before = (periods - window) * period
        walk = p.gyro_bias_walk_radps_per_sqrt_s
        self.bias = self.bias + self.drift * before
        if walk and before > 0:
            self.bias = self.bias + walk * math.sqrt(before) * self.rng.standard_normal(self.n)
        if window:
            # Units in blocks, so that N x window samples never need much memory.
            total = np.empty(self.n)
            end_bias = np.empty(self.n)
            block = max(1, REST_BLOCK_SAMPLES // window)
            for lo in range(0, self.n, block):
                hi = min(self.n, lo + block)
                steps = self.drift[lo:hi, None] * period + walk * math.sqrt(period) * (
                    self.rng.standard_normal((hi - lo, window))
                )
                path = self.bias[lo:hi, None] + np.cumsum(steps, axis=1)
                # At rest the gyro sees no rotation: its reading is bias and noise.
                rates = self._read_gyro(
                    path + p.gyro_noise_radps * self.rng.standard_normal((hi - lo, window))
                )
                total[lo:hi] = rates.sum(axis=1)
                end_bias[lo:hi] = path[:, -1]
            self.bias = end_bias
            if window == gp.bias_max_samples:  # a full window: older samples have left it
                self.win_sum = total
                self.win_count = np.full(self.n, window)
            else:  # the rest continues a stop that already began
                self.win_sum = self.win_sum + total
                self.win_count = self.win_count + window
            self.bias_est = self.win_sum / np.maximum(self.win_count, 1)
            self.bias_age = 0.5 * (self.win_count - 1) * self.params.nominal_period_s
        else:
            self.bias_age = self.bias_age + periods * period
        self.rest_periods = self.rest_periods + periods
        self.steps += periods


def simulate_batch(
    ops: list[BatchOp],
    *,
    units: int,
    profile: VehicleProfile,
    rng: np.random.Generator,
    start: tuple[float, float, float],
    params: ControllerParams | None = None,
    unit_arrays: UnitArrays | None = None,
    contact: ContactProbe | None = None,
    contact_every: int = 20,
) -> BatchResult:
    """Run the mission ``ops`` on ``units`` simulated vehicles drawn from ``profile``
    (or the given ``unit_arrays``); ``rng`` drives all the noise. With ``contact``,
    the footprints are probed every ``contact_every`` steps of every move."""
    params = params or ControllerParams()
    u = _Units(units, profile, params, rng, start, unit_arrays)
    truth: dict[str, np.ndarray] = {}
    estimate: dict[str, np.ndarray] = {}
    contacts: list[np.ndarray] = []
    for op in ops:
        if isinstance(op, BatchCheck):
            u.check(op)
        elif isinstance(op, BatchRest):
            if op.mark is not None:
                truth[op.mark] = np.column_stack([u.x, u.y, u.th])
                estimate[op.mark] = np.column_stack([u.ex, u.ey, u.eth])
            u.rest(op.duration_s)
        else:
            touched = u.run_move(op, contact, contact_every)
            if contact is not None:
                contacts.append(touched)
    return BatchResult(truth, estimate, u.steps * units, units, contacts)


class _BatchLineMove:
    """A line for every unit: eq. (8) holding the heading, eq. (4) to the tracks."""

    def __init__(self, units: _Units, op: BatchLine) -> None:
        self.u = np.array([math.cos(op.heading_rad), math.sin(op.heading_rad)])
        distance = (op.end_xy[0] - units.ex) * self.u[0] + (op.end_xy[1] - units.ey) * self.u[1]
        self.direction = np.where(distance >= 0.0, 1.0, -1.0)
        self.start_x, self.start_y = units.ex.copy(), units.ey.copy()
        self.start_th = wrap_angles(units.eth)
        self.goal = np.abs(distance)

    def orders(
        self,
        units: _Units,
        elapsed: np.ndarray,
        driving: np.ndarray,
        rate: np.ndarray,
        dt: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The tracks' orders and which units stop now."""
        p = units.params
        r = p.geometry.track_distance_m
        travelled = (units.ex - self.start_x) * self.u[0] + (units.ey - self.start_y) * self.u[1]
        remaining = self.goal - self.direction * travelled
        lp = p.linear
        speed = _profile_speed(
            elapsed,
            remaining,
            lp.cruise_speed_mps,
            lp.ramp_time_s,
            lp.creep_speed_mps,
            lp.creep_distance_m,
        )
        measured = 0.5 * (units.odo_l + units.odo_r)
        stop = driving & (remaining <= 0.5 * np.abs(measured) * dt)
        omega_est = (units.odo_r - units.odo_l) / r  # eq. (3)
        hold = lp.k_omega * (0.0 - omega_est) + lp.k_heading_per_s * wrap_angles(
            self.start_th - units.eth
        )  # eq. (8)
        hold = np.clip(hold, -lp.max_omega_radps, lp.max_omega_radps)
        new_l = self.direction * speed - 0.5 * r * hold  # eq. (4)
        new_r = self.direction * speed + 0.5 * r * hold
        return new_l, new_r, stop


class _BatchTurnMove:
    """A 90° curve for every unit: the rate regulator on the gyro (eq. 12-13), eq. (5)
    to the tracks."""

    def __init__(self, units: _Units, op: BatchTurn) -> None:
        n = units.n
        p = units.params
        side = 1 if op.angle_rad >= 0 else -1
        self.direction = np.full(n, float(side))
        self.goal = np.full(n, abs(op.angle_rad))
        self.start_th = units.eth.copy()
        self.radius = op.radius_m
        self.along, self.cross = p.geometry.turn_displacement_m(op.radius_m, side)
        self.curve_out, self.curve_last = np.zeros(n), np.zeros(n)
        self.curve_limit = 4.0 * p.curve.cruise_rate_radps

    def orders(
        self,
        units: _Units,
        elapsed: np.ndarray,
        driving: np.ndarray,
        rate: np.ndarray,
        dt: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The tracks' orders and which units stop now."""
        p = units.params
        cp = p.curve
        r = p.geometry.track_distance_m
        remaining = self.goal - self.direction * (units.eth - self.start_th)
        speed = _profile_speed(
            elapsed,
            remaining,
            cp.cruise_rate_radps,
            cp.ramp_time_s,
            cp.closing_rate_radps,
            cp.closing_angle_rad,
        )
        stop = driving & (remaining <= 0.5 * np.abs(rate) * dt)
        error = self.direction * speed - rate
        out = np.clip(
            self.curve_out
            + cp.gains.kp * (error - self.curve_last)
            + cp.gains.ki_per_s * dt * error,
            -self.curve_limit,
            self.curve_limit,
        )
        act = driving & ~stop
        self.curve_out = np.where(act, out, self.curve_out)
        self.curve_last = np.where(act, error, self.curve_last)
        v = self.radius * np.abs(out)  # eq. (5)
        return v - 0.5 * r * out, v + 0.5 * r * out, stop
