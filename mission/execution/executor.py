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
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import Enum
from typing import Any, Literal

from mission.execution.approach import ApproachParams, StationApproach, approach_sign
from mission.execution.checks import landmark_check
from mission.execution.integrity import IntegrityKeeper, IntegrityParams
from mission.execution.moves import command_for
from mission.execution.work import StationWork, robot_holds
from mission.files.rundir import Checkpoint, RunDir, free_bytes, is_disk_full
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
from vehicle.pose import wrap_angle
from vehicle.status import State

__all__ = [
    "Executor",
    "MissionReport",
    "StationResult",
    "StopCause",
    "Verdict",
    "missing_capability",
    "verdict",
]

DISK_RESERVE_BYTES = 8_000_000  # stop at a step boundary with less free: room to checkpoint


# A station's work: not yet started, done, failed (the robot), or cut off by the operator.
WorkResult = Literal["pending", "done", "failed", "interrupted"]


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


class Verdict(Enum):
    """What is known of a station's placement, from the estimate and its uncertainty."""

    WITHIN = "within"  # the estimated placement plus its 95 % radius is inside tolerance
    UNVERIFIED = "unverified"  # the uncertainty is too large to tell
    OUTSIDE = "outside"  # the estimated placement itself is beyond the tolerance


def verdict(placement_m: float, uncertainty_m: float | None, tolerance_m: float) -> Verdict:
    """A station's verdict; without an uncertainty nothing can be verified."""
    if placement_m > tolerance_m:
        return Verdict.OUTSIDE
    if uncertainty_m is None or placement_m + uncertainty_m > tolerance_m:
        return Verdict.UNVERIFIED
    return Verdict.WITHIN


class StopCause(Enum):
    """Why a mission stopped before its end: what the operator must see to."""

    VEHICLE = "vehicle"  # an e-stop or a fault of the vehicle: reset it, then resume
    ROBOT = "robot"  # the robot failed at a station or could not sight a landmark
    LINK = "link"  # the vehicle stopped answering
    OPERATOR = "operator"  # Ctrl-C: a controlled stop
    REFUSED = "refused"  # the vehicle refused a command of the plan
    DISK_FULL = "disk_full"  # the run's files could not be written: free space, then resume
    COLLISION = "collision"  # the simulated vehicle's true footprint touched the site
    INTEGRITY = "integrity"  # the uncertainty no longer fit the room: re-localise, resume


