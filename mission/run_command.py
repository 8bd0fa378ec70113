"""``trackpilot run PLAN.yaml``: check the plan, carry it out, report station by station."""

from __future__ import annotations

import contextlib
import json
import math
import signal
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer
from rich import box
from rich.console import Console
from rich.table import Table

from mission.executor import Executor, ExitCode, MissionReport, StationResult
from mission.links import InProcessLink, LinkStatus, VehicleLink
from mission.odometry_log import OdometryLog
from mission.plan import check_plan, compile_plan
from mission.plan.compile import Step
from mission.plan_commands import load_and_check, predict_option
from mission.robot import SimulatedRobot
from mission.runfiles import RunDir, plan_hash
from vehicle import Controller, Pose, SetPose
from vehicle.calibration import (
    CalibrationError,
    VehicleCalibration,
    apply_calibration,
    calibration_sigma,
)
from vehicle.params import ControllerParams, improved_params
from vehicle.pose import wrap_angle
from vehicle.sim.experiments import run_rng, seeded_unit
from vehicle.sim.model import PhysicalVehicle
from vehicle.sim.total_station import TotalStation, TotalStationParams

if TYPE_CHECKING:
    from mission.predict import CalibratedUnit

_err = Console(stderr=True, soft_wrap=True)
_out = Console(soft_wrap=True)


def _fail(message: str, code: int = ExitCode.USAGE) -> typer.Exit:
    _err.print(f"error: {message}", markup=False, highlight=False)
    return typer.Exit(code)


CONTROLLERS = ("paper", "improved")


def controller_params(name: str, calibration: VehicleCalibration | None = None) -> ControllerParams:
    """The controller core's parameters: the paper's, or with the improved options;
    with a unit's calibration in place of the drawing's values when one is given."""
    params = (
        ControllerParams(improved=improved_params()) if name == "improved" else ControllerParams()
    )
    return params if calibration is None else apply_calibration(params, calibration)


def load_calibration(path: Path | None) -> VehicleCalibration | None:
    """A ``--calibration`` file, or an error that says what is wrong with it."""
    if path is None:
        return None
    try:
        return VehicleCalibration.load(path)
    except CalibrationError as exc:
        raise _fail(str(exc)) from None


def load_calibrated_unit(path: Path | None) -> CalibratedUnit | None:
    """A ``--calibration`` file with its fit's 1σ, for a prediction of that unit."""
    from mission.predict import CalibratedUnit

    calibration = load_calibration(path)
    if calibration is None or path is None:
        return None
    try:
        return CalibratedUnit(calibration, calibration_sigma(path))
    except CalibrationError as exc:
        raise _fail(str(exc)) from None


