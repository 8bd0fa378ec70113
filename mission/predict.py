"""Predicting each station's accuracy before the job: Monte Carlo missions on simulated units.

The plan is compiled to its movement commands as for a run, and carried out by N
simulated vehicles at once (``vehicle.sim.batch``), each a unit drawn from the
vehicle profile's tolerances (wheel diameters, valve gains and dead bands, skid,
gyro scale, bias and drift, slack), with the controller core's own laws. For
each station the N true positions against the plan's give the 95 % error ellipse
(about the mean error, χ²₂ = 5.991) and the share of units within the tolerance.
The units are those of ``trackpilot run --seed k`` for the same seeds, so that a
prediction can be held against the runs of the same vehicles.

With a unit's calibration (:class:`CalibratedUnit`) the prediction is of that unit:
its controller runs with the calibration, and what the calibration measured (the
tracks' effective diameters, the gyro's scale and drift) is the calibrated value
give or take the fit's 1σ, the rest varying as in the profile.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace

import numpy as np

from mission.plan.check import CheckResult
from mission.plan.compile import CheckStep, LineStep, TurnStep, WorkStep, compile_plan
from mission.plan.landmarks import SightingParams, check_covariance
from mission.plan.model import Plan
from vehicle.calibration import VehicleCalibration, apply_calibration
from vehicle.params import ControllerParams
from vehicle.pose import Pose
from vehicle.sim.batch import (
    BatchCheck,
    BatchLine,
    BatchOp,
    BatchRest,
    BatchTurn,
    UnitArrays,
    simulate_batch,
    units_from_seeds,
)
from vehicle.sim.profile import VehicleProfile, paper_profile

__all__ = ["CalibratedUnit", "Prediction", "StationPrediction", "mission_ops", "predict_plan"]

CHI2_2DOF_95 = 5.991  # the 95 % quantile of χ² with two degrees of freedom


@dataclass(frozen=True)
class CalibratedUnit:
    """One unit's calibration and the 1σ of each value (``calibration_sigma``)."""

    calibration: VehicleCalibration
    sigma: dict[str, float] = field(default_factory=dict)

    def units(
        self, units: UnitArrays, profile: VehicleProfile, rng: np.random.Generator
    ) -> UnitArrays:
        """``units`` with what the calibration measured set to it, within its 1σ."""
        cal, n = self.calibration, len(units.scale_l)

        def around(name: str) -> np.ndarray:
            return np.asarray(
                getattr(cal, name) + self.sigma.get(name, 0.0) * rng.standard_normal(n)
            )

        nominal = profile.nominal_wheel_diameter_m
        return replace(
            units,
            scale_l=around("left_wheel_diameter_m") / nominal,
            scale_r=around("right_wheel_diameter_m") / nominal,
            gyro_scale=around("gyro_scale") - 1.0,
            drift=around("gyro_drift_radps_per_s"),
        )


@dataclass(frozen=True)
class StationPrediction:
    id: str
    planned_xy: tuple[float, float]
    p95_error_m: float
    mean_error_m: tuple[float, float]
    a_m: float
    b_m: float
    angle_deg: float
    p_within_tolerance: float
    errors_m: np.ndarray  # (N, 2): true minus estimated position
    placement_p95_m: float = 0.0  # p95 of the true position's distance from the plan

    def ellipse(self) -> tuple[float, float, float, float, float]:
        """For drawing: centre x, y (the planned position plus the mean error); a, b;
        the major axis's angle in degrees."""
        return (
            self.planned_xy[0] + self.mean_error_m[0],
            self.planned_xy[1] + self.mean_error_m[1],
            self.a_m,
            self.b_m,
            self.angle_deg,
        )

    def to_json(self) -> dict[str, object]:
        return {
            "id": self.id,
            "p95_error_m": round(self.p95_error_m, 4),
            "mean_error_m": [round(v, 4) for v in self.mean_error_m],
            "ellipse": {
                "a_m": round(self.a_m, 4),
                "b_m": round(self.b_m, 4),
                "angle_deg": round(self.angle_deg, 1),
            },
            "p_within_tolerance": round(self.p_within_tolerance, 3),
            "placement_p95_m": round(self.placement_p95_m, 4),
        }


@dataclass(frozen=True)
class Prediction:
    runs: int
    tolerance_m: float
    stations: list[StationPrediction]
    vehicle_steps_per_s: float
    seconds: float

    def to_json(self) -> dict[str, object]:
        return {
            "runs": self.runs,
            "controller": "paper",  # the one the batch simulator models
            "tolerance_m": self.tolerance_m,
            "stations": [s.to_json() for s in self.stations],
            "vehicle_steps_per_s": round(self.vehicle_steps_per_s),
            "seconds": round(self.seconds, 3),
        }


