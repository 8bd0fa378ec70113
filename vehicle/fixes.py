"""The controller's side of fusion: fixes taken as commands, fused at the next step.

The filter (``vehicle.fusion``) follows the dead reckoning every step and fuses what
was measured, both the fixes the I/O read this period and the ``Fix`` commands
taken since the last step; the estimator then carries the filter's pose (the
paper's recalibration, each step). Every ``Fix`` command ends with one ``DONE``
event saying how many measurements were used and how far the estimate moved.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace

from vehicle.commands import Fix
from vehicle.fusion import Measurement, PoseFilter
from vehicle.params import FusionParams
from vehicle.pose import Pose, PoseCovariance
from vehicle.status import Event, EventKind

__all__ = ["FixFusion"]


class FixFusion:
    """The filter, the measurements waiting for it and the fixes waiting for an answer."""

    def __init__(
        self, params: FusionParams, pose: Pose, *, known: bool = True, fuses: bool = True
    ) -> None:
        """``fuses`` False: the filter follows the dead reckoning for its covariance only."""
        self._params = params
        self._filter = PoseFilter(params, pose, known=known, fuses=fuses)
        self._measurements: list[tuple[Measurement, float]] = []  # with the time taken
        self._fixes: list[Fix] = []
        self.pose_known = known
        # Every measurement offered to the filter, and those its gate refused (for the
        # consistency benchmark: in simulation each refusal is of a correct one).
        self.offered = 0
        self.refused = 0

    @property
    def position_sigma_m(self) -> float:
        return self._filter.position_sigma_m

    @property
    def covariance(self) -> PoseCovariance:
        return self._filter.covariance

    def reset(self, pose: Pose, time_s: float, covariance: PoseCovariance | None = None) -> None:
        """The estimate was set (the operator's start pose): the filter starts there."""
        self._filter.reset(pose, time_s, covariance=covariance)
        self.pose_known = True

    def take(self, fix: Fix, time_s: float) -> None:
        """A fix command, taken at the controller's ``time_s`` (its last step): each
        measurement's age counts from then (docs/protocol.md), so the step that fuses
        it adds the time since."""
        self._measurements.extend((m, time_s) for m in fix.measurements)
        self._fixes.append(fix)

    def step(
        self,
        before: Pose,
        after: Pose,
        dt_s: float,
        read: Sequence[Measurement],
        events: list[Event],
        *,
        curve: bool,
        extra_var: tuple[float, float] = (0.0, 0.0),
    ) -> Pose | None:
        """Follow the step's dead reckoning from ``before`` to ``after`` (headings
        unwrapped; ``curve``: the heading came from the gyro) and fuse what was
        measured; the fused pose, or None when nothing was measured."""
        filt = self._filter
        filt.predict(before, after, dt_s, curve=curve, extra_var=extra_var)
        now_s = filt.time_s
        measured = [
            *read,
            *(
                m if now_s <= taken_at_s else replace(m, age_s=m.age_s + now_s - taken_at_s)
                for m, taken_at_s in self._measurements
            ),
        ]
        if not measured:
            return None
        self._measurements = []
        used = 0
        start = filt.pose
        for result in filt.fuse(measured):
            if result.accepted:
                used += 1
            else:
                events.append(Event(EventKind.FIX_REJECTED, result.detail))
        self.offered += len(measured)
        self.refused += len(measured) - used
        fused = filt.pose
        if used and not self.pose_known:
            # Measurements may tell a vehicle where it stands: once they pin down both
            # its position and its heading.
            cov = filt.covariance
            self.pose_known = (
                filt.position_sigma_m <= self._params.known_sigma_m
                and math.sqrt(cov.heading_rad2) <= self._params.known_sigma_rad
            )
        moved_m = math.hypot(fused.x_m - start.x_m, fused.y_m - start.y_m)
        for fix in self._fixes:
            events.append(
                Event(
                    EventKind.DONE,
                    f"fix: {used} of {len(measured)} measurements used, estimate moved "
                    f"{moved_m * 1000:.1f} mm (±{filt.position_sigma_m * 1000:.1f} mm)",
                    fix,
                )
            )
        self._fixes = []
        return fused
