"""A run's directory: the run log (JSON lines), the checkpoint and the station report.

The log is append-only, one JSON object a line, flushed and synced per record, so a
crash loses at most the record being written; a torn last line is skipped when the
log is read. The checkpoint is replaced atomically (written aside, then renamed).
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import json
import math
import os
import re
import shutil
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from vehicle.legs import LegPosition
from vehicle.pose import Pose, PoseCovariance

__all__ = [
    "NO_SPACE_ERRNOS",
    "Checkpoint",
    "DiskFullError",
    "RecordingError",
    "RunDir",
    "RunDirError",
    "RunMeta",
    "append_record",
    "free_bytes",
    "is_disk_full",
    "plan_hash",
    "read_log",
    "recorded_vehicle",
    "resume_run",
    "robot_done",
    "start_run",
]


# What a full disk (or a quota, or a file-size limit) answers to a write.
NO_SPACE_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EFBIG})


def is_disk_full(exc: BaseException) -> bool:
    """True for an OSError that says there is no room to write."""
    return isinstance(exc, OSError) and exc.errno in NO_SPACE_ERRNOS


def free_bytes(folder: Path) -> int | None:
    """Free bytes on the disk of ``folder``; None when it cannot be told (then the
    writes themselves will tell)."""
    try:
        return shutil.disk_usage(folder).free
    except OSError:
        return None


def plan_hash(path: Path) -> str:
    """The SHA-256 of the plan file's bytes: a checkpoint is bound to it."""
    return hashlib.sha256(path.read_bytes()).hexdigest()


def read_log(path: Path) -> Iterator[dict[str, Any]]:
    """The records of a run log; a torn (unterminated or unparsable) last line is skipped."""
    with path.open("r", encoding="utf-8", errors="replace") as f:
        lines = f.read().split("\n")
    for k, line in enumerate(lines):
        if not line:
            continue
        try:
            yield json.loads(line)
        except json.JSONDecodeError:
            if k == len(lines) - 1:
                return  # torn by a crash mid-write
            raise


def robot_done(path: Path) -> set[str]:
    """The stations the robot's journal says are done; ValueError naming the line when
    the journal is damaged (a torn last line, what a crash leaves, is skipped)."""
    if not path.exists():
        return set()
    lines = path.read_text(encoding="utf-8", errors="replace").split("\n")
    done = set()
    for k, line in enumerate(lines):
        if not line:
            continue
        try:
            record = json.loads(line)
        except ValueError:
            if k == len(lines) - 1:
                break  # torn by a crash mid-write
            raise ValueError(f"{path.name} line {k + 1} is not JSON") from None
        if not (
            isinstance(record, dict)
            and isinstance(record.get("event"), str)
            and isinstance(record.get("station"), str)
        ):
            raise ValueError(f"{path.name} line {k + 1} is not a robot record (event, station)")
        if record["event"] == "done":
            done.add(record["station"])
    return done


TAIL_BYTES = 1 << 16  # a record is far shorter: the last newline is within this


def append_record(path: Path, record: dict[str, Any]) -> None:
    """Append one JSON line, durably. A torn last line (a crash mid-write) is cut off
    first, so that the new record starts a line of its own: the fragment was never a
    record."""
    data = (json.dumps(record, separators=(",", ":")) + "\n").encode("utf-8")
    with path.open("ab+") as f:
        size = f.seek(0, os.SEEK_END)
        if size:
            f.seek(max(0, size - TAIL_BYTES))
            tail = f.read()
            if not tail.endswith(b"\n"):
                cut = tail.rfind(b"\n")
                f.truncate(size - len(tail) + cut + 1 if cut >= 0 else max(0, size - len(tail)))
        f.write(data)
        f.flush()
        os.fsync(f.fileno())


