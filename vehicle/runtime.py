"""The vehicle's runtime: the paper's five tasks (section 4) in present-day form.

- **clock**: a tick every 50 ms on absolute deadlines (``due += period``), so the
  loop does not drift; a late tick is counted as an overrun and the missed ticks
  are skipped, never caught up in a burst;
- **navigator**: ``Controller.step`` each tick, between reading and writing the I/O;
- **emergency**: polls the emergency circuit every period, independently of the
  navigator, and on an open circuit forces the valve outputs to zero through an
  output gate that the navigator cannot open again; it also stops the valves when
  the navigator stalls (no tick finished within ``watchdog_s``);
- **operator link**: commands in, status and events out;
- **message link**: every message between tasks goes through a queue whose ``put``
  never blocks, so no two tasks can ever block sending to each other, which is
  what the paper's relay task was for.

Why threads, not asyncio: the emergency task must keep running when the navigator
hangs. In asyncio a navigator step that blocks (a driver stuck in a read, a
runaway computation) stops the event loop and every task on it, the emergency
watch included. With threads the emergency watch only needs the interpreter to
switch threads, which CPython does every few milliseconds even while another
thread computes. The work per tick is small, so the GIL costs nothing here.

With a :class:`SimClock` the same runtime runs deterministically in the caller's
thread: :meth:`Runtime.tick` performs the emergency check, the navigator step and
the simulated physics in a fixed order, as fast as the CPU allows.
"""

from __future__ import annotations

import math
import queue
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Protocol

from vehicle.commands import Command, EStop, Reset
from vehicle.controller import Controller
from vehicle.io import Outputs, ResettableIO, VehicleIO
from vehicle.status import CommandRefused, Event, EventKind, State, Status

__all__ = [
    "Clock",
    "MonotonicClock",
    "Runtime",
    "RuntimeMessage",
    "SimClock",
    "Ticket",
]


class Clock(Protocol):
    """Time for the runtime: seconds since its start."""

    def now(self) -> float: ...

    def sleep_until(self, deadline_s: float) -> None: ...


class SimClock:
    """Simulated time: sleeping moves the clock, at once."""

    def __init__(self) -> None:
        self._t = 0.0

    def now(self) -> float:
        return self._t

    def sleep_until(self, deadline_s: float) -> None:
        self._t = max(self._t, deadline_s)


class MonotonicClock:
    """Real time, optionally ``speedup`` times faster (for tests and demos)."""

    def __init__(self, speedup: float = 1.0) -> None:
        if not (math.isfinite(speedup) and speedup > 0):
            raise ValueError(f"speedup must be a positive number, got {speedup}")
        self._speedup = speedup
        self._t0 = time.monotonic()

    def now(self) -> float:
        return (time.monotonic() - self._t0) * self._speedup

    def sleep_until(self, deadline_s: float) -> None:
        delay = (deadline_s - self.now()) / self._speedup
        if delay > 0:
            time.sleep(delay)


@dataclass
class Ticket:
    """The answer to a submitted command: accepted, or refused with a reason."""

    command: Command
    done: threading.Event = field(default_factory=threading.Event)
    refused: str | None = None

    def wait(self, timeout_s: float | None = None) -> bool:
        """True once the navigator has taken or refused the command."""
        return self.done.wait(timeout_s)


@dataclass(frozen=True, slots=True)
class RuntimeMessage:
    """What the navigator and the emergency task tell the operator side."""

    time_s: float
    status: Status | None
    events: tuple[Event, ...]


class _OutputGate:
    """The only way to the valves: once tripped, it passes nothing but safe outputs."""

    def __init__(self, io: VehicleIO) -> None:
        self._io = io
        self._lock = threading.Lock()
        self.tripped = False
        self.last = Outputs.safe()

    def write(self, outputs: Outputs) -> None:
        with self._lock:
            if self.tripped:
                outputs = Outputs(0.0, 0.0, legs_lower=False, legs_raise=False)
            self.last = outputs
            self._io.write(outputs)

    def trip(self) -> None:
        with self._lock:
            self.tripped = True
            self.last = Outputs.safe()
            self._io.write(self.last)

    def release(self) -> None:
        with self._lock:
            self.tripped = False


