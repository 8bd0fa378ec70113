"""The typed records of a run's files: what ``run.json`` (:class:`RunMeta`),
``checkpoint.json`` (:class:`Checkpoint`), ``report.json`` (:class:`MissionReport` with
its :class:`StationResult` rows) and each line of ``run.jsonl`` (:class:`Event`) hold.

``mission/files/rundir.py`` is the one module that reads and writes them; everything
else (the executor, ``report``, ``replay``, ``--resume``) uses these types.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from enum import Enum, StrEnum
from typing import Any, Literal, Protocol

from mission.plan.model import Plan
from vehicle.legs import LegPosition
from vehicle.pose import Pose, PoseCovariance, wrap_angle

__all__ = [
    "Checkpoint",
    "Event",
    "Log",
    "MissionReport",
    "ReportRecord",
    "RunMeta",
    "StationRecord",
    "StationResult",
    "StopCause",
    "Verdict",
    "WorkResult",
    "restore_results",
    "verdict",
]


class Event(StrEnum):
    """The named records of the run log (``run.jsonl``): every line's ``event``."""

    MISSION_START = "mission_start"  # a new run begins (plan, step)
    MISSION_RESUME = "mission_resume"  # a resumed run carries on (plan, step)
    STEP_START = "step_start"  # a step of the plan begins (step, what)
    STEP_END = "step_end"  # a step ends (step, outcome, detail)
    MISSION_END = "mission_end"  # the mission completed
    MISSION_STOPPED = "mission_stopped"  # the mission stopped before its end (cause, reason, step)
    MISSION_REFUSED = "mission_refused"  # the vehicle cannot carry the run on (reason)
    LEGS_REREAD = "legs_reread"  # on resume, the legs as the vehicle reports them
    LEGS_RAISED_ON_RESUME = "legs_raised_on_resume"  # on resume, the legs raised before a move
    COLLISION = "collision"  # the simulated vehicle's bumper stopped it (contact)
    WORK_START = "work_start"  # the robot was told to work at a station
    WORK_DONE = "work_done"  # the robot finished a station's work
    WORK_FAILED = "work_failed"  # the robot failed at a station (reason)
    WORK_ALREADY_DONE = "work_already_done"  # the robot's journal says the station was done before
    ROBOT_STOWED = "robot_stowed"  # the robot reported its arm stowed
    ROBOT_SILENT = "robot_silent"  # the robot stopped answering
    ROBOT_NOT_STOWED = "robot_not_stowed"  # the arm not stowed in time: the vehicle stays
    APPROACH = "approach"  # a manoeuvre onto the station it stood beside
    APPROACH_BLOCKED = "approach_blocked"  # the approach would leave the room the plan has
    CHECK = "check"  # a landmark check of the plan (landmarks, before, after, used)
    INTEGRITY_CHECK = "integrity_check"  # a landmark check the integrity watch asked for
    INTEGRITY_LOST = "integrity_lost"  # the uncertainty outgrew the room (step, reason)
    TS_SETUP = "ts_setup"  # the total station was set up (residuals)
    TS_LOCK_LOST = "ts_lock_lost"  # the total station lost its lock on the prism
    TS_RELOCKED = "ts_relocked"  # the total station locked on again
    TS_FIXES = "ts_fixes"  # the total station's fixes so far, once a second
    TS_FIX_REFUSED = "ts_fix_refused"  # the vehicle refused a fix
    TS_DISAGREES = "ts_disagrees"  # the total station's fixes disagree with the estimate at rest
    TS_CLOSED = "ts_closed"  # the total station's feed ended (counts)


class Log(Protocol):
    """Who writes the run log: an event and its fields."""

    def __call__(self, event: Event, **data: Any) -> None: ...


# A station's work: not yet started, done, failed (the robot), or cut off by the operator.
WorkResult = Literal["pending", "done", "failed", "interrupted"]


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
        """The station as the report and the checkpoint keep it (its record's JSON)."""
        return self.record().to_json()

    def record(self) -> StationRecord:
        """The station as written into ``report.json``: positions to 0.1 mm, headings in
        degrees, and what was derived from them at the time."""

        def pose(p: tuple[float, float, float] | None) -> tuple[float, float, float] | None:
            if p is None:
                return None
            return (round(p[0], 4), round(p[1], 4), round(math.degrees(p[2]), 3))

        def r4(value: float | None) -> float | None:
            return None if value is None else round(value, 4)

        heading = self.heading_error_deg
        return StationRecord(
            id=self.id,
            estimated=pose(self.estimated),
            measured=pose(self.measured),
            error_m=r4(self.error_m),
            heading_error_deg=None if heading is None else round(heading, 3),
            work=self.work,
            time_s=round(self.time_s, 1),
            planned=None
            if self.planned is None
            else (round(self.planned[0], 4), round(self.planned[1], 4)),
            placement_error_m=r4(self.placement_error_m),
            estimated_placement_m=r4(self.estimated_placement_m),
            uncertainty_m=r4(self.uncertainty_m),
            tolerance_m=self.tolerance_m,
            verdict=self.verdict,
            truth_within=self.truth_within,
        )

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


