"""Between the total station and the vehicle: fixes to ``Fix`` commands, and the lock.

The feed polls the instrument (in a thread of its own on a real clock, where a slow
line must not hold up the executor; inline on a simulated clock, where everything
happens in order), and the link pumps it every period it follows a command or
waits. Each fix goes to the vehicle as a ``Fix`` with its age: the host's seconds
since the fix was taken, counted in vehicle seconds (a served simulator runs its
clock, and its instrument's, faster than the wall's). A lost lock is logged once; the filter
coasts on dead reckoning, the integrity watch stops the vehicle if the room gets too
small for the uncertainty, and every ``relock_every_s`` the feed aims the instrument
at the vehicle's estimate and locks again, outside the control loop.

The run log gets the lock's changes and, once a second, the last fix's three clocks:
the instrument's milliseconds, the host's seconds and the vehicle's seconds.
"""

from __future__ import annotations

import math
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

from mission.files.records import Event, Log
from mission.instruments.total_station import LockState, Poll, SetupReport, StationFix, TotalStation
from mission.links.vehicle_link import tracks_still
from vehicle.commands import Command, Fix
from vehicle.fusion import PositionFix
from vehicle.protocol import VehicleStatus

__all__ = ["FeedLink", "FixFeed", "InstrumentRig"]

TAKE_S = 0.05  # the control period in which the vehicle takes a fix
DISAGREE_FIXES = 20  # fixes in a row at rest beyond the gate: the estimate is not trusted


class FeedLink(Protocol):
    """What the feed needs of the vehicle link."""

    def status(self) -> VehicleStatus: ...

    def send(self, command: Command) -> str | None:
        """Submit without following (a fix); why it was refused, or None."""
        ...


@dataclass(frozen=True)
class InstrumentRig:
    """A total station opened and set up for a run."""

    station: TotalStation
    report: SetupReport
    poll_hz: float
    # The host's clock in vehicle seconds (a served simulator's speed-up times the
    # wall's; the vehicle's own time in process), the one the station was opened with.
    clock: Callable[[], float]


@dataclass
class _Counts:
    fixes: int = 0
    lost: int = 0
    silent: int = 0
    refused: int = 0


