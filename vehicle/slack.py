"""Software slack take-up: wheel travel inside the tracks' backlash is not vehicle motion.

The paper took the slack up by hand before its measurements, because wheel travel
that only crosses the gap between wheel and track moves the encoder but not the
vehicle. Given the slack ``s`` (calibrated), each track's place in its gap ``g`` in
[0, s] is tracked from the encoder: a wheel step ``Δ`` moves it to
``g' = clip(g + Δ, 0, s)``, and only ``Δ - (g' - g)`` moved the track on the
floor. Where the gap stands at power-up is unknown: it starts in the middle.
"""

from __future__ import annotations

from dataclasses import dataclass

from vehicle.motion import TrackOrders
from vehicle.params import ImprovedParams

__all__ = ["SlackModel", "SlackTakeUp", "TakeUpStep"]


class SlackModel:
    """One track's backlash, as the estimator sees it."""

    def __init__(self, slack_m: float) -> None:
        self._slack_m = max(0.0, slack_m)
        self._gap_m = self._slack_m / 2.0

    def engage(self, direction: float) -> None:
        """The track has just been seen to bite in ``direction`` (+1 forward, -1 back)."""
        self._gap_m = self._slack_m if direction > 0 else 0.0

    def step(self, wheel_m: float) -> float:
        """The distance the track moved on the floor for a wheel step of ``wheel_m``."""
        if self._slack_m == 0.0:
            return wheel_m
        gap = min(max(self._gap_m + wheel_m, 0.0), self._slack_m)
        moved = wheel_m - (gap - self._gap_m)
        self._gap_m = gap
        return moved


@dataclass(frozen=True, slots=True)
class TakeUpStep:
    """What one period of the take-up asks of the controller."""

    orders: TrackOrders
    bit: bool  # a track has just bitten: the regulators start over
    finished: bool  # both gaps are known now: the move itself can start


class SlackTakeUp:
    """The improved controller's automatic slack take-up, before the first move.

    Where each track's gap stands is unknown until it has been taken up: creep one
    track at a time until the vehicle pivots on it (the gyro sees the rotation, or the
    wheel has turned twice the slack without one), wait for rest, then mark that gap
    known (its :class:`SlackModel` engaged in the direction of travel). With no slack
    configured the gaps are known from the start and nothing is taken up.
    """

    def __init__(self, params: ImprovedParams, stopped_speed_mps: float, hold_s: float) -> None:
        self._p = params
        self._stopped_speed_mps = stopped_speed_mps
        self._hold_s = hold_s
        self.left = SlackModel(params.slack_m)
        self.right = SlackModel(params.slack_m)
        self._known = params.slack_m <= 0.0
        self._tracks: list[int] = []  # still to take up: 0 left, 1 right
        self._direction = 1.0
        self._settling = False
        self._travel_m = 0.0
        self._pivot_samples = 0
        self.still_s = 0.0  # how long the vehicle has been at rest while settling

    @property
    def known(self) -> bool:
        """Whether both gaps are known (taken up, or no slack configured)."""
        return self._known

    @property
    def active(self) -> bool:
        """Whether a take-up is planned or under way."""
        return bool(self._tracks)

    def plan(self, direction: float) -> bool:
        """Before a move in ``direction`` (+1 forward, -1 back): take the slack up if the
        gaps are unknown. True when a take-up was planned."""
        if self._known:
            return False
        self._tracks = [0, 1]
        self._direction = direction
        self._start_track()
        return True

    def cancel(self) -> None:
        """Stop taking up; an unfinished take-up leaves the gaps unknown (done again later)."""
        self._tracks = []

    def _start_track(self) -> None:
        self._settling = False
        self._travel_m = 0.0
        self._pivot_samples = 0

    def step(self, left_mps: float, right_mps: float, rate_radps: float, dt_s: float) -> TakeUpStep:
        """One period: creep the current track, or wait for rest after it bit."""
        track = self._tracks[0]
        stop = TrackOrders(0.0, 0.0)
        if not self._settling:
            speed = self._direction * self._p.takeup_speed_mps
            creep = TrackOrders(speed, 0.0) if track == 0 else TrackOrders(0.0, speed)
            self._travel_m += abs(left_mps if track == 0 else right_mps) * dt_s
            pivoting = abs(rate_radps) > self._p.takeup_pivot_radps
            self._pivot_samples = self._pivot_samples + 1 if pivoting else 0
            # Two samples of pivoting, or twice the slack turned without one: it bites.
            if self._pivot_samples >= 2 or self._travel_m > 2.0 * self._p.slack_m:
                self._settling = True
                self.still_s = 0.0
                return TakeUpStep(stop, bit=True, finished=False)
            return TakeUpStep(creep, bit=False, finished=False)
        limit = self._stopped_speed_mps
        still = abs(left_mps) < limit and abs(right_mps) < limit
        self.still_s = self.still_s + dt_s if still else 0.0
        if self.still_s < self._hold_s:
            return TakeUpStep(stop, bit=False, finished=False)
        (self.left if track == 0 else self.right).engage(self._direction)
        self._tracks.pop(0)
        self._start_track()
        if not self._tracks:
            self._known = True
        return TakeUpStep(stop, bit=False, finished=self._known)
