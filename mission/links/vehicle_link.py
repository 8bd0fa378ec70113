"""The executor's links: to the vehicle (in-process or TCP) and to the robot.

The executor reaches the vehicle only through a :class:`VehicleLink`: it sends one
movement command, follows it to its end, and reads the status. It never touches
the controller's internals.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal, NamedTuple, Protocol

import numpy as np

from vehicle import Controller, EStop, Reset, Stop
from vehicle.commands import Command
from vehicle.errors import ExitCode, TrackpilotError
from vehicle.legs import LegPosition
from vehicle.pose import Pose
from vehicle.protocol import Capabilities, VehicleStatus
from vehicle.runtime import Runtime, SimClock
from vehicle.sim.model import PhysicalVehicle
from vehicle.status import Event, EventKind, State, Status

__all__ = [
    "Capabilities",
    "InProcessLink",
    "LinkLost",
    "LinkStatus",
    "Outcome",
    "OutcomeKind",
    "StepSample",
    "VehicleIdentity",
    "VehicleLink",
    "at_rest",
    "tracks_still",
]

# "failed": the robot's, at a station or a check (the vehicle's own end is never that).
# "integrity": the executor's, when the estimate's uncertainty no longer fits the room.
OutcomeKind = Literal[
    "done", "refused", "estop", "fault", "failed", "stopped", "link_lost", "integrity"
]


class StepSample(NamedTuple):
    """What one control step shows, as the recorder logs it (SI units; NaN where the
    link does not carry a value: over TCP, the orders, volts and gyro; off the
    simulator, the truth). A named tuple: one is made every control step."""

    time_s: float
    x_m: float
    y_m: float
    heading_rad: float
    true_x_m: float
    true_y_m: float
    true_heading_rad: float
    left_order_mps: float
    right_order_mps: float
    left_speed_mps: float
    right_speed_mps: float
    left_volts: float
    right_volts: float
    gyro_rate_radps: float
    gyro_bias_radps: float
    uncertainty_m: float  # the estimate's 95 % radius (PoseCovariance.radius95_m)


SampleObserver = Callable[[StepSample], None]


class LinkLost(TrackpilotError):
    """The vehicle does not answer."""

    exit_code = ExitCode.LINK_LOST


# The vehicle's status as the operator side sees it: one type on both sides of the link.
LinkStatus = VehicleStatus


@dataclass(frozen=True, slots=True)
class Outcome:
    """How a command ended."""

    kind: OutcomeKind
    detail: str
    status: LinkStatus | None = None
    robot: bool = False  # the robot, not the vehicle, ended it
    rejected: int = 0  # measurements the filter's gate refused while it ran (a fix's)


Progress = Callable[[LinkStatus], None]


@dataclass(frozen=True, slots=True)
class VehicleIdentity:
    """Which vehicle a link reaches: its unit, and the session of its current start
    (a new session: the vehicle was restarted since)."""

    unit: str
    session: str


@dataclass(frozen=True, slots=True)
class LinkEvent:
    """An event of the vehicle's, as a link hands it to the follow loop."""

    kind: EventKind
    detail: str
    ours: bool  # it is about the command being followed


class Followable(Protocol):
    """What a link supplies to :func:`follow`: how to submit, and how to get what
    happened next; the rules of following are the same for every link."""

    def status(self) -> LinkStatus: ...

    def _submit(self, command: Command) -> str | None:
        """Send the command; why it was refused, or None when it was taken."""
        ...

    def _events(self, command: Command) -> list[LinkEvent]:
        """Let a little time pass (a control period, or a short wait); the events since."""
        ...

    def _request_stop(self) -> None: ...

    def lost(self) -> bool: ...

    def _settled(self) -> LinkStatus:
        """The status once the command's end has reached it."""
        ...


MAX_COMMAND_S = 3600.0  # vehicle time: a command still running after this is a fault
PROGRESS_EVERY_S = 1.0  # vehicle time between progress calls


