"""A landmark check: the robot sights landmarks, the vehicle fuses what it measured.

The plan's checks (``check:`` items) and the ones the integrity watch asks for on
its own (mission/execution/integrity.py) are the same act, logged the same way.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from mission.files.records import Event, Log
from mission.links.vehicle_link import Outcome, VehicleLink
from mission.plan.model import Landmark
from mission.robot.link import RobotLink, SightingFailed
from vehicle.commands import Fix

__all__ = ["landmark_check"]


def landmark_check(
    link: VehicleLink,
    robot: RobotLink,
    landmarks: Sequence[Landmark],
    what: str,
    log: Log,
    event: Event = Event.CHECK,
) -> Outcome:
    """Sight ``landmarks`` from where the vehicle stands and fuse the measurements;
    ``failed`` (the robot's) when it cannot measure, ``fault`` when the vehicle
    refuses the fix. ``event`` names the log record."""
    status = link.status()
    try:
        measurements = robot.sight(landmarks, status)
    except SightingFailed as exc:
        return Outcome("failed", f"{what}: the robot could not measure: {exc}", status, robot=True)
    outcome = link.execute(Fix(tuple(measurements)))
    after = link.status()
    if outcome.kind == "refused":
        return Outcome("fault", f"{what}: the vehicle refused the fix: {outcome.detail}", after)
    used = max(0, len(measurements) - outcome.rejected)
    if outcome.kind == "done" and outcome.rejected and 2 * used <= len(measurements):
        # Most sightings were refused by the filter's gate: the estimate and the site
        # disagree, and which is right cannot be told (one wrong landmark among good
        # ones is left out; a majority is not). Driving on would be driving from a
        # pose nobody knows.
        log(event, landmarks=[lm.id for lm in landmarks], detail=outcome.detail, used=used)
        return Outcome(
            "integrity",
            f"{what}: {outcome.rejected} of the {len(measurements)} measurements "
            "disagreed with the estimate beyond the filter's gate: the vehicle is not "
            "where it believes it is, or a landmark is not where the plan puts it",
            after,
        )
    log(
        event,
        landmarks=[lm.id for lm in landmarks],
        before=[round(status.x_m, 4), round(status.y_m, 4)],
        after=[round(after.x_m, 4), round(after.y_m, 4)],
        moved_mm=round(1000 * math.hypot(after.x_m - status.x_m, after.y_m - status.y_m), 1),
        used=used,
        detail=outcome.detail,
    )
    return outcome