def simulated_link(
    seed: int,
    start: Pose,
    *,
    resumes: int = 0,
    realtime: bool = False,
    controller: str = "paper",
    total_station: bool = False,
    calibration: VehicleCalibration | None = None,
) -> InProcessLink:
    """The in-process simulated vehicle of ``seed`` at ``start``, with a simulated
    total station tracking it when asked."""
    unit, rng = seeded_unit(seed, resumes=resumes)
    station = (
        TotalStation(TotalStationParams(), run_rng(seed, "total_station", resumes))
        if total_station
        else None
    )
    vehicle = PhysicalVehicle(unit, rng, pose=start, total_station=station)
    link = InProcessLink(Controller(controller_params(controller, calibration)), vehicle)
    if realtime:
        link.realtime = True
    return link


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
    out: Annotated[
        Path | None,
        typer.Option(
            help="Run directory (default: runs/<timestamp>-<plan name>/).", show_default=False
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
    import os

    if controller not in CONTROLLERS:
        raise _fail(f"--controller must be 'paper' or 'improved', not {controller!r}")
    if controller != "paper" and vehicle != "sim":
        raise _fail(
            "--controller chooses the simulated vehicle's controller core; a vehicle over "
            "TCP runs its own (trackpilot vehicle serve)"
        )

    if total_station and vehicle != "sim":
        raise _fail(
            "--total-station simulates a total station for the in-process vehicle; a "
            "vehicle over TCP takes its fixes from its own I/O"
        )
    if total_station and controller != "improved":
        raise _fail(
            "--total-station needs --controller improved: the paper's controller has no "
            "filter to fuse the fixes with"
        )
    if calibration is not None and vehicle != "sim":
        raise _fail(
            "--calibration is for the in-process simulated vehicle; a vehicle over TCP "
            "takes its calibration on its own side (trackpilot vehicle serve --calibration)"
        )
    calibrated_unit = load_calibrated_unit(calibration)
    calibrated = calibrated_unit.calibration if calibrated_unit is not None else None
    if view and not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
        raise _fail(
            "--view needs a display; use --serve (and connect a viewer), or replay "
            "the recording afterwards with trackpilot replay"
        )
    loaded, checked = load_and_check(plan)
    if checked is None or not checked.valid or loaded.plan is None:
        findings = checked.findings if checked is not None else loaded.findings
        for f in findings:
            if f.severity == "error":
                _err.print(f.format(str(plan)), markup=False, highlight=False)
        raise _fail(f"{plan} is not a valid plan: nothing was sent to the vehicle", ExitCode.FAILED)
    p = loaded.plan
    steps = compile_plan(p, check_plan(p).items)
    checks = [s for s in steps if s.kind == "check"]
    if checks and vehicle == "sim" and controller != "improved" and resume is None:
        raise _fail(
            f"{plan} has {len(checks)} landmark check(s), which need a controller that "
            "fuses measurements: run with --controller improved"
        )
    digest = plan_hash(plan)

    checkpoint: dict[str, Any] | None = None
    meta: dict[str, Any]
    if resume is not None:
        run_dir = RunDir(resume)
        meta_path = resume / "run.json"
        if not meta_path.exists():
            raise _fail(f"{resume} is not a trackpilot run directory (no run.json)")
        meta = json.loads(meta_path.read_text(encoding="utf-8"))
        checkpoint = run_dir.read_checkpoint()
        if checkpoint is None:
            raise _fail(f"{resume} has no checkpoint to resume from")
        if checkpoint.get("plan_hash") != digest:
            raise _fail(
                f"{plan} has changed since the run in {resume} started (its hash "
                "differs): a changed plan cannot be resumed; start a new run"
            )
        if checkpoint["next_step"] >= len(steps):
            raise _fail(f"the run in {resume} has already completed")
        seed = int(meta.get("seed", seed))
        meta["resumes"] = int(meta.get("resumes", 0)) + 1
    else:
        if out is not None and out.exists() and any(out.iterdir()):
            raise _fail(f"{out} exists and is not empty: choose another --out, or --resume it")
        if out is not None:
            out.mkdir(parents=True, exist_ok=True)
            run_dir = RunDir(out)
        else:
            run_dir = RunDir.create(Path("runs"), p.name)
        meta = {
            "plan_file": str(plan),
            "plan_hash": digest,
            "seed": seed,
            "vehicle": vehicle,
            "controller": controller,
            "total_station": total_station,
            "calibration": None if calibrated is None else calibrated.to_json_values(),
            "resumes": 0,
        }
    (run_dir.path / "run.json").write_text(json.dumps(meta, indent=1), encoding="utf-8")

    link = _open_link(vehicle, p, seed, checkpoint, meta, realtime, secret_file)
    recorder = None
    if record or view or serve:
        recorder = _recorder(
            run_dir, p, checked, f"{digest}:{seed}:{meta['resumes']}", link, view=view, serve=serve
        )
    if recorder is not None and predict:
        from mission.predict import predict_plan

        stations = predict_plan(p, checked, runs=predict, unit=calibrated_unit).stations
        recorder.log_prediction({s.id: s.ellipse() for s in stations})
    robot = SimulatedRobot(
        run_dir.robot_journal,
        frozenset(fail_station or ()),
        rng=run_rng(seed, "robot", int(meta["resumes"])),
    )
    stop_requested = {"flag": False}

    def on_sigint(_signum: int, _frame: object) -> None:
        if stop_requested["flag"]:
            raise KeyboardInterrupt
        stop_requested["flag"] = True
        _err.print(
            "stopping: the vehicle ramps down and the run is checkpointed "
            "(Ctrl-C again to abort at once)"
        )

    previous = signal.signal(signal.SIGINT, on_sigint)
    reporter = _Progress(steps, len(p.stations)) if not as_json else None
    executor = Executor(
        p,
        digest,
        steps,
        link,
        robot,
        run_dir,
        skip_failed=skip_failed,
        should_stop=lambda: stop_requested["flag"],
        progress=reporter.update if reporter else None,
        hold_line=link.holds_line,
    )
    odometry = None
    if isinstance(link, InProcessLink):
        # Every step's dead reckoning and the measured stations: for trackpilot calibrate.
        odometry = OdometryLog(link.controller.params)
        link.observers.append(odometry.observe)
    on_station: list[Callable[[float, StationResult], None]] = []
    if recorder is not None:
        rec = recorder
        executor.on_record = lambda r: rec.log_event(float(r["t"]), _event_text(r), _event_level(r))
        on_station.append(
            lambda t, s: rec.log_station(t, s.id, s.estimated, s.measured, p.tolerance_m)
        )
    if odometry is not None:
        log = odometry
        on_station.append(lambda t, s: None if s.measured is None else log.measured(t, s.measured))
    if on_station:

        def station_observed(t: float, s: StationResult) -> None:
            for observer in on_station:
                observer(t, s)

        executor.on_station = station_observed
    try:
        report = executor.run_mission(checkpoint)
    finally:
        signal.signal(signal.SIGINT, previous)
        link.close()
        if odometry is not None:
            resumes = int(meta["resumes"])
            name = "odometry.npz" if resumes == 0 else f"odometry-{resumes}.npz"
            odometry.write(run_dir.path / name)
        if recorder is not None:
            recorder.close()
        if reporter is not None:
            reporter.close()
    _print_report(report, as_json)
    if report.exit_code != ExitCode.COMPLETED:
        _err.print(f"error: mission not completed: {report.reason}", markup=False, highlight=False)
        raise typer.Exit(report.exit_code)


def open_simulated(
    p: Any,
    seed: int,
    checkpoint: dict[str, Any] | None,
    resumes: int = 0,
    realtime: bool = False,
    controller: str = "paper",
    total_station: bool = False,
    calibration: VehicleCalibration | None = None,
) -> InProcessLink:
    """The in-process simulated vehicle for a fresh run, or restored from a checkpoint.

    A restored vehicle stands where the checkpoint left the one before it: at its true
    pose, with its legs as they were and its estimate as it was.
    """
    start = p.start.pose
    if checkpoint is None:
        return simulated_link(
            seed,
            start,
            realtime=realtime,
            controller=controller,
            total_station=total_station,
            calibration=calibration,
        )
    truth = checkpoint.get("truth") or [start.x_m, start.y_m, start.heading_rad]
    link = simulated_link(
        seed,
        Pose(*truth),
        resumes=resumes,
        realtime=realtime,
        controller=controller,
        total_station=total_station,
        calibration=calibration,
    )
    link.vehicle.place(Pose(*truth), legs_down=checkpoint.get("legs") != "up")
    link.runtime.tick()
    est = checkpoint["estimated"]
    link.execute(SetPose(Pose(est[0], est[1], est[2])))
    return link


def _open_link(
    vehicle: str,
    p: Any,
    seed: int,
    checkpoint: dict[str, Any] | None,
    meta: dict[str, Any],
    realtime: bool,
    secret_file: Path | None,
) -> VehicleLink:
    if vehicle == "sim":
        return open_simulated(
            p,
            seed,
            checkpoint,
            int(meta.get("resumes", 0)),
            realtime,
            str(meta.get("controller", "paper")),
            bool(meta.get("total_station", False)),
            VehicleCalibration(**meta["calibration"]) if meta.get("calibration") else None,
        )
    if vehicle.startswith("tcp://"):
        from mission.tcp_link import TcpLink, parse_address

        host, port = parse_address(vehicle)
        secret = secret_file.read_bytes().strip() if secret_file is not None else None
        try:
            link = TcpLink.connect(host, port, secret=secret)
        except (OSError, ValueError) as exc:
            raise _fail(
                f"cannot reach the vehicle at {vehicle}: {exc}", ExitCode.LINK_LOST
            ) from None
        if link.simulated and checkpoint is None:
            # A served simulator starts wherever it was: put it at the plan's start, so
            # that its truth is in the site's frame.
            refused = link.place_simulated(p.start.pose)
            if refused:
                link.close()
                raise _fail(f"cannot place the simulated vehicle at the start: {refused}")
        return link
    raise _fail(f"--vehicle must be 'sim' or tcp://HOST:PORT, not {vehicle!r}")


def _recorder(
    run_dir: RunDir,
    p: Any,
    checked: Any,
    run_key: str,
    link: VehicleLink,
    *,
    view: bool,
    serve: bool,
) -> Any:
    """The run's recording, fed each control step by the link."""

    from mission.recording import Recorder

    resumes = run_key.rsplit(":", 1)[1]
    name = "recording.rrd" if resumes == "0" else f"recording.resume-{resumes}.rrd"
    recorder = Recorder(run_dir.path / name, run_key=run_key, plan=p, checked=checked)
    if view:  # the display was checked before anything was created
        recorder.view_live()
    if serve:
        address = recorder.serve_live()
        _err.print(
            f"live recording served on loopback: connect a viewer with `rerun --connect {address}`",
            markup=False,
            highlight=False,
        )
    log_row = recorder.log_row
    if isinstance(link, InProcessLink):
        vehicle, runtime = link.vehicle, link.runtime

        def observe(t: float, status: Any) -> None:
            # The hot path of a recorded run: one tuple per step, no objects.
            truth = vehicle.truth
            out = runtime.outputs
            pose = status.pose
            log_row(
                (
                    t,
                    pose.x_m,
                    pose.y_m,
                    pose.heading_rad,
                    truth.x_m,
                    truth.y_m,
                    truth.heading_rad,
                    status.left_order_mps,
                    status.right_order_mps,
                    status.left_speed_mps,
                    status.right_speed_mps,
                    out.left_volts,
                    out.right_volts,
                    status.gyro_rate_radps,
                    status.gyro_bias_radps,
                )
            )

        link.observers.append(observe)
    else:
        from mission.tcp_link import TcpLink

        if isinstance(link, TcpLink):
            nan = math.nan

            def on_status(m: dict[str, Any]) -> None:
                # Over the network: one sample per status message (every 0.25 s), with
                # what the message carries; orders, volts and the gyro are not in it.
                truth = m.get("truth") or {}
                # A status without a pose (the vehicle not yet stepped) is skipped.
                with contextlib.suppress(KeyError, TypeError, ValueError):
                    log_row(
                        (
                            float(m["time_s"]),
                            float(m["x_m"]),
                            float(m["y_m"]),
                            float(m["heading_rad"]),
                            float(truth.get("x_m", nan)),
                            float(truth.get("y_m", nan)),
                            float(truth.get("heading_rad", nan)),
                            nan,
                            nan,
                            float(m.get("left_speed_mps", nan)),
                            float(m.get("right_speed_mps", nan)),
                            nan,
                            nan,
                            nan,
                            nan,
                        )
                    )

            link.on_status = on_status
    return recorder


def _event_text(record: dict[str, Any]) -> str:
    details = ", ".join(f"{k}={v}" for k, v in record.items() if k not in ("t", "event"))
    return f"{record['event']}: {details}" if details else str(record["event"])


def _event_level(record: dict[str, Any]) -> str:
    event = str(record["event"])
    if event in ("mission_stopped", "work_failed"):
        return "ERROR"
    if record.get("outcome") not in (None, "done"):
        return "WARN"
    return "INFO"


class _Progress:
    """One line on stderr: the step, stations done, the estimated pose, time left."""

    def __init__(self, steps: list[Step], stations: int) -> None:
        self._steps = steps
        self._stations = stations
        self._last = 0.0
        self._live = _err.is_terminal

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
            _err.print(line, end="\r", markup=False, highlight=False)

    def close(self) -> None:
        if self._live:
            _err.print(" " * 100, end="\r")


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
    _out.print(table)
    _out.print(
        f"{len(report.stations)} stations, {report.duration_s / 60:.1f} min of vehicle "
        f"time; run directory {report.run_dir}",
        markup=False,
        highlight=False,
    )
