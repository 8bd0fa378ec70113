"""The run's odometry log: every step's dead-reckoning inputs and the measured poses.

``trackpilot calibrate`` replays a run's dead reckoning with other parameters and
compares it with poses measured during the run, so a run keeps what it needs:
per control step the tracks' distances, the gyro's rate and bias, the estimator's
mode (line, curve, take-up) and whether the estimate was set; and the poses that
were measured (the simulator's truth at each station, or a surveyor's). It is
written as ``odometry.npz`` (``odometry-N.npz`` for the N-th resume) when the run
ends, with the controller's calibration parameters it was made with.

In simulation the measured poses are a surveyor's (:class:`SurveyParams`): the true
position with a robotic total station's noise, without a heading, at the stations of
a mission and at the corners of a UMBmark lap, not the exact pose after every move.
A surveyor's measurements of a real run go into ``measurements.json`` beside it:
``[{"t_s": 812.4, "x_m": 9.003, "y_m": 7.498, "heading_deg": 0.1}, ...]`` with the
vehicle's time of each measurement (``heading_deg`` may be left out).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
from array import array
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vehicle.commands import Command, Turn
from vehicle.errors import ExitCode, TrackpilotError
from vehicle.io import Outputs, Readings
from vehicle.params import ControllerParams
from vehicle.pose import Pose
from vehicle.sim.experiments import LapHooks
from vehicle.status import Status

__all__ = ["LapLogs", "OdometryLog", "OdometryRun", "SurveyParams", "load_runs"]


@dataclass(frozen=True, kw_only=True)
class SurveyParams:
    """How a site measures the vehicle for a calibration: a robotic total station on
    its prism, 1σ per axis (assumption: 1 mm + 1.5 ppm at 20 m, with centring and the
    prism's height, about 2 mm); a heading only where a second prism gives one."""

    sigma_m: float = 0.002
    heading_sigma_rad: float | None = None  # None: no heading measured
    corners_only: bool = False


class OdometryLog:
    """Collects a run's odometry from the controller's statuses; :meth:`write` saves it.

    ``survey`` with its ``rng``: each measured pose is the survey's (noise, and no
    heading unless the survey gives one); None: the exact pose."""

    def __init__(
        self,
        params: ControllerParams,
        survey: SurveyParams | None = None,
        rng: np.random.Generator | None = None,
    ) -> None:
        self._params = params
        self._survey = survey
        self._rng = rng if rng is not None else np.random.default_rng(0)
        # Flat doubles, 13 a step: a long mission's steps cost 104 bytes each, not a
        # tuple of float objects.
        self._rows = array("d")
        self._measured: list[tuple[float, float, float, float]] = []

    def observe(self, time_s: float, status: Status) -> None:
        o = status.odometry
        if o is not None:
            # The log's columns are the time, then the step's fields in their order.
            self._rows.append(time_s)
            self._rows.extend(o)

    def measured(self, time_s: float, pose: tuple[float, float, float]) -> None:
        """The vehicle's true ``pose`` at ``time_s``, as the survey measures it."""
        survey = self._survey
        if survey is None:
            self._measured.append((time_s, *pose))
            return
        x, y, heading = pose
        z = self._rng.standard_normal(3)
        turned = survey.heading_sigma_rad
        seen = math.nan if turned is None else heading + turned * float(z[2])
        sigma = survey.sigma_m
        self._measured.append((time_s, x + sigma * float(z[0]), y + sigma * float(z[1]), seen))

    def write(self, path: Path) -> None:
        g = self._params.geometry
        meta = {
            "left_wheel_diameter_m": g.left_diameter_m,
            "right_wheel_diameter_m": g.right_diameter_m,
            "track_distance_m": g.track_distance_m,
            "turn_along_ratio": g.turn_along_ratio,
            "turn_cross_ratio": g.turn_cross_ratio,
            "right_turn_along_ratio": g.right_turn_along_ratio or g.turn_along_ratio,
            "right_turn_cross_ratio": g.right_turn_cross_ratio or g.turn_cross_ratio,
            "gyro_scale": self._params.gyro.scale,
            "gyro_drift_radps_per_s": self._params.gyro.drift_radps_per_s,
            # Eq. (11) with skid (the improved controller's; 0: the paper's).
            "expansion_per_mps": self._params.improved.expansion_per_mps,
            "expansion_max": self._params.improved.expansion_max,
            "icr_offset_m": self._params.improved.icr_offset_m,
        }
        rows = np.frombuffer(self._rows, dtype=float).reshape(-1, 13)
        measured = np.array(self._measured, dtype=float).reshape(-1, 4)
        tmp = path.with_name(f".{path.name}.tmp{os.getpid()}.npz")
        try:
            np.savez_compressed(tmp, steps=rows, measured=measured, meta=json.dumps(meta))
            os.replace(tmp, path)
        except OSError:
            # A full disk: no partial temporary is left behind; the caller says so.
            with contextlib.suppress(OSError):
                tmp.unlink()
            raise


class LapLogs:
    """One odometry log per lap of ``vehicle.sim.experiments.umbmark``, fed by its hooks
    (``hooks``). With a survey (the default) each lap is measured at its corners, after
    each turn, as the survey measures; without one, exactly after every move."""

    def __init__(
        self, params: ControllerParams, survey: SurveyParams | None = None, seed: int = 0
    ) -> None:
        self._params = params
        self._survey = survey
        self._seed = seed
        self.logs: dict[int, OdometryLog] = {}

    def _observer(self, lap: int) -> Callable[[float, Readings, Status, Outputs], None]:
        # Each lap's survey noise from its own stream: the same seed, the same numbers.
        rng = np.random.default_rng([self._seed, lap, 11])
        log = self.logs.setdefault(lap, OdometryLog(self._params, self._survey, rng))
        return lambda t, _readings, status, _outputs: log.observe(t, status)

    def _measured(self, lap: int, time_s: float, truth: Pose, command: Command) -> None:
        if self._survey is not None and self._survey.corners_only and not isinstance(command, Turn):
            return  # the corners are where the lap is measured
        self.logs[lap].measured(time_s, (truth.x_m, truth.y_m, truth.heading_rad))

    @property
    def hooks(self) -> LapHooks:
        return (self._observer, self._measured)


@dataclass
class OdometryRun:
    """One log read back: steps (n, 13), measured poses (k, 4), and the parameters
    the run was made with. A step's columns: time, dt, left, right, gyro rate, bias,
    mode, signed radius, reset, the estimate before it (x, y, heading), bias age."""

    path: Path
    steps: np.ndarray
    measured: np.ndarray
    meta: dict[str, float]


class LogError(TrackpilotError):
    """A run directory without a usable odometry log; the message says why."""

    exit_code = ExitCode.FAILED


def _surveyed(path: Path) -> np.ndarray:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise LogError(f"{path}: cannot read the measurements: {exc}") from None
    if not isinstance(data, list):
        raise LogError(f"{path}: the measurements must be a JSON list of objects")
    rows = []
    for i, item in enumerate(data):
        try:
            heading = item.get("heading_deg")
            rows.append(
                (
                    float(item["t_s"]),
                    float(item["x_m"]),
                    float(item["y_m"]),
                    math.nan if heading is None else math.radians(float(heading)),
                )
            )
        except (KeyError, TypeError, ValueError, AttributeError):
            raise LogError(
                f"{path}: measurement {i + 1} needs numbers t_s, x_m, y_m (and heading_deg)"
            ) from None
    return np.array(rows, dtype=float).reshape(-1, 4)


def load_runs(paths: list[Path]) -> list[OdometryRun]:
    """The odometry logs of run directories (or of ``.npz`` files) with their measured
    poses; :class:`LogError` naming what is missing."""
    runs = []
    for path in paths:
        # A run directory, or a directory of them (`sim umbmark --out`'s laps).
        files = (
            [path]
            if path.suffix == ".npz"
            else sorted(path.glob("odometry*.npz")) or sorted(path.glob("*/odometry*.npz"))
        )
        if not files:
            raise LogError(
                f"{path}: no odometry log (odometry.npz); runs write one since this version, "
                "in-process (`trackpilot run --vehicle sim`) or by `trackpilot sim umbmark --out`"
            )
        for f in files:
            surveyed = f.parent / "measurements.json"
            try:
                with np.load(f, allow_pickle=False) as data:
                    steps, measured = data["steps"], data["measured"]
                    meta = json.loads(str(data["meta"]))
            except (OSError, KeyError, ValueError) as exc:
                raise LogError(f"{f}: not a trackpilot odometry log: {exc}") from None
            if surveyed.exists():
                measured = np.concatenate([measured, _surveyed(surveyed)])
            runs.append(OdometryRun(f, steps, measured, meta))
    return runs
