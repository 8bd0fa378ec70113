"""``trackpilot run PLAN.yaml``: check the plan, carry it out, report station by station."""

from __future__ import annotations

import json
import math
import signal
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from mission.cli.common import ExitCode, err, out, predict_option, say

if TYPE_CHECKING:
    from mission.files.records import MissionReport, StationResult
    from mission.links.vehicle_link import LinkStatus
    from mission.plan.compile import Step
    from mission.usecases.run import RunHooks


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
    from mission.usecases.run import EXIT_CODES, RunHooks, RunRequest, run_mission

    request = RunRequest(
        plan=plan,
        vehicle=vehicle,
        seed=seed,
        controller=controller,
        out_dir=out_dir,
        resume=resume,
        skip_failed=skip_failed,
        fail_stations=tuple(fail_station or ()),
        realtime=realtime,
        secret_file=secret_file,
        record=record,
        view=view,
        serve=serve,
        total_station=total_station,
        setup=setup,
        robot=robot,
        robot_secret_file=robot_secret_file,
        calibration=calibration,
        predict_runs=predict,
    )
    progress = None if as_json else _Progress()
    hooks = RunHooks(
        say=say,
        progress=None if progress is None else progress.update,
        prepared=None if progress is None else progress.prepared,
        on_serving=lambda address: say(
            f"live recording served on loopback: connect a viewer with `rerun --connect {address}`"
        ),
    )
    try:
        with _stop_on_signals(hooks):
            report = run_mission(request, hooks)
    finally:
        if progress is not None:
            progress.close()
    _print_report(report, as_json)
    _exit(report, EXIT_CODES[report.cause], as_json)


def _exit(report: MissionReport, code: ExitCode, as_json: bool) -> None:
    """The run's last words and its exit code (README: Commands)."""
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


@contextmanager
def _stop_on_signals(hooks: RunHooks) -> Iterator[None]:
    """Ctrl-C or SIGTERM as a controlled stop; twice: abort at once (KeyboardInterrupt)."""
    stop_requested = [False]
    hooks.should_stop = lambda: stop_requested[0]

    def on_sigint(signum: int, _frame: object) -> None:
        if stop_requested[0] and hooks.closing.is_set():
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

    previous = signal.signal(signal.SIGINT, on_sigint)
    previous_term = signal.signal(signal.SIGTERM, on_sigint)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
        signal.signal(signal.SIGTERM, previous_term)


class _Progress:
    """One line on stderr: the step, stations done, the estimated pose, time left."""

    def __init__(self) -> None:
        self._last = 0.0
        self._steps = self._stations = 0
        self._live = err.is_terminal

    def prepared(self, steps: int, stations: int) -> None:
        self._steps, self._stations = steps, stations

    def update(self, step: Step, status: LinkStatus, results: dict[str, StationResult]) -> None:
        from vehicle.pose import wrap_angle

        now = time.monotonic()
        if now - self._last < 0.2:
            return
        self._last = now
        done = sum(1 for r in results.values() if r.work == "done")
        line = (
            f"step {step.index}/{self._steps - 1} {step.describe():<28} "
            f"stations {done}/{self._stations}  est ({status.x_m:7.3f}, {status.y_m:7.3f}, "
            f"{math.degrees(wrap_angle(status.heading_rad)):6.1f}°)  t {status.time_s:7.1f} s"
        )
        if self._live:
            err.print(line, end="\r", markup=False, highlight=False)

    def close(self) -> None:
        if self._live:
            err.print(" " * 100, end="\r")


def _print_report(report: MissionReport, as_json: bool) -> None:
    from rich import box
    from rich.table import Table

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
