"""A simulated robotic total station: fixes of the vehicle's prism, noisy and late.

models.md: about 2-3 mm at up to 20 Hz, with a latency of tens of milliseconds.
The station samples the true position of the prism (at the vehicle's reference
point) at its rate, adds white noise, and delivers each fix ``latency_s`` later
with its age, as a real one timestamps its measurements. Its noise comes from
its own generator, so that switching it on does not change the vehicle's.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from vehicle.fusion import PositionFix

__all__ = ["TotalStation", "TotalStationParams"]


@dataclass(frozen=True, kw_only=True)
class TotalStationParams:
    """The instrument (assumptions within models.md's ranges)."""

    rate_hz: float = 20.0
    sigma_m: float = 0.0015  # 1σ per axis: about 2 mm radially
    latency_s: float = 0.06


class TotalStation:
    """Fixes of the true position, at ``rate_hz``, ``latency_s`` late."""

    def __init__(self, params: TotalStationParams, rng: np.random.Generator) -> None:
        self.params = params
        self._rng = rng
        self._next_s = 0.0
        self._in_flight: deque[tuple[float, float, float]] = deque()

    def read(self, time_s: float, x_m: float, y_m: float) -> tuple[PositionFix, ...]:
        """Sample if due; return the fixes that have arrived by ``time_s``."""
        p = self.params
        if time_s >= self._next_s:
            noise = self._rng.standard_normal(2) * p.sigma_m
            self._in_flight.append((time_s, x_m + float(noise[0]), y_m + float(noise[1])))
            self._next_s = max(self._next_s + 1.0 / p.rate_hz, time_s)
        arrived = []
        while self._in_flight and self._in_flight[0][0] + p.latency_s <= time_s + 1e-9:
            taken, x, y = self._in_flight.popleft()
            arrived.append(PositionFix(x, y, p.sigma_m, time_s - taken))
        return tuple(arrived)
