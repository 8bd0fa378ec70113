"""The executor: a checked plan, carried out station by station through the links.

It owns the mission's state machine: one command at a time, followed to its end;
at each station legs down, the robot's work, legs up; a checkpoint after every
step, bound to the plan's hash, so that a mission stopped by an e-stop, a fault,
a robot failure, a lost link or Ctrl-C can be resumed at the interrupted step,
neither repeating nor skipping a station.

Lines are sent as the distance from the vehicle's estimate to the step's nominal
end, along the step's heading: the vehicle's own along-track stop error does not
accumulate from line to line, and an interrupted line resumes with what is left.
With ``hold_line`` (the improved controller) each line also carries the planned
line itself, so that after a landmark check or a fix has corrected the estimate the
remaining moves steer the vehicle onto the plan's true lines and stations. At a
check the robot measures the landmarks and the vehicle fuses the measurements.
Before a station's legs go down the vehicle is manoeuvred onto it when the estimate
shows it beside it (mission/execution/approach.py); while a move runs its uncertainty is held
against the room the plan has (mission/execution/integrity.py); a simulated vehicle's bumper
ends the run with a collision naming what it touched.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from mission.execution.approach import ApproachParams, StationApproach, approach_sign
from mission.execution.checks import landmark_check
from mission.execution.integrity import IntegrityKeeper, IntegrityParams
from mission.execution.moves import command_for
from mission.execution.work import StationWork, robot_holds
from mission.files.records import (
    Checkpoint,
    Event,
    MissionReport,
    StationResult,
    StopCause,
    restore_results,
)
from mission.files.rundir import RunDir, free_bytes, is_disk_full
from mission.links.vehicle_link import Capabilities, LinkStatus, Outcome, VehicleLink
from mission.plan.compile import (
    CheckStep,
    LegsDownStep,
    LegsUpStep,
    LineStep,
    SetPoseStep,
    Step,
    TurnStep,
    WorkStep,
)
from mission.plan.model import Plan
from mission.robot.link import RobotLink
from vehicle import LegsUp
from vehicle.legs import LegPosition
from vehicle.status import State

__all__ = ["Executor", "missing_capability"]

DISK_RESERVE_BYTES = 8_000_000  # stop at a step boundary with less free: room to checkpoint


def missing_capability(plan_name: str, steps: list[Step], capabilities: Capabilities) -> str | None:
    """Why a vehicle with ``capabilities`` cannot carry out these steps, or None: the
    same words in process and over the network, said before anything moves."""
    if any(isinstance(s, CheckStep) for s in steps) and not capabilities.fuses:
        return (
            f"{plan_name!r} has landmark checks, which need a controller that fuses "
            "measurements; this vehicle's does not (the paper's): use the improved "
            "controller (run --controller improved, or vehicle serve --controller improved)"
        )
    return None


def contact_of(outcome: Outcome, link: VehicleLink) -> str | None:
    """What the simulated vehicle touched when it stopped, if that is why it stopped."""
    if outcome.kind not in ("estop", "fault"):
        return None
    return (outcome.status if outcome.status is not None else link.status()).contact


def collision_reason(contact: str, index: int, what: str, status: LinkStatus) -> str:
    """What a collision's report says, and what to do about it."""
    at = status.truth
    where = "" if at is None else f" with its centre at ({at.x_m:.3f}, {at.y_m:.3f})"
    return (
        f"collision at step {index} ({what}): the vehicle touched {contact}{where}, and "
        "its bumper stopped it. Neither the route nor the vehicle's accuracy kept it "
        "clear there: check the plan with `trackpilot validate PLAN --predict`; on a "
        "real vehicle, drive it clear by hand before anything else"
    )