class FixFeed:
    """See the module docstring."""

    def __init__(
        self,
        station: TotalStation,
        link: FeedLink,
        log: Log,
        *,
        clock: Callable[[], float],
        threaded: bool = True,
        poll_period_s: float = 0.1,
        relock_every_s: float = 1.0,
    ) -> None:
        self._station = station
        self._link = link
        self._log = log
        self._clock = clock
        self._period_s = poll_period_s
        self._relock_every_s = relock_every_s
        self.lock = LockState.LOCKED
        self.counts = _Counts()
        # Set when the instrument and the estimate disagree at rest: the executor stops.
        self.alarm: str | None = None
        self._far = 0
        self._last_poll = -float("inf")
        self._last_relock = -float("inf")
        self._last_summary = -float("inf")
        self._last_fix: dict[str, Any] | None = None
        self._aim: tuple[float, float] | None = None
        self._results: queue.SimpleQueue[Poll | tuple[str, str | None]] = queue.SimpleQueue()
        self._closed = threading.Event()
        self._thread: threading.Thread | None = None
        if threaded:
            self._thread = threading.Thread(target=self._poll_loop, name="fix-feed", daemon=True)
            self._thread.start()

    # --- the executor's side -------------------------------------------------------

    def pump(self) -> None:
        """Forward what the instrument said since the last call (the link calls this)."""
        status = self._link.status()
        self._aim = (status.x_m, status.y_m)
        if self._thread is None:
            self._poll_inline()
        while True:
            try:
                result = self._results.get_nowait()
            except queue.Empty:
                break
            if isinstance(result, Poll):
                self._take(result)
            else:
                self._relocked(result[1])
        now = self._clock()
        if self._last_fix is not None and now - self._last_summary >= 1.0:
            self._last_summary = now
            self._log(
                Event.TS_FIXES, fixes=self.counts.fixes, lock=self.lock.value, **self._last_fix
            )

    def _take(self, poll: Poll) -> None:
        if poll.lock is not LockState.LOCKED or poll.fix is None:
            if poll.lock is not LockState.LOCKED and self.lock is LockState.LOCKED:
                self.lock = poll.lock
                if poll.lock is LockState.LOST:
                    self.counts.lost += 1
                else:
                    self.counts.silent += 1
                self._log(Event.TS_LOCK_LOST, state=poll.lock.value, detail=poll.detail)
            return
        if self.lock is not LockState.LOCKED:
            # The instrument had come back on its own (a silent line answering again).
            self.lock = LockState.LOCKED
            self._log(Event.TS_RELOCKED, detail=poll.detail)
        fix = poll.fix
        age_s = self._age(fix, self._clock())
        status = self._link.status()
        self._watch(fix, status)
        # What the fix's time may be off by (half the best round trip, and the control
        # period the vehicle takes it in), at the vehicle's speed: its position too.
        speed = (abs(status.left_speed_mps) + abs(status.right_speed_mps)) / 2
        late_s = (self._station.offset_bound_s or 0.0) + TAKE_S
        sigma = math.hypot(fix.sigma_m, speed * late_s)
        refused = self._link.send(Fix((PositionFix(fix.x_m, fix.y_m, sigma, age_s),)))
        if refused is not None:
            self.counts.refused += 1
            if self.counts.refused == 1:
                self._log(Event.TS_FIX_REFUSED, reason=refused)
            return
        self.counts.fixes += 1
        vehicle_now = status.time_s
        offset = self._station.offset_s
        self._last_fix = {
            "instrument_ms": fix.instrument_ms,
            "host_s": round(fix.host_s, 4),
            "vehicle_s": round(vehicle_now - age_s, 4),
            "age_s": round(age_s, 4),
            "round_trip_ms": round(fix.round_trip_s * 1000, 2),
            "offset_s": None if offset is None else round(offset, 4),
            "x_m": round(fix.x_m, 4),
            "y_m": round(fix.y_m, 4),
        }

    @staticmethod
    def _age(fix: StationFix, now_s: float) -> float:
        """How long ago the fix was taken: the filter applies it then."""
        return max(0.0, now_s - fix.host_s)

    def _watch(self, fix: StationFix, status: VehicleStatus) -> None:
        """At rest, fix after fix far from the estimate: the filter's gate refuses them
        all (an estimate that went wrong, or an instrument that sees another prism), and
        the estimate is not what the station's verdict may rest on."""
        cov = status.covariance
        if not tracks_still(status) or cov is None:
            self._far = 0
            return
        apart = math.hypot(fix.x_m - status.x_m, fix.y_m - status.y_m)
        gate = 5.0 * math.hypot(fix.sigma_m, cov.radius95_m / 2.45)
        self._far = self._far + 1 if apart > gate else 0
        if self._far == DISAGREE_FIXES and self.alarm is None:
            self.alarm = (
                f"the total station puts the vehicle {apart * 1000:.0f} mm from its estimate, "
                f"{DISAGREE_FIXES} fixes in a row at rest, beyond the filter's gate "
                f"({gate * 1000:.1f} mm)"
            )
            self._log(Event.TS_DISAGREES, apart_mm=round(apart * 1000, 1), x_m=fix.x_m, y_m=fix.y_m)

    def _relocked(self, why: str | None) -> None:
        if why is None and self.lock is not LockState.LOCKED:
            self.lock = LockState.LOCKED
            self._log(Event.TS_RELOCKED, detail="aimed at the estimate and locked")

    # --- the instrument's side -----------------------------------------------------

    def _step(self) -> None:
        """One poll, or one try to lock again while the lock is lost."""
        now = self._clock()
        lost = self.lock is not LockState.LOCKED
        if lost and self._aim is not None and now - self._last_relock >= self._relock_every_s:
            self._last_relock = now
            why = self._station.relock(*self._aim)
            self._results.put(("relock", why))
            if why is not None:
                return
        self._results.put(self._station.poll())

    def _poll_inline(self) -> None:
        now = self._clock()
        if now - self._last_poll >= self._period_s - 1e-9:
            self._last_poll = now
            self._step()

    def _poll_loop(self) -> None:
        while not self._closed.is_set():
            started = time.monotonic()
            try:
                self._step()
            except Exception as exc:  # the driver's failure: reported, never the thread's end
                self._results.put(Poll(LockState.SILENT, None, f"driver error: {exc}"))
            self._closed.wait(max(0.0, self._period_s - (time.monotonic() - started)))

    def close(self) -> None:
        self._closed.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        self._station.close()
        self._log(
            Event.TS_CLOSED,
            fixes=self.counts.fixes,
            lost=self.counts.lost,
            silent=self.counts.silent,
            refused=self.counts.refused,
        )