@dataclass(frozen=True, kw_only=True)
class StationRecord:
    """One station of ``report.json`` as it was written: what the report, the as-built
    and the console read back (positions in metres to 0.1 mm, headings in degrees)."""

    id: str
    estimated: tuple[float, float, float] | None  # x_m, y_m, heading_deg
    measured: tuple[float, float, float] | None
    error_m: float | None
    heading_error_deg: float | None
    work: WorkResult
    time_s: float
    planned: tuple[float, float] | None
    placement_error_m: float | None
    estimated_placement_m: float | None
    uncertainty_m: float | None
    tolerance_m: float | None
    verdict: Verdict | None
    truth_within: bool | None

    def to_json(self) -> dict[str, Any]:
        def pose(p: tuple[float, float, float] | None) -> dict[str, float] | None:
            return None if p is None else {"x_m": p[0], "y_m": p[1], "heading_deg": p[2]}

        return {
            "id": self.id,
            "estimated": pose(self.estimated),
            "measured": pose(self.measured),
            "error_m": self.error_m,
            "heading_error_deg": self.heading_error_deg,
            "work": self.work,
            "time_s": self.time_s,
            "planned": None
            if self.planned is None
            else {"x_m": self.planned[0], "y_m": self.planned[1]},
            "placement_error_m": self.placement_error_m,
            "estimated_placement_m": self.estimated_placement_m,
            "uncertainty_m": self.uncertainty_m,
            "tolerance_m": self.tolerance_m,
            "verdict": None if self.verdict is None else self.verdict.value,
            "truth_within": self.truth_within,
        }

    @staticmethod
    def from_json(data: dict[str, Any]) -> StationRecord:
        """A row of ``report.json``; ValueError saying what is wrong."""
        result = StationResult.from_json(data)  # the id, work, positions and times checked

        def stored(key: str) -> float | None:
            value = data.get(key)
            if value is None:
                return None
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ValueError(f"{key} must be a number, not {value!r}")
            if not math.isfinite(value):
                raise ValueError(f"{key} must be finite")
            return float(value)

        def degrees(p: tuple[float, float, float] | None) -> tuple[float, float, float] | None:
            return None if p is None else (p[0], p[1], round(math.degrees(p[2]), 3))

        said = data.get("verdict")
        verdicts = {v.value: v for v in Verdict}
        if said is not None and said not in verdicts:
            raise ValueError(f"verdict must be one of {', '.join(verdicts)} or null, not {said!r}")
        truth = data.get("truth_within")
        return StationRecord(
            id=result.id,
            estimated=degrees(result.estimated),
            measured=degrees(result.measured),
            error_m=stored("error_m"),
            heading_error_deg=stored("heading_error_deg"),
            work=result.work,
            time_s=result.time_s,
            planned=result.planned,
            placement_error_m=stored("placement_error_m"),
            estimated_placement_m=stored("estimated_placement_m"),
            uncertainty_m=result.uncertainty_m,
            tolerance_m=result.tolerance_m,
            verdict=None if said is None else verdicts[said],
            truth_within=truth if isinstance(truth, bool) else None,
        )