@dataclass
class StationResult:
    """One station as the report shows it."""

    id: str
    estimated: tuple[float, float, float] | None = None  # x, y, heading (rad)
    measured: tuple[float, float, float] | None = None
    work: WorkResult = "pending"
    time_s: float = 0.0
    planned: tuple[float, float] | None = None  # where the plan puts the station
    uncertainty_m: float | None = None  # the estimate's 95 % radius when measured
    tolerance_m: float | None = None

    @property
    def estimated_placement_m(self) -> float | None:
        """How far the estimate says the vehicle stood from the planned station."""
        if self.planned is None or self.estimated is None:
            return None
        return math.hypot(self.estimated[0] - self.planned[0], self.estimated[1] - self.planned[1])

    @property
    def verdict(self) -> Verdict | None:
        """Within, unverified or outside its tolerance; None before it was reached."""
        placement = self.estimated_placement_m
        if placement is None or self.tolerance_m is None:
            return None
        return verdict(placement, self.uncertainty_m, self.tolerance_m)

    @property
    def truth_within(self) -> bool | None:
        """Simulator only: whether the vehicle really stood within the tolerance."""
        error = self.placement_error_m
        if error is None or self.tolerance_m is None:
            return None
        return error <= self.tolerance_m

    @property
    def placement_error_m(self) -> float | None:
        """How far the vehicle really stood from the planned station (simulator only)."""
        if self.planned is None or self.measured is None:
            return None
        return math.hypot(self.measured[0] - self.planned[0], self.measured[1] - self.planned[1])

    @property
    def error_m(self) -> float | None:
        if self.estimated is None or self.measured is None:
            return None
        return math.hypot(
            self.estimated[0] - self.measured[0], self.estimated[1] - self.measured[1]
        )

    @property
    def heading_error_deg(self) -> float | None:
        if self.estimated is None or self.measured is None:
            return None
        return math.degrees(wrap_angle(self.estimated[2] - self.measured[2]))

    def to_json(self) -> dict[str, Any]:
        def pose(p: tuple[float, float, float] | None) -> dict[str, float] | None:
            if p is None:
                return None
            return {
                "x_m": round(p[0], 4),
                "y_m": round(p[1], 4),
                "heading_deg": round(math.degrees(p[2]), 3),
            }

        error = self.error_m
        heading = self.heading_error_deg
        return {
            "id": self.id,
            "estimated": pose(self.estimated),
            "measured": pose(self.measured),
            "error_m": None if error is None else round(error, 4),
            "heading_error_deg": None if heading is None else round(heading, 3),
            "work": self.work,
            "time_s": round(self.time_s, 1),
            "planned": None
            if self.planned is None
            else {"x_m": round(self.planned[0], 4), "y_m": round(self.planned[1], 4)},
            "placement_error_m": None
            if self.placement_error_m is None
            else round(self.placement_error_m, 4),
            "estimated_placement_m": None
            if self.estimated_placement_m is None
            else round(self.estimated_placement_m, 4),
            "uncertainty_m": None if self.uncertainty_m is None else round(self.uncertainty_m, 4),
            "tolerance_m": self.tolerance_m,
            "verdict": None if self.verdict is None else self.verdict.value,
            "truth_within": self.truth_within,
        }

    @staticmethod
    def from_json(data: dict[str, Any]) -> StationResult:
        """A result as the checkpoint keeps it; ValueError saying what is wrong."""

        def number(value: object, what: str) -> float:
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ValueError(f"{what} must be a number, not {value!r}")
            if not math.isfinite(value):
                raise ValueError(f"{what} must be finite")
            return float(value)

        def pose(p: object, what: str) -> tuple[float, float, float] | None:
            if p is None:
                return None
            if not isinstance(p, dict):
                raise ValueError(f"{what} must be an object with x_m, y_m, heading_deg")
            return (
                number(p.get("x_m"), f"{what}.x_m"),
                number(p.get("y_m"), f"{what}.y_m"),
                math.radians(number(p.get("heading_deg"), f"{what}.heading_deg")),
            )

        def optional(value: object, what: str) -> float | None:
            return None if value is None else number(value, what)

        said = data.get("work")
        said = "pending" if said == "skipped" else said  # older run files' word for it
        works: dict[object, WorkResult] = {
            "pending": "pending",
            "done": "done",
            "failed": "failed",
            "interrupted": "interrupted",
        }
        if said not in works:
            raise ValueError(f"work must be pending, done, failed or interrupted, not {said!r}")
        work = works[said]
        sid = data.get("id")
        if not isinstance(sid, str):
            raise ValueError(f"id must be a station id, not {sid!r}")
        at = data.get("planned")
        if at is not None and not isinstance(at, dict):
            raise ValueError("planned must be an object with x_m, y_m")
        planned = (
            None
            if at is None
            else (number(at.get("x_m"), "planned.x_m"), number(at.get("y_m"), "planned.y_m"))
        )
        return StationResult(
            sid,
            pose(data.get("estimated"), "estimated"),
            pose(data.get("measured"), "measured"),
            work,
            number(data.get("time_s", 0.0), "time_s"),
            planned,
            optional(data.get("uncertainty_m"), "uncertainty_m"),
            optional(data.get("tolerance_m"), "tolerance_m"),
        )


