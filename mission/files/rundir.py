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
import os
import re
import shutil
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from mission.files.records import Checkpoint, MissionReport, ReportRecord, RunMeta
from vehicle.errors import ExitCode, TrackpilotError

__all__ = [
    "NO_SPACE_ERRNOS",
    "DiskFullError",
    "RecordingError",
    "RunDir",
    "RunDirError",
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

    def write_report(self, report: MissionReport) -> None:
        self._atomic(self.report_path, report.to_json())

    def read_report(self) -> ReportRecord:
        """``report.json`` (RunDirError saying what is wrong, or that there is none)."""
        data = self._read("report.json", "is this a run that ended?")
        try:
            return ReportRecord.from_json(data)
        except ValueError as exc:
            raise RunDirError(f"{self.report_path} is damaged: {exc}") from None

    def read_meta(self) -> RunMeta:
        """``run.json`` (RunDirError saying what is wrong, or that there is none)."""
        data = self._read("run.json", "is this a run directory?")
        try:
            return RunMeta.from_json(data, seed=0)
        except (ValueError, TypeError) as exc:
            raise RunDirError(f"{self.path / 'run.json'} is damaged: {exc}") from None

    def events(self) -> list[dict[str, Any]]:
        """The run log's records in order (none when the run wrote no log)."""
        try:
            return list(read_log(self.log_path)) if self.log_path.exists() else []
        except (OSError, ValueError) as exc:
            raise RunDirError(f"{self.log_path} cannot be read: {exc}") from None

    def recordings(self) -> list[Path]:
        """The run's recordings in the order they were made: the first leg's, then one
        per resume."""

        def leg(path: Path) -> int:
            number = path.name.removeprefix("recording.resume-").removesuffix(".rrd")
            return 0 if path.name == "recording.rrd" else int(number) if number.isdigit() else -1

        return sorted((p for p in self.path.glob("recording*.rrd") if leg(p) >= 0), key=leg)

    def _read(self, name: str, hint: str) -> dict[str, Any]:
        path = self.path / name
        try:
            return _json_object(path)
        except FileNotFoundError:
            raise RunDirError(f"{path} is missing: {hint}") from None
        except (OSError, ValueError, TypeError) as exc:
            raise RunDirError(f"{path} cannot be read: {exc}") from None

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


class RunDirError(TrackpilotError):
    """A run directory that cannot be started or resumed; the message says what to do."""

    exit_code = ExitCode.USAGE


class DiskFullError(RunDirError):
    """No room on the disk for the run's files; the message says where."""

    exit_code = ExitCode.DISK_FULL


class RecordingError(TrackpilotError):
    """The run's recording could not be finished; the message says why."""

    exit_code = ExitCode.FAILED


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


def _resumable(
    run_dir: RunDir, plan_hash: str, steps: int, seed: int
) -> tuple[RunMeta, Checkpoint]:
    """The run's metadata and checkpoint, when it can be resumed with this plan."""
    path = run_dir.path
    if not (path / "run.json").exists():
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
    return meta, checkpoint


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
    meta, checkpoint = _resumable(run_dir, plan_hash, steps, seed)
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