class Runtime:
    """The five tasks around one controller and one ``VehicleIO``."""

    def __init__(
        self,
        controller: Controller,
        io: VehicleIO,
        *,
        clock: Clock | None = None,
        advance: Callable[[float], None] | None = None,
        periods: Iterator[float] | None = None,
        watchdog_s: float = 0.2,
    ) -> None:
        """``advance(dt)`` moves a simulated vehicle's physics; ``periods`` its jittered ticks."""
        self.controller = controller
        self.io = io
        self.clock: Clock = clock or SimClock()
        self._advance = advance
        self._periods = periods
        self.period_s = controller.params.nominal_period_s
        self.watchdog_s = watchdog_s
        self._gate = _OutputGate(io)
        self._inbox: queue.SimpleQueue[Ticket] = queue.SimpleQueue()
        self._deferred: list[Ticket] = []  # resets waiting for the driver's next reading
        self.outbox: queue.SimpleQueue[RuntimeMessage] = queue.SimpleQueue()
        self.overruns = 0
        self.ticks = 0
        self.stall_trips = 0
        self.estop_trips = 0
        self._last_tick_s = 0.0
        self._last_done_s = self.clock.now()
        self._last_done_wall = time.monotonic()  # the stall watchdog counts real seconds
        self._vehicle_time_s = 0.0
        self._status: Status | None = None
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._dt_s = self.period_s
        self.step_hook: Callable[[], None] | None = None  # tests: make the navigator hang
        # Called in the navigator's thread after every step (the server's telemetry):
        # it must only ever put into a queue.
        self.step_observer: Callable[[float, Status, Outputs], None] | None = None

    # --- the operator link ---------------------------------------------------

    def submit(self, command: Command) -> Ticket:
        """Queue a command for the navigator; never blocks. Wait on the ticket for its fate."""
        ticket = Ticket(command)
        self._inbox.put(ticket)
        return ticket

    @property
    def status(self) -> Status | None:
        """The status after the last tick (a reference swap: safe to read from any thread)."""
        return self._status

    @property
    def time_s(self) -> float:
        """The vehicle's time: the sum of its periods (simulated) or the clock (hardware)."""
        return self._vehicle_time_s if self._periods is not None else self.clock.now()

    @property
    def outputs(self) -> Outputs:
        """What the valves and legs were last told."""
        return self._gate.last

    # --- the tasks -------------------------------------------------------------

    def _emergency_check(self, now_s: float, *, watch_stall: bool = True) -> None:
        """The emergency task's work for one period: the circuit, and the navigator's pulse."""
        if not self.io.read_estop() and not self._gate.tripped:
            self._gate.trip()
            self.estop_trips += 1
            self.outbox.put(
                RuntimeMessage(
                    now_s,
                    None,
                    (
                        Event(
                            EventKind.ESTOP,
                            "emergency circuit open: valves cut by the emergency task",
                        ),
                    ),
                )
            )
        stalled_s = time.monotonic() - self._last_done_wall
        if watch_stall and stalled_s > self.watchdog_s and not self._gate.tripped:
            self._gate.trip()
            self.stall_trips += 1
            # Latch the controller too, so that a navigator that wakes up again cannot
            # drive on by itself: no automatic restart, an operator must reset.
            self._inbox.put(Ticket(EStop()))
            self.outbox.put(
                RuntimeMessage(
                    now_s,
                    None,
                    (
                        Event(
                            EventKind.FAULT,
                            f"navigator stalled for {stalled_s * 1000:.0f} ms: "
                            "valves cut by the emergency task",
                        ),
                    ),
                )
            )

    def _navigator_step(self, now_s: float, dt_s: float) -> None:
        if self.step_hook is not None:
            self.step_hook()
        tickets, self._deferred = self._deferred, []
        while True:
            try:
                tickets.append(self._inbox.get_nowait())
            except queue.Empty:
                break
        for ticket in tickets:
            io = self.io
            if isinstance(ticket.command, Reset) and isinstance(io, ResettableIO) and io.in_error:
                # The driver first; the controller judges the reset by a reading taken
                # after it, so the ticket waits one tick.
                ticket.refused = io.reset()
                if ticket.refused is None:
                    self._deferred.append(ticket)
                else:
                    ticket.done.set()
                continue
            try:
                self.controller.submit(ticket.command)
            except CommandRefused as exc:
                ticket.refused = str(exc)
            ticket.done.set()
        readings = self.io.read()
        result = self.controller.step(readings, dt_s)
        state = result.status.state
        # The gate stays shut while the controller itself is latched; it opens again
        # only once an operator has reset the controller (no automatic restart).
        if (
            self._gate.tripped
            and state not in (State.ESTOPPED, State.FAULT)
            and readings.estop_closed
        ):
            self._gate.release()
        self._gate.write(result.outputs)
        self._status = result.status
        if self.step_observer is not None:
            self.step_observer(self.time_s, result.status, self._gate.last)
        self._last_done_s = self.clock.now()
        self._last_done_wall = time.monotonic()
        self.ticks += 1
        if result.events or self.ticks % 4 == 0:
            self.outbox.put(RuntimeMessage(now_s, result.status, result.events))

    def tick(self) -> None:
        """One period on the simulated clock: emergency, navigator, physics, in that order."""
        now = self.clock.now()
        # On the simulated clock the navigator cannot be late: no stall watch here.
        self._emergency_check(now, watch_stall=False)
        self._navigator_step(now, self._dt_s)
        dt = next(self._periods) if self._periods is not None else self.period_s
        if self._advance is not None:
            self._advance(dt)
        self._vehicle_time_s += dt
        self._dt_s = dt
        self.clock.sleep_until(now + dt)

    # --- real time -------------------------------------------------------------

    def start(self) -> None:
        """Run the clock+navigator and the emergency task in their own threads."""
        self._stop.clear()
        self._last_done_s = self.clock.now()
        self._last_done_wall = time.monotonic()
        nav = threading.Thread(target=self._clock_task, name="navigator", daemon=True)
        emergency = threading.Thread(target=self._emergency_task, name="emergency", daemon=True)
        self._threads = [nav, emergency]
        for t in self._threads:
            t.start()

    def stop(self, timeout_s: float = 2.0) -> None:
        """Stop the threads and leave the valves off."""
        self._stop.set()
        for t in self._threads:
            t.join(timeout_s)
        self._gate.trip()

    def _clock_task(self) -> None:
        """The clock and the navigator: absolute deadlines, overruns counted and skipped.

        With real hardware the controller gets the measured period. With a simulated
        vehicle (``periods`` given) it gets the vehicle's own periods, the clock only
        pacing them: a speeded-up run then sees a hiccup of the host as a late tick
        (counted), not as a vehicle whose loop stalled.
        """
        period = self.period_s
        due = self.clock.now() + period
        last = self.clock.now()
        while not self._stop.is_set():
            self.clock.sleep_until(due)
            now = self.clock.now()
            if now - due > period:
                # Late by more than a period: skip the missed ticks, do not burst.
                missed = math.floor((now - due) / period)
                self.overruns += missed
                due += missed * period
            self._last_tick_s = now
            dt = self._dt_s if self._periods is not None else now - last
            last = now
            if self._periods is None and self._advance is not None:
                # Measured periods: the simulated physics catches up to now before the
                # navigator reads it, so that what it reads spans the ΔT it is given.
                self._advance(dt)
            try:
                self._navigator_step(now, dt)
            except Exception as exc:  # a driver error must not leave the valves open
                self._gate.trip()
                self.outbox.put(
                    RuntimeMessage(
                        now, self._status, (Event(EventKind.FAULT, f"navigator failed: {exc!r}"),)
                    )
                )
                return
            if self._periods is not None:
                next_dt = next(self._periods)
                if self._advance is not None:
                    self._advance(next_dt)
                self._vehicle_time_s += next_dt
                self._dt_s = next_dt
                due += next_dt
            else:
                due += period

    def _emergency_task(self) -> None:
        period = self.period_s
        due = self.clock.now() + period
        while not self._stop.is_set():
            self.clock.sleep_until(due)
            self._emergency_check(self.clock.now())
            due += period
