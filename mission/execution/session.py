"""One run of a mission, wired: the executor, the robot, the recording, the odometry log.

``trackpilot run`` checks its options, opens the run directory and the vehicle, and
calls :func:`carry_out`; everything that observes the run (the recording, the
odometry log for ``trackpilot calibrate``) is attached here, and closed here whatever
way the run ends.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from mission.execution.executor import Executor
from mission.files.odometry_log import OdometryLog, SurveyParams
from mission.files.records import Checkpoint, Event, MissionReport, RunMeta, StationResult
from mission.files.rundir import RecordingError, RunDir, is_disk_full
from mission.instruments.feed import FixFeed, InstrumentRig
from mission.links.vehicle_link import InProcessLink, LinkStatus, VehicleLink
from mission.plan import CheckResult
from mission.plan.compile import Step
from mission.plan.model import Plan
from mission.robot.link import RobotLink, SimulatedRobot
from vehicle.sim.experiments import run_rng

if TYPE_CHECKING:
    from mission.files.recording import Recorder

__all__ = ["MissionRun", "Progress", "carry_out"]

Progress = Callable[[Step, LinkStatus, dict[str, StationResult]], None]


@dataclass(kw_only=True)
class MissionRun:
    """Everything a run is made of, opened and checked."""

    plan: Plan
    checked: CheckResult
    steps: list[Step]
    run_dir: RunDir
    meta: RunMeta
    checkpoint: Checkpoint | None
    link: VehicleLink
    record: bool = True
    view: bool = False
    serve: bool = False
    # Each station's predicted 95 % error ellipse, drawn into the recording (None: none).
    predicted: dict[str, tuple[float, float, float, float, float]] | None = None
    skip_failed: bool = False
    fail_stations: frozenset[str] = field(default_factory=frozenset)
    instrument: InstrumentRig | None = None  # a total station set up for the run
    robot: RobotLink | None = None  # the robot over the wire; None: the simulated one


def carry_out(
    run: MissionRun,
    *,
    should_stop: Callable[[], bool],
    progress: Progress | None = None,
    on_serving: Callable[[str], None] | None = None,
    closing: threading.Event | None = None,
    on_recording_failed: Callable[[str], None] | None = None,
) -> MissionReport:
    """Carry the plan out from the start or the checkpoint; the report. The link is
    closed and every observer's file finished, whatever way the run ends; ``closing``
    is set while they are (an abort must wait for it)."""
    unwritten: list[str] = []
    recorder = None
    if run.record or run.view or run.serve:
        try:
            recorder = _recorder(run, on_serving)
        except RecordingError as exc:
            # The mission does not depend on its recording: it goes on, and says so.
            unwritten.append(str(exc))
            if on_recording_failed is not None:
                on_recording_failed(str(exc))
    robot = run.robot or SimulatedRobot(
        run.run_dir.robot_journal,
        run.fail_stations,
        rng=run_rng(run.meta.seed, "robot", run.meta.resumes),
    )
    executor = Executor(
        run.plan,
        run.meta.plan_hash,
        run.steps,
        run.link,
        robot,
        run.run_dir,
        skip_failed=run.skip_failed,
        should_stop=should_stop,
        progress=progress,
        hold_line=run.link.holds_line,
        clearance_m=run.checked.clearance_by_item(),
    )
    odometry = _odometry(run.link, run.meta)
    _observe_stations(executor, run.plan, recorder, odometry)
    feed = _feed(run, executor)
    try:
        report = executor.run_mission(run.checkpoint)
    finally:
        if closing is not None:
            closing.set()
        run.link.pump = None
        if feed is not None:
            feed.close()
        robot.close()
        run.link.close()
        # Each file is finished on its own: one that cannot be written (a full disk)
        # does not keep the others from being finished, and is named in the report.
        if odometry is not None:
            name = run.meta.numbered("odometry", ".npz")
            try:
                odometry.write(run.run_dir.path / name)
            except OSError as exc:
                if not is_disk_full(exc):
                    raise
                unwritten.append(f"{name} ({exc.strerror})")
        if recorder is not None:
            try:
                recorder.close()
            except RecordingError as exc:
                unwritten.append(str(exc))
    report.unwritten.extend(unwritten)
    return report


def _feed(run: MissionRun, executor: Executor) -> FixFeed | None:
    """The total station's fixes into the vehicle link, pumped by it (mission/instruments/feed.py):
    in a thread on a real clock, in order on the in-process simulated clock."""
    rig = run.instrument
    if rig is None:
        return None
    link = run.link
    executor.log(Event.TS_SETUP, **rig.report.to_json())
    feed = FixFeed(
        rig.station,
        link,
        executor.log,
        clock=rig.clock,
        threaded=not isinstance(link, InProcessLink),
        poll_period_s=1.0 / rig.poll_hz,
    )
    link.pump = feed.pump
    executor.alarm = lambda: feed.alarm
    return feed


def _recorder(run: MissionRun, on_serving: Callable[[str], None] | None) -> Recorder:
    from mission.files.recording import open_recorder

    name = run.meta.recording_name
    recorder, address = open_recorder(
        run.run_dir.path / name,
        run_key=run.meta.run_key,
        plan=run.plan,
        checked=run.checked,
        link=run.link,
        view=run.view,
        serve=run.serve,
    )
    if address is not None and on_serving is not None:
        on_serving(address)
    if run.predicted:
        recorder.log_prediction(run.predicted)
    return recorder


def _odometry(link: VehicleLink, meta: RunMeta) -> OdometryLog | None:
    """Every step's dead reckoning and the stations as a surveyor measures them, for
    trackpilot calibrate (in process only: the network link does not carry the steps)."""
    if not isinstance(link, InProcessLink):
        return None
    survey_rng = run_rng(meta.seed, "survey", meta.resumes)
    odometry = OdometryLog(link.controller.params, SurveyParams(), survey_rng)
    link.observers.append(odometry.observe)
    return odometry


def _observe_stations(
    executor: Executor, plan: Plan, recorder: Recorder | None, odometry: OdometryLog | None
) -> None:
    """The executor's records and stations to the recording and the odometry log."""
    if recorder is not None:
        executor.on_record = recorder.log_record
    if recorder is None and odometry is None:
        return

    def station_observed(time_s: float, s: StationResult) -> None:
        if recorder is not None:
            recorder.log_station(time_s, s.id, s.estimated, s.measured, plan.tolerance_m)
        if odometry is not None and s.measured is not None:
            odometry.measured(time_s, s.measured)

    executor.on_station = station_observed
