"""Position integrity: does the estimate's uncertainty still fit the room the plan has?

While a move runs the true footprint is somewhere within the estimate's 95 %
radius of where the estimate puts it. The room left is how far the footprint swept
from where the estimate stands to the line's end stays from the nearest wall,
obstacle or boundary (for a turn, the plan checker's clearance of the item), and
the move may go on only while the 95 % radius, carried a few metres ahead at the
rate it has grown so far (and with a unit's systematic curvature since the last
fix, which grows with the square of the distance: every accepted fix, a check's or a
total station's, counts it from there), fits in it. When it no longer does the executor
stops the vehicle and asks for a check (the robot sights the landmarks that fix
the position best from where the vehicle stands), or, when no check can be made,
ends the run so that the operator re-localises the vehicle: it does not drive on
in hope. In the manner of the protection levels of aviation's navigation
integrity (the horizontal protection level against its alert limit).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from mission.execution.checks import landmark_check
from mission.execution.moves import command_for
from mission.files.records import Event, Log
from mission.links.vehicle_link import LinkStatus, Outcome, VehicleLink
from mission.plan.check import site_geometry, straight_clearance_m
from mission.plan.compile import LineStep, TurnStep
from mission.plan.landmarks import SightingParams, choose_landmarks
from mission.plan.model import Plan
from mission.robot.link import RobotLink
from vehicle.pose import Pose

__all__ = ["IntegrityKeeper", "IntegrityParams", "IntegrityWatch"]

HEADING_95 = 1.96  # the 95 % quantile of a normal's magnitude


@dataclass(frozen=True, kw_only=True)
class IntegrityParams:
    """How the executor keeps position integrity. Assumptions."""

    # A check must be followed by this much travel before integrity is lost again,
    # else checks cannot keep it (the room is too small for the dead reckoning).
    travel_per_check_m: float = 0.5
    # The radius's growth is measured from this far into a move, over at least as much.
    growth_after_m: float = 0.3
    # How far ahead the radius is carried: room to stop and to check before the next
    # look (a check can be had anywhere there are landmarks in sight).
    horizon_m: float = 3.0
    # A unit's curvature (its tracks' diameters differ) is systematic: its lateral
    # error grows with the square of the distance since the last fix, faster than the
    # covariance's random walk says. 0.2 % of 0.3 m over the 0.8 m track, 1σ (the
    # paper profile's spread), taken at 3σ: the tail of the units, not the mean.
    curvature_sigma_rad_per_m: float = 0.002 / 0.8
    curvature_sigmas: float = 3.0
    # A check that leaves the radius above this share of the room is not enough: the
    # move would trip again at once.
    after_check_share: float = 0.5


@dataclass
class IntegrityWatch:
    """One move, watched (see the module docstring)."""

    clearance_m: float  # the route item's least clearance
    end: Pose  # where the move ends (the plan's pose after it)
    # A line's room from where the estimate stands: how far the footprint swept from
    # there to the line's end stays from everything (None: the item's clearance).
    line_room: Callable[[Pose, Pose], float] | None
    params: IntegrityParams
    half_diagonal_m: float = 0.0  # the footprint's centre to a corner
    reason: str | None = None  # why integrity is lost (set once)

    def __post_init__(self) -> None:
        # x, y where the estimate last had a fix (or the move began), and how many
        # measurements the filter had used then.
        self._origin: tuple[float, float] | None = None
        self._fixes_used = -1
        self._start: tuple[float, float, float] | None = None  # x, y, radius

    def room_m(self, status: LinkStatus) -> float:
        """The clearance left with the estimate where it stands: for a line, swept
        from there to its end; for a turn, the item's."""
        if self.line_room is None:
            return self.clearance_m
        return self.line_room(status.pose, self.end)

    def radius_at_end_m(self, status: LinkStatus) -> float:
        """The 95 % radius carried ``horizon_m`` ahead (or to the move's end), with a
        unit's systematic curvature since the move began or was last checked (inf:
        not known)."""
        if status.covariance is None or not status.pose_known:
            return math.inf
        cov = status.covariance
        # The footprint's corners: the position's 95 % radius, and the heading's 95 %
        # swung out over the half-diagonal.
        radius = cov.radius95_m + self.half_diagonal_m * HEADING_95 * math.sqrt(cov.heading_rad2)
        if self._origin is None or status.fixes_used != self._fixes_used:
            # Every accepted fix (a check, a total station's) anchors the estimate: a
            # unit's systematic curvature, and the radius's growth, count from there.
            self._origin = (status.x_m, status.y_m)
            self._fixes_used = status.fixes_used
            self._start = None
        if self._start is None:
            # The baseline once the move is under way: a reversal's slack steps the
            # radius up in its first centimetres, which is not a rate of growth.
            ox, oy = self._origin
            if math.hypot(status.x_m - ox, status.y_m - oy) >= self.params.growth_after_m:
                self._start = (status.x_m, status.y_m, radius)
            return radius
        x0, y0, r0 = self._start
        travelled = math.hypot(status.x_m - x0, status.y_m - y0)
        if travelled < self.params.growth_after_m:
            return radius
        rate = max(0.0, radius - r0) / travelled
        left = math.hypot(self.end.x_m - status.x_m, self.end.y_m - status.y_m)
        ahead = min(left, self.params.horizon_m)
        ox, oy = self._origin
        since = math.hypot(status.x_m - ox, status.y_m - oy) + ahead
        p = self.params
        curvature = p.curvature_sigmas * p.curvature_sigma_rad_per_m * since * since / 2.0
        return radius + rate * ahead + curvature

    def observe(self, status: LinkStatus) -> None:
        """Judge the move as it stands; sets ``reason`` when integrity is lost."""
        if self.reason is not None:
            return
        radius, room = self.radius_at_end_m(status), self.room_m(status)
        if radius > room:
            self.reason = (
                f"the estimate's 95 % radius would reach {_mm(radius, up=True)} within the "
                f"next {self.params.horizon_m:g} m of the move, more than the {_mm(room)} of "
                "room the plan leaves there"
            )

    def tripped(self) -> bool:
        return self.reason is not None

    def restart(self) -> None:
        """After a check: judge the rest of the move afresh."""
        self.reason = None
        self._origin = None
        self._start = None
        self._fixes_used = -1


