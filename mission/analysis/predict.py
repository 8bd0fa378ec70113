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
from pathlib import Path

import numpy as np
import shapely

from mission.common.findings import Mark
from mission.execution.vehicles import load_calibration
from mission.plan.check import CheckResult, site_geometry
from mission.plan.compile import CheckStep, LineStep, TurnStep, WorkStep, compile_plan
from mission.plan.geometry import footprints
from mission.plan.landmarks import SightingParams, check_covariance
from mission.plan.model import Plan
from vehicle.calibration import VehicleCalibration, apply_calibration, calibration_sigma
from vehicle.params import ControllerParams
from vehicle.pose import Pose
from vehicle.sim.batch import (
    BatchCheck,
    BatchLine,
    BatchOp,
    BatchRest,
    BatchTurn,
    ContactProbe,
    UnitArrays,
    simulate_batch,
    units_from_seeds,
)
from vehicle.sim.profile import VehicleProfile, paper_profile

__all__ = [
    "CalibratedUnit",
    "LegContact",
    "Prediction",
    "StationPrediction",
    "contact_probe",
    "load_calibrated_unit",
    "mission_ops",
    "predict_plan",
    "station_prediction",
]

CONTACT_EVERY = 20  # steps between footprint probes: 1 s, 70 mm of travel at cruise
CONTACT_MARGIN_M = 0.035  # half that travel: a contact between two probes is not missed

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


def _rounded(value: float, digits: int) -> float | None:
    return None if math.isnan(value) else round(value, digits)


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
    p_reached: float = 1.0  # the share of units that got to it (missions can stop)
    placements_m: np.ndarray | None = None  # (N,): each unit's distance from the plan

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
        """The station's figures; null where no unit reached it."""
        return {
            "id": self.id,
            "p95_error_m": _rounded(self.p95_error_m, 4),
            "mean_error_m": [_rounded(v, 4) for v in self.mean_error_m],
            "ellipse": {
                "a_m": _rounded(self.a_m, 4),
                "b_m": _rounded(self.b_m, 4),
                "angle_deg": _rounded(self.angle_deg, 1),
            },
            "p_within_tolerance": round(self.p_within_tolerance, 3),
            "placement_p95_m": _rounded(self.placement_p95_m, 4),
            "p_reached": round(self.p_reached, 3),
        }


@dataclass(frozen=True)
class LegContact:
    """A move in which some simulated units' true footprints touched the site: the
    share of the units still clear when it began that touched something in it."""

    what: str  # the move, as the run log names it
    mark: Mark  # where the plan gives it
    p_contact: float  # the share of units that touched something in it
    touched: str  # what was touched most often

    def to_json(self) -> dict[str, object]:
        return {
            "leg": self.what,
            "line": self.mark.line,
            "p_contact": round(self.p_contact, 4),
            "touched": self.touched,
        }


@dataclass(frozen=True)
class Prediction:
    runs: int
    tolerance_m: float
    stations: list[StationPrediction]
    vehicle_steps_per_s: float
    seconds: float
    legs: list[LegContact] = field(default_factory=list)  # only moves with contact
    p_contact: float = 0.0  # the share of units that touched something anywhere
    controller: str = "paper"  # the batch models the paper's controller
    total_station: bool = False
    # How the units' missions ended ("completed", "collision", "integrity", ...); the
    # batch drives every unit to the end.
    outcomes: dict[str, int] = field(default_factory=dict)
    real_time_factor: float = 0.0  # simulated mission time per second of computing

    def to_json(self) -> dict[str, object]:
        return {
            "runs": self.runs,
            "controller": self.controller,
            "total_station": self.total_station,
            "tolerance_m": self.tolerance_m,
            "stations": [s.to_json() for s in self.stations],
            "p_contact": round(self.p_contact, 4),
            "contacts": [leg.to_json() for leg in self.legs],
            "outcomes": self.outcomes or {"completed": self.runs},
            "vehicle_steps_per_s": round(self.vehicle_steps_per_s),
            "real_time_factor": round(self.real_time_factor),
            "seconds": round(self.seconds, 3),
        }


def station_prediction(
    sid: str,
    planned_xy: tuple[float, float],
    errors: np.ndarray,
    placement: np.ndarray,
    tolerance_m: float,
    *,
    p_within: float | None = None,
    p_reached: float = 1.0,
) -> StationPrediction:
    """One station's figures from its units' errors (true minus estimated, (N, 2)) and
    placements (the true position's distance from the plan's, (N,)); ``p_within``
    when not every unit reached it (those that did not are not within)."""
    if len(errors) == 0:
        nan = float("nan")
        return StationPrediction(
            sid, planned_xy, nan, (nan, nan), nan, nan, 0.0, 0.0, errors, nan, p_reached, placement
        )
    radial = np.hypot(errors[:, 0], errors[:, 1])
    a, b, angle = _ellipse(errors)
    return StationPrediction(
        id=sid,
        planned_xy=planned_xy,
        p95_error_m=float(np.quantile(radial, 0.95)),
        mean_error_m=(float(errors[:, 0].mean()), float(errors[:, 1].mean())),
        a_m=a,
        b_m=b,
        angle_deg=angle,
        # Within is where the vehicle truly stood against the plan's station.
        p_within_tolerance=(
            float(np.mean(placement <= tolerance_m)) if p_within is None else p_within
        ),
        errors_m=errors,
        placement_p95_m=float(np.quantile(placement, 0.95)),
        p_reached=p_reached,
        placements_m=placement,
    )


