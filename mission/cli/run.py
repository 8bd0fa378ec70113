"""``trackpilot run PLAN.yaml``: check the plan, carry it out, report station by station."""

from __future__ import annotations

import json
import math
import os
import signal
import threading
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
from mission.cli.instruments import open_instrument, open_robot
from mission.execution.executor import (
    MissionReport,
    StationResult,
    StopCause,
    missing_capability,
    restore_results,
)
from mission.execution.session import MissionRun, carry_out
from mission.execution.vehicles import (
    CONTROLLERS,
    VehicleOpenError,
    controller_params,
    open_vehicle,
)
from mission.files.rundir import (
    Checkpoint,
    DiskFullError,
    RunDir,
    RunDirError,
    RunMeta,
    plan_hash,
    recorded_vehicle,
    resume_run,
    start_run,
)
from mission.instruments.feed import InstrumentRig
from mission.instruments.total_station import parse_instrument_address
from mission.links.vehicle_link import Capabilities, LinkStatus, VehicleLink
from mission.plan import compile_plan
from mission.plan.check import keep_out_at
from mission.plan.compile import Step
from mission.plan.model import Plan
from mission.robot.client import TcpRobot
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
    StopCause.DISK_FULL: ExitCode.DISK_FULL,
    StopCause.COLLISION: ExitCode.COLLISION,
    StopCause.INTEGRITY: ExitCode.INTEGRITY,
}


def run(
    plan: Annotated[Path, typer.Argument(help="The site plan (YAML).", show_default=False)],
    vehicle: Annotated[
        str | None,
        typer.Option(
            help="'sim' (the simulated vehicle in this process) or tcp://HOST:PORT "
            "(trackpilot vehicle serve). A resumed run uses the vehicle it ran on.",
            show_default="sim",
        ),
    ] = None,
    seed: Annotated[int, typer.Option(min=0, help="Seed of the simulated vehicle and robot.")] = 1,
    controller: Annotated[
        str | None,
        typer.Option(
            help="The simulated vehicle's controller core: 'improved' (automatic slack "
            "take-up, cross-track correction, fusion of checks; docs/accuracy.md), or "
            "'paper' (the paper's, as published). A vehicle over TCP runs its own.",
            show_default="improved",
        ),
    ] = None,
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
        str | None,
        typer.Option(
            "--total-station",
            help="A robotic total station tracks the vehicle and the improved controller "
            "fuses its fixes: 'sim' (simulated in this process: 2 mm, 20 Hz, 60 ms late), "
            "geocom://HOST:PORT or serial:///dev/ttyUSB0?baud=115200 (GeoCOM; with --setup).",
            show_default=False,
        ),
    ] = None,
    setup: Annotated[
        Path | None,
        typer.Option(
            help="The total station's set-up file (docs/instruments.md).", show_default=False
        ),
    ] = None,
    robot: Annotated[
        str | None,
        typer.Option(
            help="The robot over the robot protocol: tcp://HOST:PORT (trackpilot robot serve "
            "--sim to try it). Default: the simulated robot in this process.",
            show_default=False,
        ),
    ] = None,
    robot_secret_file: Annotated[
        Path | None,
        typer.Option(help="Shared secret for a robot on another host.", show_default=False),
    ] = None,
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
    vehicle = _run_vehicle(vehicle, resume)
    _check_options(vehicle, controller, total_station, calibration, view)
    _check_instruments(vehicle, total_station, robot)
    controller = controller or "improved"
    unit = read_calibrated_unit(calibration)
    p, checked = valid_plan(plan, "is not a valid plan: nothing was sent to the vehicle")
    steps = compile_plan(p, checked.items)
    # In process (a new run) the controller is known now.
    in_process = controller if vehicle == "sim" and resume is None else None
    _refuse_early(plan, p, steps, fail_station, in_process, robot)
    meta = RunMeta(
        plan_file=str(plan),
        plan_hash=plan_hash(plan),
        seed=seed,
        vehicle=vehicle,
        controller=controller,
        total_station=total_station == "sim",
        calibration=None if unit is None else unit.calibration.to_json_values(),
        instrument=None if total_station in (None, "sim") else total_station,
        instrument_setup=None if setup is None else str(setup),
        robot=robot,
    )
    run_dir, meta, checkpoint = _open_run_dir(resume, out_dir, p, meta, len(steps))
    _refuse_in_keep_out(p, checkpoint)
    link = _open_link(vehicle, p, meta, checkpoint, realtime, secret_file)
    rig, wired_robot = _open_instruments(link, p, meta, checkpoint, robot_secret_file)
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
        instrument=rig,
        robot=wired_robot,
    )
    report = _carry_out(mission, None if as_json else _Progress(steps, len(p.stations)))
    _print_report(report, as_json)
    code = EXIT_CODES[report.cause]
    if report.unwritten:
        for what in report.unwritten:
            say(f"error: not written: {what}")
        if code in (ExitCode.COMPLETED, ExitCode.COMPLETED_UNSETTLED):
            say(
                f"error: the mission {'completed' if report.completed else 'stopped'}, but the "
                f"disk is full: free space on the disk of {report.run_dir}"
            )
            raise typer.Exit(ExitCode.DISK_FULL)
    if code != ExitCode.COMPLETED:
        say(f"error: mission not completed: {report.reason}")
        raise typer.Exit(code)
    unsettled = report.unsettled
    if unsettled:
        what = ", ".join(
            f"{s.id} {'failed' if s.work == 'failed' else s.verdict.value if s.verdict else '-'}"
            for s in unsettled
        )
        say(
            f"warning: the mission completed, but {len(unsettled)} of {len(report.stations)} "
            f"stations are not known to be within ±{report.tolerance_m * 1000:.0f} mm: {what} "
            "(docs/running.md: verdicts)"
        )
        raise typer.Exit(ExitCode.COMPLETED_UNSETTLED)
    if not as_json:
        out.print(
            f"completed: all {len(report.stations)} stations done and within "
            f"±{report.tolerance_m * 1000:.0f} mm",
            markup=False,
            highlight=False,
        )