def _mm(value_m: float, *, up: bool = False) -> str:
    """Millimetres, rounded down (a room) or up (a radius): never equal when one is over."""
    if math.isinf(value_m):
        return "an unknown distance"
    return f"{(math.ceil if up else math.floor)(1000 * value_m)} mm"


@dataclass
class IntegrityKeeper:
    """Follows a move under watch, asking for checks when integrity is lost."""

    link: VehicleLink
    robot: RobotLink
    plan: Plan
    params: IntegrityParams
    log: Log
    should_stop: Callable[[], bool]

    def __post_init__(self) -> None:
        boundary, things, _ = site_geometry(self.plan)
        self._blockers = [(t.name, t.geometry) for t in things if t.kind.solid]
        vehicle = self.plan.vehicle

        def line_room(start: Pose, end: Pose) -> float:
            return straight_clearance_m(
                boundary, things, start, end, vehicle.length_m, vehicle.width_m
            )

        self._line_room = line_room

    def follow(
        self,
        step: LineStep | TurnStep,
        clearance_m: float,
        hold_line: bool,
        resumed: bool,
        progress: Callable[[LinkStatus], None] | None,
    ) -> Outcome:
        """Carry ``step`` out (what is left of it from where the estimate stands, as
        ``mission.execution.moves.command_for`` sends it), stopping for a check whenever
        integrity is lost; ``integrity`` when no check can restore it."""
        room = self._line_room if isinstance(step, LineStep) else None
        vehicle = self.plan.vehicle
        corner = 0.5 * math.hypot(vehicle.length_m, vehicle.width_m)
        watch = IntegrityWatch(clearance_m, step.pose_after, room, self.params, corner)

        def observe(status: LinkStatus) -> None:
            watch.observe(status)
            if progress is not None:
                progress(status)

        checked_at: LinkStatus | None = None
        while True:
            # Again after a check: what is left of it, from the corrected estimate.
            again = resumed or checked_at is not None
            command = command_for(step, self.link.status(), hold_line=hold_line, resumed=again)
            if command is None:
                return Outcome("done", "nothing left to do", self.link.status())
            watch.observe(self.link.status())
            if not watch.tripped():
                outcome = self.link.execute(
                    command,
                    should_stop=lambda: self.should_stop() or watch.tripped(),
                    progress=observe,
                )
                if outcome.kind != "stopped" or not watch.tripped() or self.should_stop():
                    return outcome
            now = self.link.status()
            self.log(Event.INTEGRITY_LOST, step=step.index, reason=watch.reason)
            short = checked_at is not None and (
                math.hypot(now.x_m - checked_at.x_m, now.y_m - checked_at.y_m)
                < self.params.travel_per_check_m
            )
            why_not = (
                f"the last check did not hold it for {self.params.travel_per_check_m:g} m of travel"
                if short
                else self._check(watch)
            )
            if why_not is not None:
                return Outcome("integrity", f"{watch.reason}; {why_not}", now)
            checked_at = self.link.status()
            watch.restart()

    def _check(self, watch: IntegrityWatch) -> str | None:
        """A check where the vehicle stands; why it could not restore integrity, or None."""
        if not self.link.capabilities.fuses:
            return "this vehicle's controller cannot fuse a check (the paper's)"
        status = self.link.status()
        chosen = choose_landmarks(
            self.plan.site.landmarks,
            status.x_m,
            status.y_m,
            status.heading_rad,
            self._blockers,
            SightingParams(),
        )
        if not chosen:
            return "no landmark of the plan is in the robot's sight here"
        what = f"the check for integrity ({', '.join(lm.id for lm in chosen)})"
        event = Event.INTEGRITY_CHECK
        outcome = landmark_check(self.link, self.robot, chosen, what, self.log, event)
        if outcome.kind != "done":
            return outcome.detail
        after = self.link.status()
        radius = after.covariance.radius95_m if after.covariance else math.inf
        room = watch.room_m(after)
        if radius > self.params.after_check_share * room:
            names = ", ".join(lm.id for lm in chosen)
            return f"the check ({names}) left it ±{_mm(radius)} in {_mm(room)} of room"
        return None