@dataclass(frozen=True, kw_only=True)
class ReportRecord:
    """``report.json`` as it was written at the run's end."""

    plan: str
    completed: bool
    all_within: bool
    cause: StopCause | None
    stations: tuple[StationRecord, ...]
    duration_s: float
    run_dir: str
    reason: str
    unwritten: tuple[str, ...]

    @staticmethod
    def from_json(data: dict[str, Any]) -> ReportRecord:
        """``report.json``; ValueError saying what is wrong."""
        stations = data.get("stations")
        if not isinstance(stations, list) or not all(isinstance(s, dict) for s in stations):
            raise ValueError("stations must be a list of station results")
        rows = []
        for k, station in enumerate(stations):
            try:
                rows.append(StationRecord.from_json(station))
            except ValueError as exc:
                raise ValueError(f"station {k + 1}: {exc}") from None
        cause = data.get("cause")
        causes = {c.value: c for c in StopCause}
        if cause is not None and cause not in causes:
            raise ValueError(f"cause must be one of {', '.join(causes)} or null, not {cause!r}")
        duration = data.get("duration_s", 0.0)
        if isinstance(duration, bool) or not isinstance(duration, int | float):
            raise ValueError(f"duration_s must be a number, not {duration!r}")
        return ReportRecord(
            plan=str(data.get("plan", "")),
            completed=data.get("completed") is True,
            all_within=data.get("all_within") is True,
            cause=None if cause is None else causes[cause],
            stations=tuple(rows),
            duration_s=float(duration),
            run_dir=str(data.get("run_dir", "")),
            reason=str(data.get("reason", "")),
            unwritten=tuple(str(u) for u in data.get("unwritten") or ()),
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


@dataclass
class Checkpoint:
    """Where a run stands after a step (``checkpoint.json``), bound to the plan's hash:
    the next step, the stations so far, and the vehicle as it was."""

    plan_hash: str
    plan_name: str
    next_step: int
    stations: dict[str, dict[str, Any]]  # each station's report (StationResult.to_json)
    estimated: Pose
    truth: Pose | None  # the simulator's, when the vehicle is simulated
    legs: LegPosition
    elapsed_s: float = 0.0
    unit: str = ""  # the vehicle of the run, and the session it was in
    session: str = ""
    pose_known: bool = True
    covariance: PoseCovariance | None = None  # the estimate's

    def to_json(self) -> dict[str, Any]:
        def xyh(pose: Pose | None) -> list[float] | None:
            return None if pose is None else [pose.x_m, pose.y_m, pose.heading_rad]

        return {
            "plan_hash": self.plan_hash,
            "plan_name": self.plan_name,
            "next_step": self.next_step,
            "stations": self.stations,
            "estimated": xyh(self.estimated),
            "truth": xyh(self.truth),
            "legs": self.legs.value,
            "elapsed_s": self.elapsed_s,
            "unit": self.unit,
            "session": self.session,
            "pose_known": self.pose_known,
            "covariance": None if self.covariance is None else list(self.covariance),
        }

    @staticmethod
    def from_json(data: dict[str, Any]) -> Checkpoint:
        """Read ``checkpoint.json`` (KeyError, TypeError or ValueError when damaged)."""
        truth = data.get("truth")
        cov = data.get("covariance")
        next_step = data["next_step"]
        if isinstance(next_step, bool) or not isinstance(next_step, int) or next_step < 0:
            raise ValueError(f"next_step must be a step number (0 or more), not {next_step!r}")
        stations = data["stations"]
        if not isinstance(stations, dict) or not all(
            isinstance(k, str) and isinstance(v, dict) for k, v in stations.items()
        ):
            raise ValueError("stations must map each station id to its result")
        elapsed = _finite(data.get("elapsed_s", 0.0), "elapsed_s")
        if elapsed < 0:
            raise ValueError(f"elapsed_s must not be negative, not {elapsed}")
        return Checkpoint(
            plan_hash=str(data["plan_hash"]),
            plan_name=str(data.get("plan_name", "")),
            next_step=next_step,
            stations=dict(stations),
            estimated=Pose(*_finite_list(data["estimated"], "estimated", 3)),
            truth=None if not truth else Pose(*_finite_list(truth, "truth", 3)),
            legs=LegPosition(data.get("legs", "between")),
            elapsed_s=elapsed,
            unit=str(data.get("unit", "")),
            session=str(data.get("session", "")),
            pose_known=data.get("pose_known") is not False,
            covariance=None if not cov else PoseCovariance(*_finite_list(cov, "covariance", 4)),
        )


def _finite(value: object, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"{what} must be a number, not {value!r}")
    number = float(value)
    if not math.isfinite(number):
        raise ValueError(f"{what} must be finite, not {value!r}")
    return number


def _finite_list(value: object, what: str, n: int) -> list[float]:
    if not isinstance(value, list) or len(value) != n:
        raise ValueError(f"{what} must be a list of {n} numbers")
    return [_finite(v, what) for v in value]


def _text_or_none(value: object) -> str | None:
    return value if isinstance(value, str) and value else None


@dataclass
class RunMeta:
    """What a run was started with (``run.json``): a resume runs the same way."""

    plan_file: str
    plan_hash: str
    seed: int
    vehicle: str
    controller: str = "paper"
    total_station: bool = False  # the simulated one, in process
    calibration: dict[str, float] | None = None
    resumes: int = 0
    instrument: str | None = None  # a total station's address (geocom://, serial://)
    instrument_setup: str | None = None  # its set-up file
    robot: str | None = None  # the robot's address (tcp://), None: the simulated robot

    def to_json(self) -> dict[str, Any]:
        return asdict(self)

    @staticmethod
    def from_json(data: dict[str, Any], *, seed: int) -> RunMeta:
        """Read ``run.json``; what an older file lacks takes the defaults."""
        return RunMeta(
            plan_file=str(data.get("plan_file", "")),
            plan_hash=str(data.get("plan_hash", "")),
            seed=int(data.get("seed", seed)),
            vehicle=str(data.get("vehicle", "sim")),
            controller=str(data.get("controller", "paper")),
            total_station=bool(data.get("total_station", False)),
            calibration=data.get("calibration"),
            resumes=int(data.get("resumes", 0)),
            instrument=_text_or_none(data.get("instrument")),
            instrument_setup=_text_or_none(data.get("instrument_setup")),
            robot=_text_or_none(data.get("robot")),
        )

    @property
    def run_key(self) -> str:
        """The recording's identity: plan, seed and resume."""
        return f"{self.plan_hash}:{self.seed}:{self.resumes}"

    @property
    def recording_name(self) -> str:
        """This leg's recording: ``recording.rrd``, then ``recording.resume-N.rrd``."""
        return "recording.rrd" if self.resumes == 0 else f"recording.resume-{self.resumes}.rrd"

    def numbered(self, stem: str, suffix: str) -> str:
        """``stem.suffix`` for the first leg of the run, ``stem-N.suffix`` after resume N."""
        return f"{stem}{suffix}" if self.resumes == 0 else f"{stem}-{self.resumes}{suffix}"
