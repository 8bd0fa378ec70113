"""``trackpilot sim ...``: the controller core driving a simulated vehicle."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

if TYPE_CHECKING:
    from mission.files.odometry_log import LapLogs
    from vehicle.sim.experiments import ExperimentSummary, UmbmarkResult
import typer

from mission.cli.common import fail

app = typer.Typer(help="Run the controller core against a simulated vehicle.", no_args_is_help=True)


def _check_positive(value: int, name: str) -> None:
    if value < 1:
        raise fail(f"{name} must be at least 1, got {value}")


@app.command(
    "demo",
    short_help="Drive the paper's Fig. 3 move (1.5 m straight, 90° left) and a station, "
    "closed loop.",
)
def demo(
    plant: Annotated[
        str, typer.Option(help="Simulated vehicle: 'paper' (realistic) or 'ideal' (no errors).")
    ] = "paper",
    seed: Annotated[int, typer.Option(min=0, help="Seed of the simulated vehicle.")] = 1,
    as_json: Annotated[bool, typer.Option("--json", help="Print the result as JSON.")] = False,
) -> None:
    """Drive the paper's Fig. 3 move (1.5 m straight, 90° left) and a station, closed loop."""
    import numpy as np
    from rich.console import Console
    from rich.table import Table

    from vehicle import Controller, LegsDown, LegsUp, Line, Pose, Turn
    from vehicle.commands import Command
    from vehicle.sim import IdealVehicle, ideal_params, run_commands
    from vehicle.sim.experiments import child_seed
    from vehicle.sim.model import PhysicalVehicle
    from vehicle.sim.profile import paper_profile
    from vehicle.status import EventKind

    commands: list[Command] = [Line(1.5), Turn(math.pi / 2), LegsDown(), LegsUp(), Line(1.0)]
    if plant == "ideal":
        params = ideal_params()
        controller = Controller(params, pose=Pose(0.0, 0.0, 0.0))
        vehicle: IdealVehicle | PhysicalVehicle = IdealVehicle(params, Pose(0.0, 0.0, 0.0))
        result = run_commands(controller, vehicle, commands)
    elif plant == "paper":
        controller = Controller(pose=Pose(0.0, 0.0, 0.0))
        root = np.random.SeedSequence(seed)
        unit = paper_profile().sample_unit(np.random.default_rng(child_seed(root, 0)))
        vehicle = PhysicalVehicle(unit, np.random.default_rng(child_seed(root, 1)))
        result = run_commands(controller, vehicle, commands, periods=vehicle.periods())
    else:
        raise fail(f"unknown plant {plant!r}: use 'paper' or 'ideal'")
    est = controller.pose
    true = vehicle.truth
    error_m = math.hypot(est.x_m - true.x_m, est.y_m - true.y_m)
    done = [e for e in result.events if e.kind is EventKind.DONE]
    summary = {
        "plant": plant,
        "seed": seed if plant == "paper" else None,
        "completed": result.completed,
        "reason": result.reason,
        "simulated_s": round(result.time_s, 3),
        "steps": result.steps,
        "commands": [e.detail for e in done],
        "estimated": _pose_json(est.x_m, est.y_m, est.heading_rad),
        "true": _pose_json(true.x_m, true.y_m, true.heading_rad),
        "position_error_m": round(error_m, 4),
    }
    if as_json:
        typer.echo(json.dumps(summary))
    else:
        console = Console()
        what = (
            "the ideal simulated vehicle (no slip, no noise, no slack)"
            if plant == "ideal"
            else f"the simulated vehicle, profile 'paper', seed {seed}"
        )
        console.print(
            f"[bold]trackpilot sim demo[/bold]: the controller core, closed loop, on {what}"
        )
        table = Table("command", "done")
        for e in done:
            table.add_row(e.detail, "yes")
        console.print(table)
        console.print(
            f"{result.steps} control steps, {result.time_s:.1f} s simulated. "
            f"Estimated pose {_pose_text(est.x_m, est.y_m, est.heading_rad)}, "
            f"true pose {_pose_text(true.x_m, true.y_m, true.heading_rad)}, "
            f"error {error_m * 1000:.1f} mm."
        )
    if not result.completed:
        raise fail(f"the demo stopped: {result.reason}", 1)


