"""``trackpilot predict``: each station's accuracy before the job, by Monte Carlo."""

from __future__ import annotations

import json
import math
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from mission.cli.common import out as _out

if TYPE_CHECKING:
    from mission.analysis.predict import Prediction

MAX_LEGS_SHOWN = 5
BATCH_RUNS = 1000  # the batch's default (mission/usecases/predict.py)
MISSION_RUNS = 100


def predict(
    plan: Annotated[Path, typer.Argument(help="The site plan (YAML).", show_default=False)],
    controller: Annotated[
        str,
        typer.Option(
            help="The controller core to predict, as `run --controller`: 'improved' runs "
            "the whole mission per unit (filter, sightings, approach, integrity watch); "
            "'paper' is the vectorised batch of the paper's controller.",
        ),
    ] = "improved",
    total_station: Annotated[
        bool,
        typer.Option(
            "--total-station",
            help="A simulated total station tracks each unit, as `run --total-station`.",
        ),
    ] = False,
    runs: Annotated[
        int | None,
        typer.Option(
            "--runs",
            min=10,
            max=100_000,
            help=f"Simulated missions (default {MISSION_RUNS} with the improved "
            f"controller, {BATCH_RUNS} with the paper's).",
            show_default=False,
        ),
    ] = None,
    seed: Annotated[
        int, typer.Option(min=0, help="The first unit: units are those of `run --seed k`.")
    ] = 1,
    jobs: Annotated[
        int | None,
        typer.Option(
            min=1,
            max=256,
            help="Processes for the improved controller's missions (default: the CPUs).",
            show_default=False,
        ),
    ] = None,
    calibration: Annotated[
        Path | None,
        typer.Option(
            help="Predict for the unit of this calibration (trackpilot calibrate): its "
            "controller runs with it, its diameters and gyro as calibrated.",
            show_default=False,
        ),
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print the prediction as JSON.")] = False,
) -> None:
    """Predict each station's error and placement: N simulated missions on units of the
    vehicle profile, with the controller that runs (as `run`, the improved one)."""
    from mission.usecases.predict import PredictRequest, predict_request

    request = PredictRequest(
        plan=plan,
        controller=controller,
        total_station=total_station,
        runs=runs,
        seed=seed,
        jobs=jobs,
        calibration=calibration,
    )
    p, result = predict_request(request, _progress())
    if as_json:
        typer.echo(json.dumps(result.to_json()))
        return
    _print(p.name, p.tolerance_m, result, calibration)


def _progress() -> Callable[[int, int], None]:
    """The missions done, on a terminal only and at most twice a second: a log gets the
    result alone."""
    began = time.monotonic()
    shown = [0.0]

    def progress(done: int, total: int) -> None:
        now = time.monotonic()
        if not sys.stderr.isatty() or (now - shown[0] < 0.5 and done < total):
            return
        shown[0] = now
        left = (now - began) / done * (total - done)
        end = "\n" if done == total else ""
        sys.stderr.write(f"\rpredicting: {done} of {total} missions, {left:.0f} s left  {end}")
        sys.stderr.flush()

    return progress


def _mm(value: float) -> str:
    if math.isnan(value):
        return "-"
    # Tenths below a centimetre: checked and tracked stations are known to those.
    return f"{value * 1000:.1f} mm" if value < 0.01 else f"{value * 1000:.0f} mm"


def _print(name: str, tolerance_m: float, result: Prediction, calibration: Path | None) -> None:
    from rich import box
    from rich.table import Table

    who = f" of the unit of {calibration.name}" if calibration is not None else ""
    law = "the paper's controller" if result.controller == "paper" else "the improved controller"
    if result.total_station:
        law += " and a total station"
    table = Table(
        title=f"{name}: {result.runs} simulated missions{who} with {law}, "
        f"tolerance ±{tolerance_m * 1000:.0f} mm",
        box=box.SIMPLE_HEAD,
        pad_edge=False,
    )
    reached = any(s.p_reached < 1.0 for s in result.stations)
    columns = ["station", "error p95", "placement p95", "95 % ellipse a × b", "axis", "within"]
    for col in [*columns, *(["reached"] if reached else [])]:
        table.add_column(col, justify="left" if col == "station" else "right", no_wrap=True)
    for s in result.stations:
        row = [
            s.id,
            _mm(s.p95_error_m),
            _mm(s.placement_p95_m),
            "-" if math.isnan(s.a_m) else f"{_mm(s.a_m)[:-3]} × {_mm(s.b_m)}",
            "-" if math.isnan(s.angle_deg) else f"{s.angle_deg:.0f}°",
            f"{s.p_within_tolerance * 100:.0f} %",
        ]
        table.add_row(*row, *([f"{s.p_reached * 100:.0f} %"] if reached else []))
    _out.print(table)
    _line(
        "error p95: the true position against the estimate (what the robot's work "
        "inherits); placement p95: the true position against the plan's; within: the "
        "share of units truly within the tolerance"
    )
    missed = [s.id for s in result.stations if s.p_within_tolerance < 0.95]
    speed = (
        f"{result.real_time_factor:,.0f}× real time"
        if result.real_time_factor
        else f"{result.vehicle_steps_per_s:,.0f} vehicle steps/s"
    )
    _line(
        f"{len(missed)} of {len(result.stations)} stations below 95 % within tolerance"
        + (f": {', '.join(missed)}" if missed else "")
        + f" ({result.seconds:.1f} s, {speed})"
    )
    if result.outcomes and set(result.outcomes) != {"completed"}:
        ended = ", ".join(f"{n} {cause}" for cause, n in sorted(result.outcomes.items()))
        _line(f"missions: {ended}")
    if not result.legs:
        _line("contact: none of the units touched the site")
        return
    how, began = (
        ("driving on regardless", "still clear when it began")
        if result.controller == "paper"
        else ("each stopped by its bumper, as a run would be", "that began it")
    )
    _line(
        f"contact: {result.p_contact * 100:.0f} % of the units touch the site somewhere "
        f"(true footprints, {how}); per leg, of the units {began}:"
    )
    for leg in sorted(result.legs, key=lambda g: -g.p_contact)[:MAX_LEGS_SHOWN]:
        _line(
            f"  line {leg.mark.line} ({leg.what}): {leg.p_contact * 100:.1f} %, "
            f"most often {leg.touched}"
        )


def _line(text: str) -> None:
    _out.print(text, markup=False, highlight=False)
