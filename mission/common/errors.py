"""The operator side's errors: the one root (``TrackpilotError``, with its exit code) and
the two kinds every package raises for what the user gave it."""

from __future__ import annotations

from vehicle.errors import ExitCode, TrackpilotError

__all__ = ["ExitCode", "Refused", "TrackpilotError", "UsageError"]


class UsageError(TrackpilotError):
    """Options or files that cannot be used as given (exit 2); the message says what to
    give instead."""

    exit_code = ExitCode.USAGE


class Refused(TrackpilotError):
    """What was asked cannot be done now or with this plan (exit 1); nothing moved."""

    exit_code = ExitCode.FAILED
