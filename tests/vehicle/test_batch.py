"""The vectorised batch simulator against the scalar controller core and physical vehicle."""

import math
from dataclasses import replace

import numpy as np
import pytest

from vehicle.calibration import VehicleCalibration, apply_calibration
from vehicle.commands import Line, SetPose, Turn
from vehicle.controller import Controller
from vehicle.params import ControllerParams
from vehicle.pose import Pose
from vehicle.sim.batch import (
    BatchLine,
    BatchRest,
    BatchTurn,
    draw_units,
    simulate_batch,
    units_from_seeds,
)
from vehicle.sim.experiments import seeded_unit
from vehicle.sim.loop import run_commands
from vehicle.sim.model import PhysicalVehicle
from vehicle.sim.profile import ideal_profile, paper_profile

GEOMETRY = ControllerParams().geometry
ALONG, CROSS = GEOMETRY.turn_displacement_m(1.5)
# A short mission: 3 m east, a station, a left turn, 2 m north, a station.
P1 = (3.0, 0.0)
P2 = (3.0 + ALONG, CROSS + 2.0)
OPS = [
    BatchLine(P1, 0.0),
    BatchRest(10.0, "A"),
    BatchTurn(math.pi / 2, 1.5),
    BatchLine(P2, math.pi / 2),
    BatchRest(1.0, "B"),
]


def _scalar(seed, params=None):
    unit, rng = seeded_unit(seed)
    vehicle = PhysicalVehicle(unit, rng)
    controller = Controller(params)
    marks = {}

    def commands():
        yield SetPose(Pose(0.0, 0.0, 0.0))
        yield Line(P1[0] - controller.pose.x_m)
        marks["A"] = vehicle.truth
        yield Turn(math.pi / 2, 1.5)
        yield Line(P2[1] - controller.pose.y_m)
        marks["B"] = vehicle.truth

    result = run_commands(controller, vehicle, commands(), periods=vehicle.periods())
    assert result.completed
    marks["B"] = vehicle.truth
    return marks


def _batch(seeds, rng_seed, params=None):
    """The batch over the units of ``trackpilot run --seed k`` for ``seeds``."""
    return simulate_batch(
        OPS,
        units=len(seeds),
        profile=paper_profile(),
        rng=np.random.default_rng(rng_seed),
        start=(0, 0, 0),
        params=params,
        unit_arrays=units_from_seeds(seeds, paper_profile()),
    )


def test_units_of_the_runs_seeds_are_the_runs_vehicles():
    units = units_from_seeds(range(1, 6), paper_profile())
    for k, seed in enumerate(range(1, 6)):
        unit, rng = seeded_unit(seed)
        vehicle = PhysicalVehicle(unit, rng)
        assert vehicle._phase_counts == [units.phase_l[k], units.phase_r[k]]
        assert vehicle._ground[0] == pytest.approx(-units.engagement_l[k] * units.half_slack_l[k])
        assert units.scale_l[k] == pytest.approx(
            unit.left_effective_diameter_m / unit.nominal_wheel_diameter_m
        )
        assert units.bias[k] == vehicle._bias  # with this power-up's own turn-on offset


def test_an_ideal_vehicle_ends_where_the_mission_says():
    result = simulate_batch(
        OPS, units=4, profile=ideal_profile(), rng=np.random.default_rng(1), start=(0, 0, 0)
    )
    a, b = result.truth["A"], result.truth["B"]
    assert np.allclose(a[:, :2], P1, atol=0.005)
    # The estimate follows the calibrated turn (R_x, R_y); an ideal vehicle without
    # skid turns on the true circle of 1.5 m, so its truth ends 0.3 m short in x.
    assert np.allclose(result.estimate["B"][:, :2], P2, atol=0.02)
    assert np.allclose(b[:, :2], (3.0 + 1.5, 1.5 + 2.0), atol=0.02)
    assert np.allclose(b[:, 2], math.pi / 2, atol=math.radians(0.5))


def test_the_same_seed_gives_the_same_batch():
    def run():
        return simulate_batch(
            OPS, units=20, profile=paper_profile(), rng=np.random.default_rng(7), start=(0, 0, 0)
        ).truth["B"]

    assert np.array_equal(run(), run())


def test_drawn_units_follow_the_profile_tolerances():
    p = paper_profile()
    units = draw_units(p, 20000, np.random.default_rng(2))
    diff = units.scale_r / units.scale_l - 1.0
    assert np.std(diff) == pytest.approx(p.tolerances.wheel_diameter_diff_frac, rel=0.05)
    assert np.mean(units.bias) == pytest.approx(p.gyro_bias_radps, rel=0.05)
    assert np.all(np.abs(units.engagement_l) <= 1.0)


def test_batch_and_scalar_agree_over_the_same_seeds():
    seeds = range(1, 61)
    batch = _batch(seeds, 11)
    scalar = [_scalar(s) for s in seeds]
    for mark, nominal in (("A", P1), ("B", P2)):
        s_err = np.array([[m[mark].x_m - nominal[0], m[mark].y_m - nominal[1]] for m in scalar])
        b_err = batch.truth[mark][:, :2] - np.array(nominal)
        s95 = np.quantile(np.hypot(*s_err.T), 0.95)
        b95 = np.quantile(np.hypot(*b_err.T), 0.95)
        assert b95 == pytest.approx(s95, rel=0.2), mark
        # The same units: their systematic errors correlate unit by unit.
        corr = np.corrcoef(s_err[:, 1], b_err[:, 1])[0, 1]
        assert corr > 0.7, mark


def test_batch_and_scalar_agree_with_a_calibration():
    # Deliberately wrong values, so that each one's effect is far above the noise: the
    # batch must count each track with its own diameter, divide the gyro by its scale
    # and carry the bias forward at the drift rate, as the controller core does.
    base = ControllerParams()
    params = apply_calibration(
        base,
        replace(
            VehicleCalibration.of(base),
            left_wheel_diameter_m=0.3015,
            gyro_scale=1.02,
            gyro_drift_radps_per_s=2e-5,
        ),
    )
    seeds = range(1, 41)
    batch = _batch(seeds, 12, params)
    plain = _batch(seeds, 12)
    scalar = [_scalar(s, params) for s in seeds]
    s_err = np.array([[m["B"].x_m - P2[0], m["B"].y_m - P2[1]] for m in scalar])
    b_err = batch.truth["B"][:, :2] - np.array(P2)
    p_err = plain.truth["B"][:, :2] - np.array(P2)
    shift = np.hypot(*(s_err.mean(axis=0) - p_err.mean(axis=0)))
    assert shift > 0.05  # the wrong calibration moves the stations far
    assert np.hypot(*(b_err.mean(axis=0) - s_err.mean(axis=0))) < 0.1 * shift
