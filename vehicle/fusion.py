"""External measurements and the filter that fuses them with dead reckoning (issue 8).

The paper's conclusion: dead reckoning alone cannot hold ±50 mm for long, so
external position measurements should be integrated. Three kinds reach the
controller core:

- :class:`PositionFix`: a robotic total station's fix of the prism at the
  vehicle's reference point (2-3 mm, up to 20 Hz, with latency);
- :class:`FaceSighting`: the robot's distance and angle to a known wall face
  (models.md: "a fix in one axis per wall and a heading");
- :class:`MarkSighting`: the robot's sighting of a known mark, in the vehicle's
  frame (x forward, y left).

:class:`PoseFilter` is an extended Kalman filter over ``(x, y, Ω, b)``: the pose
and the residual gyro bias ``b`` left after the bias estimate at rest. Its
prediction is the dead reckoning itself (eq. 9-11 in lines, 14-17 in curves, as
the estimator computes them); the filter adds their uncertainty and, in curves,
the bias, whose error integrates into the heading (eq. 17: ``Ω += ΔT·(ω - b)``).
Every measurement carries its age: the filter keeps a short history of states
and of the dead-reckoning steps since, goes back to the moment the measurement
was taken, updates there, and replays the steps (latency compensation: at
0.07 m/s every 10 ms of latency is 0.7 mm along the track). A measurement that
disagrees with the estimate beyond the gate is rejected and reported, not fused.
Reference: Thrun, Burgard, Fox, *Probabilistic Robotics*, ch. 3 (EKF) and 7.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import astuple, dataclass, replace

import numpy as np

from vehicle.params import FusionParams
from vehicle.pose import Pose, PoseCovariance, wrap_angle

__all__ = [
    "FaceSighting",
    "FuseResult",
    "MarkSighting",
    "Measurement",
    "PoseFilter",
    "PositionFix",
    "describe_measurement",
]


@dataclass(frozen=True, slots=True)
class PositionFix:
    """The vehicle's reference point in the site frame, measured ``age_s`` ago."""

    x_m: float
    y_m: float
    sigma_m: float  # 1σ per axis
    age_s: float = 0.0


@dataclass(frozen=True, slots=True)
class FaceSighting:
    """Distance and angle to a wall face: the line through ``(face_x_m, face_y_m)``
    along ``face_angle_rad``.

    ``distance_m`` is signed: positive with the vehicle's reference point on the
    face's left (counter-clockwise normal). ``angle_rad`` is the vehicle's heading
    less the face's direction (the robot sights two points of the face).
    """

    face_x_m: float
    face_y_m: float
    face_angle_rad: float
    distance_m: float
    angle_rad: float
    sigma_m: float
    sigma_rad: float
    age_s: float = 0.0


@dataclass(frozen=True, slots=True)
class MarkSighting:
    """A mark at ``(mark_x_m, mark_y_m)`` seen at ``(forward_m, left_m)`` in the vehicle's frame."""

    mark_x_m: float
    mark_y_m: float
    forward_m: float
    left_m: float
    sigma_m: float
    age_s: float = 0.0


Measurement = PositionFix | FaceSighting | MarkSighting


def describe_measurement(m: Measurement) -> str:
    """One line for an event: what was measured."""
    match m:
        case PositionFix():
            return f"position fix ({m.x_m:.3f}, {m.y_m:.3f}) m"
        case FaceSighting():
            return f"wall face at {m.distance_m:.3f} m, {math.degrees(m.angle_rad):.2f}°"
        case MarkSighting():
            return (
                f"mark ({m.mark_x_m:.3f}, {m.mark_y_m:.3f}) seen at "
                f"({m.forward_m:.3f}, {m.left_m:.3f}) m"
            )


def check_measurement(m: Measurement) -> str | None:
    """Why ``m`` cannot be used, or ``None``: finite values, positive sigmas, a sane age."""
    values = [float(v) for v in astuple(m)]
    if not all(math.isfinite(v) for v in values):
        return "a measurement needs finite numbers"
    sigmas = [m.sigma_m] + ([m.sigma_rad] if isinstance(m, FaceSighting) else [])
    if any(s <= 0.0 for s in sigmas):
        return "a measurement's sigma must be positive"
    if m.age_s < 0.0:
        return "a measurement cannot be from the future (negative age)"
    return None


@dataclass(frozen=True, slots=True)
class FuseResult:
    """What became of one measurement."""

    accepted: bool
    detail: str


