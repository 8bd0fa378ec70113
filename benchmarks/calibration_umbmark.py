"""Does calibration remove the systematic error? UMBmark and Fig. 3, before and after (not a test).

For each unit: the calibration laps (``trackpilot sim umbmark --side 10 --out``, one
noise seed; each lap measured at its four corners as a surveyor would, 2 mm per
axis, no heading; ``--exact`` for the exact pose after every move) are calibrated
(``trackpilot calibrate``); then the 4 m UMBmark is
driven with other noise, ``--laps`` each way, with the drawing's parameters, with
the calibration, and with the unit's true diameters, gyro scale and drift (what a
perfect calibration would leave on the same noise: the evaluation's floor).
E_max,syst is the larger distance of the two centroids of the return errors
(Borenstein & Feng). Five laps each way, as in the original, cannot resolve a few
millimetres on this vehicle: one lap's random error is about 35 mm, so the centroid
of N laps carries 35/√N mm of noise (400 laps: under 2 mm). Then the paper's Fig. 3
move (1.5 m line, 90° turn, slack present) with the improved controller,
``--fig3-runs`` times on the unit, without and with the calibration. Units run in
parallel (``--jobs``). Prints JSON; the goals (issue 8): the UMBmark ratio at least
10, Fig. 3's p95 at most 25 mm.

    python benchmarks/calibration_umbmark.py [--units 7 8 9] [--laps 400]
        [--calibration-laps 200] [--fig3-runs 100] [--controller paper|improved]
        [--jobs 2]
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path

from mission.analysis.calibrate import fit_calibration
from mission.execution.vehicles import controller_params
from mission.files.odometry_log import LapLogs, SurveyParams, load_runs
from vehicle.calibration import VehicleCalibration, apply_calibration
from vehicle.params import ControllerParams
from vehicle.sim.experiments import paper_table, seeded_unit, umbmark


def calibrate_unit(
    unit: int, laps: int, tmp: Path, params: ControllerParams, survey: SurveyParams | None
) -> VehicleCalibration:
    lap_logs = LapLogs(params, survey, seed=1)
    umbmark(
        seed=1,
        unit_seed=unit,
        side_m=10.0,
        laps=laps,
        hooks=lap_logs.hooks,
        controller_params=params,
    )
    paths = []
    for k, log in lap_logs.logs.items():
        path = tmp / f"u{unit}-lap{k}.npz"
        log.write(path)
        paths.append(path)
    fit = fit_calibration(load_runs(paths), VehicleCalibration.of(params))
    return fit.calibration


def true_parameters(unit: int, params: ControllerParams) -> VehicleCalibration:
    """The simulated unit's own diameters, gyro scale and drift (the turn's ratios as
    drawn): a calibration without error, to show the evaluation's floor."""
    profile, _ = seeded_unit(unit)  # the unit umbmark(unit_seed=unit) drives
    return replace(
        VehicleCalibration.of(params),
        left_wheel_diameter_m=profile.left_effective_diameter_m,
        right_wheel_diameter_m=profile.right_effective_diameter_m,
        gyro_scale=1.0 + profile.gyro_scale_error,
        gyro_drift_radps_per_s=profile.gyro_drift_radps_per_s,
    )


def unit_row(unit: int, args: argparse.Namespace) -> dict[str, float]:
    began = time.perf_counter()
    base = controller_params(args.controller)
    with tempfile.TemporaryDirectory() as tmp:
        survey = None if args.exact else SurveyParams(sigma_m=args.survey_mm / 1000.0)
        cal = calibrate_unit(unit, args.calibration_laps, Path(tmp), base, survey)
    e_max = {}
    for name, params in (
        ("before", base),
        ("after", apply_calibration(base, cal)),
        ("true_params", apply_calibration(base, true_parameters(unit, base))),
    ):
        result = umbmark(seed=2, unit_seed=unit, laps=args.laps, controller_params=params)
        e_max[name] = result.e_max_syst_m
    fig3 = {}
    for name, params in (
        ("before", controller_params("improved")),
        ("after", controller_params("improved", cal)),
    ):
        (present,) = [
            s
            for s in paper_table(
                runs=args.fig3_runs,
                seed=3,
                controller_params=params,
                experiments=("fig3",),
                unit_seed=unit,
            )
            if s.slack == "present"
        ]
        fig3[name] = round(present.position_error_p95_m * 1000, 1)
    return {
        "unit": unit,
        "e_max_syst_before_mm": round(e_max["before"] * 1000, 1),
        "e_max_syst_after_mm": round(e_max["after"] * 1000, 1),
        "e_max_syst_true_params_mm": round(e_max["true_params"] * 1000, 1),
        "ratio": round(e_max["before"] / e_max["after"], 1),
        "fig3_present_p95_before_mm": fig3["before"],
        "fig3_present_p95_after_mm": fig3["after"],
        "seconds": round(time.perf_counter() - began, 1),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--units", type=int, nargs="+", default=[7, 8, 9])
    parser.add_argument("--laps", type=int, default=400)
    parser.add_argument("--calibration-laps", type=int, default=200)
    parser.add_argument("--fig3-runs", type=int, default=100)
    parser.add_argument("--survey-mm", type=float, default=2.0)
    parser.add_argument("--exact", action="store_true", help="the exact pose after every move")
    parser.add_argument(
        "--controller",
        choices=("paper", "improved"),
        default="paper",
        help="the controller of the calibration laps and of UMBmark (Fig. 3: improved)",
    )
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    args = parser.parse_args()
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        rows = list(pool.map(unit_row, args.units, [args] * len(args.units)))
    for row in rows:
        print(json.dumps(row), flush=True)
    ratios = [r["ratio"] for r in rows]
    print(
        json.dumps(
            {
                "controller": args.controller,
                "laps_each_way": args.laps,
                "calibration_laps_each_way": args.calibration_laps,
                "units": rows,
                "ratio_min": min(ratios),
                "at_least_10x": all(r >= 10 for r in ratios),
                "fig3_after_max_mm": max(r["fig3_present_p95_after_mm"] for r in rows),
                "fig3_at_most_25_mm": all(r["fig3_present_p95_after_mm"] <= 25 for r in rows),
            }
        )
    )


if __name__ == "__main__":
    main()
