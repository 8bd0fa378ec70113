"""Software slack take-up: wheel travel inside the tracks' backlash is not vehicle motion.

The paper took the slack up by hand before its measurements, because wheel travel
that only crosses the gap between wheel and track moves the encoder but not the
vehicle. Given the slack ``s`` (calibrated), each track's place in its gap ``g`` in
[0, s] is tracked from the encoder: a wheel step ``Δ`` moves it to
``g' = clip(g + Δ, 0, s)``, and only ``Δ - (g' - g)`` moved the track on the
floor. Where the gap stands at power-up is unknown: it starts in the middle.
"""

from __future__ import annotations

__all__ = ["SlackModel"]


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
