"""What every command shares: the two consoles, the error printer and the exit codes."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import typer

from mission.common.errors import ExitCode, TrackpilotError

if TYPE_CHECKING:
    from rich.console import Console

    from mission.analysis.predict import CalibratedUnit
    from mission.plan import CheckResult, LoadResult, Plan
    from vehicle.calibration import VehicleCalibration

__all__ = [
    "ExitCode",
    "err",
    "fail",
    "load_and_check",
    "out",
    "predict_option",
    "read_calibrated_unit",
    "read_calibration",
    "say",
    "valid_plan",
]


# soft_wrap: rich would otherwise wrap file:line:col lines at 80 columns.
class _Console:
    """A rich console made when first used: importing rich costs more than a command's
    whole ``--help``."""

    def __init__(self, **options: Any) -> None:
        self._options = options
        self._console: Console | None = None

    def __getattr__(self, name: str) -> Any:
        if self._console is None:
            from rich.console import Console

            self._console = Console(**self._options)
        return getattr(self._console, name)


err = cast("Console", _Console(stderr=True, soft_wrap=True))
out = cast("Console", _Console(soft_wrap=True))


def say(message: str) -> None:
    """A line on stderr, as it is (no markup, no highlighting)."""
    err.print(message, markup=False, highlight=False)


def fail(
    message: str, code: int = ExitCode.USAGE, *, details: tuple[str, ...] = ()
) -> TrackpilotError:
    """The error to raise for ``message``: the command line prints ``details``, then
    ``error: message``, and exits with ``code`` (:func:`exit_on_error`)."""
    return TrackpilotError(message, exit_code=ExitCode(code), details=details)


def exit_on_error(error: TrackpilotError) -> typer.Exit:
    """The one place an error becomes what the user sees: ``error: message`` on
    stderr, and the exit code of its kind."""
    for line in error.details:
        say(line)
    say(f"error: {error}")
    return typer.Exit(error.exit_code)


def valid_plan(path: Path, refused: str) -> tuple[Plan, CheckResult]:
    """The plan at ``path``, loaded and checked (``mission.usecases.plans``)."""
    from mission.usecases.plans import checked_plan

    return checked_plan(path, refused)


def predict_option(help_text: str) -> Any:
    """``--predict N``: how many simulated missions a command predicts from (0: none)."""
    return typer.Option("--predict", min=0, max=100_000, help=help_text)


def load_and_check(
    path: Path, *, desk_accuracy: bool = True
) -> tuple[LoadResult, CheckResult | None]:
    """Load and check a plan (``mission.usecases.plans``)."""
    from mission.usecases.plans import load_and_check as load

    return load(path, desk_accuracy=desk_accuracy)


def read_calibration(path: Path | None) -> VehicleCalibration | None:
    """A ``--calibration`` file (CalibrationError, exit 2, saying what is wrong), or None."""
    from mission.execution.vehicles import load_calibration

    return load_calibration(path)


def read_calibrated_unit(path: Path | None) -> CalibratedUnit | None:
    """A ``--calibration`` file with its fit's 1σ, for a prediction of that unit."""
    from mission.analysis.predict import load_calibrated_unit

    return load_calibrated_unit(path)