def mission_ops(
    plan: Plan, checked: CheckResult, legs_travel_s: float
) -> tuple[list[BatchOp], dict[str, tuple[float, float]]]:
    """The plan as the batch simulator's operations, and each station's planned position."""
    ops: list[BatchOp] = []
    nominal: dict[str, tuple[float, float]] = {}
    for step in compile_plan(plan, checked.items):
        pose = step.pose_after
        if isinstance(step, LineStep):
            ops.append(BatchLine((pose.x_m, pose.y_m), pose.heading_rad))
        elif isinstance(step, TurnStep):
            # The compiled command carries the angle and the radius (the plan's or the
            # vehicle's), as the executor sends it.
            assert step.command.radius_m is not None  # compile_plan gives every turn one
            ops.append(BatchTurn(step.command.angle_rad, step.command.radius_m))
        elif isinstance(step, CheckStep):
            ops.append(_check_op(plan, step.check.landmarks, pose))
        elif isinstance(step, WorkStep):
            sid = step.station.id
            nominal.setdefault(sid, (pose.x_m, pose.y_m))
            ops.append(BatchRest(2 * legs_travel_s + step.station.duration_s, mark=sid))
    return ops, nominal


def _check_op(plan: Plan, landmark_ids: tuple[str, ...], pose: Pose) -> BatchCheck:
    """What a check leaves: the filter's posterior from its landmarks' sightings."""
    found = [lm for i in landmark_ids if (lm := plan.site.landmark(i)) is not None]
    cov = check_covariance(found, pose.x_m, pose.y_m, pose.heading_rad, SightingParams())
    return BatchCheck(tuple(float(v) for v in cov.ravel()))


def _ellipse(errors: np.ndarray) -> tuple[float, float, float]:
    cov = np.cov(errors.T) if len(errors) > 1 else np.zeros((2, 2))
    values, vectors = np.linalg.eigh(cov)
    values = np.maximum(values, 0.0)
    major = vectors[:, 1]
    angle = math.degrees(math.atan2(major[1], major[0]))
    angle = (angle + 90.0) % 180.0 - 90.0  # an axis, not a direction
    return (
        math.sqrt(CHI2_2DOF_95 * values[1]),
        math.sqrt(CHI2_2DOF_95 * values[0]),
        angle,
    )


def predict_plan(
    plan: Plan,
    checked: CheckResult,
    *,
    runs: int = 1000,
    seed: int = 1,
    profile: VehicleProfile | None = None,
    params: ControllerParams | None = None,
    unit: CalibratedUnit | None = None,
) -> Prediction:
    """Monte Carlo prediction of every station's error (see the module docstring)."""
    profile = profile or paper_profile()
    ops, nominal = mission_ops(plan, checked, profile.leg_travel_s)
    start = (plan.start.pose.x_m, plan.start.pose.y_m, plan.start.pose.heading_rad)
    began = time.perf_counter()
    # The units of `trackpilot run --seed k` for k = seed .. seed + runs - 1.
    units = units_from_seeds(range(seed, seed + runs), profile)
    if unit is not None:
        units = unit.units(units, profile, np.random.default_rng([seed, runs, 9]))
        params = apply_calibration(params or ControllerParams(), unit.calibration)
    result = simulate_batch(
        ops,
        units=runs,
        profile=profile,
        rng=np.random.default_rng(np.random.SeedSequence([seed, runs, 8])),
        start=start,
        params=params,
        unit_arrays=units,
    )
    seconds = time.perf_counter() - began
    stations = []
    for sid, (nx, ny) in nominal.items():
        # A station's error is the run report's: where the vehicle is against where it
        # believes it is (what the robot's work inherits). Without checks the estimate
        # stands at the plan within millimetres, so this is also the placement error.
        errors = result.truth[sid][:, :2] - result.estimate[sid][:, :2]
        placement = np.hypot(*(result.truth[sid][:, :2] - np.array([nx, ny])).T)
        radial = np.hypot(errors[:, 0], errors[:, 1])
        a, b, angle = _ellipse(errors)
        stations.append(
            StationPrediction(
                id=sid,
                planned_xy=(nx, ny),
                p95_error_m=float(np.quantile(radial, 0.95)),
                mean_error_m=(float(errors[:, 0].mean()), float(errors[:, 1].mean())),
                a_m=a,
                b_m=b,
                angle_deg=angle,
                p_within_tolerance=float(np.mean(radial <= plan.tolerance_m)),
                errors_m=errors,
                placement_p95_m=float(np.quantile(placement, 0.95)),
            )
        )
    return Prediction(
        runs=runs,
        tolerance_m=plan.tolerance_m,
        stations=stations,
        vehicle_steps_per_s=result.vehicle_steps / seconds if seconds > 0 else 0.0,
        seconds=seconds,
    )
