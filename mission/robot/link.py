"""The robot link: "work at this station", then done, failed or a timeout.

A real robot's driver implements :class:`RobotLink`; :class:`SimulatedRobot` takes
each station's duration in the vehicle's (simulated) time and can be told to fail.
It keeps a journal, as a robot controller knows which jobs it finished, so that a
resumed mission neither repeats nor skips a station.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Literal, Protocol

import numpy as np

from mission.files.rundir import append_record, robot_done
from mission.plan.landmarks import SightingParams, sightings
from mission.plan.model import Landmark
from vehicle.errors import ExitCode, TrackpilotError
from vehicle.fusion import Measurement

if TYPE_CHECKING:
    from mission.links.vehicle_link import LinkStatus

__all__ = ["RobotLink", "SightingFailed", "SimulatedRobot", "WorkOrder", "WorkState"]

WorkState = Literal["working", "done", "failed"]


@dataclass(frozen=True, slots=True)
class WorkOrder:
    """What the robot is told at a station."""

    station_id: str
    work: str
    duration_s: float
    x_m: float  # the vehicle's estimated pose
    y_m: float
    heading_rad: float
    uncertainty_m: float | None = None  # its 95 % radius, when known


class RobotLink(Protocol):
    """The robot, as the executor sees it."""

    reason: str  # why the last work failed, in the robot's words

    def start(self, order: WorkOrder, status: LinkStatus) -> None:
        """Tell the robot to work (the legs are confirmed down, the tracks at rest)."""
        ...

    def poll(self, status: LinkStatus) -> WorkState:
        """How the current work stands; the robot is told the vehicle's state."""
        ...

    def finished(self, station_id: str) -> bool:
        """True when the robot has already completed the work at ``station_id``."""
        ...

    def stowed(self, status: LinkStatus) -> bool | None:
        """Whether the arm is stowed, so the vehicle may move (None: no answer)."""
        ...

    def close(self) -> None: ...

    def sight(self, landmarks: Sequence[Landmark], status: LinkStatus) -> tuple[Measurement, ...]:
        """Measure ``landmarks`` from where the vehicle stands; :class:`SightingFailed`
        saying why when it cannot."""
        ...


class SightingFailed(TrackpilotError):
    """The robot could not measure a landmark; the message says which and why."""

    exit_code = ExitCode.FAILED


class SimulatedRobot:
    """Works for the station's duration in vehicle time; fails where it is told to."""

    def __init__(
        self,
        journal: Path | None = None,
        fail: frozenset[str] = frozenset(),
        rng: np.random.Generator | None = None,
        sighting: SightingParams | None = None,
    ) -> None:
        self._journal = journal
        self._fail = fail
        self._rng = rng if rng is not None else np.random.default_rng(0)
        self._sighting = sighting or SightingParams()
        self._order: WorkOrder | None = None
        self._started_s = 0.0
        self.reason = ""
        self._done: set[str] = set()
        if journal is not None:
            self._done = robot_done(journal)  # resume_run has checked it

    def _write(self, record: dict[str, object]) -> None:
        if self._journal is None:
            return
        append_record(self._journal, record)

    def start(self, order: WorkOrder, status: LinkStatus) -> None:
        self._order = order
        self._started_s = status.time_s
        self.reason = ""
        self._write({"event": "start", "station": order.station_id, "work": order.work})

    def poll(self, status: LinkStatus) -> WorkState:
        order = self._order
        now_s = status.time_s
        if order is None:
            self.reason = "the robot has no work"
            return "failed"
        if order.station_id in self._fail and now_s - self._started_s >= order.duration_s / 2:
            self._write({"event": "failed", "station": order.station_id})
            self._order = None
            self.reason = "robot reported a failure"
            return "failed"
        if now_s - self._started_s >= order.duration_s:
            self._done.add(order.station_id)
            self._write({"event": "done", "station": order.station_id})
            self._order = None
            return "done"
        return "working"

    def finished(self, station_id: str) -> bool:
        return station_id in self._done

    def stowed(self, status: LinkStatus) -> bool | None:
        return self._order is None  # the simulated arm stows as its work ends

    def close(self) -> None:
        pass

    def sight(self, landmarks: Sequence[Landmark], status: LinkStatus) -> tuple[Measurement, ...]:
        """Millimetre sightings from the simulated vehicle's true pose."""
        truth = status.truth
        if truth is None:
            raise SightingFailed(
                "the simulated robot measures from the simulated vehicle's true pose, and "
                "this vehicle reports none (a real vehicle needs a real robot's sightings)"
            )
        return sightings(
            landmarks, truth.x_m, truth.y_m, truth.heading_rad, self._rng, self._sighting
        )
