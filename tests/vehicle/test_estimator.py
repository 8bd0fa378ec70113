"""Eq. (9)-(11) in lines and (14)-(17) in curves, R_x and R_y in the start frame."""

import math

import pytest

from vehicle.estimator import PoseEstimator
from vehicle.pose import Pose


def test_straight_line():
    est = PoseEstimator(Pose(1.0, 2.0, math.pi / 2))
    for _ in range(100):
        est.update_linear(0.01, 0.01, 1.0)  # both tracks 10 mm a period
    assert (est.pose.x_m, est.pose.y_m) == pytest.approx((1.0, 3.0))
    assert est.pose.heading_rad == pytest.approx(math.pi / 2)


def test_rotation_in_place_by_tracks():
    # Eq. (11): tracks ∓0.05 m with r = 1 m turn by 0.1 rad and do not move the centre.
    est = PoseEstimator()
    est.update_linear(-0.05, 0.05, 1.0)
    assert est.pose == Pose(0.0, 0.0, pytest.approx(0.1))


def curve(est: PoseEstimator, angle: float, rx: float, ry: float, steps: int = 2000) -> None:
    est.begin_curve()
    omega = angle / (steps * 0.05)
    for _ in range(steps):
        est.update_curve(omega, 0.05, rx, ry)


def test_left_90_from_zero_is_the_papers_point():
    # The paper: a left 90° turn from (0, 0, 0°) ends at (1.8 m, 1.5 m, 90°):
    # ∫ R_x cos φ dφ = R_x, ∫ R_y sin φ dφ = R_y over 0..π/2.
    est = PoseEstimator()
    curve(est, math.pi / 2, 1.8, 1.5)
    assert est.pose.x_m == pytest.approx(1.8, abs=1e-3)
    assert est.pose.y_m == pytest.approx(1.5, abs=1e-3)
    assert est.pose.heading_rad == pytest.approx(math.pi / 2)


def test_right_90_mirrors():
    est = PoseEstimator()
    curve(est, -math.pi / 2, 1.8, 1.5)
    assert (est.pose.x_m, est.pose.y_m) == pytest.approx((1.8, -1.5), abs=1e-3)
    assert est.pose.heading_rad == pytest.approx(-math.pi / 2)


def test_turn_from_heading_90_uses_the_start_frame():
    # Facing +y, a left turn goes R_x along +y and R_y to the left (-x):
    # (0, 0, 90°) -> (-1.5, 1.8, 180°). The paper's site-axes reading would give (-1.8, 1.5).
    est = PoseEstimator(Pose(0.0, 0.0, math.pi / 2))
    curve(est, math.pi / 2, 1.8, 1.5)
    assert (est.pose.x_m, est.pose.y_m) == pytest.approx((-1.5, 1.8), abs=1e-3)
    assert abs(est.pose.heading_rad) == pytest.approx(math.pi)


def test_set_pose():
    est = PoseEstimator()
    est.set_pose(Pose(5.0, 6.0, 1.0))
    assert est.pose == Pose(5.0, 6.0, 1.0)
