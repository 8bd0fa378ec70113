"""The desk estimate of each station's accuracy: first-order error propagation along the route.

Dead reckoning's errors are mostly *coherent*: one unit's wheel diameters, its gyro's
scale and drift, where its track slack stood at power-up, are the same all
mission long, so a heading error made early is carried into every later line and
the lateral error grows with the distance driven (with its square, for a
left/right diameter difference). Adding per-move figures in quadrature misses
that and calls stations fine that the simulator shows missing by metres.

The estimate follows the paper's controller (eq. 8-11 on lines: heading from the
encoders; eq. 12-17 in turns: heading from the gyro) along the nominal route and
keeps the error truth - estimate as a linear function of each unit-to-unit
parameter (1σ from the vehicle profile's tolerances) plus white terms per turn:

- slack: at the first move and at every change of direction the wheels take up
  the slack before the ground moves; the encoders count it, so the estimate runs
  ahead by the mean take-up and turns by the left/right difference over the track
  distance;
- left/right effective diameter difference: on a line the true heading turns
  ``d·s/r`` away from the held estimate;
- common diameter error: along-track error ``c·s``;
- gyro scale error ``g·α`` per turn, and the gyro bias left after the estimate at
  rest (noise over the samples taken, drift since the samples' middle) over the
  turn's duration;
- the paper's ±30 mm of position after a curve (skid), independent per turn.

A heading error at the start of a move turns that move's displacement. A landmark
check replaces everything with the filter's posterior. The result per station is
the mean and covariance of the error; its 95 % radius is the distance from the
plan to the far edge of the 95 % ellipse (mean plus the ellipse's major semi-axis),
which is never below the true 95 % radius of that Gaussian.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from mission.plan.geometry import ItemGeometry
from mission.plan.landmarks import SightingParams, check_covariance
from mission.plan.model import CheckItem, LineItem, Plan, StationItem, TurnItem
from vehicle.params import ControllerParams
from vehicle.sim.profile import VehicleProfile, paper_profile

__all__ = ["DeskAccuracy", "ErrorSources", "desk_accuracy"]

CHI2_2DOF_95 = 5.991  # the 95 % quantile of χ² with two degrees of freedom

# The coherent sources, in the columns of the propagation.
_TAKE_UP_DIFF, _TAKE_UP_MEAN, _GAP_DIFF, _GAP_MEAN, _DIAMETER_DIFF, _DIAMETER = range(6)
_GYRO_SCALE, _GYRO_DRIFT = 6, 7
_SOURCES = 8


@dataclass(frozen=True, kw_only=True)
class ErrorSources:
    """What the desk estimate propagates: the unit-to-unit spreads (1σ) and means."""

    track_distance_m: float
    # Slack: the wheel travel before the ground moves, per track.
    take_up_mean_m: float  # at the first move: uniform between 0 and the gap
    take_up_diff_sigma_m: float  # left minus right at the first move
    take_up_mean_sigma_m: float  # the mean of the two at the first move
    gap_m: float  # at a change of direction: the whole gap
    gap_diff_sigma_m: float
    gap_mean_sigma_m: float
    diameter_diff: float  # (right - left) / nominal, its mean
    diameter_diff_sigma: float
    diameter: float  # common (effective / nominal - 1), its mean
    diameter_sigma: float
    gyro_scale: float
    gyro_scale_sigma: float
    gyro_drift_sigma_radps_per_s: float
    gyro_noise_radps: float  # white, per sample
    gyro_bias_walk_radps_per_sqrt_s: float
    bias_samples_after_line: int  # what a turn right after a line averages
    bias_window_s: float  # the longest window at rest
    sample_period_s: float
    turn_position_sigma_m: float  # per axis, per turn (skid)

    @classmethod
    def of(
        cls,
        profile: VehicleProfile,
        params: ControllerParams,
        turn_error_m: float,
    ) -> ErrorSources:
        """The sources of ``profile``'s units driven by a controller with ``params``."""
        t = profile.tolerances
        slack = 0.5 * (profile.left_slack_m + profile.right_slack_m)
        nominal = profile.nominal_wheel_diameter_m
        left = profile.left_effective_diameter_m / nominal
        right = profile.right_effective_diameter_m / nominal
        gp = params.gyro
        samples = gp.bias_min_samples
        return cls(
            track_distance_m=params.geometry.track_distance_m,
            # Two independent uniform take-ups on [0, gap]: their difference and mean.
            take_up_mean_m=slack / 2,
            take_up_diff_sigma_m=slack / math.sqrt(6.0),
            take_up_mean_sigma_m=slack / math.sqrt(24.0),
            gap_m=slack,
            gap_diff_sigma_m=slack * t.slack_frac * math.sqrt(2.0),
            gap_mean_sigma_m=slack * t.slack_frac / math.sqrt(2.0),
            diameter_diff=right - left,
            diameter_diff_sigma=t.wheel_diameter_diff_frac,
            diameter=0.5 * (left + right) - 1.0,
            diameter_sigma=t.wheel_diameter_frac,
            gyro_scale=profile.gyro_scale_error,
            gyro_scale_sigma=t.gyro_scale_frac,
            gyro_drift_sigma_radps_per_s=t.gyro_drift_radps_per_s,
            gyro_noise_radps=profile.gyro_noise_radps,
            gyro_bias_walk_radps_per_sqrt_s=profile.gyro_bias_walk_radps_per_sqrt_s,
            bias_samples_after_line=samples,
            bias_window_s=gp.bias_max_samples * params.nominal_period_s,
            sample_period_s=params.nominal_period_s,
            # The paper's ±30 mm after a curve, read as a 95 % radius: σ per axis.
            turn_position_sigma_m=turn_error_m / math.sqrt(CHI2_2DOF_95),
        )

    def sigmas(self) -> np.ndarray:
        """The 1σ of each coherent source, in column order."""
        return np.array(
            [
                self.take_up_diff_sigma_m,
                self.take_up_mean_sigma_m,
                self.gap_diff_sigma_m,
                self.gap_mean_sigma_m,
                self.diameter_diff_sigma,
                self.diameter_sigma,
                self.gyro_scale_sigma,
                self.gyro_drift_sigma_radps_per_s,
            ]
        )


