"""``trackpilot calibrate RUN_DIR...``: estimate a unit's systematic parameters."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Annotated

import typer

from mission.cli.common import out as _out

_UNITS = {
    "left_wheel_diameter_m": ("mm", 1000.0),
    "right_wheel_diameter_m": ("mm", 1000.0),
    "track_distance_m": ("mm", 1000.0),
    "turn_along_ratio": ("", 1.0),
    "turn_cross_ratio": ("", 1.0),
    "right_turn_along_ratio": ("", 1.0),
    "right_turn_cross_ratio": ("", 1.0),
    "gyro_scale": ("", 1.0),
    "gyro_drift_radps_per_s": ("°/s per h", math.degrees(1.0) * 3600.0),
}


def calibrate(
    runs: Annotated[
        list[Path],
        typer.Argument(
            help="Run directories (or odometry .npz files) with measured poses.",
            show_default=False,
        ),
    ],
    output: Annotated[
        Path,
        typer.Option(
            "--output", "-o", help="Write the calibration here (JSON).", show_default=False
        ),
    ],
    start: Annotated[
        Path | None,
        typer.Option(
            help="Start from this calibration instead of the drawing's values.",
            show_default=False,
        ),
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print the report as JSON.")] = False,
) -> None:
    """Estimate the effective wheel diameters, track distance, R_x/R_y of left and right
    turns and the gyro scale from runs with measured poses."""
    from mission.analysis.calibrate import NAMES
    from mission.usecases.calibrate import calibrate_runs

    fit, report = calibrate_runs(runs, output, start)
    logs = report.pop("logs")
    if as_json:
        typer.echo(json.dumps({**report, "output": str(output)}))
        return
    _out.print(
        f"{logs} logs, {fit.measurements} measured poses; position residual RMS "
        f"{fit.rms_before_m * 1000:.1f} mm with the drawing's values -> "
        f"{fit.rms_after_m * 1000:.1f} mm calibrated",
        markup=False,
        highlight=False,
    )
    for name in NAMES:
        unit, factor = _UNITS[name]
        b, a = getattr(fit.before, name) * factor, getattr(fit.calibration, name) * factor
        sigma = fit.sigma[name] * factor
        how = "" if fit.determined[name] else "  (not shown by these runs: kept as drawn)"
        _out.print(
            f"  {name:24s} {b:10.4f} -> {a:10.4f} ± {sigma:.4f} {unit}{how}".rstrip(),
            markup=False,
            highlight=False,
        )
    skid = fit.calibration.expansion_per_mps
    _out.print(
        "  expansion_per_mps        "
        + (
            f"{skid:10.4f} ± {fit.expansion_sigma:.4f} s/m (eq. 11's skid, from "
            f"{fit.expansion_turns} turns; the improved controller's)"
            if skid is not None and fit.expansion_turns
            else "not measured: no turn in these runs"
        ),
        markup=False,
        highlight=False,
    )
    _out.print(
        f"wrote {output}; use it with `trackpilot run PLAN --calibration {output}`",
        markup=False,
        highlight=False,
    )