def contact_probe(plan: Plan, margin_m: float = CONTACT_MARGIN_M) -> tuple[ContactProbe, list[str]]:
    """The batch simulator's probe of the plan's site (footprints ``margin_m`` larger
    than the plan's vehicle), and the names its indices stand for."""
    boundary, solids, _ = site_geometry(plan)
    things = [t for t in solids if t.kind.solid]  # a keep-out zone is nothing to touch
    names = [t.name for t in things]
    geometries = [t.geometry for t in things]
    if boundary is not None:
        names.append("the site boundary")
        geometries.append(boundary.boundary)
    tree = shapely.STRtree(geometries)
    length = plan.vehicle.length_m + 2 * margin_m
    width = plan.vehicle.width_m + 2 * margin_m
    outside = len(names) - 1

    def probe(x: np.ndarray, y: np.ndarray, heading: np.ndarray) -> np.ndarray:
        bodies = shapely.polygons(footprints(np.column_stack([x, y, heading]), length, width))
        hits = np.full(len(x), -1)
        unit, thing = tree.query(bodies, predicate="intersects")
        # The first thing in the site's order, as the simulated bumper names it.
        order = np.lexsort((thing, unit))
        unit, thing = unit[order], thing[order]
        first = np.r_[True, unit[1:] != unit[:-1]] if len(unit) else np.array([], bool)
        hits[unit[first]] = thing[first]
        if boundary is not None:
            gone = (hits < 0) & ~shapely.contains(boundary, bodies)
            hits[gone] = outside
        return hits

    return probe, names


def mission_ops(
    plan: Plan, checked: CheckResult, legs_travel_s: float
) -> tuple[list[BatchOp], dict[str, tuple[float, float]]]:
    """The plan as the batch simulator's operations, and each station's planned position."""
    ops, nominal, _ = _mission_ops(plan, checked, legs_travel_s)
    return ops, nominal


def _mission_ops(
    plan: Plan, checked: CheckResult, legs_travel_s: float
) -> tuple[list[BatchOp], dict[str, tuple[float, float]], list[LineStep | TurnStep]]:
    """The batch's operations, the stations' planned positions, and the move steps in
    the order of their operations."""
    ops: list[BatchOp] = []
    nominal: dict[str, tuple[float, float]] = {}
    moves: list[LineStep | TurnStep] = []
    for step in compile_plan(plan, checked.items):
        pose = step.pose_after
        if isinstance(step, LineStep | TurnStep):
            moves.append(step)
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
    return ops, nominal, moves


def _check_op(plan: Plan, landmark_ids: tuple[str, ...], pose: Pose) -> BatchCheck:
    """What a check leaves: the filter's posterior from its landmarks' sightings."""
    found = [lm for i in landmark_ids if (lm := plan.site.landmark(i)) is not None]
    cov = check_covariance(found, pose.x_m, pose.y_m, pose.heading_rad, SightingParams())
    return BatchCheck(tuple(float(v) for v in cov.ravel()))


def _leg_contacts(
    moves: list[LineStep | TurnStep], contacts: list[np.ndarray], names: list[str], runs: int
) -> tuple[list[LegContact], np.ndarray]:
    """Per move, the share of the units still clear before it that touch something in
    it (a unit that touched drives on through in the batch: what it does after is not
    counted); and which units never touched."""
    legs = []
    clean = np.ones(runs, dtype=bool)
    for step, touched in zip(moves, contacts, strict=True):
        new = clean & (touched >= 0)
        if new.any() and step.item is not None:
            most = names[int(np.bincount(touched[new]).argmax())]
            share = float(new.sum() / clean.sum())
            legs.append(LegContact(step.describe(), step.item.mark, share, most))
        clean &= ~new
    return legs, clean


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
    ops, nominal, moves = _mission_ops(plan, checked, profile.leg_travel_s)
    probe, names = contact_probe(plan)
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
        contact=probe,
        contact_every=CONTACT_EVERY,
    )
    seconds = time.perf_counter() - began
    legs, clean = _leg_contacts(moves, result.contacts, names, runs)
    stations = []
    for sid, (nx, ny) in nominal.items():
        # A station's error is the run report's: where the vehicle is against where it
        # believes it is (what the robot's work inherits). Without checks the estimate
        # stands at the plan within millimetres, so this is also the placement error.
        errors = result.truth[sid][:, :2] - result.estimate[sid][:, :2]
        placement = np.hypot(*(result.truth[sid][:, :2] - np.array([nx, ny])).T)
        stations.append(station_prediction(sid, (nx, ny), errors, placement, plan.tolerance_m))
    return Prediction(
        runs=runs,
        tolerance_m=plan.tolerance_m,
        stations=stations,
        vehicle_steps_per_s=result.vehicle_steps / seconds if seconds > 0 else 0.0,
        seconds=seconds,
        legs=legs,
        p_contact=float(1.0 - clean.mean()),
        real_time_factor=(
            result.vehicle_steps * profile.period_s / seconds if seconds > 0 else 0.0
        ),
    )


def load_calibrated_unit(path: Path | None) -> CalibratedUnit | None:
    """A ``--calibration`` file with its fit's 1σ, for a prediction of that unit."""
    calibration = load_calibration(path)
    if calibration is None or path is None:
        return None
    return CalibratedUnit(calibration, calibration_sigma(path))