@dataclass
class RunDir:
    """The files of one run."""

    path: Path

    @staticmethod
    def create(root: Path, plan_name: str, now: datetime | None = None) -> RunDir:
        """``root/<UTC timestamp>-<plan name>/``, new."""
        stamp = (now or datetime.now(UTC)).strftime("%Y%m%dT%H%M%SZ")
        slug = re.sub(r"[^a-z0-9]+", "-", plan_name.lower()).strip("-")[:48] or "plan"
        path = root / f"{stamp}-{slug}"
        k = 1
        while path.exists():
            k += 1
            path = root / f"{stamp}-{slug}-{k}"
        path.mkdir(parents=True)
        return RunDir(path)

    @property
    def log_path(self) -> Path:
        return self.path / "run.jsonl"

    @property
    def checkpoint_path(self) -> Path:
        return self.path / "checkpoint.json"

    @property
    def report_path(self) -> Path:
        return self.path / "report.json"

    @property
    def robot_journal(self) -> Path:
        return self.path / "robot.jsonl"

    def log(self, record: dict[str, Any]) -> None:
        append_record(self.log_path, record)

    def write_meta(self, meta: RunMeta) -> None:
        self._atomic(self.path / "run.json", meta.to_json())

    def write_checkpoint(self, checkpoint: Checkpoint) -> None:
        self._atomic(self.checkpoint_path, checkpoint.to_json())

    def read_checkpoint(self) -> Checkpoint | None:
        if not self.checkpoint_path.exists():
            return None
        return Checkpoint.from_json(_json_object(self.checkpoint_path))

    def write_report(self, data: dict[str, Any]) -> None:
        self._atomic(self.report_path, data)

    @staticmethod
    def _atomic(path: Path, data: dict[str, Any]) -> None:
        """Write through a temporary and a rename: the last good file stays in place
        until the new one is whole, and a failed write leaves no temporary behind."""
        tmp = path.with_suffix(".tmp")
        try:
            _write_json(tmp, data, path)
        except OSError:
            with contextlib.suppress(OSError):
                tmp.unlink()
            raise


def _write_json(tmp: Path, data: dict[str, Any], path: Path) -> None:
    with tmp.open("w", encoding="utf-8") as f:
        json.dump(data, f, indent=1)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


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


class RunDirError(Exception):
    """A run directory that cannot be started or resumed; the message says what to do."""


class DiskFullError(RunDirError):
    """No room on the disk for the run's files; the message says where."""


class RecordingError(Exception):
    """The run's recording could not be finished; the message says why."""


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

    def numbered(self, stem: str, suffix: str) -> str:
        """``stem.suffix`` for the first leg of the run, ``stem-N.suffix`` after resume N."""
        return f"{stem}{suffix}" if self.resumes == 0 else f"{stem}-{self.resumes}{suffix}"


def start_run(out: Path | None, plan_name: str, meta: RunMeta) -> RunDir:
    """A new run directory (``out``, or ``runs/<timestamp>-<plan>/``) with its ``run.json``."""
    if out is not None and out.exists() and (not out.is_dir() or any(out.iterdir())):
        if not _never_started(out):
            raise RunDirError(
                f"{out} exists and is not empty: choose another --out, or --resume it"
            )
        # A run that failed before its first checkpoint (a refused link, a kill at
        # start-up) carried nothing out: its directory is used again.
        for name in _RUN_FILES:
            for stale in out.glob(name):
                stale.unlink()
    try:
        if out is not None:
            out.mkdir(parents=True, exist_ok=True)
            run_dir = RunDir(out)
        else:
            run_dir = RunDir.create(Path("runs"), plan_name)
        run_dir.write_meta(meta)
    except OSError as exc:
        where = out if out is not None else Path("runs")
        if is_disk_full(exc):
            raise DiskFullError(
                f"the disk is full: the run directory in {where} cannot be written "
                f"({exc.strerror}); free space on it, or choose another --out"
            ) from None
        raise RunDirError(
            f"cannot create the run directory in {where}: {exc.strerror or exc}; "
            "choose another --out"
        ) from None
    return run_dir


