"""The gas rate gyroscope: volts to angular rate, bias at rest, saturation (paper, section 2).

The output is ±2.5 V for ±50 °/s. Its bias drifts (about 1.98 °/s per hour), so it
is estimated before each move from samples taken at rest and subtracted during the
move; the paper averaged the last ten samples, and we average more when the
vehicle has stood still longer, since averaging white noise over ``n`` samples
leaves an error that falls as ``1/√n``.
"""

from __future__ import annotations

from collections import deque
from typing import NamedTuple

from vehicle.params import GyroParams

__all__ = ["Gyro", "GyroBiasEstimator", "GyroReading", "gyro_rate_radps", "gyro_saturated"]


def gyro_rate_radps(volts: float, params: GyroParams) -> float:
    """Angular rate from the gyro's output voltage: linear, ±2.5 V for ±50 °/s, divided
    by the gyro's calibrated scale."""
    return volts * params.full_scale_rate_radps / params.full_scale_volts / params.scale


def gyro_saturated(volts: float, params: GyroParams) -> bool:
    """True when the reading is at the end of the range, so the true rate is unknown."""
    return abs(volts) >= params.saturation_fraction * params.full_scale_volts


class GyroBiasEstimator:
    """Average of the gyro's rate while the vehicle is at rest.

    ``step(rate, at_rest)`` each period. While at rest (after a settle time), samples
    are collected, up to ``bias_max_samples``; motion clears the window so that the
    next stop starts afresh, since the bias may have drifted meanwhile. The estimate
    changes only when a window of at least ``bias_min_samples`` exists, and is held
    through a move.
    """

    def __init__(self, params: GyroParams, nominal_period_s: float) -> None:
        self._params = params
        self._settle_periods = round(params.rest_settle_s / nominal_period_s)
        self._window: deque[float] = deque(maxlen=params.bias_max_samples)
        self._rest_periods = 0
        self._sum = 0.0
        self._bias_radps = 0.0
        self._valid = False

    @property
    def bias_radps(self) -> float:
        """The current bias estimate (0 until one has been formed)."""
        return self._bias_radps

    @property
    def valid(self) -> bool:
        """True once at least ``bias_min_samples`` samples at rest have been averaged."""
        return self._valid

    @property
    def samples(self) -> int:
        """Number of samples in the current window."""
        return len(self._window)

    def step(self, rate_radps: float, at_rest: bool) -> float:
        """Take one sample; return the bias estimate."""
        if not at_rest:
            self._rest_periods = 0
            self._window.clear()
            self._sum = 0.0
            return self._bias_radps
        self._rest_periods += 1
        if self._rest_periods <= self._settle_periods:
            return self._bias_radps
        if len(self._window) == self._window.maxlen:
            self._sum -= self._window[0]
        self._window.append(rate_radps)
        self._sum += rate_radps
        if len(self._window) >= self._params.bias_min_samples:
            # Recompute from scratch now and then, so that rounding in the running
            # sum cannot accumulate over hours at rest.
            if len(self._window) % 256 == 0:
                self._sum = float(sum(self._window))
            self._bias_radps = self._sum / len(self._window)
            self._valid = True
        return self._bias_radps


class GyroReading(NamedTuple):
    """One period's gyro: the raw rate, the rate with the bias taken out, the bias."""

    raw_radps: float  # volts times the data sheet's rate per volt, over the scale
    rate_radps: float  # drift-compensated: what the estimator integrates in curves
    bias_radps: float  # the bias at rest, carried forward at the drift rate by its age
    saturated: bool


class Gyro:
    """The gyro channel as the controller core reads it, one period at a time.

    The bias is estimated at rest (:class:`GyroBiasEstimator`) and carried through a
    move; its age is half the window while the window is being formed at rest, and
    grows otherwise, so that a calibrated drift rate (or none) moves it on meanwhile.
    """

    def __init__(self, params: GyroParams, nominal_period_s: float) -> None:
        self._p = params
        self._period_s = nominal_period_s
        self._bias = GyroBiasEstimator(params, nominal_period_s)
        self.bias_age_s = 0.0  # since the middle of the bias estimate's window

    @property
    def samples(self) -> int:
        """Samples in the bias estimate's current window (taken at rest)."""
        return self._bias.samples

    def step(self, volts: float, at_rest: bool, dt_s: float) -> GyroReading:
        p = self._p
        raw = gyro_rate_radps(volts, p)
        bias = self._bias.step(raw, at_rest)
        if at_rest and self._bias.samples >= p.bias_min_samples:
            self.bias_age_s = 0.5 * (self._bias.samples - 1) * self._period_s
        else:
            self.bias_age_s += dt_s
        bias += p.drift_radps_per_s * self.bias_age_s
        return GyroReading(raw, raw - bias, bias, gyro_saturated(volts, p))
