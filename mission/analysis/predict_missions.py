"""Predicting a plan with the controller that runs: the mission itself, unit by unit.

``trackpilot predict --controller improved`` (the default, as for ``run``) carries the
plan out N times on the simulated vehicle, each time exactly as ``trackpilot run
--seed k`` would for k = seed .. seed + N - 1: the executor with its approach and
integrity watch, the controller core with its filter, the robot's landmark sightings,
the total station when asked, the bumper. Nothing is modelled twice, so there is
nothing to hold equal: the prediction of unit k is the run of seed k. The price is
speed (one mission at a few hundred times real time per core, against the batch's
thousands of units at once for the paper's controller), paid across processes.

Units that stop before a station (a collision, an integrity stop) leave it out of
that station's errors; the station's ``p_reached`` says how many got there, and a
station not reached counts as not within its tolerance.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing
import os
import signal
import tempfile
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from mission.analysis.predict import (
    CalibratedUnit,
    LegContact,
    Prediction,
    predict_plan,
    station_prediction,
)
from mission.common.findings import Mark
from mission.execution.session import MissionRun, carry_out
from mission.execution.vehicles import open_simulated
from mission.files.records import MissionReport, RunMeta, StopCause
from mission.files.rundir import start_run
from mission.links.vehicle_link import InProcessLink
from mission.plan.check import CheckResult
from mission.plan.compile import Step, WorkStep, compile_plan
from mission.plan.model import Plan
from vehicle.params import ControllerParams
from vehicle.sim.profile import VehicleProfile

__all__ = ["UnitOutcome", "predict_for", "predict_missions", "unit_mission"]

Progress = Callable[[int, int], None]  # (missions done, missions in all)


@dataclass(frozen=True)
class StationOutcome:
    """One station of one unit's mission, as its report gives it."""

    id: str
    error_xy_m: tuple[float, float]  # true minus estimated position
    placement_m: float  # the true position's distance from the plan's
    verdict: str  # within, unverified or outside
    truth_within: bool


@dataclass(frozen=True)
class UnitOutcome:
    """How one unit's mission went: its stations, and why it stopped if it did."""

    seed: int
    stations: tuple[StationOutcome, ...]
    cause: str | None  # None: completed
    stopped_at_step: int  # the step it stopped at (the number of steps when completed)
    touched: str | None  # what its bumper met, for a collision
    duration_s: float  # simulated mission time


@dataclass(frozen=True)
class UnitJob:
    plan: Plan
    checked: CheckResult
    steps: list[Step]  # compiled once, for every unit
    controller: str
    total_station: bool
    unit: CalibratedUnit | None


def run_unit(
    job: UnitJob,
    seed: int,
    *,
    adjust_unit: Callable[[VehicleProfile], VehicleProfile] | None = None,
    on_link: Callable[[InProcessLink], None] | None = None,
) -> tuple[MissionReport, InProcessLink]:
    """The mission of ``trackpilot run --seed SEED`` in this process, its files in a
    temporary directory (nothing recorded); ``adjust_unit`` changes the seed's unit
    (else the calibrated one's, if any), ``on_link`` sees the link before it moves."""
    meta = RunMeta(
        plan_file="",
        plan_hash="",
        seed=seed,
        vehicle="sim",
        controller=job.controller,
        total_station=job.total_station,
    )
    calibration = None if job.unit is None else job.unit.calibration
    with tempfile.TemporaryDirectory(prefix="trackpilot-predict-") as tmp:
        run_dir = start_run(Path(tmp) / "run", job.plan.name, meta)
        link = open_simulated(
            job.plan,
            seed,
            None,
            controller=job.controller,
            total_station=job.total_station,
            calibration=calibration,
            adjust_unit=adjust_unit or _calibrated(job.unit, seed),
        )
        if on_link is not None:
            on_link(link)
        run = MissionRun(
            plan=job.plan,
            checked=job.checked,
            steps=job.steps,
            run_dir=run_dir,
            meta=meta,
            checkpoint=None,
            link=link,
            record=False,
        )
        return carry_out(run, should_stop=lambda: False), link


def unit_mission(job: UnitJob, seed: int) -> UnitOutcome:
    """The mission of ``trackpilot run --seed SEED``, reduced to what a prediction uses."""
    steps = job.steps
    report, link = run_unit(job, seed)
    stations = []
    for s in report.stations:
        if s.measured is None or s.estimated is None or s.placement_error_m is None:
            continue
        stations.append(
            StationOutcome(
                s.id,
                (s.measured[0] - s.estimated[0], s.measured[1] - s.estimated[1]),
                s.placement_error_m,
                "" if s.verdict is None else s.verdict.value,
                bool(s.truth_within),
            )
        )
    return UnitOutcome(
        seed=seed,
        stations=tuple(stations),
        cause=None if report.cause is None else report.cause.value,
        stopped_at_step=len(steps) if report.completed else report.next_step,
        touched=link.vehicle.contact if report.cause is StopCause.COLLISION else None,
        duration_s=report.duration_s,
    )


def _calibrated(
    unit: CalibratedUnit | None, seed: int
) -> Callable[[VehicleProfile], VehicleProfile] | None:
    """The seed's unit with what the calibration measured set to it, within its 1σ
    (as the batch does: the prediction is of the calibrated unit)."""
    if unit is None:
        return None
    cal, sigma = unit.calibration, unit.sigma
    rng = np.random.default_rng([seed, 9])

    def around(name: str) -> float:
        return float(getattr(cal, name) + sigma.get(name, 0.0) * rng.standard_normal())

    def adjust(profile: VehicleProfile) -> VehicleProfile:
        return replace(
            profile,
            left_effective_diameter_m=around("left_wheel_diameter_m"),
            right_effective_diameter_m=around("right_wheel_diameter_m"),
            gyro_scale_error=around("gyro_scale") - 1.0,
            gyro_drift_radps_per_s=around("gyro_drift_radps_per_s"),
        )

    return adjust


