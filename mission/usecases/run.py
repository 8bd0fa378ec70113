"""``trackpilot run``'s job: a plan checked, its run prepared (run directory, vehicle,
instruments, robot) and carried out station by station; the report.

The command line builds a :class:`RunRequest` from its options and calls
:func:`run_mission` once; everything below it (the executor, the links, the run's files)
is reached from here, and only the report comes back up.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from mission.common.errors import ExitCode, Refused, TrackpilotError, UsageError
from mission.execution.executor import missing_capability
from mission.execution.session import MissionRun, Progress, carry_out
from mission.execution.vehicles import CONTROLLERS, controller_params, open_vehicle
from mission.files.records import Checkpoint, MissionReport, RunMeta, StopCause, restore_results
from mission.files.rundir import RunDir, plan_hash, recorded_vehicle, resume_run, start_run
from mission.instruments.feed import InstrumentRig
from mission.instruments.total_station import parse_instrument_address
from mission.links.vehicle_link import Capabilities, VehicleLink
from mission.plan import compile_plan
from mission.plan.check import keep_out_at
from mission.plan.compile import Step
from mission.plan.model import Plan
from mission.robot.client import TcpRobot
from mission.usecases.instruments import Say, open_instrument, open_robot
from mission.usecases.plans import checked_plan

__all__ = ["EXIT_CODES", "MissionAborted", "RunHooks", "RunRequest", "run_mission"]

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


class MissionAborted(TrackpilotError):
    """A second Ctrl-C cut the mission short; the message says where it stands."""

    exit_code = ExitCode.INTERRUPTED


@dataclass(frozen=True, kw_only=True)
class RunRequest:
    """What ``trackpilot run`` was asked for (its options, unchecked)."""

    plan: Path
    vehicle: str | None = None  # 'sim', tcp://HOST:PORT; None: sim, or the resumed run's
    seed: int = 1
    controller: str | None = None  # None: improved
    out_dir: Path | None = None
    resume: Path | None = None
    skip_failed: bool = False
    fail_stations: tuple[str, ...] = ()
    realtime: bool = False
    secret_file: Path | None = None
    record: bool = True
    view: bool = False
    serve: bool = False
    total_station: str | None = None  # 'sim', geocom://…, serial://…
    setup: Path | None = None
    robot: str | None = None
    robot_secret_file: Path | None = None
    calibration: Path | None = None
    predict_runs: int = 0


@dataclass(kw_only=True)
class RunHooks:
    """How the run talks to whoever started it: lines to say, progress, whether to stop."""

    say: Say = lambda _line: None
    should_stop: Callable[[], bool] = lambda: False
    progress: Progress | None = None
    prepared: Callable[[int, int], None] | None = None  # steps, stations: about to run
    on_serving: Callable[[str], None] | None = None
    # Set while the run's files are being finished (an abort must wait for it).
    closing: threading.Event = field(default_factory=threading.Event)


def run_mission(request: RunRequest, hooks: RunHooks) -> MissionReport:
    """Check the request and the plan, prepare the run and carry it out; the report.
    Typed errors (UsageError, Refused, PlanInvalid, ...) before anything moved."""
    mission = _prepare(request, hooks)
    if hooks.prepared is not None:
        hooks.prepared(len(mission.steps), len(mission.plan.stations))
    try:
        return carry_out(
            mission,
            should_stop=hooks.should_stop,
            progress=hooks.progress,
            on_serving=hooks.on_serving,
            closing=hooks.closing,
            on_recording_failed=lambda why: hooks.say(f"warning: {why}; the mission goes on"),
        )
    except KeyboardInterrupt:
        raise MissionAborted(_aborted(mission)) from None


def _prepare(request: RunRequest, hooks: RunHooks) -> MissionRun:
    """The mission, opened and checked: nothing has moved yet."""
    from mission.analysis.predict import load_calibrated_unit

    vehicle = _run_vehicle(request.vehicle, request.resume)
    _check_options(request, vehicle)
    _check_instruments(vehicle, request.total_station, request.robot)
    controller = request.controller or "improved"
    unit = load_calibrated_unit(request.calibration)
    p, checked = checked_plan(request.plan, "is not a valid plan: nothing was sent to the vehicle")
    steps = compile_plan(p, checked.items)
    # In process (a new run) the controller is known now.
    in_process = controller if vehicle == "sim" and request.resume is None else None
    _refuse_early(request, p, steps, in_process)
    meta = RunMeta(
        plan_file=str(request.plan),
        plan_hash=plan_hash(request.plan),
        seed=request.seed,
        vehicle=vehicle,
        controller=controller,
        total_station=request.total_station == "sim",
        calibration=None if unit is None else unit.calibration.to_json_values(),
        instrument=None if request.total_station in (None, "sim") else request.total_station,
        instrument_setup=None if request.setup is None else str(request.setup),
        robot=request.robot,
    )
    run_dir, meta, checkpoint = _open_run_dir(request, p, meta, len(steps))
    _refuse_in_keep_out(p, checkpoint)
    link = open_vehicle(
        vehicle,
        p,
        checkpoint=checkpoint,
        meta=meta,
        realtime=request.realtime,
        secret_file=request.secret_file,
    )
    rig, robot = _open_instruments(link, p, meta, checkpoint, request, hooks.say)
    predicted = None
    if request.predict_runs:
        from mission.analysis.predict import predict_plan

        prediction = predict_plan(p, checked, runs=request.predict_runs, unit=unit)
        predicted = {s.id: s.ellipse() for s in prediction.stations}
    return MissionRun(
        plan=p,
        checked=checked,
        steps=steps,
        run_dir=run_dir,
        meta=meta,
        checkpoint=checkpoint,
        link=link,
        record=request.record,
        view=request.view,
        serve=request.serve,
        predicted=predicted,
        skip_failed=request.skip_failed,
        fail_stations=frozenset(request.fail_stations),
        instrument=rig,
        robot=robot,
    )


def _run_vehicle(vehicle: str | None, resume: Path | None) -> str:
    """The vehicle to run on: the one asked for, or on resume the one the run was on."""
    recorded = None if resume is None else recorded_vehicle(resume)
    if recorded is None:
        return vehicle or "sim"  # a new run, or resume_run says what is wrong with it
    if vehicle is None:
        return recorded
    if (vehicle == "sim") != (recorded == "sim"):
        raise UsageError(
            f"the run in {resume} was on --vehicle {recorded}, not {vehicle}: a run resumes "
            f"only on its own vehicle (leave --vehicle out to use {recorded})"
        )
    return vehicle


def _check_options(request: RunRequest, vehicle: str) -> None:
    """Options that cannot go together, refused before anything is opened."""
    controller, total_station = request.controller, request.total_station
    if controller is not None and controller not in CONTROLLERS:
        raise UsageError(f"--controller must be 'paper' or 'improved', not {controller!r}")
    if controller is not None and vehicle != "sim":
        raise UsageError(
            "--controller chooses the simulated vehicle's controller core; a vehicle over "
            "TCP runs its own (trackpilot vehicle serve)"
        )
    if total_station == "sim" and vehicle != "sim":
        raise UsageError(
            "--total-station sim simulates a total station for the in-process vehicle; for a "
            "vehicle over TCP give the instrument's address (geocom://HOST:PORT)"
        )
    if total_station is not None and controller == "paper":
        raise UsageError(
            "--total-station needs --controller improved: the paper's controller has no "
            "filter to fuse the fixes with"
        )
    if request.calibration is not None and vehicle != "sim":
        raise UsageError(
            "--calibration is for the in-process simulated vehicle; a vehicle over TCP "
            "takes its calibration on its own side (trackpilot vehicle serve --calibration)"
        )
    if request.view and not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
        raise UsageError(
            "--view needs a display; use --serve (and connect a viewer), or replay "
            "the recording afterwards with trackpilot replay"
        )


def _check_instruments(vehicle: str, total_station: str | None, robot: str | None) -> None:
    """The instruments' addresses against the vehicle, before anything is opened."""
    if total_station not in (None, "sim"):
        try:
            parse_instrument_address(total_station)
        except ValueError as exc:
            raise UsageError(f"--total-station: {exc} (or 'sim' for the simulated one)") from None
    if total_station not in (None, "sim") and vehicle == "sim":
        raise UsageError(
            f"--total-station {total_station} needs a vehicle over TCP (trackpilot vehicle "
            "serve): the simulated vehicle in this process runs on its own clock, which an "
            "instrument cannot follow (use --total-station sim with it)"
        )
    if robot is not None and not robot.startswith("tcp://"):
        raise UsageError(f"--robot must be tcp://HOST:PORT, not {robot!r}")


