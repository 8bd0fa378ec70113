"""The simulated bumper's shortcut: a footprint that moved less than its clearance
cannot have touched anything (vehicle/sim/contact.py, PhysicalVehicle._bump)."""

import math

import numpy as np
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st

from vehicle.pose import Pose
from vehicle.sim.contact import SiteSolids, Solid
from vehicle.sim.model import PhysicalVehicle
from vehicle.sim.profile import paper_profile

SITE = SiteSolids(
    [
        Solid("wall 'w1'", shapely.LineString([(0, 4), (6, 4)])),
        Solid("obstacle 'column'", shapely.box(7, 1, 7.4, 1.4)),
    ],
    shapely.box(0, 0, 10, 6),
    length_m=1.2,
    width_m=0.8,
)


@settings(max_examples=200, deadline=None)
@given(
    st.floats(0.5, 9.5),
    st.floats(0.5, 5.5),
    st.floats(-math.pi, math.pi),
    st.floats(0.0, 1.0),
    st.floats(-math.pi, math.pi),
    st.floats(-1.0, 1.0),
)
def test_a_footprint_that_moved_less_than_its_clearance_touches_nothing(
    x, y, heading, share, direction, turn_share
):
    clear = SITE.clear_m(x, y, heading)
    if clear == 0.0:
        assert SITE.touching(x, y, heading) is not None
        return
    assert SITE.touching(x, y, heading) is None
    # Spend a share of the clearance on the move and the turn together, as _bump does.
    budget = 0.999 * share * clear
    dtheta = turn_share * budget / SITE.half_diagonal_m
    moved = budget - abs(dtheta) * SITE.half_diagonal_m
    x1, y1 = x + moved * math.cos(direction), y + moved * math.sin(direction)
    assert SITE.touching(x1, y1, heading + dtheta) is None


def test_the_bumper_with_its_shortcut_stops_where_a_check_every_step_would():
    # A unit driven into the wall: every step checked, or only when the clearance is
    # spent, it stops at the same step, touching the same wall.
    def drive(shortcut: bool) -> tuple[str | None, float]:
        unit = paper_profile()
        vehicle = PhysicalVehicle(unit, np.random.default_rng(3), pose=Pose(3, 2.5, math.pi / 2))
        vehicle.site = SITE
        for _ in range(2000):
            if not shortcut:
                vehicle._clear_at = None
            vehicle._wheel_speed = [0.07, 0.07]
            vehicle._ground_speed = [0.07, 0.07]
            vehicle._x += 0.0035 * math.cos(vehicle._heading)
            vehicle._y += 0.0035 * math.sin(vehicle._heading)
            vehicle._bump()
            if vehicle.contact is not None:
                break
        return vehicle.contact, vehicle._y

    with_shortcut, every_step = drive(True), drive(False)
    assert with_shortcut == every_step
    touched, y = with_shortcut
    # Its front (0.6 m ahead of the centre) reached the wall within the last step.
    assert touched == "wall 'w1'" and 4.0 - 0.6 <= y < 4.0 - 0.6 + 0.0035
