"""A station's work, and the interlock between the robot and the vehicle.

The robot is told to work only while the vehicle's legs are confirmed down and its
tracks at rest (the robot keeps its own half: it stops when told otherwise); the
vehicle moves, its legs included, only once the robot reports its arm stowed. A
robot that fails, does not finish within its time, or stops answering ends the
station as failed; the run can then be resumed at the work (docs/running.md).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

from mission.files.records import Event, Log, StationResult
from mission.links.vehicle_link import LinkStatus, Outcome, VehicleLink, at_rest
from mission.robot.link import RobotLink, WorkOrder
from vehicle.status import State

if TYPE_CHECKING:
    from mission.plan.model import StationItem as Station

__all__ = ["STOW_WAIT_S", "StationWork", "robot_holds"]

STOW_WAIT_S = 60.0  # vehicle seconds to wait for the arm to be reported stowed


def robot_holds(
    link: VehicleLink, robot: RobotLink, log: Log, should_stop: Callable[[], bool]
) -> Outcome | None:
    """Before the vehicle moves: wait for the arm to be reported stowed; the outcome
    that ends the step when it is not (None: the vehicle may move)."""
    waited_from = link.status().time_s
    logged = False
    while True:
        status = link.status()
        stowed = robot.stowed(status)
        if stowed:
            if logged:
                log(Event.ROBOT_STOWED)
            return None
        if stowed is None:
            log(Event.ROBOT_SILENT, reason=robot.reason or "no answer")
            return Outcome(
                "failed",
                "the robot does not answer, so its arm is not known to be stowed: the vehicle "
                "does not move",
                status,
                robot=True,
            )
        if not logged:
            log(Event.ROBOT_NOT_STOWED)
            logged = True
        if status.time_s - waited_from > STOW_WAIT_S:
            return Outcome(
                "failed",
                f"the robot has not reported its arm stowed within {STOW_WAIT_S:.0f} s: the "
                "vehicle does not move until it is",
                status,
                robot=True,
            )
        if should_stop():
            return Outcome("stopped", "stopped by the operator, the arm not stowed", status)
        link.wait(0.5)


@dataclass
class StationWork:
    """The robot's work at one station (the executor's ``WorkStep``)."""

    link: VehicleLink
    robot: RobotLink
    log: Log
    should_stop: Callable[[], bool]
    timeout_s: float
    skip_failed: bool
    measure: Callable[[LinkStatus], None]

    def run(self, station: Station, result: StationResult) -> Outcome:
        status = self.link.status()
        if not at_rest(status):
            return Outcome(
                "fault",
                f"station {station.id}: legs are {status.legs.value} and the vehicle "
                f"{status.state.value}: the robot may work only with the legs down and the "
                "tracks at rest",
                status,
            )
        if self.robot.finished(station.id):
            # Resumed after a kill during work that the robot had in fact completed.
            self.log(Event.WORK_ALREADY_DONE, station=station.id)
            result.work = "done"
            self.measure(status)
            return Outcome("done", "already done", status)
        cov = status.covariance
        order = WorkOrder(
            station.id,
            station.work,
            station.duration_s,
            status.x_m,
            status.y_m,
            status.heading_rad,
            None if cov is None else cov.radius95_m,
        )
        self.robot.start(order, status)
        self.log(Event.WORK_START, station=station.id, work=station.work)
        self.measure(status)
        return self._follow(station, result, status.time_s)

    def _follow(self, station: Station, result: StationResult, started: float) -> Outcome:
        while True:
            status = self.link.status()
            state = self.robot.poll(status)
            if state == "done":
                result.work = "done"
                result.time_s = status.time_s - started
                self.log(Event.WORK_DONE, station=station.id)
                return Outcome("done", "work done", status)
            if state == "failed" or status.time_s - started > self.timeout_s:
                why = (
                    self.robot.reason or "robot reported a failure"
                    if state == "failed"
                    else f"robot did not finish within {self.timeout_s:.0f} s"
                )
                return self._failed(station, result, why, status.time_s - started)
            if self.should_stop():
                result.work = "interrupted"
                result.time_s = status.time_s - started
                return Outcome("stopped", "stopped by the operator during work", status)
            status = self.link.wait(min(1.0, max(0.05, station.duration_s / 20)))
            if self.link.lost():
                # The vehicle's time stands still without it: the robot's clock too.
                return Outcome("link_lost", "the vehicle stopped answering during work", status)
            if status.state in (State.ESTOPPED, State.FAULT):
                return Outcome(
                    "estop" if status.state is State.ESTOPPED else "fault",
                    f"vehicle {status.state.value} during work",
                    status,
                )

    def _failed(self, station: Station, result: StationResult, why: str, took_s: float) -> Outcome:
        self.log(Event.WORK_FAILED, station=station.id, reason=why)
        result.time_s = took_s
        result.work = "failed"
        status = self.link.status()
        if self.skip_failed:
            return Outcome("done", why, status)
        return Outcome("failed", f"station {station.id}: {why}", status, robot=True)
