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
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import Enum
from typing import Any, Literal

from mission.links import LinkStatus, Outcome, VehicleLink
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
from mission.robot import RobotLink, SightingFailed, WorkOrder
from mission.runfiles import Checkpoint, RunDir
from vehicle import LegsUp, Line, Turn
from vehicle.commands import Command, Fix
from vehicle.legs import LegPosition
from vehicle.pose import wrap_angle
from vehicle.status import State

__all__ = ["Executor", "MissionReport", "StationResult", "StopCause"]

MIN_MOVE_M = 0.0005  # a remaining line shorter than this is not worth a command
MIN_TURN_RAD = math.radians(0.2)
WorkResult = Literal["done", "failed", "skipped"]


class StopCause(Enum):
    """Why a mission stopped before its end: what the operator must see to."""

    VEHICLE = "vehicle"  # an e-stop or a fault of the vehicle: reset it, then resume
    ROBOT = "robot"  # the robot failed at a station or could not sight a landmark
    LINK = "link"  # the vehicle stopped answering
    OPERATOR = "operator"  # Ctrl-C: a controlled stop
    REFUSED = "refused"  # the vehicle refused a command of the plan


@dataclass
class StationResult:
    """One station as the report shows it."""

    id: str
    estimated: tuple[float, float, float] | None = None  # x, y, heading (rad)
    measured: tuple[float, float, float] | None = None
    work: WorkResult = "skipped"
    time_s: float = 0.0
    planned: tuple[float, float] | None = None  # where the plan puts the station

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
        }

    @staticmethod
    def from_json(data: dict[str, Any]) -> StationResult:
        def pose(p: dict[str, float] | None) -> tuple[float, float, float] | None:
            if p is None:
                return None
            return (p["x_m"], p["y_m"], math.radians(p["heading_deg"]))

        return StationResult(
            data["id"],
            pose(data["estimated"]),
            pose(data["measured"]),
            data["work"],
            data.get("time_s", 0.0),
            None
            if data.get("planned") is None
            else (data["planned"]["x_m"], data["planned"]["y_m"]),
        )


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

    def to_json(self) -> dict[str, Any]:
        return {
            "plan": self.plan,
            "completed": self.completed,
            "stations": [s.to_json() for s in self.stations],
            "duration_s": round(self.duration_s, 1),
            "run_dir": self.run_dir,
            "reason": self.reason,
        }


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

    def _log(self, event: str, **data: Any) -> None:
        record = {"t": round(self.link.status().time_s, 3), "event": event, **data}
        self.run.log(record)
        if self.on_record is not None:
            self.on_record(record)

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
            )
        )

    def run_mission(self, checkpoint: Checkpoint | None = None) -> MissionReport:
        """Run from the start, or from ``checkpoint``'s next step."""
        results: dict[str, StationResult] = {}
        start_index = 0
        elapsed_before = 0.0
        if checkpoint is not None:
            start_index = checkpoint.next_step
            results = {k: StationResult.from_json(v) for k, v in checkpoint.stations.items()}
            elapsed_before = checkpoint.elapsed_s
        started_s = self.link.status().time_s - elapsed_before
        self._log(
            "mission_start" if checkpoint is None else "mission_resume",
            plan=self.plan.name,
            step=start_index,
        )
        if checkpoint is not None:
            outcome = self._reread_legs(start_index)
            if outcome is not None:
                return self._stopped(outcome, start_index, results, started_s)
        index = start_index
        while index < len(self.steps):
            if self.boundary_hook is not None:
                self.boundary_hook(index)
            step = self.steps[index]
            if self.should_stop():
                return self._interrupted(
                    index, results, started_s, f"stopped by the operator before step {index}"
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
                    f"stopped by the operator during step {index} ({step.describe()})",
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

    def _interrupted(
        self, index: int, results: dict[str, StationResult], started_s: float, why: str
    ) -> MissionReport:
        """Ctrl-C: checkpoint at step ``index`` (resume carries it out) and report."""
        self._checkpoint(index, results, started_s)
        return self._report(results, started_s, False, StopCause.OPERATOR, why, index)

    # --- steps ---------------------------------------------------------------

    def _carry_out(
        self, step: Step, results: dict[str, StationResult], *, resumed: bool
    ) -> Outcome:
        """One step: the robot's (work, check), or a vehicle command followed to its end."""
        if isinstance(step, WorkStep):
            return self._work(step, results)
        if isinstance(step, CheckStep):
            return self._check(step)
        command = self._command_for(step, resumed=resumed)
        if command is None:
            return Outcome("done", "nothing left to do")
        return self.link.execute(
            command, should_stop=self.should_stop, progress=self._progress_cb(step, results)
        )

    def _command_for(
        self, step: SetPoseStep | LineStep | TurnStep | LegsDownStep | LegsUpStep, *, resumed: bool
    ) -> Command | None:
        target = step.pose_after
        status = self.link.status()
        if isinstance(step, LineStep):
            # What is left to the nominal end, along the step's heading.
            c, s = math.cos(target.heading_rad), math.sin(target.heading_rad)
            remaining = (target.x_m - status.x_m) * c + (target.y_m - status.y_m) * s
            if abs(remaining) < MIN_MOVE_M:
                return None
            return Line(remaining, target) if self.hold_line else Line(remaining)
        if isinstance(step, TurnStep):
            if not resumed and not self.hold_line:
                return step.command
            # Resumed, or re-planned after fixes: turn to the planned heading.
            left = wrap_angle(target.heading_rad - status.heading_rad)
            if abs(left) < MIN_TURN_RAD:
                return None
            return Turn(left, step.command.radius_m)
        return step.command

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
        status = self.link.status()
        if status.legs is not LegPosition.DOWN:
            return Outcome(
                "fault",
                f"station {station.id}: legs are {status.legs.value}, not down: "
                "the robot may not work",
                status,
            )
        if self.robot.finished(station.id):
            # Resumed after a kill during work that the robot had in fact completed.
            self._log("work_already_done", station=station.id)
            result.work = "done"
            self._measure(result, status)
            return Outcome("done", "already done", status)
        order = WorkOrder(
            station.id, station.work, station.duration_s, status.x_m, status.y_m, status.heading_rad
        )
        self.robot.start(order, status.time_s)
        self._log("work_start", station=station.id, work=station.work)
        self._measure(result, status)
        started = status.time_s
        timeout = self.robot_timeout_s(station.duration_s)
        while True:
            state = self.robot.poll(self.link.status().time_s)
            if state == "done":
                result.work = "done"
                result.time_s = self.link.status().time_s - started
                self._log("work_done", station=station.id)
                return Outcome("done", "work done", self.link.status())
            if state == "failed" or self.link.status().time_s - started > timeout:
                why = (
                    "robot reported a failure"
                    if state == "failed"
                    else f"robot did not finish within {timeout:.0f} s"
                )
                self._log("work_failed", station=station.id, reason=why)
                result.time_s = self.link.status().time_s - started
                if self.skip_failed:
                    result.work = "failed"
                    return Outcome("done", why, self.link.status())
                return Outcome(
                    "fault", f"station {station.id}: {why}", self.link.status(), robot=True
                )
            if self.should_stop():
                return Outcome("stopped", "stopped by the operator during work", self.link.status())
            status = self.link.wait(min(1.0, max(0.05, station.duration_s / 20)))
            if status.state in (State.ESTOPPED, State.FAULT):
                return Outcome(
                    "estop" if status.state is State.ESTOPPED else "fault",
                    f"vehicle {status.state.value} during work",
                    status,
                )

    def _check(self, step: CheckStep) -> Outcome:
        """The robot sights the check's landmarks; the vehicle fuses what it measured."""
        item = step.check
        landmarks = [self.plan.site.landmark(i) for i in item.landmarks]
        status = self.link.status()
        what = f"check at step {step.index} ({', '.join(item.landmarks)})"
        try:
            measurements = self.robot.sight([lm for lm in landmarks if lm is not None], status)
        except SightingFailed as exc:
            return Outcome(
                "fault", f"{what}: the robot could not measure: {exc}", status, robot=True
            )
        outcome = self.link.execute(Fix(tuple(measurements)))
        after = self.link.status()
        if outcome.kind == "refused":
            return Outcome("fault", f"{what}: the vehicle refused the fix: {outcome.detail}", after)
        self._log(
            "check",
            landmarks=list(item.landmarks),
            before=[round(status.x_m, 4), round(status.y_m, 4)],
            after=[round(after.x_m, 4), round(after.y_m, 4)],
            moved_mm=round(1000 * math.hypot(after.x_m - status.x_m, after.y_m - status.y_m), 1),
            detail=outcome.detail,
        )
        return outcome

    def _measure(self, result: StationResult, status: LinkStatus) -> None:
        self._measure_only(result, status)
        if self.on_station is not None:
            self.on_station(status.time_s, result)

    def _measure_only(self, result: StationResult, status: LinkStatus) -> None:
        result.estimated = (status.x_m, status.y_m, status.heading_rad)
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
        if outcome.kind == "link_lost":
            cause, advice = StopCause.LINK, "restore the link, then resume"
        elif outcome.robot:
            cause, advice = StopCause.ROBOT, "resolve it, then resume (or use --skip-failed)"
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
        )
        self.run.write_report(report.to_json())
        return report
