"""The root of trackpilot's errors, and the exit code each kind of error ends a command with.

Every error a user can act on derives from :class:`TrackpilotError`: its message says
what to change, and its ``exit_code`` is what the command line exits with. The command
line maps them in one place (``mission/cli/common.py``); nothing else picks exit codes.
It lives on the vehicle side because both sides raise such errors and the operator side
imports the vehicle side, never the other way.
"""

from __future__ import annotations

from enum import IntEnum
from typing import ClassVar

__all__ = ["ExitCode", "TrackpilotError"]


class ExitCode(IntEnum):
    """The commands' exit codes (README: Commands)."""

    COMPLETED = 0
    FAILED = 1  # an invalid plan, a refusal, a robot failure without --skip-failed
    USAGE = 2  # options or files that cannot be used as given
    STOPPED = 3  # e-stop or vehicle fault: reset, then --resume
    LINK_LOST = 4
    # The mission completed, but not every station is known to be within tolerance:
    # some are unverified or outside, or failed and skipped (--skip-failed).
    COMPLETED_UNSETTLED = 5
    DISK_FULL = 6  # the run's files could not be written: free space, then --resume
    COLLISION = 7  # the simulated vehicle touched a wall, an obstacle or the boundary
    INTEGRITY = 8  # the uncertainty no longer fit the room, no check restored it
    INTERRUPTED = 130  # Ctrl-C: a controlled stop


class TrackpilotError(Exception):
    """An error whose message tells the user what to change; ``exit_code`` defaults to
    the class's own; ``details`` are lines shown before the message (each error of a
    file at its line, say)."""

    exit_code: ClassVar[ExitCode] = ExitCode.FAILED

    def __init__(
        self,
        message: str = "",
        *,
        exit_code: ExitCode | None = None,
        details: tuple[str, ...] = (),
    ) -> None:
        super().__init__(message)
        self.details = details
        if exit_code is not None:
            # An instance may end its command differently from its kind (a vehicle
            # that cannot be opened is a lost link when it did not answer at all).
            self.exit_code = exit_code  # type: ignore[misc]
