"""Sensor plausibility: each sensor judged against the rest of the vehicle.

A sensor fault must be flagged, not integrated (reliability.md of the design). Each
check watches for a symptom and reports its :class:`Fault` once the symptom has
persisted for longer than its limit; one good period clears it, so that one odd
reading does not stop a mission but a failed sensor does. The encoders' own checks
(jumps, noise, missing reads) are in ``vehicle.encoder``; these compare sensors with
each other and with the orders.
"""

from __future__ import annotations

from collections import deque
from enum import Enum

from vehicle.kinematics import omega_from_tracks
from vehicle.motion import TrackOrders
from vehicle.params import SensorCheckParams
from vehicle.status import Fault

__all__ = ["SensorCheck", "SensorChecks"]


class SensorCheck(Enum):
    """The persisting symptoms; :attr:`fault` is what each latches."""

    ENCODER_LEFT_STUCK = "left encoder still while its track is driven"
    ENCODER_RIGHT_STUCK = "right encoder still while its track is driven"
    GYRO_AGREES = "gyro against the tracks in a turn"
    GYRO_STILL = "gyro turning while both encoders are still"

    @property
    def fault(self) -> Fault:
        return _FAULTS[self]


_FAULTS = {
    SensorCheck.ENCODER_LEFT_STUCK: Fault.ENCODER_LEFT_STUCK,
    SensorCheck.ENCODER_RIGHT_STUCK: Fault.ENCODER_RIGHT_STUCK,
    SensorCheck.GYRO_AGREES: Fault.GYRO_DISAGREES,
    SensorCheck.GYRO_STILL: Fault.GYRO_DISAGREES,
}


class SensorChecks:
    """The plausibility checks' memory: how long each symptom has lasted, and the
    gyro's recent sample differences. Each check returns the faults it finds."""

    def __init__(self, params: SensorCheckParams, track_distance_m: float) -> None:
        self._p = params
        self._track_distance_m = track_distance_m
        self._held_s: dict[SensorCheck, float] = {}
        self._rate_diffs: deque[float] = deque()
        self._rate_diffs_sq = 0.0  # running sum of the squared differences in the window
        self._last_raw_rate: float | None = None
        self._samples = 0

    def new_command(self) -> None:
        """A new command: the move-related symptoms start over."""
        for check in (
            SensorCheck.ENCODER_LEFT_STUCK,
            SensorCheck.ENCODER_RIGHT_STUCK,
            SensorCheck.GYRO_AGREES,
        ):
            self._held_s.pop(check, None)

    def _persisting(self, check: SensorCheck, bad: bool, dt_s: float, after_s: float) -> bool:
        held = self._held_s.get(check, 0.0) + dt_s if bad else 0.0
        self._held_s[check] = held
        return held > after_s

    def encoders_stuck(
        self, orders: TrackOrders, left_mps: float, right_mps: float, dt_s: float
    ) -> list[Fault]:
        """An encoder that shows nothing while its track is ordered to move is stuck."""
        c = self._p
        left_idle = abs(orders.left_mps) >= c.stuck_order_mps and left_mps == 0.0
        right_idle = abs(orders.right_mps) >= c.stuck_order_mps and right_mps == 0.0
        found = []
        for check, idle in (
            (SensorCheck.ENCODER_LEFT_STUCK, left_idle),
            (SensorCheck.ENCODER_RIGHT_STUCK, right_idle),
        ):
            if self._persisting(check, idle, dt_s, c.stuck_after_s):
                found.append(check.fault)
        return found

    def gyro_agrees(
        self, elapsed_s: float, left_mps: float, right_mps: float, rate_radps: float, dt_s: float
    ) -> list[Fault]:
        """In a turn, once started, the gyro's rate must be the tracks' rate over χ."""
        c = self._p
        if elapsed_s <= c.gyro_check_from_s:
            return []
        track_rate = omega_from_tracks(left_mps, right_mps, self._track_distance_m)
        # Too slow a turn says nothing: that clears the symptom like agreement does.
        bad = abs(track_rate) >= c.gyro_check_min_track_radps and not (
            c.gyro_track_min_ratio <= rate_radps / track_rate <= c.gyro_track_max_ratio
        )
        check = SensorCheck.GYRO_AGREES
        return [check.fault] if self._persisting(check, bad, dt_s, c.gyro_disagree_after_s) else []

    def gyro_still(
        self, left_mps: float, right_mps: float, rate_radps: float, dt_s: float
    ) -> list[Fault]:
        """Both encoders still and the gyro turning: the gyro is wrong."""
        c = self._p
        bad = left_mps == 0.0 and right_mps == 0.0 and abs(rate_radps) > c.gyro_still_limit_radps
        check = SensorCheck.GYRO_STILL
        return [check.fault] if self._persisting(check, bad, dt_s, c.gyro_still_after_s) else []

    def gyro_noise(self, raw_rate_radps: float) -> list[Fault]:
        """The RMS of consecutive differences is √2 times the gyro's white noise."""
        c = self._p
        self._samples += 1
        last = self._last_raw_rate
        self._last_raw_rate = raw_rate_radps
        if last is None:
            return []
        diffs = self._rate_diffs
        d = raw_rate_radps - last
        diffs.append(d)
        self._rate_diffs_sq += d * d
        if len(diffs) > c.gyro_noise_window:
            old = diffs.popleft()
            self._rate_diffs_sq -= old * old
        if len(diffs) < c.gyro_noise_window:
            return []
        mean_sq = max(0.0, self._rate_diffs_sq) / len(diffs)
        found = [Fault.GYRO_NOISY] if mean_sq > 2.0 * c.gyro_noise_limit_radps**2 else []
        # Recompute now and then so that rounding in the running sum cannot accumulate.
        if self._samples % 1024 == 0:
            self._rate_diffs_sq = sum(x * x for x in diffs)
        return found
