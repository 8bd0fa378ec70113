"""Closed loop against the ideal plant (no slip, no noise, no slack): the controller's own error."""

import math

import pytest

from vehicle import Controller, LegsDown, LegsUp, Line, Pose, Turn
from vehicle.sim import IdealVehicle, ideal_params, run_commands


def run(commands, pose=None, counts=(0, 0)):
    pose = pose or Pose(0.0, 0.0, 0.0)
    params = ideal_params()
    ctl = Controller(params, pose=pose)
    veh = IdealVehicle(params, Pose(pose.x_m, pose.y_m, pose.heading_rad), initial_counts=counts)
    result = run_commands(ctl, veh, commands)
    assert result.completed, result.reason
    return ctl, veh


@pytest.mark.parametrize("distance", [1.5, -1.5, 0.05])
@pytest.mark.parametrize("counts", [(0, 0), (4090, 7)])
def test_line_ends_within_1_mm(distance, counts):
    ctl, veh = run([Line(distance)], counts=counts)
    est, true = ctl.pose, veh.truth
    assert abs(est.x_m - distance) < 1e-3
    assert abs(true.x_m - distance) < 1e-3
    assert math.hypot(est.x_m - true.x_m, est.y_m - true.y_m) < 1e-3


@pytest.mark.parametrize("angle", [math.pi / 2, -math.pi / 2])
def test_turn_ends_within_a_tenth_of_a_degree(angle):
    ctl, veh = run([Turn(angle)])
    assert abs(math.degrees(veh.truth.heading_rad - angle)) < 0.1
    assert abs(math.degrees(ctl.pose.heading_rad - angle)) < 0.1


def test_line_along_y_and_station():
    _ctl, veh = run([Line(1.0), LegsDown(), LegsUp()], pose=Pose(2.0, 3.0, math.pi / 2))
    assert (veh.truth.x_m, veh.truth.y_m) == pytest.approx((2.0, 4.0), abs=1e-3)


def test_speed_profile_follows_the_paper():
    # Observe the true body speed: cruise at 0.07 m/s, reached after about 1.5 s.
    params = ideal_params()
    ctl, veh = Controller(params), IdealVehicle(params)
    speeds: list[tuple[float, float]] = []
    last = [0.0]

    def observe(t, _r, _s, _o):
        x = veh.truth.x_m
        speeds.append((t, (x - last[0]) / 0.05))
        last[0] = x

    run_commands(ctl, veh, [Line(1.5)], observer=observe)
    cruise = [v for t, v in speeds if 3.0 < t < 15.0]
    assert sum(cruise) / len(cruise) == pytest.approx(0.07, abs=0.0005)
    # The ripple is the encoder's one count per period (4.6 mm/s) through the PI.
    assert max(cruise) - min(cruise) < 0.01
    early = [v for t, v in speeds if t < 0.7]
    assert max(early) < 0.05  # still ramping
