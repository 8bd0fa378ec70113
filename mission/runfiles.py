"""A run's directory: the run log (JSON lines), the checkpoint and the station report.

The log is append-only, one JSON object a line, flushed and synced per record, so a
crash loses at most the record being written; a torn last line is skipped when the
log is read. The checkpoint is replaced atomically (written aside, then renamed).
"""

from __future__ import annotations

import hashlib
import json
import os
import re
from collections.abc import Iterator
from dataclasses import asdict, dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from vehicle.legs import LegPosition
from vehicle.pose import Pose, PoseCovariance

__all__ = [
    "Checkpoint",
    "RunDir",
    "RunDirError",
    "RunMeta",
    "plan_hash",
    "read_log",
    "recorded_vehicle",
    "resume_run",
    "start_run",
]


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
        with self.log_path.open("a", encoding="utf-8") as f:
            f.write(json.dumps(record, separators=(",", ":")) + "\n")
            f.flush()
            os.fsync(f.fileno())

    def write_meta(self, meta: RunMeta) -> None:
        (self.path / "run.json").write_text(json.dumps(meta.to_json(), indent=1), encoding="utf-8")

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
        tmp = path.with_suffix(".tmp")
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
        return Checkpoint(
            plan_hash=str(data["plan_hash"]),
            plan_name=str(data.get("plan_name", "")),
            next_step=int(data["next_step"]),
            stations=dict(data["stations"]),
            estimated=Pose(*map(float, data["estimated"])),
            truth=None if not truth else Pose(*map(float, truth)),
            legs=LegPosition(data.get("legs", "between")),
            elapsed_s=float(data.get("elapsed_s", 0.0)),
            unit=str(data.get("unit", "")),
            session=str(data.get("session", "")),
            pose_known=data.get("pose_known") is not False,
            covariance=None if not cov else PoseCovariance(*map(float, cov)),
        )


class RunDirError(Exception):
    """A run directory that cannot be started or resumed; the message says what to do."""


@dataclass
class RunMeta:
    """What a run was started with (``run.json``): a resume runs the same way."""

    plan_file: str
    plan_hash: str
    seed: int
    vehicle: str
    controller: str = "paper"
    total_station: bool = False
    calibration: dict[str, float] | None = None
    resumes: int = 0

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
        raise RunDirError(f"{out} exists and is not empty: choose another --out, or --resume it")
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        run_dir = RunDir(out)
    else:
        run_dir = RunDir.create(Path("runs"), plan_name)
    run_dir.write_meta(meta)
    return run_dir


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
    path: Path, plan_hash: str, steps: int, *, seed: int
) -> tuple[RunDir, RunMeta, Checkpoint]:
    """The run in ``path``, its metadata (one more resume) and its checkpoint, when the
    plan is unchanged and the run not yet complete."""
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
        raise RunDirError(f"{path} has no checkpoint to resume from")
    if checkpoint.plan_hash != plan_hash:
        raise RunDirError(
            f"the plan has changed since the run in {path} started (its hash differs): "
            "a changed plan cannot be resumed; start a new run"
        )
    if checkpoint.next_step >= steps:
        raise RunDirError(f"the run in {path} has already completed")
    meta.resumes += 1
    run_dir.write_meta(meta)
    return run_dir, meta, checkpoint