@app.command(
    "paper",
    short_help="Reproduce the paper's experiments (line, curve, Fig. 3) with and without slack "
    "take-up.",
)
def paper(
    runs: Annotated[int, typer.Option(help="Runs of each experiment (one unit each).")] = 20,
    seed: Annotated[int, typer.Option(min=0, help="Seed of the per-unit variation and noise.")] = 1,
    as_json: Annotated[bool, typer.Option("--json", help="Print the table as JSON.")] = False,
    controller: Annotated[
        str,
        typer.Option(
            help="'paper': the paper's controller; 'improved': with software slack take-up, "
            "cross-track correction and a longer gyro bias window before turns; 'both'."
        ),
    ] = "paper",
    calibration: Annotated[
        Path | None,
        typer.Option(
            help="A calibration (trackpilot calibrate) for the controller; the experiments "
            "then drive that one unit (--unit) with each run's own noise.",
            show_default=False,
        ),
    ] = None,
    unit: Annotated[
        int | None,
        typer.Option(
            help="Drive this one unit in every run (default: a new unit each run).",
            show_default=False,
        ),
    ] = None,
) -> None:
    """Reproduce the paper's experiments (line, curve, Fig. 3) with and without slack take-up."""
    from mission.cli.common import read_calibration as load_calibration
    from mission.execution.vehicles import controller_params
    from vehicle.sim.experiments import paper_table

    _check_positive(runs, "--runs")
    cal = load_calibration(calibration)
    if cal is not None and unit is None:
        raise fail(
            "a calibration is of one unit: give --unit (the seed the calibrated "
            "unit was drawn from)"
        )
    if controller not in ("paper", "improved", "both"):
        raise fail(f"--controller must be paper, improved or both, not {controller!r}")
    which = ["paper", "improved"] if controller == "both" else [controller]
    tables = {
        name: paper_table(
            runs=runs,
            seed=seed,
            controller_params=controller_params(name, cal),
            unit_seed=unit,
        )
        for name in which
    }
    if as_json:
        typer.echo(
            json.dumps(
                {
                    "seed": seed,
                    "controllers": {
                        name: [s.to_json() for s in table] for name, table in tables.items()
                    },
                    "experiments": [s.to_json() for s in tables[which[0]]],
                }
            )
        )
        return
    for name, table in tables.items():
        _paper_table(table, seed, name)


def _paper_table(table: list[ExperimentSummary], seed: int, controller: str) -> None:
    from rich import box
    from rich.console import Console
    from rich.table import Table

    from vehicle.sim.experiments import PAPER_RESULTS

    out = Table(
        title=f"The paper's experiments, profile 'paper', {controller} controller, seed {seed}",
        box=box.SIMPLE_HEAD,
        show_edge=False,
        pad_edge=False,
        collapse_padding=True,
    )
    for header in ("test", "slack", "runs", "pos p95 (paper)", "hdg p95 (paper)", "mean true end"):
        out.add_column(header, no_wrap=True)
    for s in table:
        ref = PAPER_RESULTS[(s.name, s.slack)]
        t = s.mean_true_end
        runs_text = str(s.runs) if not s.failed_runs else f"{s.runs} ({s.failed_runs} failed)"
        out.add_row(
            s.name,
            s.slack,
            runs_text,
            f"{s.position_error_p95_m * 1000:.1f} mm ({_ref_mm(ref.get('position_error_m'))})",
            f"{s.heading_error_p95_deg:.2f}° ({_ref_deg(ref.get('heading_error_deg'))})",
            f"{t.x_m:.3f} {t.y_m:.3f} {math.degrees(t.heading_rad):.1f}°",
        )
    Console().print(out)