def follow(
    link: Followable,
    command: Command,
    *,
    progress: Progress | None = None,
    should_stop: Callable[[], bool] | None = None,
    max_command_s: float = MAX_COMMAND_S,
) -> Outcome:
    """Send ``command`` and follow it to its end, by the same rules on every link: its
    ``done`` ends it (``stopped`` after the operator's stop); an e-stop, a fault, the
    command aborted, or the vehicle found stopped ends it as ``estop`` or ``fault``;
    silence ends it as ``link_lost``; so does a command running past
    ``max_command_s`` of vehicle time, as a ``fault``."""
    refused = link._submit(command)
    if refused is not None:
        kind: OutcomeKind = "link_lost" if link.lost() else "refused"
        return Outcome(kind, refused, link.status())
    started = link.status().time_s
    last_progress = -math.inf
    stop_sent = False
    rejected = 0
    while True:
        if link.lost():
            return Outcome("link_lost", "the vehicle stopped answering", link.status())
        for event in link._events(command):
            rejected += event.kind is EventKind.FIX_REJECTED
            if event.kind is EventKind.DONE and event.ours:
                ended: OutcomeKind = "stopped" if stop_sent else "done"
                return Outcome(ended, event.detail, link._settled(), rejected=rejected)
            if event.kind in (EventKind.ESTOP, EventKind.FAULT):
                # The status as it stands after the stop (the last broadcast may be older).
                kind = "estop" if event.kind is EventKind.ESTOP else "fault"
                return Outcome(kind, event.detail, link._settled())
            if event.kind is EventKind.ABORTED and event.ours:
                return Outcome("fault", event.detail, link._settled())
        status = link.status()
        if status.state in (State.ESTOPPED, State.FAULT) and status.time_s > started:
            kind = "estop" if status.state is State.ESTOPPED else "fault"
            return Outcome(kind, status.state.value, status)
        if should_stop is not None and not stop_sent and should_stop():
            link._request_stop()
            stop_sent = True
        if status.time_s - started > max_command_s:
            return Outcome("fault", f"command took longer than {max_command_s:.0f} s", status)
        if progress is not None and status.time_s - last_progress >= PROGRESS_EVERY_S:
            last_progress = status.time_s
            progress(status)


class VehicleLink(Protocol):
    """What the executor needs from a vehicle, wherever it is."""

    def execute(
        self,
        command: Command,
        *,
        progress: Progress | None = None,
        should_stop: Callable[[], bool] | None = None,
    ) -> Outcome:
        """Send ``command`` and follow it to its end."""
        ...

    def status(self) -> LinkStatus:
        """The vehicle's current status."""
        ...

    @property
    def holds_line(self) -> bool:
        """Whether the vehicle's controller holds a line's planned line
        (``Line.reference``) and so takes every move re-planned from its estimate."""
        ...

    @property
    def capabilities(self) -> Capabilities:
        """What the vehicle's controller can do."""
        ...

    @property
    def identity(self) -> VehicleIdentity:
        """Which vehicle this is, in which session."""
        ...

    def wait(self, seconds: float) -> LinkStatus:
        """Let ``seconds`` of the vehicle's time pass (while the robot works)."""
        ...

    def send(self, command: Command) -> str | None:
        """Submit a command without following it (a total station's fix)."""
        ...

    def vehicle_time_now(self) -> float:
        """The vehicle's time now, as well as this side can tell (its clock)."""
        ...

    # Called while the link follows a command or waits (the total station's feed).
    pump: Callable[[], None] | None

    def lost(self) -> bool:
        """Whether the vehicle has stopped answering."""
        ...

    def estop(self) -> LinkStatus | None:
        """E-stop; the status at the moment the vehicle took it, when known."""
        ...

    def reset(self) -> str | None:
        """Reset a latched stop; the reason when refused."""
        ...

    def observe(self, observer: SampleObserver) -> None:
        """Call ``observer`` with every step's sample the link sees (the recorder)."""
        ...

    def close(self) -> None: ...


