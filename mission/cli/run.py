"""``trackpilot run PLAN.yaml``: check the plan, carry it out, report station by station."""

from __future__ import annotations

import json
import math
import os
import signal
import time
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer
from rich import box
from rich.table import Table

from mission.cli.common import (
    ExitCode,
    err,
    fail,
    out,
    predict_option,
    read_calibrated_unit,
    say,
    valid_plan,
)
from mission.executor import MissionReport, StationResult, StopCause
from mission.links import LinkStatus, VehicleLink
from mission.missions import MissionRun, carry_out
from mission.plan import compile_plan
from mission.plan.compile import CheckStep, Step
from mission.plan.model import Plan
from mission.runfiles import (
    Checkpoint,
    RunDir,
    RunDirError,
    RunMeta,
    plan_hash,
    resume_run,
    start_run,
)
from mission.vehicles import CONTROLLERS, VehicleOpenError, open_vehicle
from vehicle.pose import wrap_angle

if TYPE_CHECKING:
    pass

# The exit code of each way a mission can stop (README: Commands).
EXIT_CODES = {
    None: ExitCode.COMPLETED,
    StopCause.VEHICLE: ExitCode.STOPPED,
    StopCause.ROBOT: ExitCode.FAILED,
    StopCause.LINK: ExitCode.LINK_LOST,
    StopCause.OPERATOR: ExitCode.INTERRUPTED,
    StopCause.REFUSED: ExitCode.FAILED,
}


def run(
    plan: Annotated[Path, typer.Argument(help="The site plan (YAML).", show_default=False)],
    vehicle: Annotated[
        str,
        typer.Option(
            help="'sim' (the simulated vehicle in this process) or tcp://HOST:PORT "
            "(trackpilot vehicle serve)."
        ),
    ] = "sim",
    seed: Annotated[int, typer.Option(help="Seed of the simulated vehicle and robot.")] = 1,
    controller: Annotated[
        str,
        typer.Option(
            help="The simulated vehicle's controller core: 'paper', or 'improved' "
            "(automatic slack take-up, cross-track correction; docs/accuracy.md)."
        ),
    ] = "paper",
    out_dir: Annotated[
        Path | None,
        typer.Option(
            "--out",
            help="Run directory (default: runs/<timestamp>-<plan name>/).",
            show_default=False,
        ),
    ] = None,
    resume: Annotated[
        Path | None,
        typer.Option(
            help="Continue the run in this directory at its interrupted step.", show_default=False
        ),
    ] = None,
    skip_failed: Annotated[
        bool, typer.Option("--skip-failed", help="Go on when the robot fails at a station.")
    ] = False,
    fail_station: Annotated[
        list[str] | None,
        typer.Option(
            help="Simulated robot: fail at this station (repeatable).", show_default=False
        ),
    ] = None,
    realtime: Annotated[
        bool, typer.Option("--realtime", help="Run the in-process simulation in real time.")
    ] = False,
    secret_file: Annotated[
        Path | None,
        typer.Option(help="Shared secret for a vehicle on another host.", show_default=False),
    ] = None,
    record: Annotated[
        bool,
        typer.Option(
            "--record/--no-record", help="Write a rerun recording into the run directory."
        ),
    ] = True,
    view: Annotated[
        bool,
        typer.Option("--view", help="Stream the recording to a viewer (spawned; needs a display)."),
    ] = False,
    serve: Annotated[
        bool,
        typer.Option(
            "--serve", help="Serve the live recording on loopback for a viewer to connect."
        ),
    ] = False,
    total_station: Annotated[
        bool,
        typer.Option(
            "--total-station",
            help="Simulated vehicle: a robotic total station tracks it (2 mm, 20 Hz, "
            "60 ms late) and the improved controller fuses its fixes.",
        ),
    ] = False,
    calibration: Annotated[
        Path | None,
        typer.Option(
            help="Simulated vehicle: the unit's calibration (trackpilot calibrate) for its "
            "controller core.",
            show_default=False,
        ),
    ] = None,
    predict: Annotated[
        int,
        predict_option(
            "Draw each station's predicted 95 % error ellipse from N simulated "
            "missions into the recording (trackpilot predict)."
        ),
    ] = 0,
    as_json: Annotated[bool, typer.Option("--json", help="Print the report as JSON.")] = False,
) -> None:
    """Carry out a site plan: check it, drive it station by station, report each station."""
    _check_options(vehicle, controller, total_station, calibration, view)
    unit = read_calibrated_unit(calibration)
    p, checked = valid_plan(plan, "is not a valid plan: nothing was sent to the vehicle")
    steps = compile_plan(p, checked.items)
    checks = any(isinstance(s, CheckStep) for s in steps)
    if checks and vehicle == "sim" and controller != "improved" and resume is None:
        raise fail(
            f"{plan} has landmark checks, which need a controller that fuses "
            "measurements: run with --controller improved"
        )
    meta = RunMeta(
        plan_file=str(plan),
        plan_hash=plan_hash(plan),
        seed=seed,
        vehicle=vehicle,
        controller=controller,
        total_station=total_station,
        calibration=None if unit is None else unit.calibration.to_json_values(),
    )
    run_dir, meta, checkpoint = _open_run_dir(resume, out_dir, p, meta, len(steps))
    link = _open_link(vehicle, p, meta, checkpoint, realtime, secret_file)
    mission = MissionRun(
        plan=p,
        checked=checked,
        steps=steps,
        run_dir=run_dir,
        meta=meta,
        checkpoint=checkpoint,
        link=link,
        record=record,
        view=view,
        serve=serve,
        predict_runs=predict,
        calibrated_unit=unit,
        skip_failed=skip_failed,
        fail_stations=frozenset(fail_station or ()),
    )
    report = _carry_out(mission, None if as_json else _Progress(steps, len(p.stations)))
    _print_report(report, as_json)
    code = EXIT_CODES[report.cause]
    if code != ExitCode.COMPLETED:
        say(f"error: mission not completed: {report.reason}")
        raise typer.Exit(code)