def restore_results(checkpoint: Checkpoint, plan: Plan) -> dict[str, StationResult]:
    """The station results a checkpoint holds; ValueError naming the station and what
    is wrong with it (an edited or damaged checkpoint is not trusted)."""
    known = {s.id for s in plan.stations}
    results = {}
    for sid, data in checkpoint.stations.items():
        if sid not in known:
            raise ValueError(f"station {sid!r} is not in the plan")
        try:
            results[sid] = StationResult.from_json(data)
        except ValueError as exc:
            raise ValueError(f"station {sid}: {exc}") from None
        if results[sid].id != sid:
            raise ValueError(f"station {sid}: its result names {results[sid].id!r}")
    return results


@dataclass
class MissionReport:
    """How the mission went."""

    plan: str
    completed: bool
    stations: list[StationResult]
    duration_s: float
    run_dir: str
    cause: StopCause | None = None  # None: completed
    reason: str = ""
    next_step: int = 0
    tolerance_m: float = 0.0
    # Run files that could not be written (a full disk), each with the reason.
    unwritten: list[str] = field(default_factory=list)

    @property
    def unsettled(self) -> list[StationResult]:
        """The stations that are not known to be done within tolerance: failed, or
        with a verdict other than ``within``."""
        return [s for s in self.stations if s.work != "done" or s.verdict is not Verdict.WITHIN]

    def to_json(self) -> dict[str, Any]:
        return {
            "plan": self.plan,
            "completed": self.completed,
            "all_within": self.completed and not self.unsettled,
            "cause": None if self.cause is None else self.cause.value,
            "stations": [s.to_json() for s in self.stations],
            "duration_s": round(self.duration_s, 1),
            "run_dir": self.run_dir,
            "reason": self.reason,
            "unwritten": self.unwritten,
        }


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

    def _log(self, event: str, **data: Any) -> None:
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
            self._log("mission_refused", step=start_index, reason=refused)
            return self._report(results, started_s, False, StopCause.REFUSED, refused, start_index)
        self._at = start_index
        try:
            self._log(
                "mission_start" if checkpoint is None else "mission_resume",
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
            self._log("step_start", step=index, kind=step.kind, what=step.describe())
            resumed = index == start_index and checkpoint is not None
            outcome = self._carry_out(step, results, resumed=resumed)
            self._log("step_end", step=index, outcome=outcome.kind, detail=outcome.detail)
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
        self._log("mission_end", completed=True)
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
            self._log("mission_stopped", step=index, outcome="disk_full", reason=reason)
        return self._report(results, started_s, False, StopCause.DISK_FULL, reason, index)

    def _interrupted(
        self, index: int, results: dict[str, StationResult], started_s: float, why: str
    ) -> MissionReport:
        """Ctrl-C: checkpoint at step ``index`` (resume carries it out) and report."""
        self._checkpoint(index, results, started_s)
        reason = f"interrupted {why}; resume with --resume {self.run.path}"
        self._log("mission_stopped", step=index, outcome="interrupted", reason=reason)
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
        self._log("legs_reread", legs=status.legs.value, state=status.state.value)
        if status.state in (State.ESTOPPED, State.FAULT):
            return Outcome(
                "estop" if status.state is State.ESTOPPED else "fault",
                f"the vehicle is {status.state.value}: reset it before resuming",
                status,
            )
        next_kind = self.steps[index].kind if index < len(self.steps) else None
        if status.legs is not LegPosition.UP and next_kind in ("line", "turn", "set_pose"):
            outcome = self.link.execute(LegsUp())
            self._log("legs_raised_on_resume", outcome=outcome.kind)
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
        self._log("mission_stopped", step=index, outcome=outcome.kind, reason=reason)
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
        self._log("collision", step=index, contact=contact)
        self._log("mission_stopped", step=index, outcome="collision", reason=reason)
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
            self.run.write_report(report.to_json())
        except OSError as exc:
            if not is_disk_full(exc):
                raise
            report.unwritten.append(f"{self.run.report_path.name} ({exc.strerror})")
        return report