def _refuse_early(request: RunRequest, p: Plan, steps: list[Step], in_process: str | None) -> None:
    """What the plan cannot be run with, refused before any file is written;
    ``in_process``: the in-process vehicle's controller (known now), or None."""
    unknown = sorted(set(request.fail_stations) - {st.id for st in p.stations})
    if unknown:
        ids = ", ".join(st.id for st in p.stations)
        raise UsageError(
            f"--fail-station {', '.join(unknown)}: the plan has no such station; "
            f"its stations: {ids}"
        )
    if in_process is not None:
        missing = missing_capability(p.name, steps, Capabilities.of(controller_params(in_process)))
        if missing is not None:
            raise UsageError(missing)
    if request.robot is not None and any(step.kind == "check" for step in steps):
        raise UsageError(
            f"{request.plan} has landmark checks, and the robot protocol has no landmark "
            "sightings yet: run it with the simulated robot, or a plan without checks"
        )


def _open_run_dir(
    request: RunRequest, plan: Plan, meta: RunMeta, steps: int
) -> tuple[RunDir, RunMeta, Checkpoint | None]:
    """A new run directory, or the resumed run's with its checkpoint (RunDirError)."""
    if request.resume is not None:
        return resume_run(
            request.resume,
            meta.plan_hash,
            steps,
            seed=meta.seed,
            check=lambda checkpoint: restore_results(checkpoint, plan),
        )
    return start_run(request.out_dir, plan.name, meta), meta, None


