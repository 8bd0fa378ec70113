"""``trackpilot calibrate``'s job: a unit's systematic parameters fitted to runs with
measured poses, and written where asked."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from mission.analysis.calibrate import CalibrationFit, fit_calibration
from mission.common.errors import Refused, UsageError
from mission.files.odometry_log import load_runs
from vehicle.calibration import CalibrationError, VehicleCalibration
from vehicle.params import ControllerParams

__all__ = ["calibrate_runs"]


def calibrate_runs(
    runs: list[Path], output: Path, start: Path | None = None
) -> tuple[CalibrationFit, dict[str, Any]]:
    """The fit from the runs' odometry logs (from ``start``'s calibration, or the
    drawing's values), saved to ``output``; its report (with the runs and how many)."""
    logs = load_runs(runs)
    try:
        before = (
            VehicleCalibration.load(start)
            if start is not None
            else VehicleCalibration.of(ControllerParams())
        )
    except CalibrationError as exc:
        raise Refused(str(exc)) from None  # the file to start from, not an option's
    fit = fit_calibration(logs, before)
    report = fit.report()
    report["runs"] = [str(r.path) for r in logs]
    report["logs"] = len(logs)
    try:
        fit.calibration.save(output, {"fit": report})
    except OSError as exc:
        raise UsageError(f"cannot write {output}: {exc.strerror or exc}") from None
    return fit, report