def _run_vehicle(vehicle: str | None, resume: Path | None) -> str:
    """The vehicle to run on: the one asked for, or on resume the one the run was on."""
    recorded = None if resume is None else recorded_vehicle(resume)
    if recorded is None:
        return vehicle or "sim"  # a new run, or resume_run says what is wrong with it
    if vehicle is None:
        return recorded
    if (vehicle == "sim") != (recorded == "sim"):
        raise fail(
            f"the run in {resume} was on --vehicle {recorded}, not {vehicle}: a run resumes "
            f"only on its own vehicle (leave --vehicle out to use {recorded})"
        )
    return vehicle


def _refuse_early(
    path: Path,
    p: Plan,
    steps: list[Step],
    fail_station: list[str] | None,
    in_process: str | None,
    robot: str | None,
) -> None:
    """What the plan cannot be run with, refused before any file is written;
    ``in_process``: the in-process vehicle's controller (known now), or None."""
    unknown = sorted(set(fail_station or ()) - {st.id for st in p.stations})
    if unknown:
        ids = ", ".join(st.id for st in p.stations)
        raise fail(
            f"--fail-station {', '.join(unknown)}: the plan has no such station; "
            f"its stations: {ids}"
        )
    if in_process is not None:
        missing = missing_capability(p.name, steps, Capabilities.of(controller_params(in_process)))
        if missing is not None:
            raise fail(missing)
    if robot is not None and any(step.kind == "check" for step in steps):
        raise fail(
            f"{path} has landmark checks, and the robot protocol has no landmark sightings "
            "yet: run it with the simulated robot, or a plan without checks"
        )


def _refuse_in_keep_out(p: Plan, checkpoint: Checkpoint | None) -> None:
    """Never start or resume with the vehicle's footprint in a keep-out zone."""
    pose = checkpoint.estimated if checkpoint is not None else p.start.pose
    zone = keep_out_at(p, pose)
    if zone is not None:
        raise fail(
            f"the vehicle stands in keep-out zone '{zone.name}' (its footprint at "
            f"({pose.x_m:.2f}, {pose.y_m:.2f})): move it out under hand control, set its "
            "pose, then resume; nothing moved",
            ExitCode.FAILED,
        )


def _check_instruments(vehicle: str, total_station: str | None, robot: str | None) -> None:
    """The instruments' addresses against the vehicle, before anything is opened."""
    if total_station not in (None, "sim"):
        try:
            parse_instrument_address(total_station)
        except ValueError as exc:
            raise fail(f"--total-station: {exc} (or 'sim' for the simulated one)") from None
    if total_station not in (None, "sim") and vehicle == "sim":
        raise fail(
            f"--total-station {total_station} needs a vehicle over TCP (trackpilot vehicle "
            "serve): the simulated vehicle in this process runs on its own clock, which an "
            "instrument cannot follow (use --total-station sim with it)"
        )
    if robot is not None and not robot.startswith("tcp://"):
        raise fail(f"--robot must be tcp://HOST:PORT, not {robot!r}")


def _open_instruments(
    link: VehicleLink,
    plan: Plan,
    meta: RunMeta,
    checkpoint: Checkpoint | None,
    robot_secret_file: Path | None,
) -> tuple[InstrumentRig | None, TcpRobot | None]:
    """The run's total station and robot (its own or, on resume, the run's); the link
    is closed when either cannot be opened."""
    rig = robot = None
    try:
        if meta.instrument is not None and not link.capabilities.fuses:
            raise fail(
                "the vehicle's controller does not fuse fixes (the paper's): serve it with "
                "the improved controller to use a total station"
            )
        if meta.instrument is not None:
            at = checkpoint.estimated if checkpoint is not None else plan.start.pose
            setup = Path(meta.instrument_setup) if meta.instrument_setup else None
            rig = open_instrument(meta.instrument, setup, link, (at.x_m, at.y_m))
        if meta.robot is not None:
            robot = open_robot(meta.robot, robot_secret_file)
    except BaseException:
        if rig is not None:
            rig.station.close()
        link.close()
        raise
    return rig, robot