_WORKER_JOB: list[UnitJob] = []


def _start_worker(job: UnitJob) -> None:
    # The parent handles Ctrl-C; a worker finishes its mission and is not given another.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _WORKER_JOB[:] = [job]


def _in_worker(seed: int) -> UnitOutcome:
    return unit_mission(_WORKER_JOB[0], seed)


def predict_missions(
    plan: Plan,
    checked: CheckResult,
    *,
    runs: int = 100,
    seed: int = 1,
    controller: str = "improved",
    total_station: bool = False,
    unit: CalibratedUnit | None = None,
    jobs: int = 1,
    progress: Progress | None = None,
) -> Prediction:
    """Each station's error and placement over the missions of seeds ``seed`` ..
    ``seed + runs - 1``, run in ``jobs`` processes (1: in this one)."""
    job = UnitJob(plan, checked, compile_plan(plan, checked.items), controller, total_station, unit)
    seeds = range(seed, seed + runs)
    began = time.perf_counter()
    outcomes: list[UnitOutcome] = []
    if jobs <= 1:
        for k in seeds:
            outcomes.append(unit_mission(job, k))
            if progress is not None:
                progress(len(outcomes), runs)
    else:
        # spawn: a worker starts clean, whatever threads the caller has.
        context = multiprocessing.get_context("spawn")
        with cf.ProcessPoolExecutor(
            jobs, mp_context=context, initializer=_start_worker, initargs=(job,)
        ) as pool:
            futures = [pool.submit(_in_worker, k) for k in seeds]
            try:
                for future in cf.as_completed(futures):
                    outcomes.append(future.result())
                    if progress is not None:
                        progress(len(outcomes), runs)
            except BaseException:
                pool.shutdown(wait=False, cancel_futures=True)
                raise
        outcomes.sort(key=lambda o: o.seed)
    seconds = time.perf_counter() - began
    return summarise(plan, checked, outcomes, controller, total_station, seconds)


def predict_for(
    plan: Plan,
    checked: CheckResult,
    *,
    controller: str,
    runs: int,
    seed: int = 1,
    total_station: bool = False,
    unit: CalibratedUnit | None = None,
    jobs: int | None = None,
    progress: Progress | None = None,
) -> Prediction:
    """The prediction for ``controller``: the batch for the paper's, the missions for
    the improved one (``jobs`` processes, default one per CPU)."""
    if controller == "paper":
        return predict_plan(plan, checked, runs=runs, seed=seed, unit=unit)
    return predict_missions(
        plan,
        checked,
        runs=runs,
        seed=seed,
        controller=controller,
        total_station=total_station,
        unit=unit,
        jobs=jobs or min(os.cpu_count() or 1, runs),
        progress=progress,
    )


def summarise(
    plan: Plan,
    checked: CheckResult,
    outcomes: list[UnitOutcome],
    controller: str,
    total_station: bool,
    seconds: float,
) -> Prediction:
    """The prediction the units' missions make."""
    steps = compile_plan(plan, checked.items)
    runs = len(outcomes)
    nominal: dict[str, tuple[float, float]] = {}
    for step in steps:
        if isinstance(step, WorkStep):
            nominal.setdefault(step.station.id, (step.pose_after.x_m, step.pose_after.y_m))
    stations = []
    for sid, planned in nominal.items():
        got = [s for o in outcomes for s in o.stations if s.id == sid]
        errors = np.array([s.error_xy_m for s in got]).reshape(-1, 2)
        placement = np.array([s.placement_m for s in got])
        within = sum(s.truth_within for s in got) / runs
        stations.append(
            station_prediction(
                sid,
                planned,
                errors,
                placement,
                plan.tolerance_m,
                p_within=within,
                p_reached=len(got) / runs,
            )
        )
    legs = _leg_contacts(steps, outcomes)
    simulated_s = sum(o.duration_s for o in outcomes)
    period_s = ControllerParams().nominal_period_s
    return Prediction(
        runs=runs,
        tolerance_m=plan.tolerance_m,
        stations=stations,
        vehicle_steps_per_s=simulated_s / period_s / seconds if seconds > 0 else 0.0,
        seconds=seconds,
        legs=legs,
        p_contact=sum(o.cause == StopCause.COLLISION.value for o in outcomes) / max(runs, 1),
        controller=controller,
        total_station=total_station,
        outcomes=dict(Counter(o.cause or "completed" for o in outcomes)),
        real_time_factor=simulated_s / seconds if seconds > 0 else 0.0,
    )


def _leg_contacts(steps: list[Step], outcomes: list[UnitOutcome]) -> list[LegContact]:
    """Per move where units collided: the share of the units that began it that
    touched something in it, and what they touched most often."""
    by_step: dict[int, list[str]] = {}
    for o in outcomes:
        if o.cause == StopCause.COLLISION.value:
            by_step.setdefault(o.stopped_at_step, []).append(o.touched or "the site")
    legs = []
    for index, touched in sorted(by_step.items()):
        began = sum(1 for o in outcomes if o.stopped_at_step >= index)
        step = steps[index] if index < len(steps) else None
        item = None if step is None else step.item
        mark = item.mark if item is not None else Mark(0, 0, "")
        what = step.describe() if step is not None else "after the last step"
        most = Counter(touched).most_common(1)[0][0]
        legs.append(LegContact(what, mark, len(touched) / max(began, 1), most))
    return legs
