"""``trackpilot calibrate``: a unit's systematic parameters from runs with measured poses.

Each run's odometry log (``mission.files.odometry_log``) is replayed through the
estimator's equations with candidate parameters: the tracks' distances scaled by
each track's effective diameter (eq. 1), eq. (11)'s heading with the track
distance, the gyro's rate divided by its scale (eq. 17), the turn's R_x, R_y
(eq. 15-16), and eq. (11)'s skid growth, measured first from the turns (the gyro's
rotation against the tracks' difference). The parameters that bring the replayed
poses closest to the measured ones (weighted least squares, Levenberg-Marquardt,
with a weak prior towards the drawing's values so that what the runs do not show
stays as drawn) are the calibration. This is Borenstein & Feng's idea (UMBmark:
measure the return error, infer the systematic parameters) made general: any runs
with measured poses — UMBmark squares, or missions whose stations were measured —
contribute, each measurement with what it says about each parameter.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from mission.files.odometry_log import OdometryRun
from vehicle.calibration import VehicleCalibration
from vehicle.errors import ExitCode, TrackpilotError
from vehicle.pose import wrap_angle, wrap_angles

__all__ = ["CalibrationFit", "FitError", "expansion_from_turns", "fit_calibration", "replay"]

NAMES = (
    "left_wheel_diameter_m",
    "right_wheel_diameter_m",
    "track_distance_m",
    "turn_along_ratio",
    "turn_cross_ratio",
    "right_turn_along_ratio",
    "right_turn_cross_ratio",
    "gyro_scale",
    "gyro_drift_radps_per_s",
)
# The prior's 1σ: what a unit may differ from the drawing by, relative to the drawing's
# value, or at least the absolute one (the drift's drawing value is 0).
PRIOR_REL = np.array([0.02, 0.02, 0.02, 0.10, 0.10, 0.10, 0.10, 0.02, 0.0])
PRIOR_ABS = np.array([0, 0, 0, 0, 0, 0, 0, 0, math.radians(4.0) / 3600.0])
POSITION_SIGMA_M = 0.005  # what one measured pose is worth: the runs' random error
HEADING_SIGMA_RAD = math.radians(0.3)
MAX_TIME_GAP_S = 0.2  # a measurement this far from any logged step is not matched


class FitError(TrackpilotError):
    """The runs cannot calibrate anything; the message says why."""

    exit_code = ExitCode.FAILED


def _vector(cal: VehicleCalibration) -> np.ndarray:
    return np.array([getattr(cal, n) for n in NAMES])


def replay(
    run: OdometryRun, theta: np.ndarray, expansion_per_mps: float | None = None
) -> np.ndarray:
    """The estimator's poses (n, 3) after each logged step, with parameters ``theta``
    (and eq. (11)'s skid growth: the run's own when not given)."""
    s = run.steps
    meta = run.meta
    dl, dr, track, along_l, cross_l, along_r, cross_r, scale, drift = theta
    left = s[:, 2] * (dl / meta["left_wheel_diameter_m"])
    right = s[:, 3] * (dr / meta["right_wheel_diameter_m"])
    # The logged bias was estimated on the rate divided by the run's own scale and
    # carried forward with the run's own drift.
    age = s[:, 12]
    window_bias = s[:, 5] - meta.get("gyro_drift_radps_per_s", 0.0) * age
    rate = (s[:, 4] - window_bias * meta["gyro_scale"]) / scale - drift * age
    mode = s[:, 6].astype(int)
    signed = s[:, 7]  # + left, - right
    radius = np.abs(signed)
    along = np.where(signed < 0, along_r, along_l)
    cross = np.where(signed < 0, cross_r, cross_l)
    along, cross = (r * _driven_radius_factor(run, theta, signed) for r in (along, cross))
    reset = s[:, 8] > 0.5
    reset[0] = True
    k = meta.get("expansion_per_mps", 0.0) if expansion_per_mps is None else expansion_per_mps
    dt = s[:, 1]
    chi = np.minimum(
        meta.get("expansion_max", 1.0),
        1.0 + k * np.abs(right - left) / np.where(dt > 0, dt, np.inf),
    )
    dtheta = np.where(mode == 0, (right - left) / (track * chi), rate * dt)
    # Segments between resets: each starts from the logged estimate there.
    seg = np.cumsum(reset) - 1
    starts = np.flatnonzero(reset)
    heading0 = s[starts, 11]
    cum = np.cumsum(dtheta)
    base = np.concatenate([[0.0], cum])[starts]  # cumsum before each segment's first step
    heading_after = heading0[seg] + cum - base[seg]
    heading_before = heading_after - dtheta
    # Curves: each run of curve steps turns in the frame of its start heading.
    curve = mode == 1
    first = curve & ~np.concatenate([[False], curve[:-1]]) | (curve & reset)
    curve_id = np.cumsum(first) - 1
    curve_start = heading_before[first]
    start = curve_start[np.maximum(curve_id, 0)]
    phi = heading_after - start
    step = np.abs(dtheta)
    d_along = step * along * radius * np.cos(phi)
    d_cross = step * cross * radius * np.sin(phi)
    ds = 0.5 * (left + right)
    side = -meta.get("icr_offset_m", 0.0) * dtheta  # the skid's sideways slide in lines
    c_after, s_after = np.cos(heading_after), np.sin(heading_after)
    dx = np.where(
        mode == 0,
        ds * c_after - side * s_after,
        np.where(curve, np.cos(start) * d_along - np.sin(start) * d_cross, 0.0),
    )
    dy = np.where(
        mode == 0,
        ds * s_after + side * c_after,
        np.where(curve, np.sin(start) * d_along + np.cos(start) * d_cross, 0.0),
    )
    out = np.empty((len(s), 3))
    for k, key in enumerate((dx, dy)):
        c = np.cumsum(key)
        b = np.concatenate([[0.0], c])[starts]
        out[:, k] = s[starts, 9 + k][seg] + c - b[seg]
    out[:, 2] = heading_after
    return out


MIN_TURN_RAD = math.radians(30.0)  # a turn shorter than this says little about the skid


def expansion_from_turns(runs: list[OdometryRun], theta: np.ndarray) -> tuple[float, float, int]:
    """Eq. (11)'s skid growth ``k`` (s/m) from the runs' turns, with its 1σ and the
    number of turns; NaN when no turn was logged.

    In a turn the gyro gives the rotation and the tracks their difference, which skid
    makes larger than ``B·ω`` by ``χ = 1 + k·|Δv|``. Summed over a turn's steps,
    ``Σ(Δr - Δl) - B·Σω·dt = B·k·Σ|Δv|·ω·dt``: one equation per turn, free of the
    encoders' quantisation in any one step; ``k`` is their least-squares solution.
    """
    num, den, per_turn = 0.0, 0.0, []
    for run in runs:
        s = run.steps
        meta = run.meta
        left = s[:, 2] * (theta[0] / meta["left_wheel_diameter_m"])
        right = s[:, 3] * (theta[1] / meta["right_wheel_diameter_m"])
        age = s[:, 12]
        window_bias = s[:, 5] - meta.get("gyro_drift_radps_per_s", 0.0) * age
        rate = (s[:, 4] - window_bias * meta["gyro_scale"]) / theta[7] - theta[8] * age
        dt = s[:, 1]
        curve = (s[:, 6].astype(int) == 1) & (dt > 0)
        first = curve & ~np.concatenate([[False], curve[:-1]])
        turn_id = np.cumsum(first) - 1
        for t in range(int(first.sum())):
            k = curve & (turn_id == t)
            turned = float(np.sum(rate[k] * dt[k]))
            if abs(turned) < MIN_TURN_RAD:
                continue
            diff = right[k] - left[k]
            excess = float(np.sum(diff)) - theta[2] * turned
            lever = theta[2] * float(np.sum(np.abs(diff / dt[k]) * rate[k] * dt[k]))
            num += excess * lever
            den += lever * lever
            per_turn.append(excess / lever if lever else math.nan)
    if den <= 0.0:
        return math.nan, math.nan, 0
    k = num / den
    spread = np.array([v for v in per_turn if math.isfinite(v)])
    sigma = float(np.std(spread, ddof=1) / math.sqrt(len(spread))) if len(spread) > 1 else math.nan
    return k, sigma, len(spread)


def _driven_radius_factor(run: OdometryRun, theta: np.ndarray, signed: np.ndarray) -> np.ndarray:
    """How much larger the run's curves were than those of a unit with ``theta``.

    The parameters are those of the curves a unit drives with ``theta`` applied, but a
    run made with other diameters and track distance drove other curves. Eq. (5) sends
    the tracks v ∓ B/2·u with v = R·|u|, u the rate regulator's output, and the gyro
    holds the true rate: a track distance B' in place of B changes u, so the radius,
    by B/B'; a diameter error (k_l, k_r: the true distance per counted metre) turns the
    vehicle by (k_r - k_l)·v as well. Solved for the radius, relative to that of a unit
    whose diameters are right:
    ρ/ρ₀ = (B/B')·(1 ± δ·B'/4R) / (1 ± δ·R/B'), δ = (k_r - k_l)/k̄, + for left turns.
    """
    meta = run.meta
    k_l = theta[0] / meta["left_wheel_diameter_m"]
    k_r = theta[1] / meta["right_wheel_diameter_m"]
    delta = (k_r - k_l) / (0.5 * (k_l + k_r)) * np.sign(signed)
    run_track = meta["track_distance_m"]
    q = np.abs(signed) / run_track
    safe = np.where(q > 0, q, 1.0)
    factor = (theta[2] / run_track) * (1 + delta / (4 * safe)) / (1 + delta * safe)
    return np.where(q > 0, factor, 1.0)


@dataclass
class CalibrationFit:
    calibration: VehicleCalibration
    before: VehicleCalibration
    sigma: dict[str, float]  # 1σ of each estimate
    determined: dict[str, bool]  # whether the runs (not the prior) set it
    measurements: int
    rms_before_m: float  # position residual RMS with the drawing's parameters
    rms_after_m: float
    expansion_sigma: float = math.nan  # 1σ of eq. (11)'s skid growth, from the turns
    expansion_turns: int = 0  # how many turns measured it

    def report(self) -> dict[str, object]:
        return {
            "measurements": self.measurements,
            "position_rms_before_m": round(self.rms_before_m, 5),
            "position_rms_after_m": round(self.rms_after_m, 5),
            "parameters": {
                n: {
                    "before": round(getattr(self.before, n), 7),
                    "after": round(getattr(self.calibration, n), 7),
                    "sigma": round(self.sigma[n], 7),
                    "determined_by_runs": self.determined[n],
                }
                for n in NAMES
            },
            "expansion_per_mps": {
                "before": self.before.expansion_per_mps,
                "after": self.calibration.expansion_per_mps,
                "sigma": None
                if not math.isfinite(self.expansion_sigma)
                else round(self.expansion_sigma, 4),
                "turns": self.expansion_turns,
            },
        }


def _matches(run: OdometryRun) -> tuple[np.ndarray, np.ndarray]:
    """Indices of the logged steps at the measured times, and the measurements."""
    times = run.steps[:, 0]
    if not len(times) or not len(run.measured):
        return np.zeros(0, dtype=int), np.zeros((0, 4))
    idx = np.clip(np.searchsorted(times, run.measured[:, 0]), 0, len(times) - 1)
    prev = np.clip(idx - 1, 0, len(times) - 1)
    idx = np.where(
        np.abs(times[prev] - run.measured[:, 0]) < np.abs(times[idx] - run.measured[:, 0]),
        prev,
        idx,
    )
    ok = np.abs(times[idx] - run.measured[:, 0]) <= MAX_TIME_GAP_S
    return idx[ok], run.measured[ok]


def _anchored(run: OdometryRun, idx: np.ndarray, measured: np.ndarray) -> OdometryRun:
    """``run`` replayed from each measured pose (with a heading) onwards: each residual
    then says what its own stretch (a line, a turn) did, not what all before it did."""
    steps = run.steps.copy()
    for i, (_, x, y, heading) in zip(idx.tolist(), measured.tolist(), strict=True):
        if math.isfinite(heading) and i + 1 < len(steps):
            steps[i + 1, 8] = 1.0
            steps[i + 1, 9:12] = (x, y, _unwrap_near(heading, steps[i + 1, 11]))
    return OdometryRun(run.path, steps, run.measured, run.meta)


def _unwrap_near(angle: float, reference: float) -> float:
    return reference + wrap_angle(angle - reference)


def _levenberg_marquardt(
    residuals: Callable[[np.ndarray], np.ndarray], theta0: np.ndarray, free: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Minimise the squared residuals over the ``free`` parameters from ``theta0``; the
    estimate and the 1σ of each free parameter (0 for the fixed ones)."""
    index = np.flatnonzero(free)
    theta = theta0.copy()
    damping = 1e-3
    cost = float(np.sum(residuals(theta) ** 2))
    jac = np.zeros((0, len(index)))
    for _ in range(50):
        r = residuals(theta)
        jac = np.empty((len(r), len(index)))
        for j, k in enumerate(index):
            h = 1e-7 * max(abs(theta[k]), 1e-3)
            up, down = theta.copy(), theta.copy()
            up[k] += h
            down[k] -= h
            jac[:, j] = (residuals(up) - residuals(down)) / (2 * h)
        normal = jac.T @ jac
        gradient = jac.T @ r
        improved = False
        step = np.zeros(len(index))
        while damping < 1e9:
            step = np.linalg.solve(normal + damping * np.diag(np.diag(normal)), -gradient)
            trial = theta.copy()
            trial[index] += step
            trial_cost = float(np.sum(residuals(trial) ** 2))
            if trial_cost < cost:
                theta, cost = trial, trial_cost
                damping = max(damping / 10, 1e-9)
                improved = True
                break
            damping *= 10
        if not improved or np.all(np.abs(step) <= 1e-10 * np.maximum(np.abs(theta[index]), 1e-6)):
            break
    sigma = np.zeros(len(theta0))
    sigma[index] = np.sqrt(np.diag(np.linalg.inv(jac.T @ jac)))
    return theta, sigma


def fit_calibration(runs: list[OdometryRun], before: VehicleCalibration) -> CalibrationFit:
    """The calibration that best explains the measured poses (see the module docstring)."""
    matched = [(run, *_matches(run)) for run in runs]
    matched = [(_anchored(run, idx, meas), idx, meas) for run, idx, meas in matched]
    count = sum(len(i) for _, i, _ in matched)
    if count == 0:
        raise FitError(
            "no measured pose in these runs: calibration needs runs whose poses were "
            "measured (simulated runs measure every station; `trackpilot sim umbmark --out` "
            "every lap's return; a real run needs a surveyor's measurements.json)"
        )
    theta0 = _vector(before)
    prior_sigma = np.maximum(PRIOR_REL * np.abs(theta0), PRIOR_ABS)
    # The skid's growth from the turns first (the gyro against the tracks), so that the
    # lines' replay counts their corrections as the controller will.
    expansion, expansion_sigma, turns = expansion_from_turns([r for r, _, _ in matched], theta0)
    k = expansion if math.isfinite(expansion) else before.expansion_per_mps or 0.0

    def residuals(theta: np.ndarray) -> np.ndarray:
        parts = []
        for run, idx, meas in matched:
            if not len(idx):
                continue
            pose = replay(run, theta, k)[idx]
            parts.append((pose[:, 0] - meas[:, 1]) / POSITION_SIGMA_M)
            parts.append((pose[:, 1] - meas[:, 2]) / POSITION_SIGMA_M)
            heading = meas[:, 3]
            known = np.isfinite(heading)
            diff = wrap_angles(pose[known, 2] - heading[known])
            parts.append(diff / HEADING_SIGMA_RAD)
        parts.append((theta - theta0) / prior_sigma)
        return np.concatenate(parts)

    def position_rms(theta: np.ndarray) -> float:
        total, n = 0.0, 0
        for run, idx, meas in matched:
            if len(idx):
                pose = replay(run, theta, k)[idx]
                total += float(np.sum((pose[:, :2] - meas[:, 1:3]) ** 2))
                n += len(idx)
        return math.sqrt(total / n)

    # First every parameter; then again with those the runs do not show (the prior
    # alone holds them) kept exactly as drawn. Not only so that noise cannot move them:
    # the track distance also splits a turn's track speeds (eq. 5), so a unit moved
    # from the drawing would drive other curves than the runs' curves, whose R_x and R_y
    # this fit measured.
    theta, sigma = _levenberg_marquardt(residuals, theta0, np.ones(len(NAMES), dtype=bool))
    determined = sigma < 0.5 * prior_sigma
    if not determined.all():
        theta, sigma_free = _levenberg_marquardt(residuals, theta0, determined)
        sigma = np.where(determined, sigma_free, sigma)
    values = dict(zip(NAMES, theta.tolist(), strict=True))
    if math.isfinite(expansion):
        # Again with the fitted diameters, track distance and gyro.
        expansion, expansion_sigma, turns = expansion_from_turns([r for r, _, _ in matched], theta)
    return CalibrationFit(
        calibration=VehicleCalibration(
            **values,
            expansion_per_mps=round(expansion, 4)
            if math.isfinite(expansion)
            else before.expansion_per_mps,
        ),
        expansion_sigma=expansion_sigma,
        expansion_turns=turns,
        before=before,
        sigma=dict(zip(NAMES, sigma.tolist(), strict=True)),
        determined={n: bool(determined[k]) for k, n in enumerate(NAMES)},
        measurements=count,
        rms_before_m=position_rms(theta0),
        rms_after_m=position_rms(theta),
    )