def _check_options(
    vehicle: str,
    controller: str | None,
    total_station: str | None,
    calibration: Path | None,
    view: bool,
) -> None:
    """Options that cannot go together, refused before anything is opened."""
    if controller is not None and controller not in CONTROLLERS:
        raise fail(f"--controller must be 'paper' or 'improved', not {controller!r}")
    if controller is not None and vehicle != "sim":
        raise fail(
            "--controller chooses the simulated vehicle's controller core; a vehicle over "
            "TCP runs its own (trackpilot vehicle serve)"
        )
    if total_station == "sim" and vehicle != "sim":
        raise fail(
            "--total-station sim simulates a total station for the in-process vehicle; for a "
            "vehicle over TCP give the instrument's address (geocom://HOST:PORT)"
        )
    if total_station is not None and controller == "paper":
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
            return resume_run(
                resume,
                meta.plan_hash,
                steps,
                seed=meta.seed,
                check=lambda checkpoint: restore_results(checkpoint, plan),
            )
        return start_run(out_dir, plan.name, meta), meta, None
    except DiskFullError as exc:
        say(f"error: {exc}")
        raise typer.Exit(ExitCode.DISK_FULL) from None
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

    closing = threading.Event()

    def on_sigint(signum: int, _frame: object) -> None:
        if stop_requested[0] and closing.is_set():
            say("finishing the run's files first (the odometry, the report, the recording)")
            return
        if stop_requested[0]:
            # Abort now; a third signal must not cut the files' closing short.
            signal.signal(signal.SIGINT, signal.SIG_IGN)
            signal.signal(signal.SIGTERM, signal.SIG_IGN)
            raise KeyboardInterrupt
        stop_requested[0] = True
        # SIGTERM (a service manager, `kill`) is an operator's stop like Ctrl-C.
        why = "terminated" if signum == signal.SIGTERM else "stopping"
        say(
            f"{why}: the vehicle ramps down and the run is checkpointed "
            "(Ctrl-C again to abort at once)"
        )

    def on_serving(address: str) -> None:
        say(f"live recording served on loopback: connect a viewer with `rerun --connect {address}`")

    previous = signal.signal(signal.SIGINT, on_sigint)
    previous_term = signal.signal(signal.SIGTERM, on_sigint)
    try:
        return carry_out(
            mission,
            should_stop=lambda: stop_requested[0],
            progress=progress.update if progress is not None else None,
            on_serving=on_serving,
            closing=closing,
            on_recording_failed=lambda why: say(f"warning: {why}; the mission goes on"),
        )
    except KeyboardInterrupt:
        if progress is not None:
            progress.close()
        _aborted(mission)
        raise typer.Exit(ExitCode.INTERRUPTED) from None
    finally:
        signal.signal(signal.SIGINT, previous)
        signal.signal(signal.SIGTERM, previous_term)
        if progress is not None:
            progress.close()


def _aborted(mission: MissionRun) -> None:
    """After a second Ctrl-C: where the run stands on disk, and how to go on."""
    try:
        checkpoint = mission.run_dir.read_checkpoint() or mission.checkpoint
    except (OSError, ValueError, KeyError, TypeError):
        checkpoint = mission.checkpoint
    index = 0 if checkpoint is None else checkpoint.next_step
    what = mission.steps[index].describe() if index < len(mission.steps) else "the end"
    say(
        f"error: mission aborted by a second Ctrl-C; the run stands at step {index} "
        f"({what}), its files are closed; the vehicle was told to stop (over TCP the "
        f"vehicle stops when the link closes). Resume with --resume {mission.run_dir.path}"
    )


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
        done = sum(1 for r in results.values() if r.work == "done")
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
    simulated = any(s.measured is not None for s in report.stations)
    # est x/y: the estimate; error: against the simulator's truth; placed: the estimate's
    # distance from the planned station; ±95 %: its uncertainty (docs/running.md).
    columns = ["est x", "est y", "placed", "±95 %", "verdict", "work", "time"]
    if simulated:
        columns[2:2] = ["error"]
    for col in columns:
        table.add_column(col, justify="right", no_wrap=True)

    def coord(p: tuple[float, float, float] | None, k: int) -> str:
        return "-" if p is None else f"{p[k]:.3f}"

    def mm(value: float | None) -> str:
        return "-" if value is None else f"{value * 1000:.0f} mm"

    for s in report.stations:
        row = [s.id, coord(s.estimated, 0), coord(s.estimated, 1)]
        if simulated:
            row += [mm(s.error_m)]
        verdict = "-" if s.verdict is None else s.verdict.value
        row += [mm(s.estimated_placement_m), mm(s.uncertainty_m), verdict, s.work]
        table.add_row(*row, f"{s.time_s:.0f} s")
    out.print(table)
    out.print(
        f"{len(report.stations)} stations, {report.duration_s / 60:.1f} min of vehicle "
        f"time; run directory {report.run_dir}",
        markup=False,
        highlight=False,
    )
