"""What every command shares: the two consoles, the error printer and the exit codes."""

from __future__ import annotations

from enum import IntEnum
from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer
from rich.console import Console

from mission.execution.vehicles import load_calibrated_unit, load_calibration
from mission.plan import CheckResult, LoadResult, Plan, PlanFileError, check_plan, load_plan
from vehicle.calibration import CalibrationError, VehicleCalibration

if TYPE_CHECKING:
    from mission.analysis.predict import CalibratedUnit

__all__ = [
    "ExitCode",
    "err",
    "fail",
    "load_and_check",
    "out",
    "predict_option",
    "read_calibrated_unit",
    "read_calibration",
    "read_secret",
    "say",
    "valid_plan",
]

# soft_wrap: rich would otherwise wrap file:line:col lines at 80 columns.
err = Console(stderr=True, soft_wrap=True)
out = Console(soft_wrap=True)


class ExitCode(IntEnum):
    """The commands' exit codes (README: Commands)."""

    COMPLETED = 0
    FAILED = 1  # an invalid plan, a robot failure without --skip-failed
    USAGE = 2
    STOPPED = 3  # e-stop or vehicle fault: reset, then --resume
    LINK_LOST = 4
    # The mission completed, but not every station is known to be within tolerance:
    # some are unverified or outside, or failed and skipped (--skip-failed).
    COMPLETED_UNSETTLED = 5
    DISK_FULL = 6  # the run's files could not be written: free space, then --resume
    COLLISION = 7  # the simulated vehicle touched a wall, an obstacle or the boundary
    INTEGRITY = 8  # the uncertainty no longer fit the room, no check restored it
    INTERRUPTED = 130  # Ctrl-C: a controlled stop


def read_secret(path: Path | None) -> bytes | None:
    """A shared secret from its file (16 characters at least), or exit 2 saying why."""
    if path is None:
        return None
    try:
        data = path.read_bytes().strip()
    except OSError as exc:
        raise fail(f"cannot read the secret file {path}: {exc.strerror or exc}") from None
    if len(data) < 16:
        raise fail(f"the secret in {path} is too short: use at least 16 characters")
    return data


def say(message: str) -> None:
    """A line on stderr, as it is (no markup, no highlighting)."""
    err.print(message, markup=False, highlight=False)


def fail(message: str, code: int = ExitCode.USAGE) -> typer.Exit:
    """Print ``error: message`` on stderr; the exit to raise."""
    say(f"error: {message}")
    return typer.Exit(code)


def valid_plan(path: Path, refused: str) -> tuple[Plan, CheckResult]:
    """The plan at ``path``, loaded and checked; when it is not valid, its errors as
    ``path:line:col: error: ...``, then ``error: <path> <refused>``, and exit 1."""
    loaded, checked = load_and_check(path)
    if checked is None or not checked.valid or loaded.plan is None:
        for f in checked.findings if checked is not None else loaded.findings:
            if f.severity == "error":
                say(f.format(str(path)))
        raise fail(f"{path} {refused}", ExitCode.FAILED)
    return loaded.plan, checked


def predict_option(help_text: str) -> Any:
    """``--predict N``: how many simulated missions a command predicts from (0: none)."""
    return typer.Option("--predict", min=0, max=100_000, help=help_text)


def load_and_check(
    path: Path, *, desk_accuracy: bool = True
) -> tuple[LoadResult, CheckResult | None]:
    """Load and check a plan; a file that cannot be read exits 2 with one line."""
    try:
        loaded = load_plan(path)
    except PlanFileError as exc:
        raise fail(str(exc)) from None
    if loaded.plan is None:
        return loaded, None
    return loaded, check_plan(loaded.plan, desk_accuracy=desk_accuracy)


def read_calibration(path: Path | None) -> VehicleCalibration | None:
    """A ``--calibration`` file, or exit 2 saying what is wrong with it."""
    try:
        return load_calibration(path)
    except CalibrationError as exc:
        raise fail(str(exc)) from None


def read_calibrated_unit(path: Path | None) -> CalibratedUnit | None:
    """A ``--calibration`` file with its fit's 1σ, or exit 2 saying what is wrong."""
    try:
        return load_calibrated_unit(path)
    except CalibrationError as exc:
        raise fail(str(exc)) from None