@dataclass(frozen=True)
class DeskAccuracy:
    """A station's predicted error (truth - estimate): mean and covariance (x, y)."""

    mean_m: tuple[float, float]
    covariance_m2: tuple[tuple[float, float], tuple[float, float]]

    @property
    def radius95_m(self) -> float:
        """The far edge of the 95 % ellipse from the plan: |mean| + major semi-axis."""
        major = float(np.linalg.eigvalsh(np.array(self.covariance_m2))[-1])
        return math.hypot(*self.mean_m) + math.sqrt(CHI2_2DOF_95 * max(major, 0.0))


class _Error:
    """The error state (x, y, heading) as mean + coherent part + white covariance."""

    def __init__(self) -> None:
        self.mean = np.zeros(3)
        self.coherent = np.zeros((3, _SOURCES))  # the error per unit of each source
        self.white = np.zeros((3, 3))

    def carry(self, dx: float, dy: float) -> None:
        """A move of displacement (dx, dy): a heading error turns it (first order)."""
        f = np.array([[1.0, 0.0, -dy], [0.0, 1.0, dx], [0.0, 0.0, 1.0]])
        self.mean = f @ self.mean
        self.coherent = f @ self.coherent
        self.white = f @ self.white @ f.T

    def reset(self, covariance: np.ndarray) -> None:
        self.mean = np.zeros(3)
        self.coherent = np.zeros((3, _SOURCES))
        self.white = covariance.copy()