# What a run writes into its directory (and nothing else).
_RUN_FILES = (
    "run.json",
    "run.jsonl",
    "robot.jsonl",
    "report.json",
    "checkpoint.json",
    "*.tmp",
    "recording*.rrd",
    "odometry*.npz",
)


def _never_started(path: Path) -> bool:
    """A run directory with a run.json, no checkpoint, and nothing but run files."""
    if not path.is_dir() or not (path / "run.json").is_file():
        return False
    if (path / "checkpoint.json").exists():
        return False
    ours = {p for name in _RUN_FILES for p in path.glob(name)}
    return all(p in ours for p in path.iterdir())


def _read_meta(path: Path, *, seed: int) -> RunMeta:
    """``run.json`` of the run in ``path`` (OSError, ValueError, TypeError when unreadable)."""
    return RunMeta.from_json(_json_object(path / "run.json"), seed=seed)


def _json_object(path: Path) -> dict[str, Any]:
    """The JSON object in ``path`` (ValueError when the file holds anything else)."""
    data = json.loads(path.read_text(encoding="utf-8"))
    if not isinstance(data, dict):
        raise ValueError(f"{path.name} holds a JSON {type(data).__name__}, not an object")
    return data


def recorded_vehicle(path: Path) -> str | None:
    """The vehicle the run in ``path`` ran on, or None when its run.json cannot be read."""
    try:
        return _read_meta(path, seed=0).vehicle
    except (OSError, ValueError, TypeError):
        return None


def resume_run(
    path: Path,
    plan_hash: str,
    steps: int,
    *,
    seed: int,
    check: Callable[[Checkpoint], object] | None = None,
) -> tuple[RunDir, RunMeta, Checkpoint]:
    """The run in ``path``, its metadata (one more resume) and its checkpoint, when the
    plan is unchanged and the run not yet complete; ``check`` (ValueError when the
    checkpoint's content does not fit the plan) runs before anything is written."""
    run_dir = RunDir(path)
    meta_path = path / "run.json"
    if not meta_path.exists():
        raise RunDirError(f"{path} is not a trackpilot run directory (no run.json)")
    try:
        meta = _read_meta(path, seed=seed)
        checkpoint = run_dir.read_checkpoint()
    except KeyError as exc:
        raise RunDirError(
            f"{path}: its checkpoint is damaged (it lacks {exc}): start a new run"
        ) from None
    except (OSError, ValueError, TypeError) as exc:
        raise RunDirError(f"{path}: its run.json or checkpoint cannot be read: {exc}") from None
    if checkpoint is None:
        raise RunDirError(
            f"{path} has no checkpoint: the run stopped before its first step was done, "
            f"so nothing of it was carried out; start it again with --out {path}"
        )
    if checkpoint.plan_hash != plan_hash:
        raise RunDirError(
            f"the plan has changed since the run in {path} started (its hash differs): "
            "a changed plan cannot be resumed; start a new run"
        )
    if checkpoint.next_step > steps:
        raise RunDirError(
            f"{path}: its checkpoint is damaged (next_step {checkpoint.next_step} is beyond "
            f"the plan's {steps} steps): start a new run"
        )
    if checkpoint.next_step == steps:
        raise RunDirError(f"the run in {path} has already completed")
    try:
        robot_done(run_dir.robot_journal)
    except (OSError, ValueError) as exc:
        raise RunDirError(f"{path}: the robot's journal is damaged: {exc}") from None
    if check is not None:
        try:
            check(checkpoint)
        except ValueError as exc:
            raise RunDirError(
                f"{path}: its checkpoint is damaged ({exc}): start a new run"
            ) from None
    meta.resumes += 1
    try:
        run_dir.write_meta(meta)
    except OSError as exc:
        if is_disk_full(exc):
            raise DiskFullError(
                f"the disk is full: {path}/run.json cannot be written ({exc.strerror}); "
                "free space on it, then resume"
            ) from None
        raise RunDirError(f"{path}/run.json cannot be written: {exc.strerror or exc}") from None
    return run_dir, meta, checkpoint