@dataclass
class InProcessLink:
    """The controller core and a simulated vehicle in this process, on a simulated clock."""

    controller: Controller
    vehicle: PhysicalVehicle
    runtime: Runtime = field(init=False)
    observers: list[Callable[[float, Status], None]] = field(default_factory=list)
    sample_observers: list[SampleObserver] = field(default_factory=list)
    max_command_s: float = MAX_COMMAND_S
    realtime: bool = False  # pace the simulated clock to the wall clock
    # The simulated vehicle lives in the run's process; a resumed run restores it from
    # the checkpoint, session and all, as a vehicle that stood still in between.
    identity: VehicleIdentity = VehicleIdentity("simulated", "in-process")
    # Called every control period (the total station's feed, mission/instruments/feed.py).
    pump: Callable[[], None] | None = None

    def __post_init__(self) -> None:
        self._wall0: float | None = None
        # The truth the last step's readings saw (kept while anyone observes the steps).
        self.step_truth: Pose = self.vehicle.truth
        self.runtime = Runtime(
            self.controller,
            self.vehicle,
            clock=SimClock(),
            advance=self.vehicle.advance,
            periods=self.vehicle.periods(),
        )
        self.runtime.tick()  # power-up: one reading before the first command

    @property
    def holds_line(self) -> bool:
        return self.controller.params.improved.holds_line

    @property
    def capabilities(self) -> Capabilities:
        return Capabilities.of(self.controller.params)

    @staticmethod
    def simulated(seed: int, *, profile_seed: int | None = None) -> InProcessLink:
        """A fresh simulated vehicle of the 'paper' profile, seeded."""
        from vehicle.sim.experiments import child_seed
        from vehicle.sim.profile import paper_profile

        root = np.random.SeedSequence(seed if profile_seed is None else profile_seed)
        unit = paper_profile().sample_unit(np.random.default_rng(child_seed(root, 0)))
        run_rng = np.random.default_rng(child_seed(np.random.SeedSequence(seed), 1))
        return InProcessLink(Controller(), PhysicalVehicle(unit, run_rng))

    @property
    def time_s(self) -> float:
        return self.runtime.time_s

    def _tick(self) -> Status:
        if self.observers or self.sample_observers:
            # The truth as the step's readings saw it: the tick's physics then advances
            # the vehicle by a period, and observers compare the estimate with this.
            self.step_truth = self.vehicle.truth
        self.runtime.tick()
        if self.realtime:
            import time

            if self._wall0 is None:
                self._wall0 = time.monotonic() - self.time_s
            delay = self._wall0 + self.time_s - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        status = self.runtime.status
        assert status is not None
        for observer in self.observers:
            observer(self.time_s, status)
        if self.sample_observers:
            sample = self._sample(status)
            for sample_observer in self.sample_observers:
                sample_observer(sample)
        if self.pump is not None:
            self.pump()
        return status

    def _sample(self, status: Status) -> StepSample:
        # The hot path of a recorded run: one named tuple per step.
        truth = self.step_truth
        out = self.runtime.outputs
        pose = status.pose
        return StepSample(
            self.time_s,
            pose.x_m,
            pose.y_m,
            pose.heading_rad,
            truth.x_m,
            truth.y_m,
            truth.heading_rad,
            status.left_order_mps,
            status.right_order_mps,
            status.left_speed_mps,
            status.right_speed_mps,
            out.left_volts,
            out.right_volts,
            status.gyro_rate_radps,
            status.gyro_bias_radps,
            math.nan if status.covariance is None else status.covariance.radius95_m,
        )

    def observe(self, observer: SampleObserver) -> None:
        self.sample_observers.append(observer)

    def _drain(self) -> list[Event]:
        events: list[Event] = []
        while not self.runtime.outbox.empty():
            events.extend(self.runtime.outbox.get().events)
        return events

    def status(self) -> LinkStatus:
        status = self.runtime.status
        assert status is not None
        return VehicleStatus.of(status, self.time_s, self.vehicle.truth, self.vehicle.contact)

    def execute(
        self,
        command: Command,
        *,
        progress: Progress | None = None,
        should_stop: Callable[[], bool] | None = None,
    ) -> Outcome:
        return follow(
            self,
            command,
            progress=progress,
            should_stop=should_stop,
            max_command_s=self.max_command_s,
        )

    def _submit(self, command: Command) -> str | None:
        self._drain()
        ticket = self.runtime.submit(command)
        self._tick()
        return ticket.refused

    def send(self, command: Command) -> str | None:
        """Submit without following (a fix); the controller takes it at the next period,
        and a refusal comes as its event."""
        self.runtime.submit(command)
        return None

    def vehicle_time_now(self) -> float:
        return self.time_s

    def _events(self, command: Command) -> list[LinkEvent]:
        events = [LinkEvent(e.kind, e.detail, e.command == command) for e in self._drain()]
        if not events:
            self._tick()
        return events

    def _request_stop(self) -> None:
        status = self.runtime.status
        if status is not None and status.state is State.MOVING:
            self.runtime.submit(Stop())

    def lost(self) -> bool:
        return False

    def _settled(self) -> LinkStatus:
        return self.status()

    def wait(self, seconds: float) -> LinkStatus:
        end = self.time_s + seconds
        while self.time_s < end:
            self._tick()
        return self.status()

    def estop(self) -> LinkStatus | None:
        self.runtime.submit(EStop())
        self._tick()
        return self.status()

    def reset(self) -> str | None:
        self._tick()  # the controller judges a reset by its latest reading of the circuit
        ticket = self.runtime.submit(Reset())
        self._tick()
        return ticket.refused

    def close(self) -> None:
        pass


def tracks_still(status: LinkStatus) -> bool:
    """The vehicle idle and both tracks at zero speed."""
    return (
        status.state is State.IDLE
        and status.left_speed_mps == 0.0
        and status.right_speed_mps == 0.0
    )


def at_rest(status: LinkStatus) -> bool:
    """Legs confirmed down and the tracks still: the robot may work."""
    return status.legs is LegPosition.DOWN and tracks_still(status)
