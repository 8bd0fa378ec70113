"""The filter that fuses external measurements with dead reckoning (vehicle/fusion.py)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vehicle.commands import Fix, Line
from vehicle.fusion import FaceSighting, MarkSighting, PoseFilter, PositionFix, _Step
from vehicle.motion import LinearMove
from vehicle.params import ControllerParams, FusionParams, LinearMoveParams, improved_params
from vehicle.pose import Pose
from vehicle.protocol import decode_command, encode_command
from vehicle.sim.total_station import TotalStation, TotalStationParams
from vehicle.status import CommandRefused, EventKind

from .helpers import readings, ready_controller

DT = 0.05


def drive(filt: PoseFilter, truth_x: float, steps: int, speed: float, over: float) -> float:
    """Drive along x: the odometry says ``over`` times the true distance. Returns truth."""
    est = filt.pose
    for _ in range(steps):
        truth_x += speed * DT
        after = Pose(est.x_m + speed * DT * over, est.y_m, est.heading_rad)
        filt.predict(est, after, DT, curve=False)
        est = filt.pose
    return truth_x


def test_a_fix_at_rest_pulls_the_estimate_to_it_and_shrinks_the_uncertainty():
    filt = PoseFilter(FusionParams(), Pose(0.0, 0.0, 0.0))
    drive(filt, 0.0, 400, 0.07, 1.0)  # 1.4 m: a few mm of uncertainty
    sigma_before = filt.position_sigma_m
    (result,) = filt.fuse([PositionFix(1.405, 0.002, 0.0005)])
    assert result.accepted
    assert filt.pose.x_m == pytest.approx(1.405, abs=0.001)
    assert filt.pose.y_m == pytest.approx(0.002, abs=0.001)
    assert filt.position_sigma_m < 0.5 * sigma_before


def test_a_late_fix_is_applied_when_it_was_taken():
    # 2 % too long odometry (a filter told 1 % per √m): after 20 s at 0.07 m/s the
    # estimate is 28 mm ahead. The fix of the true position is 0.3 s old: applied at
    # its time and replayed, the estimate now is right; applied as if new it would be
    # 21 mm (0.07 x 0.3) behind.
    def run(age_s: float) -> float:
        filt = PoseFilter(FusionParams(line_along_var_m2_per_m=0.01**2), Pose(0.0, 0.0, 0.0))
        truth = drive(filt, 0.0, 400, 0.07, 1.02)
        taken = truth - 0.07 * 0.3
        filt.fuse([PositionFix(taken, 0.0, 0.0003, age_s=age_s)])
        return filt.pose.x_m - truth

    assert abs(run(0.3)) < 0.002
    assert run(0.0) < -0.015


def test_a_fix_that_disagrees_beyond_the_gate_is_not_used():
    filt = PoseFilter(FusionParams(), Pose(0.0, 0.0, 0.0))
    drive(filt, 0.0, 20, 0.07, 1.0)
    before = filt.pose
    (result,) = filt.fuse([PositionFix(1.0, 0.0, 0.001)])  # 0.93 m off after 7 cm
    assert not result.accepted and "gate" in result.detail
    assert filt.pose == before


def test_a_fix_older_than_the_history_is_refused():
    filt = PoseFilter(FusionParams(history_s=1.0), Pose(0.0, 0.0, 0.0))
    drive(filt, 0.0, 100, 0.07, 1.0)
    (result,) = filt.fuse([PositionFix(0.0, 0.0, 0.001, age_s=2.0)])
    assert not result.accepted and "older" in result.detail


def test_two_faces_at_right_angles_fix_position_and_heading():
    # The vehicle is at (2, 3) heading 0.5°; it believes (2.03, 2.98, 0°).
    filt = PoseFilter(FusionParams(start_sigma_m=0.05, start_sigma_rad=0.02), Pose(2.03, 2.98, 0.0))
    heading = math.radians(0.5)
    south = FaceSighting(0.0, 0.0, 0.0, 3.0, heading, 0.001, 0.002)  # the wall y = 0, along x
    west = FaceSighting(0.0, 10.0, -math.pi / 2, 2.0, heading + math.pi / 2, 0.001, 0.002)
    results = filt.fuse([south, west])
    assert all(r.accepted for r in results)
    assert filt.pose.x_m == pytest.approx(2.0, abs=0.002)
    assert filt.pose.y_m == pytest.approx(3.0, abs=0.002)
    assert filt.pose.heading_rad == pytest.approx(heading, abs=0.002)


def test_marks_far_from_the_estimate_converge_by_iterating():
    # 0.3 m and 3° off: one linearisation would miss; the iterated update does not.
    truth = (5.0, 2.0, math.radians(3.0))
    filt = PoseFilter(FusionParams(start_sigma_m=0.3, start_sigma_rad=0.06), Pose(5.2, 2.2, 0.0))
    c, s = math.cos(truth[2]), math.sin(truth[2])
    marks = []
    for mx, my in ((7.0, 0.0), (3.0, 0.0)):
        dx, dy = mx - truth[0], my - truth[1]
        marks.append(MarkSighting(mx, my, c * dx + s * dy, -s * dx + c * dy, 0.001))
    assert all(r.accepted for r in filt.fuse(marks))
    assert filt.pose.x_m == pytest.approx(5.0, abs=0.002)
    assert filt.pose.y_m == pytest.approx(2.0, abs=0.002)
    assert filt.pose.heading_rad == pytest.approx(truth[2], abs=0.002)


def test_a_wrong_landmark_among_good_ones_is_left_out():
    filt = PoseFilter(FusionParams(start_sigma_m=0.05), Pose(1.0, 1.0, 0.0))
    good = [
        MarkSighting(3.0, 1.0, 2.0, 0.0, 0.001),
        MarkSighting(1.0, 4.0, 3.0 * 0.0, 3.0, 0.001),
        MarkSighting(4.0, 4.0, 3.0, 3.0, 0.001),
    ]
    wrong = MarkSighting(0.0, 0.0, 0.5, 2.0, 0.001)  # another mark than the one named
    results = filt.fuse([*good, wrong])
    assert [r.accepted for r in results] == [True, True, True, False]
    assert filt.pose.x_m == pytest.approx(1.0, abs=0.002)


@settings(max_examples=40, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.floats(min_value=0.0, max_value=0.01),
            st.floats(min_value=-0.02, max_value=0.02),
            st.booleans(),
            st.floats(min_value=-0.01, max_value=0.01),
        ),
        min_size=1,
        max_size=40,
    )
)
def test_the_covariance_stays_symmetric_and_positive(moves):
    filt = PoseFilter(FusionParams(), Pose(0.0, 0.0, 0.0))
    for k, (ds, dh, curve, fix_dx) in enumerate(moves):
        est = filt.pose
        c, s = math.cos(est.heading_rad), math.sin(est.heading_rad)
        filt.predict(
            est, Pose(est.x_m + ds * c, est.y_m + ds * s, est.heading_rad + dh), DT, curve=curve
        )
        if k % 3 == 0:
            filt.fuse([PositionFix(filt.pose.x_m + fix_dx, filt.pose.y_m, 0.002, age_s=0.1)])
        cov = filt._cov
        assert np.allclose(cov, cov.T, atol=1e-15)
        assert np.all(np.linalg.eigvalsh(cov) > 0.0)


def test_the_papers_controller_refuses_measurements_and_the_improved_one_fuses_them():
    paper = ready_controller(ControllerParams())
    with pytest.raises(CommandRefused, match="improved controller"):
        paper.submit(Fix((PositionFix(0.0, 0.0, 0.001),)))
    improved = ready_controller(ControllerParams(improved=improved_params()))
    fix = Fix((PositionFix(0.004, -0.003, 0.0005),))
    improved.submit(fix)
    result = improved.step(readings(), DT)
    done = [e for e in result.events if e.kind is EventKind.DONE and e.command == fix]
    assert done and "1 of 1 measurements used" in done[0].detail
    assert improved.pose.x_m == pytest.approx(0.004, abs=0.001)
    assert result.status.position_sigma_m is not None and result.status.position_sigma_m < 0.001


def test_a_bad_measurement_is_refused_with_its_reason():
    c = ready_controller(ControllerParams(improved=improved_params()))
    with pytest.raises(CommandRefused, match="sigma"):
        c.submit(Fix((PositionFix(0.0, 0.0, 0.0),)))
    with pytest.raises(CommandRefused, match="finite"):
        c.submit(Fix((PositionFix(math.nan, 0.0, 0.001),)))
    with pytest.raises(CommandRefused, match="at least one"):
        c.submit(Fix(()))


def test_fixes_and_reference_lines_cross_the_link():
    commands = [
        Fix(
            (
                PositionFix(1.0, 2.0, 0.002, 0.06),
                FaceSighting(0.0, 0.0, 0.0, 1.5, 0.01, 0.001, 0.003),
                MarkSighting(3.0, 4.0, 1.0, -0.5, 0.001),
            )
        ),
        Line(2.5, Pose(1.0, 2.0, math.pi / 2)),
        Line(-1.0),
    ]
    for command in commands:
        assert decode_command(encode_command(command)) == command


def test_the_total_station_delivers_its_fixes_late_with_their_age():
    station = TotalStation(
        TotalStationParams(rate_hz=20.0, latency_s=0.06), np.random.default_rng(1)
    )
    got = []
    for k in range(200):
        t = k * DT
        got += [(t, f) for f in station.read(t, 0.07 * t, 1.0)]
    assert 195 <= len(got) <= 200  # one per 50 ms read, each 60 ms late
    for t, f in got:
        assert f.age_s == pytest.approx(0.1, abs=1e-9)  # taken two reads before
        assert abs(f.x_m - 0.07 * (t - f.age_s)) < 0.01


def test_a_line_with_a_reference_holds_the_planned_line():
    # 0.2 m left of the planned line along x: the move counts along it and steers right.
    move = LinearMove(
        2.0,
        Pose(1.0, 0.2, 0.0),
        LinearMoveParams(),
        0.8,
        cross_track_per_m=0.6,
        reference=Pose(0.0, 0.0, 0.0),
    )
    assert move.remaining_m(Pose(1.5, 0.2, 0.0)) == pytest.approx(1.5)
    orders = move.step(
        pose=Pose(1.0, 0.2, 0.0), left_mps=0.05, right_mps=0.05, elapsed_s=3.0, dt_s=DT
    )
    assert orders is not None and orders.left_mps > orders.right_mps  # turning right


@settings(max_examples=60, deadline=None)
@given(
    st.floats(min_value=-math.pi, max_value=math.pi),
    st.floats(min_value=-0.01, max_value=0.01),
    st.floats(min_value=-0.002, max_value=0.002),
    st.sampled_from([0.0, DT]),
    st.integers(0, 2**32 - 1),
)
def test_the_covariance_step_is_the_jacobians(heading, forward, left, gyro_dt, seed):
    # The filter's in-place step against P' = J P Jᵀ + Q written out as matrices, for
    # a step of random variances (what predict makes of a move is not the question).
    params = FusionParams()
    filt = PoseFilter(params, Pose(1.0, 2.0, heading))
    rng = np.random.default_rng(seed)
    a = rng.standard_normal((4, 4))
    filt._cov = 1e-4 * (a @ a.T) + 1e-8 * np.eye(4)
    before_cov = filt._cov.copy()
    var_f, var_l, var_h = 1e-6 * rng.random(3)
    filt._apply(_Step(DT, forward, left, 0.001, gyro_dt, var_f, var_l, var_h), DT)
    c, s = math.cos(heading), math.sin(heading)
    jac = np.eye(4)
    jac[0, 2], jac[1, 2] = -s * forward - c * left, c * forward - s * left
    jac[2, 3] = -gyro_dt
    rot = np.array([[c, -s], [s, c]])
    q = np.zeros((4, 4))
    q[:2, :2] = rot @ np.diag([var_f, var_l]) @ rot.T
    q[2, 2] = var_h
    q[3, 3] = params.bias_walk_var_radps2_per_s * DT
    expected = jac @ before_cov @ jac.T + q
    assert np.allclose(filt._cov, expected, rtol=1e-9, atol=1e-18)
    major = math.sqrt(max(np.linalg.eigvalsh(filt._cov[:2, :2])))
    assert filt.position_sigma_m == pytest.approx(major, rel=1e-9)
