"""``trackpilot predict``'s job (and ``validate --predict``'s): each station's accuracy
before the job, from N simulated missions of the controller that runs."""

from __future__ import annotations

import tempfile
from collections.abc import Callable
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path

from mission.analysis.predict import CalibratedUnit, Prediction, load_calibrated_unit
from mission.common.errors import ExitCode, Refused, TrackpilotError, UsageError
from mission.execution.executor import missing_capability
from mission.execution.vehicles import CONTROLLERS, controller_params
from mission.plan import CheckResult, Plan
from mission.plan.compile import compile_plan
from mission.usecases.plans import checked_plan
from vehicle.protocol import Capabilities

__all__ = ["BATCH_RUNS", "MISSION_RUNS", "PredictRequest", "predict_request", "run_prediction"]

BATCH_RUNS = 1000  # the batch's default: thousands of units cost seconds
MISSION_RUNS = 100  # whole missions cost seconds each

Progress = Callable[[int, int], None]


@dataclass(frozen=True, kw_only=True)
class PredictRequest:
    """What ``trackpilot predict`` was asked for."""

    plan: Path
    controller: str = "improved"
    total_station: bool = False
    runs: int | None = None  # None: the engine's default
    seed: int = 1
    jobs: int | None = None
    calibration: Path | None = None


def predict_request(
    request: PredictRequest, progress: Progress | None = None
) -> tuple[Plan, Prediction]:
    """The plan checked and predicted as asked; typed errors saying what to change."""
    if request.controller not in CONTROLLERS:
        raise UsageError(f"--controller must be 'paper' or 'improved', not {request.controller!r}")
    if request.total_station and request.controller == "paper":
        raise UsageError(
            "--total-station needs --controller improved: the paper's controller has no "
            "filter to fuse the fixes"
        )
    p, checked = checked_plan(request.plan, "is not valid; fix it first (trackpilot validate)")
    refuse_unfusable(p, checked, request.controller, "predict it with --controller improved")
    unit = load_calibrated_unit(request.calibration)
    default = BATCH_RUNS if request.controller == "paper" else MISSION_RUNS
    return p, run_prediction(
        p,
        checked,
        controller=request.controller,
        runs=request.runs or default,
        seed=request.seed,
        jobs=request.jobs,
        total_station=request.total_station,
        unit=unit,
        progress=progress,
    )


def refuse_unfusable(
    p: Plan, checked: CheckResult, controller: str, instead: str, *, prefix: str = ""
) -> None:
    """A plan with landmark checks cannot be predicted for the paper's controller."""
    missing = missing_capability(
        p.name, compile_plan(p, checked.items), Capabilities.of(controller_params(controller))
    )
    if missing is not None:
        # The run's words name run's options; here the choice is the command's.
        raise UsageError(
            f"{prefix}{p.name!r} has landmark checks, which the paper's controller cannot fuse "
            f"(neither can it run the plan): {instead}"
        )


def run_prediction(
    p: Plan,
    checked: CheckResult,
    *,
    controller: str,
    runs: int,
    seed: int = 1,
    jobs: int | None = None,
    total_station: bool = False,
    unit: CalibratedUnit | None = None,
    progress: Progress | None = None,
) -> Prediction:
    """The prediction; Ctrl-C, a dead worker process and a full temporary directory as
    typed errors."""
    from mission.analysis.predict_missions import predict_for

    try:
        return predict_for(
            p,
            checked,
            controller=controller,
            runs=runs,
            seed=seed,
            total_station=total_station,
            unit=unit,
            jobs=jobs,
            progress=progress,
        )
    except KeyboardInterrupt:
        raise TrackpilotError(
            "prediction interrupted; nothing was written", exit_code=ExitCode.INTERRUPTED
        ) from None
    except OSError as exc:
        # Each mission keeps its run files in a temporary directory while it runs.
        raise Refused(
            f"a simulated mission could not keep its files ({exc.strerror or exc}): free "
            f"space in {tempfile.gettempdir()}, or point TMPDIR at a disk that has it"
        ) from None
    except BrokenProcessPool as exc:
        raise Refused(
            f"a prediction worker process died ({exc}); try --jobs 1, or fewer --runs if "
            "the machine is short of memory"
        ) from None