def desk_accuracy(
    plan: Plan,
    items: Sequence[ItemGeometry],
    *,
    params: ControllerParams | None = None,
    profile: VehicleProfile | None = None,
    turn_error_m: float = 0.030,
    check_error_m: float = 0.002,
) -> dict[str, DeskAccuracy]:
    """Each station's predicted error at its first visit (see the module docstring)."""
    params = params or ControllerParams()
    src = ErrorSources.of(profile or paper_profile(), params, turn_error_m)
    sigma = src.sigmas()
    r = src.track_distance_m
    e = _Error()
    direction = 0.0  # of the last motion of the tracks: 0 before the first
    rested_s = 0.0  # how long the vehicle stood before the next move
    out: dict[str, DeskAccuracy] = {}
    for g in items:
        item = g.item
        if isinstance(item, LineItem):
            s = item.distance_m
            c, si = math.cos(g.before.heading_rad), math.sin(g.before.heading_rad)
            u, n = np.array([c, si]), np.array([-si, c])
            new = math.copysign(1.0, s)
            if new != direction:
                _take_up(e, src, u, new, first=direction == 0.0)
            direction = new
            e.carry(s * c, s * si)
            # The held estimate stays on the heading; the truth turns d·s/r away.
            lateral = s * s / (2.0 * r)
            e.mean[2] += src.diameter_diff * s / r
            e.mean[:2] += src.diameter_diff * lateral * n + src.diameter * s * u
            e.coherent[2, _DIAMETER_DIFF] += s / r
            e.coherent[:2, _DIAMETER_DIFF] += lateral * n
            e.coherent[:2, _DIAMETER] += s * u
            rested_s = 0.0
        elif isinstance(item, TurnItem):
            dx, dy = g.after.x_m - g.before.x_m, g.after.y_m - g.before.y_m
            e.carry(dx, dy)
            _turn(e, src, params, item.angle_rad, rested_s, (dx, dy))
            direction = 1.0  # a turn drives both tracks forward
            rested_s = 0.0
        elif isinstance(item, CheckItem):
            found = [lm for i in item.landmarks if (lm := plan.site.landmark(i)) is not None]
            at = g.after
            cov = check_covariance(found, at.x_m, at.y_m, at.heading_rad, SightingParams())
            e.reset(cov + np.diag([check_error_m**2, check_error_m**2, 0.0]))
        elif isinstance(item, StationItem):
            if item.id not in out:
                cov = e.coherent[:2] * sigma
                total = cov @ cov.T + e.white[:2, :2]
                out[item.id] = DeskAccuracy(
                    (float(e.mean[0]), float(e.mean[1])),
                    (
                        (float(total[0, 0]), float(total[0, 1])),
                        (float(total[1, 0]), float(total[1, 1])),
                    ),
                )
            rested_s += item.duration_s
    return out


def _take_up(e: _Error, src: ErrorSources, u: np.ndarray, new: float, *, first: bool) -> None:
    """The encoders count the slack the wheels take up before the ground moves: the
    estimate runs ahead by the mean take-up and turns by the difference over r."""
    r = src.track_distance_m
    diff, mean = (_TAKE_UP_DIFF, _TAKE_UP_MEAN) if first else (_GAP_DIFF, _GAP_MEAN)
    e.mean[:2] -= new * (src.take_up_mean_m if first else src.gap_m) * u
    e.coherent[2, diff] -= new / r
    e.coherent[:2, mean] -= new * u


def _turn(
    e: _Error,
    src: ErrorSources,
    params: ControllerParams,
    angle_rad: float,
    rested_s: float,
    chord: tuple[float, float],
) -> None:
    """A turn's heading comes from the gyro: its scale error over the angle, and the
    bias left after the estimate at rest over the turn's duration."""
    cur = params.curve
    duration = abs(angle_rad) / cur.cruise_rate_radps + cur.ramp_time_s
    if rested_s > 0.0:  # after a station: the window at rest, up to its longest
        window = min(rested_s, src.bias_window_s)
    else:  # after a line: the turn waits for its samples
        window = src.bias_samples_after_line * src.sample_period_s
    samples = max(1.0, window / src.sample_period_s)
    # The bias estimate stands for the window's middle; the bias drifts from there.
    age = window / 2
    drift_lever = age * duration + duration * duration / 2
    noise = src.gyro_noise_radps / math.sqrt(samples) * duration
    walk = src.gyro_bias_walk_radps_per_sqrt_s * math.sqrt(age + duration / 2) * duration
    # The turn's own heading error turns its displacement by about half of it.
    half = 0.5 * np.array([-chord[1], chord[0]])
    e.mean[2] += src.gyro_scale * angle_rad
    e.mean[:2] += src.gyro_scale * angle_rad * half
    for col, value in ((_GYRO_SCALE, angle_rad), (_GYRO_DRIFT, drift_lever)):
        e.coherent[2, col] += value
        e.coherent[:2, col] += value * half
    e.white[2, 2] += noise**2 + walk**2
    e.white[0, 0] += src.turn_position_sigma_m**2
    e.white[1, 1] += src.turn_position_sigma_m**2
