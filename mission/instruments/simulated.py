"""The simulated total station's world: the served simulated vehicle's truth and clock.

``trackpilot sim total-station`` serves a simulated GeoCOM instrument
(vehicle/sim/geocom.py) whose prism is the simulated vehicle's. The vehicle runs in
``trackpilot vehicle serve --sim``; this follows its telemetry (every control step's
true pose) as an observer, so that the instrument's clock is the vehicle's time and
each coordinate is the true position at the time the instrument says it took it.
"""

from __future__ import annotations

import bisect
import threading
import time
from collections import deque

from mission.links.tcp import TcpLink
from mission.links.vehicle_link import StepSample

__all__ = ["VehicleWorld"]

KEEP_S = 30.0  # vehicle seconds of truth kept


class VehicleWorld:
    """The served simulator's truth by time, and its clock seen from here."""

    def __init__(self, link: TcpLink) -> None:
        if not link.simulated:
            raise ValueError(
                "the vehicle is not a simulator: a simulated total station needs the "
                "simulated vehicle's true position (trackpilot vehicle serve --sim)"
            )
        self._link = link
        self._rate = link.rate
        self._times: deque[float] = deque()
        self._xy: deque[tuple[float, float]] = deque()
        self._mark: tuple[float, float] | None = None  # the last row's time, and when
        self._lock = threading.Lock()
        link.observe(self._observe)

    def _observe(self, sample: StepSample) -> None:
        if sample.true_x_m != sample.true_x_m:  # NaN: no truth in this row
            return
        wall = time.monotonic()
        with self._lock:
            if self._times and sample.time_s <= self._times[-1]:
                return
            self._mark = (sample.time_s, wall)
            self._times.append(sample.time_s)
            self._xy.append((sample.true_x_m, sample.true_y_m))
            while self._times and self._times[0] < sample.time_s - KEEP_S:
                self._times.popleft()
                self._xy.popleft()

    def now(self) -> float:
        """The vehicle's time now: its freshest telemetry row's, and the clock's rate
        since it came (started again from every row: a served simulator that skips
        ticks falls behind the wall's clock)."""
        with self._lock:
            mark = self._mark
        return 0.0 if mark is None else mark[0] + self._rate * (time.monotonic() - mark[1])

    def prism(self, t_s: float) -> tuple[float, float, float] | None:
        """The true position at vehicle time ``t_s`` (interpolated between steps), or
        the latest the telemetry has brought when it has not reached ``t_s`` yet: (its
        time, x, y). None before the first row or once the link is lost."""
        with self._lock:
            if not self._times or self._link.lost():
                return None
            times = self._times
            if t_s >= times[-1]:
                return times[-1], *self._xy[-1]
            i = bisect.bisect_left(times, t_s)
            if i == 0:
                return times[0], *self._xy[0]
            t0, t1 = times[i - 1], times[i]
            (x0, y0), (x1, y1) = self._xy[i - 1], self._xy[i]
            share = (t_s - t0) / (t1 - t0) if t1 > t0 else 1.0
            return t_s, x0 + (x1 - x0) * share, y0 + (y1 - y0) * share