@dataclass(slots=True)
class _Step:
    """One dead-reckoning step: the move in the frame of the pose before it."""

    time_s: float
    forward_m: float
    left_m: float
    dheading_rad: float
    gyro_dt_s: float  # > 0 in curves, where the heading comes from the gyro
    var_forward: float
    var_left: float
    var_heading: float


class PoseFilter:
    """EKF over ``(x, y, Ω, b)`` with latency compensation (see the module docstring)."""

    def __init__(
        self, params: FusionParams, pose: Pose, *, known: bool = True, fuses: bool = True
    ) -> None:
        """``fuses`` False: only the covariance is followed (no past kept to go back to)."""
        self._p = params
        self._keeps_history = fuses
        self.reset(pose, 0.0, known=known)

    def reset(
        self,
        pose: Pose,
        time_s: float,
        *,
        known: bool = True,
        covariance: PoseCovariance | None = None,
    ) -> None:
        """Start again from ``pose`` (the operator's start pose): its own uncertainty,
        or, when ``pose`` is only a placeholder, the unknown pose's."""
        p = self._p
        self._mean = np.array([pose.x_m, pose.y_m, pose.heading_rad, 0.0])
        sigma_m = p.start_sigma_m if known else p.unknown_sigma_m
        sigma_rad = p.start_sigma_rad if known else p.unknown_sigma_rad
        self._cov = np.diag([sigma_m**2, sigma_m**2, sigma_rad**2, p.bias_sigma_radps**2])
        if covariance is not None:
            c = covariance
            self._cov[:3, :3] = [
                [c.xx_m2, c.xy_m2, 0.0],
                [c.xy_m2, c.yy_m2, 0.0],
                [0, 0, c.heading_rad2],
            ]
        self._time_s = time_s
        # (time, mean, cov) after each step, and the steps: the past to go back to.
        self._history: deque[tuple[float, np.ndarray, np.ndarray]] = deque()
        self._steps: deque[_Step] = deque()
        self._history.append((time_s, self._mean.copy(), self._cov.copy()))

    @property
    def pose(self) -> Pose:
        """The filter's pose (heading unwrapped, as the estimator keeps it)."""
        return Pose(float(self._mean[0]), float(self._mean[1]), float(self._mean[2]))

    @property
    def time_s(self) -> float:
        """The time of the state (the last step's)."""
        return self._time_s

    @property
    def position_sigma_m(self) -> float:
        """1σ of the position: the square root of the larger eigenvalue of its covariance."""
        # The 2×2 symmetric case in closed form: this is read every control period.
        a, b, c = self._cov[0, 0], self._cov[0, 1], self._cov[1, 1]
        return float(math.sqrt(max(0.0, 0.5 * (a + c) + math.hypot(0.5 * (a - c), b))))

    @property
    def covariance(self) -> PoseCovariance:
        """The pose's covariance (position and heading)."""
        c = self._cov
        return PoseCovariance(float(c[0, 0]), float(c[0, 1]), float(c[1, 1]), float(c[2, 2]))

    def predict(
        self,
        before: Pose,
        after: Pose,
        dt_s: float,
        *,
        curve: bool,
        extra_var: tuple[float, float] = (0.0, 0.0),
    ) -> None:
        """One period of dead reckoning: the estimator moved from ``before`` to ``after``;
        ``extra_var`` (along m², heading rad²) is what the step adds beyond the
        per-metre terms (the slack a gap absorbed)."""
        c, s = math.cos(before.heading_rad), math.sin(before.heading_rad)
        dx, dy = after.x_m - before.x_m, after.y_m - before.y_m
        forward = c * dx + s * dy
        left = -s * dx + c * dy
        dheading = after.heading_rad - before.heading_rad
        p = self._p
        dist = math.hypot(forward, left)
        turned = abs(dheading)
        if curve:
            var_f = var_l = p.curve_position_var_m2_per_rad * turned
            var_h = p.curve_heading_var_rad2_per_rad * turned
        else:
            var_f = p.line_along_var_m2_per_m * dist
            var_l = p.line_cross_var_m2_per_m * dist
            var_h = p.line_heading_var_rad2_per_m * dist
        step = _Step(
            self._time_s + dt_s,
            forward,
            left,
            dheading,
            dt_s if curve else 0.0,
            var_f + extra_var[0],
            var_l,
            var_h + extra_var[1] + p.heading_var_rad2_per_s * dt_s,
        )
        self._apply(step, dt_s)
        if not self._keeps_history:
            return
        self._steps.append(step)
        self._history.append((self._time_s, self._mean.copy(), self._cov.copy()))
        horizon = self._time_s - p.history_s
        while len(self._history) > 1 and self._history[1][0] <= horizon:
            self._history.popleft()
            self._steps.popleft()

    def _apply(self, step: _Step, dt_s: float) -> None:
        m, cov = self._mean, self._cov
        heading = m[2]
        c, s = math.cos(heading), math.sin(heading)
        f, lft = step.forward_m, step.left_m
        m[0] += c * f - s * lft
        m[1] += s * f + c * lft
        m[2] += step.dheading_rad - m[3] * step.gyro_dt_s
        # P' = J P Jᵀ + Q with J the identity but for (0,2), (1,2) and (2,3): done as
        # row then column operations (this runs every control period).
        j02, j12, j23 = -s * f - c * lft, c * f - s * lft, -step.gyro_dt_s
        cov = cov.copy()
        if j02 or j12 or j23:  # at rest J is the identity (most periods of a mission)
            cov[0] += j02 * cov[2]
            cov[1] += j12 * cov[2]
            cov[2] += j23 * cov[3]
            cov[:, 0] += j02 * cov[:, 2]
            cov[:, 1] += j12 * cov[:, 2]
            cov[:, 2] += j23 * cov[:, 3]
        # Q: the step's along and across variances turned into the site's frame.
        vf, vl = step.var_forward, step.var_left
        cov[0, 0] += c * c * vf + s * s * vl
        cov[1, 1] += s * s * vf + c * c * vl
        cross = c * s * (vf - vl)
        cov[0, 1] += cross
        cov[1, 0] += cross
        cov[2, 2] += step.var_heading
        cov[3, 3] += self._p.bias_walk_var_radps2_per_s * dt_s
        self._cov = cov
        self._time_s = step.time_s

    def fuse(self, measurements: Sequence[Measurement]) -> list[FuseResult]:
        """Fuse measurements taken together (the same age): go back to when they were
        taken, update there, replay the steps since. One result per measurement."""
        results: list[FuseResult | None] = [None] * len(measurements)
        usable: list[int] = []
        for i, m in enumerate(measurements):
            reason = check_measurement(m)
            if reason is None and m.age_s > self._p.history_s:
                reason = (
                    f"measured {m.age_s:.2f} s ago, older than the "
                    f"{self._p.history_s:.1f} s the filter keeps"
                )
            if reason is not None:
                results[i] = FuseResult(False, reason)
            else:
                usable.append(i)
        by_age: dict[float, list[int]] = {}
        for i in usable:
            by_age.setdefault(measurements[i].age_s, []).append(i)
        for age in sorted(by_age, reverse=True):  # the oldest first
            group = by_age[age]
            fused = self._fuse_group(age, [measurements[i] for i in group])
            for i, result in zip(group, fused, strict=True):
                results[i] = result
        return [r for r in results if r is not None]

    def _fuse_group(self, age_s: float, group: list[Measurement]) -> list[FuseResult]:
        taken_s = self._time_s - age_s
        # The newest stored state at or before the measurements' time.
        k = len(self._history) - 1
        while k > 0 and self._history[k][0] > taken_s + 1e-9:
            k -= 1
        now = self._time_s
        saved_mean, saved_cov = self._mean, self._cov
        _, mean_k, cov_k = self._history[k]
        self._mean, self._cov = mean_k.copy(), cov_k.copy()
        used, verdicts = self._update(self._back_to(k, taken_s, group))
        if not any(used):
            self._mean, self._cov = saved_mean, saved_cov
            return [FuseResult(False, v) for v in verdicts]
        # Replay: the stored states after k are rewritten from the corrected one.
        history = list(self._history)[: k + 1]
        history[k] = (history[k][0], self._mean.copy(), self._cov.copy())
        self._time_s = history[k][0]
        for step in list(self._steps)[k:]:
            dt_s = step.time_s - self._time_s
            self._apply(step, dt_s)
            history.append((self._time_s, self._mean.copy(), self._cov.copy()))
        self._history = deque(history)
        self._time_s = now
        return [FuseResult(ok, verdict) for ok, verdict in zip(used, verdicts, strict=True)]

    def _back_to(self, k: int, taken_s: float, group: list[Measurement]) -> list[Measurement]:
        """Position fixes taken between stored states k and k+1, moved back to state k's
        time by the estimated motion in between: a fix 30 ms into a 50 ms period of a
        vehicle at 0.07 m/s is otherwise applied 2 mm off."""
        t_k, mean_k, _ = self._history[k]
        if k + 1 >= len(self._history) or taken_s <= t_k + 1e-9:
            return group
        t_next, mean_next, _ = self._history[k + 1]
        share = (taken_s - t_k) / (t_next - t_k)
        dx = float(mean_next[0] - mean_k[0]) * share
        dy = float(mean_next[1] - mean_k[1]) * share
        return [
            replace(m, x_m=m.x_m - dx, y_m=m.y_m - dy) if isinstance(m, PositionFix) else m
            for m in group
        ]

    def _update(self, group: list[Measurement]) -> tuple[list[bool], list[str]]:
        """The iterated EKF update with the whole group, re-linearised at each iterate
        (a fix after metres of dead reckoning is far from the prior). A group that fails
        the gate is tried without each measurement in turn: the worst is left out."""
        chosen = list(range(len(group)))
        while chosen:
            outcome = self._iterated([group[i] for i in chosen])
            if outcome is not None:
                self._mean, self._cov = outcome
                used = [i in chosen for i in range(len(group))]
                return used, [
                    describe_measurement(m)
                    if ok
                    else f"{describe_measurement(m)} disagrees with the other measurements "
                    "and the estimate: not used"
                    for m, ok in zip(group, used, strict=True)
                ]
            if len(chosen) == 1:
                break
            # Leave out the measurement whose removal fits best.
            scores = []
            for drop in chosen:
                rest = [group[i] for i in chosen if i != drop]
                scores.append((self._solve(rest)[1], drop))
            chosen.remove(min(scores)[1])
        return [False] * len(group), [
            f"{describe_measurement(m)} disagrees with the estimate beyond the "
            f"{math.sqrt(self._p.gate_chi2):.0f}σ gate: not used"
            for m in group
        ]

    def _stack(self, group: list[Measurement], at: np.ndarray) -> tuple[np.ndarray, ...]:
        """Jacobian, residual and noise of the group, linearised at state ``at``."""
        rows, residuals, variances = [], [], []
        x, y, heading, _ = at
        c, s = math.cos(heading), math.sin(heading)
        for m in group:
            match m:
                case PositionFix():
                    rows += [[1.0, 0, 0, 0], [0, 1.0, 0, 0]]
                    residuals += [m.x_m - x, m.y_m - y]
                    variances += [m.sigma_m**2, m.sigma_m**2]
                case FaceSighting():
                    nx, ny = -math.sin(m.face_angle_rad), math.cos(m.face_angle_rad)
                    predicted = nx * (x - m.face_x_m) + ny * (y - m.face_y_m)
                    angle = wrap_angle(heading - m.face_angle_rad)
                    rows += [[nx, ny, 0, 0], [0, 0, 1.0, 0]]
                    residuals += [m.distance_m - predicted, wrap_angle(m.angle_rad - angle)]
                    variances += [m.sigma_m**2, m.sigma_rad**2]
                case MarkSighting():
                    dx, dy = m.mark_x_m - x, m.mark_y_m - y
                    forward = c * dx + s * dy
                    left = -s * dx + c * dy
                    rows += [[-c, -s, left, 0], [s, -c, -forward, 0]]
                    residuals += [m.forward_m - forward, m.left_m - left]
                    variances += [m.sigma_m**2, m.sigma_m**2]
        return np.array(rows), np.array(residuals), np.diag(variances)

    def _solve(self, group: list[Measurement]) -> tuple[np.ndarray, float]:
        """The iterated update's mean (re-linearised until it settles) and the group's
        squared Mahalanobis distance from the prior, linearised there."""
        prior, cov = self._mean, self._cov
        mean = prior.copy()
        for _ in range(8):
            h, residual, r = self._stack(group, mean)
            gain = cov @ h.T @ np.linalg.inv(h @ cov @ h.T + r)
            new = prior + gain @ (residual + h @ (mean - prior))
            settled = float(np.max(np.abs(new - mean))) < 1e-9
            mean = new
            if settled:
                break
        h, residual, r = self._stack(group, mean)
        e = residual + h @ (mean - prior)
        return mean, float(e @ np.linalg.inv(h @ self._cov @ h.T + r) @ e)

    def _iterated(self, group: list[Measurement]) -> tuple[np.ndarray, np.ndarray] | None:
        """The updated mean and covariance, or ``None`` when the group is gated out."""
        mean, distance2 = self._solve(group)
        if distance2 > self._gate(group):
            return None
        cov = self._cov
        h, _, r = self._stack(group, mean)
        gain = cov @ h.T @ np.linalg.inv(h @ cov @ h.T + r)
        # Joseph form: stays symmetric and positive with any gain.
        eye = np.eye(4) - gain @ h
        return mean, eye @ cov @ eye.T + gain @ r @ gain.T

    def _gate(self, group: list[Measurement]) -> float:
        """The gate grows with the number of measurements (two values each)."""
        return self._p.gate_chi2 * len(group)
