"""Getting onto a station that a check or a fix has shown the vehicle to stand beside.

A line holds its planned line (the improved controller's cross-track term), but an
offset found at the end of a leg (a check at the station, a leg too short after a
turn for the cross-track term to take out what the turn left) has no line left to
be taken out on. The paper names this as its future work: "after we have
calibrated the exact position the system should change its moving commands … so
that the vehicle really goes to the right positions".

Before the legs go down, the executor compares the estimate with the station:

- along the station's heading only: one short line takes it out;
- across it: the vehicle backs out along its heading (forward, if it reversed in)
  and drives in again holding the planned line, whose cross-track law closes an
  offset over about a metre. The retrace is swept against the site with the plan's
  clearance, widened by the estimate's uncertainty, before it is driven (the
  plan's own check, made on the spot for a move the plan did not list): the
  longest of a few lengths that keeps clear is taken, none when none does.

After a check the robot sights the same landmarks again, and the comparison is
repeated, a few times at most. Small offsets are left alone: driving a line again
costs its dead reckoning again (millimetres a metre, more on an uncalibrated
unit), so a manoeuvre only pays for offsets larger than that.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import shapely

from mission.execution.moves import MIN_MOVE_M
from mission.files.records import Event, Log
from mission.links.vehicle_link import LinkStatus, Outcome, VehicleLink
from mission.plan.check import Thing, site_geometry, straight_clearance_m
from mission.plan.compile import CheckStep, LegsDownStep, LineStep, Step
from mission.plan.model import Plan
from vehicle import Line
from vehicle.legs import LegPosition
from vehicle.pose import Pose

__all__ = ["ApproachParams", "StationApproach", "approach_sign"]


@dataclass(frozen=True, kw_only=True)
class ApproachParams:
    """How hard the executor tries to stand on a station. Assumptions."""

    # An estimated placement within this share of the plan's tolerance is left as it
    # is (see the module docstring).
    within_share: float = 0.2
    # ...and never more than this: what a total station's millimetres can deliver.
    within_max_m: float = 0.008
    attempts: int = 3  # manoeuvres at most, then the station is taken as it stands
    max_retrace_m: float = 1.5  # the cross-track law closes an offset over ~1 m


def approach_sign(steps: list[Step], index: int) -> float:
    """+1 when the vehicle came into the station at step ``index`` forwards (a forward
    line or a turn), -1 when it reversed into it."""
    for step in reversed(steps[:index]):
        if isinstance(step, LineStep):
            return math.copysign(1.0, step.line.distance_m)
        if not isinstance(step, CheckStep):
            break
    return 1.0


def retrace_m(
    site: tuple[shapely.Polygon | None, list[Thing]],
    plan: Plan,
    status: LinkStatus,
    sign: float,
    params: ApproachParams,
) -> float:
    """The longest retrace (of a few tried) whose swept footprint, from where the
    estimate stands give or take its uncertainty, keeps the plan's clearance; 0.0
    when none does."""
    boundary, things = site
    vehicle = plan.vehicle
    margin = vehicle.clearance_m + (status.covariance.radius95_m if status.covariance else 0.0)
    c, s = math.cos(status.heading_rad), math.sin(status.heading_rad)
    for length in (params.max_retrace_m, params.max_retrace_m / 2, params.max_retrace_m / 4):
        back = sign * length
        end = Pose(status.x_m - back * c, status.y_m - back * s, status.heading_rad)
        clear = straight_clearance_m(
            boundary, things, status.pose, end, vehicle.length_m, vehicle.width_m
        )
        if clear >= margin:
            return length
    return 0.0


@dataclass
class StationApproach:
    """One station's approach (see the module docstring), driven through the link."""

    link: VehicleLink
    plan: Plan
    params: ApproachParams
    log: Log
    recheck: Callable[[], Outcome] | None  # the check before the station, again
    should_stop: Callable[[], bool]

    def __post_init__(self) -> None:
        self.site = site_geometry(self.plan)[:2]

    def run(self, step: LegsDownStep, sign: float) -> Outcome:
        """Manoeuvre until the estimate stands on the station (or the attempts are
        spent); the outcome of a move that did not end done, else done."""
        target = step.pose_after
        within_m = min(self.params.within_share * self.plan.tolerance_m, self.params.within_max_m)
        status = self.link.status()
        # Where the drive in aims, across the station's line: a unit's manoeuvre
        # leaves much the same offset each time (its curvature against the
        # cross-track law over one retrace), so what one left is aimed off the next.
        aim_left_m = 0.0
        for attempt in range(1, self.params.attempts + 1):
            if status.legs is not LegPosition.UP:
                break
            along, lateral = _offsets(target, status)
            uncertainty = status.covariance.radius95_m if status.covariance else math.inf
            if math.hypot(along, lateral) <= max(within_m, uncertainty):
                break  # on the station, or not known well enough to do better
            retrace = 0.0
            if abs(lateral) > within_m:
                retrace = retrace_m(self.site, self.plan, status, sign, self.params)
                if not retrace:
                    self.log(Event.APPROACH_BLOCKED, station=step.station.id, **_mm(along, lateral))
                    if abs(along) <= within_m:
                        break  # nothing the vehicle may drive would take it out
            self.log(
                Event.APPROACH,
                station=step.station.id,
                attempt=attempt,
                retrace_m=round(retrace, 3),
                aim_mm=round(1000 * aim_left_m, 1),
                **_mm(along, lateral),
            )
            outcome = self._drive(_beside(target, aim_left_m), sign * retrace)
            if outcome is None and self.recheck is not None:
                outcome = self.recheck()
                outcome = None if outcome.kind == "done" else outcome
            if outcome is not None:
                return outcome
            status = self.link.status()
            if retrace:
                aim_left_m += _offsets(target, status)[1]
        return Outcome("done", "on the station", status)

    def _drive(self, target: Pose, retrace: float) -> Outcome | None:
        """Back out by ``retrace`` (signed: in the direction the vehicle came from) and
        in again to the station, holding the planned line; None when both were done."""
        if retrace:
            outcome = self.link.execute(Line(-retrace, target), should_stop=self.should_stop)
            if outcome.kind != "done":
                return outcome
        along, _ = _offsets(target, self.link.status())
        if abs(along) >= MIN_MOVE_M:
            outcome = self.link.execute(Line(along, target), should_stop=self.should_stop)
            if outcome.kind != "done":
                return outcome
        return None


def _beside(target: Pose, left_m: float) -> Pose:
    """``target`` moved ``left_m`` to its left (across its heading)."""
    c, s = math.cos(target.heading_rad), math.sin(target.heading_rad)
    return Pose(target.x_m - left_m * s, target.y_m + left_m * c, target.heading_rad)


def _offsets(target: Pose, status: LinkStatus) -> tuple[float, float]:
    """The station from the estimate: along its heading, and to its left."""
    c, s = math.cos(target.heading_rad), math.sin(target.heading_rad)
    dx, dy = target.x_m - status.x_m, target.y_m - status.y_m
    return dx * c + dy * s, -dx * s + dy * c


def _mm(along_m: float, lateral_m: float) -> dict[str, Any]:
    return {"along_mm": round(1000 * along_m, 1), "lateral_mm": round(1000 * lateral_m, 1)}