def _check_options(
    vehicle: str, controller: str, total_station: bool, calibration: Path | None, view: bool
) -> None:
    """Options that cannot go together, refused before anything is opened."""
    if controller not in CONTROLLERS:
        raise fail(f"--controller must be 'paper' or 'improved', not {controller!r}")
    if controller != "paper" and vehicle != "sim":
        raise fail(
            "--controller chooses the simulated vehicle's controller core; a vehicle over "
            "TCP runs its own (trackpilot vehicle serve)"
        )
    if total_station and vehicle != "sim":
        raise fail(
            "--total-station simulates a total station for the in-process vehicle; a "
            "vehicle over TCP takes its fixes from its own I/O"
        )
    if total_station and controller != "improved":
        raise fail(
            "--total-station needs --controller improved: the paper's controller has no "
            "filter to fuse the fixes with"
        )
    if calibration is not None and vehicle != "sim":
        raise fail(
            "--calibration is for the in-process simulated vehicle; a vehicle over TCP "
            "takes its calibration on its own side (trackpilot vehicle serve --calibration)"
        )
    if view and not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
        raise fail(
            "--view needs a display; use --serve (and connect a viewer), or replay "
            "the recording afterwards with trackpilot replay"
        )


def _open_run_dir(
    resume: Path | None, out_dir: Path | None, plan: Plan, meta: RunMeta, steps: int
) -> tuple[RunDir, RunMeta, Checkpoint | None]:
    try:
        if resume is not None:
            return resume_run(resume, meta.plan_hash, steps, seed=meta.seed)
        return start_run(out_dir, plan.name, meta), meta, None
    except RunDirError as exc:
        raise fail(str(exc)) from None


def _open_link(
    vehicle: str,
    plan: Plan,
    meta: RunMeta,
    checkpoint: Checkpoint | None,
    realtime: bool,
    secret_file: Path | None,
) -> VehicleLink:
    try:
        return open_vehicle(
            vehicle,
            plan,
            checkpoint=checkpoint,
            meta=meta,
            realtime=realtime,
            secret_file=secret_file,
        )
    except VehicleOpenError as exc:
        raise fail(str(exc), ExitCode.LINK_LOST if exc.unreachable else ExitCode.USAGE) from None


def _carry_out(mission: MissionRun, progress: _Progress | None) -> MissionReport:
    """The mission with Ctrl-C as a controlled stop (twice: abort at once)."""
    stop_requested = [False]

    def on_sigint(_signum: int, _frame: object) -> None:
        if stop_requested[0]:
            raise KeyboardInterrupt
        stop_requested[0] = True
        say(
            "stopping: the vehicle ramps down and the run is checkpointed "
            "(Ctrl-C again to abort at once)"
        )

    def on_serving(address: str) -> None:
        say(f"live recording served on loopback: connect a viewer with `rerun --connect {address}`")

    previous = signal.signal(signal.SIGINT, on_sigint)
    try:
        return carry_out(
            mission,
            should_stop=lambda: stop_requested[0],
            progress=progress.update if progress is not None else None,
            on_serving=on_serving,
        )
    finally:
        signal.signal(signal.SIGINT, previous)
        if progress is not None:
            progress.close()


class _Progress:
    """One line on stderr: the step, stations done, the estimated pose, time left."""

    def __init__(self, steps: list[Step], stations: int) -> None:
        self._steps = steps
        self._stations = stations
        self._last = 0.0
        self._live = err.is_terminal

    def update(self, step: Step, status: LinkStatus, results: dict[str, StationResult]) -> None:
        now = time.monotonic()
        if now - self._last < 0.2:
            return
        self._last = now
        done = sum(1 for r in results.values() if r.work != "skipped")
        line = (
            f"step {step.index}/{len(self._steps) - 1} {step.describe():<28} "
            f"stations {done}/{self._stations}  est ({status.x_m:7.3f}, {status.y_m:7.3f}, "
            f"{math.degrees(wrap_angle(status.heading_rad)):6.1f}°)  t {status.time_s:7.1f} s"
        )
        if self._live:
            err.print(line, end="\r", markup=False, highlight=False)

    def close(self) -> None:
        if self._live:
            err.print(" " * 100, end="\r")


def _print_report(report: MissionReport, as_json: bool) -> None:
    if as_json:
        typer.echo(json.dumps(report.to_json()))
        return
    table = Table(
        title=f"{report.plan}: " + ("completed" if report.completed else "not completed"),
        box=box.SIMPLE_HEAD,
        pad_edge=False,
    )
    table.add_column("station", no_wrap=True)
    for col in ("est x", "est y", "true x", "true y", "error", "θ err", "work", "time"):
        table.add_column(col, justify="right", no_wrap=True)

    def coord(p: tuple[float, float, float] | None, k: int) -> str:
        return "-" if p is None else f"{p[k]:.3f}"

    for s in report.stations:
        error, heading = s.error_m, s.heading_error_deg
        table.add_row(
            s.id,
            coord(s.estimated, 0),
            coord(s.estimated, 1),
            coord(s.measured, 0),
            coord(s.measured, 1),
            "-" if error is None else f"{error * 1000:.0f} mm",
            "-" if heading is None else f"{heading:+.2f}°",
            s.work,
            f"{s.time_s:.0f} s",
        )
    out.print(table)
    out.print(
        f"{len(report.stations)} stations, {report.duration_s / 60:.1f} min of vehicle "
        f"time; run directory {report.run_dir}",
        markup=False,
        highlight=False,
    )
