"""The closed loop on a simulated clock: read, step, write, advance; as fast as the CPU allows.

This is the in-process form of the paper's clock and navigator tasks, for tests,
the demo and the simulator's experiments. Periods come from an injected sequence
(constant, or jittered by a seeded generator), so runs are deterministic.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from typing import Protocol

from vehicle.commands import Command
from vehicle.controller import Controller
from vehicle.io import Outputs, Readings
from vehicle.pose import Pose
from vehicle.status import Event, EventKind, State, Status

__all__ = ["LoopResult", "SimulatedVehicle", "StepObserver", "run_commands"]


class SimulatedVehicle(Protocol):
    """A simulated vehicle: ``VehicleIO`` plus time and the truth."""

    def read(self) -> Readings: ...

    def write(self, outputs: Outputs) -> None: ...

    def read_estop(self) -> bool: ...

    def advance(self, dt_s: float) -> None:
        """Integrate the physics over ``dt_s`` with the outputs last written."""
        ...

    @property
    def truth(self) -> Pose: ...


StepObserver = Callable[[float, Readings, Status, Outputs], None]


@dataclass
class LoopResult:
    """What a closed-loop run did."""

    time_s: float
    steps: int
    events: list[Event] = field(default_factory=list)
    status: Status | None = None
    completed: bool = False  # every command ended DONE
    reason: str = ""


def constant_periods(period_s: float) -> Iterator[float]:
    """An endless sequence of equal periods."""
    while True:
        yield period_s


def run_commands(
    controller: Controller,
    vehicle: SimulatedVehicle,
    commands: Iterable[Command],
    *,
    periods: Iterator[float] | None = None,
    timeout_s: float = 600.0,
    observer: StepObserver | None = None,
    start_time_s: float = 0.0,
) -> LoopResult:
    """Run ``commands`` one after the other until each is done, or something stops the run.

    The first period is the nominal one. Stops early (``completed`` False) when the
    controller latches an e-stop or a fault, or when a command takes longer than
    ``timeout_s``.
    """
    periods = (
        periods if periods is not None else constant_periods(controller.params.nominal_period_s)
    )
    result = LoopResult(time_s=start_time_s, steps=0)
    dt_s = controller.params.nominal_period_s
    if controller.steps == 0:
        # Power-up: the controller needs one reading of the switches before a command.
        first = controller.step(vehicle.read(), dt_s)
        vehicle.write(first.outputs)
        result.events.extend(first.events)
        result.status = first.status
        vehicle.advance(dt_s)
        result.time_s += dt_s
    for command in commands:
        controller.submit(command)
        started_s = result.time_s
        done = False
        while not done:
            readings = vehicle.read()
            step = controller.step(readings, dt_s)
            vehicle.write(step.outputs)
            if observer is not None:
                observer(result.time_s, readings, step.status, step.outputs)
            result.events.extend(step.events)
            result.status = step.status
            result.steps += 1
            if any(e.kind is EventKind.DONE and e.command == command for e in step.events):
                done = True
            elif step.status.state in (State.ESTOPPED, State.FAULT):
                result.reason = (
                    "; ".join(
                        e.detail
                        for e in step.events
                        if e.kind in (EventKind.ESTOP, EventKind.FAULT)
                    )
                    or step.status.state.value
                )
                return result
            elif result.time_s - started_s > timeout_s:
                result.reason = f"timed out after {timeout_s:.0f} s"
                return result
            dt_s = next(periods)
            if not (math.isfinite(dt_s) and dt_s > 0.0):
                raise ValueError(f"simulated period must be positive, got {dt_s}")
            vehicle.advance(dt_s)
            result.time_s += dt_s
    result.completed = True
    return result
