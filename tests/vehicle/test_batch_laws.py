"""The batch's array forms of the controller core's laws, held equal to the scalar
ones on random inputs (the paper's controller; the improved one is predicted by
running it, mission/analysis/predict_missions.py)."""

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from vehicle.estimator import PoseEstimator
from vehicle.params import ControllerParams
from vehicle.pose import Pose
from vehicle.regulator import IncrementalPI
from vehicle.sim.batch import _Units
from vehicle.sim.profile import paper_profile
from vehicle.valve import speed_to_volts

N = 8
SEEDS = st.integers(0, 2**32 - 1)


def units(seed: int) -> tuple[_Units, np.random.Generator]:
    rng = np.random.default_rng(seed)
    batch = _Units(N, paper_profile(), ControllerParams(), rng, (0.0, 0.0, 0.0))
    batch.ex, batch.ey = rng.uniform(-20, 20, N), rng.uniform(-20, 20, N)
    batch.eth = rng.uniform(-2 * math.pi, 2 * math.pi, N)
    return batch, rng


def scalar(batch: _Units, k: int) -> PoseEstimator:
    return PoseEstimator(Pose(float(batch.ex[k]), float(batch.ey[k]), float(batch.eth[k])))


@settings(max_examples=50, deadline=None)
@given(SEEDS)
def test_eq_9_to_11_in_the_batch_are_the_estimators(seed):
    batch, rng = units(seed)
    dl, dr = rng.uniform(-0.01, 0.01, N), rng.uniform(-0.01, 0.01, N)
    mask = rng.random(N) < 0.7
    estimators = [scalar(batch, k) for k in range(N)]
    batch.update_linear(dl, dr, mask)
    track = ControllerParams().geometry.track_distance_m
    for k, est in enumerate(estimators):
        if mask[k]:
            est.update_linear(float(dl[k]), float(dr[k]), track)
        assert np.allclose([batch.ex[k], batch.ey[k], batch.eth[k]], est.state, rtol=0, atol=1e-12)


@settings(max_examples=50, deadline=None)
@given(SEEDS, st.floats(0.2, 3.0), st.floats(0.2, 3.0))
def test_eq_15_to_17_in_the_batch_are_the_estimators(seed, along, cross):
    batch, rng = units(seed)
    start = batch.eth.copy()
    estimators = [scalar(batch, k) for k in range(N)]
    for est in estimators:
        est.begin_curve()
    for _ in range(5):
        rate, dt = rng.uniform(-0.1, 0.1, N), rng.uniform(0.045, 0.055, N)
        mask = rng.random(N) < 0.8
        batch.update_curve(rate, dt, start, along, cross, mask)
        for k, est in enumerate(estimators):
            if mask[k]:
                est.update_curve(float(rate[k]), float(dt[k]), along, cross)
    for k, est in enumerate(estimators):
        assert np.allclose([batch.ex[k], batch.ey[k], batch.eth[k]], est.state, rtol=0, atol=1e-12)


@settings(max_examples=50, deadline=None)
@given(SEEDS)
def test_eq_6_7_and_the_valve_curve_in_the_batch_are_the_controllers(seed):
    batch, rng = units(seed)
    p = batch.params
    orders = rng.uniform(-0.12, 0.12, (2, N))
    batch.odo_l, batch.odo_r = rng.uniform(-0.12, 0.12, N), rng.uniform(-0.12, 0.12, N)
    state = [rng.uniform(-0.1, 0.1, N) for _ in range(4)]
    driving = rng.random(N) < 0.8
    dt = rng.uniform(0.045, 0.055, N)
    pi = [a.copy() for a in state]
    batch.outputs(orders[0], orders[1], pi, driving, dt)
    for k in range(N):
        for side, (curve, measured, volts) in enumerate(
            (
                (p.valve_left, batch.odo_l, batch.volts_l),
                (p.valve_right, batch.odo_r, batch.volts_r),
            )
        ):
            regulator = IncrementalPI(p.track_gains, output_limit=curve.speed_at_max_mps)
            regulator.reset(float(state[2 * side][k]))
            regulator._last_error = float(state[2 * side + 1][k])
            u = regulator.step(float(orders[side][k]), float(measured[k]), float(dt[k]))
            expected = speed_to_volts(u, curve) if driving[k] else 0.0
            assert math.isclose(volts[k], expected, rel_tol=1e-12, abs_tol=1e-12)
            assert math.isclose(pi[2 * side][k], u if driving[k] else 0.0, abs_tol=1e-15)
