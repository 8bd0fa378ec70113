"""Is the filter's covariance the uncertainty the vehicle has? (not a test)

For each bundled plan, N seeded missions of the improved controller on the simulated
vehicle, as ``trackpilot run --seed k`` carries them out, in three modes:

- ``dead-reckoning``: the example plans (``plans/*.yaml``), no external measurement;
- ``checks``: the plans with landmark checks (``plans/checked/*.yaml``);
- ``total-station``: the example plans with the in-process simulated total station;

on the nominal unit of the seed, and on a pessimistic one (the same unit with the gyro's
noise x10, the tracks' slack x2 and the skid x2: (χ - 1) and the ICR offset doubled; the
controller and its filter are not told). At every 10th control step while moving, and at
each station once the legs are down, the true position (as the step's readings saw it) is
compared with the estimate and its covariance. Prints, per plan, mode and unit:

- ``nees``, moving and at stations: the mean 2-D position NEES, e' P^-1 e (consistent:
  2), and ``within_chi2_95``, the share of samples inside chi-square(2)'s 95 % point
  (consistent: 0.95);
- ``inside95_along`` / ``inside95_across`` (moving and at stations): the share of true
  errors along and across the track inside the 95 % bound (consistent: 0.93-0.97);
- ``refused``: the measurements the filter's gate refused (each a correct one: nothing
  here is faulty), of those offered;
- ``stops``: the runs that did not complete, by cause; for integrity stops, the true
  footprint's least clearance at the stop.

    python benchmarks/consistency.py [--seeds 40] [--jobs 2] [--mode ...] [--unit ...]
        [PLAN ...]
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import json
import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import shapely

from mission.analysis.predict_missions import UnitJob, run_unit
from mission.files.records import StopCause
from mission.links.vehicle_link import InProcessLink
from mission.plan import check_plan, compile_plan, load_plan
from mission.plan.check import site_geometry
from mission.plan.geometry import footprints
from vehicle.legs import LegPosition
from vehicle.pose import Pose
from vehicle.sim.profile import VehicleProfile
from vehicle.status import State, Status

ROOT = Path(__file__).parents[1]
MODES = ("dead-reckoning", "checks", "total-station")
UNITS = ("nominal", "pessimistic")
Z95 = 1.959964  # a normal's 95 % two-sided bound
CHI2_2_95 = 5.991465  # chi-square with 2 degrees of freedom, 95 %
EVERY = 10  # moving samples: every 10th control step (neighbours are nearly the same)


def pessimistic(profile: VehicleProfile) -> VehicleProfile:
    """The seed's unit, worse than the vehicle profile says (issue 31's goals)."""
    return replace(
        profile,
        gyro_noise_radps=10 * profile.gyro_noise_radps,
        left_slack_m=2 * profile.left_slack_m,
        right_slack_m=2 * profile.right_slack_m,
        expansion_ref=1 + 2 * (profile.expansion_ref - 1),
        icr_offset_m=2 * profile.icr_offset_m,
    )


@dataclass
class Samples:
    """What one mission showed: per sample the error along and across the track, its
    variances along and across, and its NEES."""

    moving: list[tuple[float, float, float, float, float]] = field(default_factory=list)
    stations: list[tuple[float, float, float, float, float]] = field(default_factory=list)
    offered: int = 0
    refused: int = 0
    cause: str | None = None
    clearance_m: float | None = None  # the true footprint's, at an integrity stop


def _sample(status: Status, truth: Pose) -> tuple[float, float, float, float, float] | None:
    cov = status.covariance
    if cov is None or not status.pose_known:
        return None
    e = np.array([truth.x_m - status.pose.x_m, truth.y_m - status.pose.y_m])
    p = np.array([[cov.xx_m2, cov.xy_m2], [cov.xy_m2, cov.yy_m2]])
    if np.linalg.det(p) <= 0:
        return None
    h = status.pose.heading_rad
    along_u, across_u = np.array([math.cos(h), math.sin(h)]), np.array([-math.sin(h), math.cos(h)])
    nees = float(e @ np.linalg.solve(p, e))
    return (
        float(e @ along_u),
        float(e @ across_u),
        float(along_u @ p @ along_u),
        float(across_u @ p @ across_u),
        nees,
    )


def mission(plan_path: Path, seed: int, mode: str, unit: str) -> Samples:
    plan = load_plan(plan_path).plan
    assert plan is not None
    checked = check_plan(plan)
    job = UnitJob(plan, checked, compile_plan(plan, checked.items), "improved", False, None)
    if mode == "total-station":
        job = replace(job, total_station=True)
    out = Samples()
    watched: list[InProcessLink] = []

    def watch(link: InProcessLink) -> None:
        watched.append(link)
        count = [0]
        at_station = [False]

        def observe(_time_s: float, status: Status) -> None:
            count[0] += 1
            down = status.legs is LegPosition.DOWN and status.state is State.IDLE
            if down and not at_station[0]:
                sample = _sample(status, link.step_truth)
                if sample is not None:
                    out.stations.append(sample)
            at_station[0] = down
            if status.state is State.MOVING and count[0] % EVERY == 0:
                sample = _sample(status, link.step_truth)
                if sample is not None:
                    out.moving.append(sample)

        link.observers.append(observe)

    report, link = run_unit(
        job, seed, adjust_unit=pessimistic if unit == "pessimistic" else None, on_link=watch
    )
    final = link.runtime.status
    assert final is not None
    out.offered = final.fixes_used + final.fixes_refused
    out.refused = final.fixes_refused
    out.cause = None if report.cause is None else report.cause.value
    if report.cause is StopCause.INTEGRITY:
        out.clearance_m = _true_clearance(plan, link.vehicle.truth)
    return out


def _true_clearance(plan, truth: Pose) -> float:
    """How far the true footprint stands from the nearest wall, obstacle or boundary."""
    boundary, things, _ = site_geometry(plan)
    corners = footprints(
        np.array([[truth.x_m, truth.y_m, truth.heading_rad]]),
        plan.vehicle.length_m,
        plan.vehicle.width_m,
    )
    foot = shapely.Polygon(corners[0])
    solids = [t.geometry for t in things if t.kind.solid]
    gaps = [shapely.distance(foot, s) for s in solids]
    gaps.append(shapely.distance(foot, boundary.exterior))
    return float(min(gaps))


def summary(runs: list[Samples]) -> dict[str, object]:
    def block(rows: list[tuple[float, float, float, float, float]]) -> dict[str, object]:
        if not rows:
            return {"samples": 0}
        a = np.array(rows)
        nees = a[:, 4]
        # The 95 % band of the mean of n independent chi-square(2) values (samples of one
        # run are not independent: the band is a guide, the shares below the measure).
        n = len(nees)
        lo = 2 - Z95 * 2 / math.sqrt(n)
        hi = 2 + Z95 * 2 / math.sqrt(n)
        return {
            "samples": n,
            "nees": round(float(nees.mean()), 2),
            "nees_band": [round(max(0.0, lo), 2), round(hi, 2)],
            # Consistent: 95 % of the samples within chi-square(2)'s 95 % point.
            "within_chi2_95": round(float(np.mean(nees <= CHI2_2_95)), 3),
            "inside95_along": round(float(np.mean(np.abs(a[:, 0]) <= Z95 * np.sqrt(a[:, 2]))), 3),
            "inside95_across": round(float(np.mean(np.abs(a[:, 1]) <= Z95 * np.sqrt(a[:, 3]))), 3),
        }

    stops: dict[str, list[float | None]] = {}
    for r in runs:
        if r.cause is not None:
            stops.setdefault(r.cause, []).append(
                None if r.clearance_m is None else round(r.clearance_m, 3)
            )
    offered = sum(r.offered for r in runs)
    refused = sum(r.refused for r in runs)
    return {
        "runs": len(runs),
        "moving": block([s for r in runs for s in r.moving]),
        "stations": block([s for r in runs for s in r.stations]),
        "refused": refused,
        "offered": offered,
        "refused_share": round(refused / offered, 4) if offered else None,
        "stops": stops,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("plans", nargs="*", type=Path)
    parser.add_argument("--seeds", type=int, default=40)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--mode", choices=MODES, action="append")
    parser.add_argument("--unit", choices=UNITS, action="append")
    args = parser.parse_args()
    results = []
    with cf.ProcessPoolExecutor(args.jobs) as pool:
        for mode in args.mode or MODES:
            folder = ROOT / "plans" / ("checked" if mode == "checks" else "")
            for plan in args.plans or sorted(folder.glob("*.yaml")):
                for unit in args.unit or UNITS:
                    seeds = range(1, args.seeds + 1)
                    runs = list(
                        pool.map(
                            mission,
                            [plan] * len(seeds),
                            seeds,
                            [mode] * len(seeds),
                            [unit] * len(seeds),
                        )
                    )
                    row = {"plan": plan.name, "mode": mode, "unit": unit, **summary(runs)}
                    print(json.dumps(row), flush=True)
                    results.append(row)


if __name__ == "__main__":
    main()