@app.command("umbmark")
def umbmark_command(
    seed: Annotated[
        int, typer.Option(min=0, help="Seed of the laps' noise (and of the unit).")
    ] = 1,
    unit: Annotated[
        int | None,
        typer.Option(help="Seed of the unit, when it differs from --seed.", show_default=False),
    ] = None,
    side: Annotated[float, typer.Option(help="Side of the square, metres.")] = 4.0,
    laps: Annotated[
        int,
        typer.Option(
            min=1, max=1000, help="Laps each way (Borenstein & Feng: 5; more average the noise)."
        ),
    ] = 5,
    calibration: Annotated[
        Path | None,
        typer.Option(
            help="The unit's calibration (trackpilot calibrate) for its controller.",
            show_default=False,
        ),
    ] = None,
    systematic: Annotated[
        bool,
        typer.Option(
            "--systematic",
            help="Switch the unit's random errors off (gyro noise, bias walk and drift, "
            "loop jitter): measure its systematic error alone.",
        ),
    ] = False,
    controller: Annotated[
        str, typer.Option(help="The controller core: 'paper' or 'improved'.")
    ] = "paper",
    out: Annotated[
        Path | None,
        typer.Option(
            help="Write each lap's odometry log, with the lap's corners as a surveyor "
            "measures them, into this directory (for trackpilot calibrate).",
            show_default=False,
        ),
    ] = None,
    survey_mm: Annotated[
        float,
        typer.Option(
            "--survey-mm",
            min=0.0,
            max=100.0,
            help="The survey's 1σ per axis at each corner, mm (a robotic total station "
            "on the prism: about 2).",
        ),
    ] = 2.0,
    survey_heading_deg: Annotated[
        float | None,
        typer.Option(
            "--survey-heading-deg",
            min=0.0,
            max=10.0,
            help="The survey's heading 1σ, degrees, where it measures one (two prisms); "
            "default: no heading.",
            show_default=False,
        ),
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print the result as JSON.")] = False,
) -> None:
    """Borenstein & Feng's UMBmark: five 4 m squares each way; systematic errors and corrections."""
    from mission.cli.common import read_calibration as load_calibration
    from mission.execution.vehicles import CONTROLLERS, controller_params
    from mission.files.odometry_log import LapLogs, SurveyParams
    from vehicle.sim.experiments import umbmark

    if not (math.isfinite(side) and side > 0):
        raise fail(f"--side must be a positive number of metres, got {side}")
    if controller not in CONTROLLERS:
        raise fail(f"--controller must be paper or improved, not {controller!r}")
    params = controller_params(controller, load_calibration(calibration))
    survey = SurveyParams(
        sigma_m=survey_mm / 1000.0,
        heading_sigma_rad=None if survey_heading_deg is None else math.radians(survey_heading_deg),
    )
    laps_logs = LapLogs(params, survey, seed)
    if out is not None and out.exists() and any(out.iterdir()):
        raise fail(f"{out} exists and is not empty: choose another --out")
    try:
        r = umbmark(
            seed=seed,
            side_m=side,
            unit_seed=unit,
            systematic=systematic,
            controller_params=params,
            hooks=laps_logs.hooks if out is not None else None,
            laps=laps,
        )
    except ValueError as exc:
        raise fail(f"{exc}") from None
    if out is not None:
        _write_laps(out, laps_logs, laps)
    unit_seed = seed if unit is None else unit
    if as_json:
        typer.echo(json.dumps(_umbmark_json(r, seed, unit_seed, side, systematic, calibration)))
        return
    title = (
        f"UMBmark, {side:g} m square, unit {unit_seed}, seed {seed}"
        + (", systematic errors only" if systematic else "")
        + (", calibrated" if calibration is not None else "")
    )
    _print_umbmark(r, title)


def _write_laps(out: Path, logs: LapLogs, laps: int) -> None:
    """Each lap's odometry log in a directory of its own, for trackpilot calibrate."""
    try:
        out.mkdir(parents=True, exist_ok=True)
        for k, log in sorted(logs.logs.items()):
            lap = out / f"lap{k + 1:03d}-{'cw' if k < laps else 'ccw'}"
            lap.mkdir(exist_ok=True)
            log.write(lap / "odometry.npz")
    except OSError as exc:
        raise fail(f"cannot write the laps into {out}: {exc.strerror or exc}") from None


def _umbmark_json(
    r: UmbmarkResult,
    seed: int,
    unit_seed: int,
    side_m: float,
    systematic: bool,
    calibration: Path | None,
) -> dict[str, object]:
    return {
        "seed": seed,
        "unit": unit_seed,
        "systematic": systematic,
        "calibrated": calibration is not None,
        "side_m": side_m,
        "cw_errors_m": [[round(x, 5), round(y, 5)] for x, y in r.cw_errors],
        "ccw_errors_m": [[round(x, 5), round(y, 5)] for x, y in r.ccw_errors],
        "cw_centroid_m": [round(v, 5) for v in r.cw_centroid],
        "ccw_centroid_m": [round(v, 5) for v in r.ccw_centroid],
        "e_max_syst_m": round(r.e_max_syst_m, 5),
        "alpha_deg": round(math.degrees(r.alpha_rad), 4),
        "beta_deg": round(math.degrees(r.beta_rad), 4),
        "wheel_diameter_ratio": round(r.wheel_diameter_ratio, 6),
        "track_distance_factor": round(r.track_distance_factor, 6),
        "left_diameter_correction": round(r.left_diameter_correction, 6),
        "right_diameter_correction": round(r.right_diameter_correction, 6),
    }


def _print_umbmark(r: UmbmarkResult, title: str) -> None:
    from rich.console import Console
    from rich.table import Table

    console = Console()
    table = Table("direction", "return errors (x, y) mm", "centroid mm", title=title)
    for name, errs, cg in (
        ("clockwise", r.cw_errors, r.cw_centroid),
        ("counter-clockwise", r.ccw_errors, r.ccw_centroid),
    ):
        table.add_row(
            name,
            " ".join(f"({x * 1000:.0f}, {y * 1000:.0f})" for x, y in errs),
            f"({cg[0] * 1000:.1f}, {cg[1] * 1000:.1f})",
        )
    console.print(table)
    console.print(
        f"E_max,syst = {r.e_max_syst_m * 1000:.1f} mm. "
        f"α = {math.degrees(r.alpha_rad):.3f}° (turn error), β = {math.degrees(r.beta_rad):.3f}° "
        f"(curvature error). Implied: wheel diameter ratio E_d = D_R/D_L = "
        f"{r.wheel_diameter_ratio:.5f} (correct the left diameter by "
        f"{r.left_diameter_correction:.5f}, the right by {r.right_diameter_correction:.5f}); "
        f"effective track distance factor E_b = {r.track_distance_factor:.5f}."
    )


def _ref_mm(value: float | None) -> str:
    return "-" if value is None else f"±{value * 1000:.0f}"


def _ref_deg(value: float | None) -> str:
    return "-" if value is None else f"±{value:.0f}°"


def _pose_json(x_m: float, y_m: float, heading_rad: float) -> dict[str, float]:
    return {
        "x_m": round(x_m, 4),
        "y_m": round(y_m, 4),
        "heading_deg": round(math.degrees(heading_rad), 3),
    }


def _pose_text(x_m: float, y_m: float, heading_rad: float) -> str:
    return f"({x_m:.3f} m, {y_m:.3f} m, {math.degrees(heading_rad):.2f}°)"