def _refuse_in_keep_out(p: Plan, checkpoint: Checkpoint | None) -> None:
    """Never start or resume with the vehicle's footprint in a keep-out zone."""
    pose = checkpoint.estimated if checkpoint is not None else p.start.pose
    zone = keep_out_at(p, pose)
    if zone is not None:
        raise Refused(
            f"the vehicle stands in keep-out zone '{zone.name}' (its footprint at "
            f"({pose.x_m:.2f}, {pose.y_m:.2f})): move it out under hand control, set its "
            "pose, then resume; nothing moved"
        )


def _open_instruments(
    link: VehicleLink,
    plan: Plan,
    meta: RunMeta,
    checkpoint: Checkpoint | None,
    request: RunRequest,
    say: Say,
) -> tuple[InstrumentRig | None, TcpRobot | None]:
    """The run's total station and robot (its own or, on resume, the run's); the link
    is closed when either cannot be opened."""
    rig = robot = None
    try:
        if meta.instrument is not None and not link.capabilities.fuses:
            raise UsageError(
                "the vehicle's controller does not fuse fixes (the paper's): serve it with "
                "the improved controller to use a total station"
            )
        if meta.instrument is not None:
            at = checkpoint.estimated if checkpoint is not None else plan.start.pose
            setup = Path(meta.instrument_setup) if meta.instrument_setup else None
            rig = open_instrument(meta.instrument, setup, link, (at.x_m, at.y_m), say)
        if meta.robot is not None:
            robot = open_robot(meta.robot, request.robot_secret_file, say)
    except BaseException:
        if rig is not None:
            rig.station.close()
        link.close()
        raise
    return rig, robot


def _aborted(mission: MissionRun) -> str:
    """After a second Ctrl-C: where the run stands on disk, and how to go on."""
    try:
        checkpoint = mission.run_dir.read_checkpoint() or mission.checkpoint
    except (OSError, ValueError, KeyError, TypeError):
        checkpoint = mission.checkpoint
    index = 0 if checkpoint is None else checkpoint.next_step
    what = mission.steps[index].describe() if index < len(mission.steps) else "the end"
    return (
        f"mission aborted by a second Ctrl-C; the run stands at step {index} "
        f"({what}), its files are closed; the vehicle was told to stop (over TCP the "
        f"vehicle stops when the link closes). Resume with --resume {mission.run_dir.path}"
    )