def vehicle_refusal(link: VehicleLink, steps: list[Step], checkpoint: Checkpoint) -> str | None:
    """Why the vehicle found cannot carry on the checkpoint's run, or None."""
    identity, status = link.identity, link.status()
    if checkpoint.unit and identity.unit != checkpoint.unit:
        return (
            f"this is vehicle {identity.unit!r}, the run was on {checkpoint.unit!r}: "
            "resume it on its own vehicle"
        )
    # The plan's own start pose comes first: nothing to re-localise before it.
    sets_pose = checkpoint.next_step < len(steps) and isinstance(
        steps[checkpoint.next_step], SetPoseStep
    )
    if not status.pose_known and not sets_pose:
        restarted = checkpoint.session and identity.session != checkpoint.session
        why = "it was restarted since the run stopped, and " if restarted else ""
        return (
            f"the vehicle does not know where it stands ({why}its pose is not known): "
            "re-localise it first, with `trackpilot vehicle set-pose X Y HEADING_DEG` "
            "from a survey of where it stands, or a landmark check or total-station "
            "fix; then resume"
        )
    return None


@dataclass
class Executor:
    """Carries out the compiled steps of a plan."""

    plan: Plan
    plan_hash: str
    steps: list[Step]
    link: VehicleLink
    robot: RobotLink
    run: RunDir
    skip_failed: bool = False
    should_stop: Callable[[], bool] = field(default=lambda: False)
    progress: Callable[[Step, LinkStatus, dict[str, StationResult]], None] | None = None
    robot_timeout_s: Callable[[float], float] = field(default=lambda d: 2.0 * d + 60.0)
    # For tests: called at each step boundary with the step index (a simulated kill).
    boundary_hook: Callable[[int], None] | None = None
    # Observers (the recorder): every log record, and every station as it is measured.
    on_record: Callable[[dict[str, Any]], None] | None = None
    on_station: Callable[[float, StationResult], None] | None = None
    # Send each line with the planned line as its reference (re-planning after fixes).
    hold_line: bool = False
    # Free bytes on the run directory's disk (injected in tests; default: the disk's).
    free_bytes: Callable[[], int] | None = None
    # Manoeuvre onto a station the estimate shows it beside (with ``hold_line``).
    approach: ApproachParams | None = field(default_factory=ApproachParams)
    # Each route item's least clearance (the plan checker's), for position integrity:
    # without it moves are not watched.
    clearance_m: dict[int, float | None] | None = None
    integrity: IntegrityParams = field(default_factory=IntegrityParams)
    # Why the estimate is no longer to be trusted (the total station disagrees), or None.
    alarm: Callable[[], str | None] | None = None
    _at: int = field(default=0, init=False, repr=False)  # the step under way

    def _log(self, event: Event, **data: Any) -> None:
        record = {"t": round(self.link.status().time_s, 3), "event": event, **data}
        self.run.log(record)
        if self.on_record is not None:
            self.on_record(record)

    log = _log  # for the run's other writers (the total station's feed)

    def _checkpoint(
        self, next_step: int, results: dict[str, StationResult], started_s: float
    ) -> None:
        status = self.link.status()
        self.run.write_checkpoint(
            Checkpoint(
                plan_hash=self.plan_hash,
                plan_name=self.plan.name,
                next_step=next_step,
                stations={k: v.to_json() for k, v in results.items()},
                estimated=status.pose,
                truth=status.truth,
                legs=status.legs,
                elapsed_s=status.time_s - started_s,
                unit=self.link.identity.unit,
                session=self.link.identity.session,
                pose_known=status.pose_known,
                covariance=status.covariance,
            )
        )

    def run_mission(self, checkpoint: Checkpoint | None = None) -> MissionReport:
        """Run from the start, or from ``checkpoint``'s next step."""
        results: dict[str, StationResult] = {}
        start_index = 0
        elapsed_before = 0.0
        if checkpoint is not None:
            start_index = checkpoint.next_step
            results = restore_results(checkpoint, self.plan)
            elapsed_before = checkpoint.elapsed_s
        started_s = self.link.status().time_s - elapsed_before
        refused = missing_capability(self.plan.name, self.steps, self.link.capabilities)
        if refused is None and checkpoint is not None:
            refused = vehicle_refusal(self.link, self.steps, checkpoint)
        if refused is not None:
            # Nothing moved, and the checkpoint stays as it was for a later resume.
            self._log(Event.MISSION_REFUSED, step=start_index, reason=refused)
            return self._report(results, started_s, False, StopCause.REFUSED, refused, start_index)
        self._at = start_index
        try:
            self._log(
                Event.MISSION_START if checkpoint is None else Event.MISSION_RESUME,
                plan=self.plan.name,
                step=start_index,
            )
            if checkpoint is not None:
                outcome = self._reread_legs(start_index)
                if outcome is not None:
                    return self._stopped(outcome, start_index, results, started_s)
            return self._steps_from(start_index, results, started_s, checkpoint)
        except OSError as exc:
            if not is_disk_full(exc):
                raise
            what = exc.filename or "a run file"
            return self._disk_full(
                self._at, results, started_s, f"writing {what} failed ({exc.strerror})"
            )

    def _steps_from(
        self,
        start_index: int,
        results: dict[str, StationResult],
        started_s: float,
        checkpoint: Checkpoint | None,
    ) -> MissionReport:
        index = start_index
        while index < len(self.steps):
            self._at = index
            if self.boundary_hook is not None:
                self.boundary_hook(index)
            step = self.steps[index]
            if self.should_stop():
                return self._interrupted(
                    index, results, started_s, f"by the operator before step {index}"
                )
            free = self.free_bytes() if self.free_bytes else free_bytes(self.run.path)
            if free is not None and free < DISK_RESERVE_BYTES:
                # Stop while there is room for the checkpoint: a step carried out but
                # not recorded would be repeated by the resume.
                return self._disk_full(
                    index,
                    results,
                    started_s,
                    f"only {free / 1e6:.1f} MB are left on the disk (the run keeps "
                    f"{DISK_RESERVE_BYTES / 1e6:.0f} MB in hand)",
                )
            self._log(Event.STEP_START, step=index, kind=step.kind, what=step.describe())
            resumed = index == start_index and checkpoint is not None
            outcome = self._carry_out(step, results, resumed=resumed)
            self._log(Event.STEP_END, step=index, outcome=outcome.kind, detail=outcome.detail)
            if outcome.kind == "stopped":
                # Ctrl-C mid-move: the vehicle ramped to a stop; resume finishes the step.
                return self._interrupted(
                    index,
                    results,
                    started_s,
                    f"by the operator at step {index} ({step.describe()})",
                )
            if outcome.kind != "done":
                return self._stopped(outcome, index, results, started_s)
            if isinstance(step, LegsDownStep):
                results.setdefault(step.station.id, StationResult(step.station.id))
            index += 1
            self._checkpoint(index, results, started_s)
        report = self._report(results, started_s, True, None, "", index)
        self._log(Event.MISSION_END, completed=True)
        return report

    def _disk_full(
        self, index: int, results: dict[str, StationResult], started_s: float, why: str
    ) -> MissionReport:
        """The run's files cannot be written: the vehicle stands (writes happen between
        moves and while it is idle); checkpoint if there is still room, and report."""
        try:
            self._checkpoint(index, results, started_s)
            kept = f"the run is checkpointed at step {index}"
        except OSError:
            kept = "the last checkpoint that could be written stands"
        reason = (
            f"the disk is full at step {index}: {why}; {kept}. Free space on the disk of "
            f"{self.run.path}, then resume with --resume {self.run.path}"
        )
        with contextlib.suppress(OSError):
            self._log(Event.MISSION_STOPPED, step=index, outcome="disk_full", reason=reason)
        return self._report(results, started_s, False, StopCause.DISK_FULL, reason, index)

    def _interrupted(
        self, index: int, results: dict[str, StationResult], started_s: float, why: str
    ) -> MissionReport:
        """Ctrl-C: checkpoint at step ``index`` (resume carries it out) and report."""
        self._checkpoint(index, results, started_s)
        reason = f"interrupted {why}; resume with --resume {self.run.path}"
        self._log(Event.MISSION_STOPPED, step=index, outcome="interrupted", reason=reason)
        return self._report(results, started_s, False, StopCause.OPERATOR, reason, index)

    # --- steps ---------------------------------------------------------------

    def _carry_out(
        self, step: Step, results: dict[str, StationResult], *, resumed: bool
    ) -> Outcome:
        """One step: the robot's (work, check), or a vehicle command followed to its end."""
        why = self.alarm() if self.alarm is not None else None
        if why is not None:
            return Outcome("integrity", why, self.link.status())
        if isinstance(step, WorkStep):
            return self._work(step, results)
        if isinstance(step, CheckStep):
            return self._check(step)
        if isinstance(step, LegsDownStep | LegsUpStep | LineStep | TurnStep):
            held = robot_holds(self.link, self.robot, self._log, self.should_stop)
            if held is not None:
                return held
        if isinstance(step, LegsDownStep) and self.hold_line and self.approach is not None:
            outcome = self._approach(step, self.approach)
            if outcome.kind != "done":
                return outcome
        item = step.item
        clearance = (
            None if self.clearance_m is None or item is None else self.clearance_m.get(item.index)
        )
        if isinstance(step, LineStep | TurnStep) and clearance is not None:
            keeper = IntegrityKeeper(
                self.link, self.robot, self.plan, self.integrity, self._log, self.should_stop
            )
            progress = self._progress_cb(step, results)
            return keeper.follow(step, clearance, self.hold_line, resumed, progress)
        command = command_for(step, self.link.status(), hold_line=self.hold_line, resumed=resumed)
        if command is None:
            return Outcome("done", "nothing left to do")
        return self.link.execute(
            command, should_stop=self.should_stop, progress=self._progress_cb(step, results)
        )

    def _approach(self, step: LegsDownStep, params: ApproachParams) -> Outcome:
        """Onto the station before the legs go down (mission/execution/approach.py)."""
        before = self.steps[self._at - 1] if self._at > 0 else None
        check = before if isinstance(before, CheckStep) else None
        return StationApproach(
            self.link,
            self.plan,
            params,
            log=self._log,
            recheck=None if check is None else (lambda: self._check(check)),
            should_stop=self.should_stop,
        ).run(step, approach_sign(self.steps, self._at))

    def _reread_legs(self, index: int) -> Outcome | None:
        """On resume, read the legs before anything moves; raise them if a move is next."""
        status = self.link.status()
        self._log(Event.LEGS_REREAD, legs=status.legs.value, state=status.state.value)
        if status.state in (State.ESTOPPED, State.FAULT):
            return Outcome(
                "estop" if status.state is State.ESTOPPED else "fault",
                f"the vehicle is {status.state.value}: reset it before resuming",
                status,
            )
        next_kind = self.steps[index].kind if index < len(self.steps) else None
        if status.legs is not LegPosition.UP and next_kind in ("line", "turn", "set_pose"):
            outcome = self.link.execute(LegsUp())
            self._log(Event.LEGS_RAISED_ON_RESUME, outcome=outcome.kind)
            return None if outcome.kind == "done" else outcome
        return None

    def _work(self, step: WorkStep, results: dict[str, StationResult]) -> Outcome:
        station = step.station
        result = results.setdefault(station.id, StationResult(station.id))
        result.planned = (step.pose_after.x_m, step.pose_after.y_m)
        result.tolerance_m = self.plan.tolerance_m
        return StationWork(
            self.link,
            self.robot,
            self._log,
            self.should_stop,
            self.robot_timeout_s(station.duration_s),
            self.skip_failed,
            measure=lambda status: self._measure(result, status),
        ).run(station, result)

    def _check(self, step: CheckStep) -> Outcome:
        """The robot sights the check's landmarks; the vehicle fuses what it measured."""
        names = step.check.landmarks
        landmarks = [lm for i in names if (lm := self.plan.site.landmark(i)) is not None]
        what = f"check at step {step.index} ({', '.join(names)})"
        return landmark_check(self.link, self.robot, landmarks, what, self._log)

    def _measure(self, result: StationResult, status: LinkStatus) -> None:
        self._measure_only(result, status)
        if self.on_station is not None:
            self.on_station(status.time_s, result)

    def _measure_only(self, result: StationResult, status: LinkStatus) -> None:
        result.estimated = (status.x_m, status.y_m, status.heading_rad)
        cov = status.covariance
        result.uncertainty_m = None if cov is None else cov.radius95_m
        truth = status.truth
        result.measured = None if truth is None else (truth.x_m, truth.y_m, truth.heading_rad)

    def _progress_cb(
        self, step: Step, results: dict[str, StationResult]
    ) -> Callable[[LinkStatus], None] | None:
        if self.progress is None:
            return None
        progress = self.progress
        return lambda status: progress(step, status, results)

    # --- endings ---------------------------------------------------------------

    def _stopped(
        self, outcome: Outcome, index: int, results: dict[str, StationResult], started_s: float
    ) -> MissionReport:
        self._checkpoint(index, results, started_s)
        step = self.steps[index] if index < len(self.steps) else None
        what = step.describe() if step is not None else "the end"
        contact = contact_of(outcome, self.link)
        if contact is not None:
            return self._collided(contact, index, what, results, started_s)
        if outcome.kind == "integrity":
            cause = StopCause.INTEGRITY
            advice = (
                "re-localise the vehicle (a landmark check, a total-station fix, or "
                "`trackpilot vehicle set-pose X Y HEADING_DEG` from a survey), then resume"
            )
        elif outcome.kind == "link_lost":
            cause, advice = StopCause.LINK, "restore the link, then resume"
        elif outcome.robot:
            # --skip-failed passes over failed work, not over an arm left out.
            skip = " (or use --skip-failed)" if isinstance(step, WorkStep) else ""
            cause, advice = StopCause.ROBOT, f"resolve it, then resume{skip}"
        elif outcome.kind in ("estop", "fault"):
            cause, advice = StopCause.VEHICLE, "reset the vehicle, then resume"
        else:
            cause, advice = StopCause.REFUSED, "resolve it, then resume"
        reason = (
            f"{outcome.kind} at step {index} ({what}): {outcome.detail}; {advice} with "
            f"--resume {self.run.path}"
        )
        self._log(Event.MISSION_STOPPED, step=index, outcome=outcome.kind, reason=reason)
        return self._report(results, started_s, False, cause, reason, index)

    def _collided(
        self,
        contact: str,
        index: int,
        what: str,
        results: dict[str, StationResult],
        started_s: float,
    ) -> MissionReport:
        """The vehicle's bumper stopped it against the site: the run ends there."""
        reason = collision_reason(contact, index, what, self.link.status())
        self._log(Event.COLLISION, step=index, contact=contact)
        self._log(Event.MISSION_STOPPED, step=index, outcome="collision", reason=reason)
        return self._report(results, started_s, False, StopCause.COLLISION, reason, index)

    def _report(
        self,
        results: dict[str, StationResult],
        started_s: float,
        completed: bool,
        cause: StopCause | None,
        reason: str,
        next_step: int,
    ) -> MissionReport:
        ordered = [results[s.id] for s in self.plan.stations if s.id in results]
        report = MissionReport(
            self.plan.name,
            completed,
            ordered,
            self.link.status().time_s - started_s,
            str(self.run.path),
            cause,
            reason,
            next_step,
            self.plan.tolerance_m,
        )
        try:
            self.run.write_report(report)
        except OSError as exc:
            if not is_disk_full(exc):
                raise
            report.unwritten.append(f"{self.run.report_path.name} ({exc.strerror})")
        return report
