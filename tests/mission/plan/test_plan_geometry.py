"""Route geometry: turns by the calibrated displacement, lines exact, clearances measured."""

import math

import pytest
import shapely
from hypothesis import given
from hypothesis import strategies as st

from mission.plan import check_plan, parse_plan
from mission.plan.geometry import footprint, trace_route
from vehicle.params import GeometryParams
from vehicle.pose import Pose

SITE = """plan: 1
name: geometry
site:
  boundary: [[-50, -50], [50, -50], [50, 50], [-50, 50]]
{extra}
start: {{x: 0, y: 0, heading: {heading}}}
route:
{route}
"""


def plan(route: str, heading: int = 0, extra: str = ""):
    result = parse_plan(SITE.format(route=route, heading=heading, extra=extra))
    assert result.plan is not None, result.findings
    return result.plan


@pytest.mark.parametrize("turn,end", [("left", (1.8, 1.5, 90)), ("right", (1.8, -1.5, -90))])
def test_turn_uses_the_papers_displacement(turn, end):
    items = trace_route(plan(f"  - turn: {turn}"), GeometryParams())
    pose = items[0].after
    assert (pose.x_m, pose.y_m) == pytest.approx(end[:2])
    assert math.degrees(pose.heading_rad) == pytest.approx(end[2])


def test_turn_displacement_scales_with_radius_and_start_frame():
    # Facing north, a left turn at 3 m: 3.6 m along (north), 3.0 m to the left (west).
    items = trace_route(
        plan("  - turn: {direction: left, radius: 3.0}", heading=90), GeometryParams()
    )
    assert (items[0].after.x_m, items[0].after.y_m) == pytest.approx((-3.0, 3.6))


def test_line_swept_area_is_exact():
    items = trace_route(plan("  - line: 5"), GeometryParams())
    swept = shapely.union_all(items[0].hulls)
    # 5 m plus the 2.2 m length, by 1.3 m.
    assert swept.area == pytest.approx(7.2 * 1.3)


@given(st.sampled_from([0, 90, 180, 270]), st.floats(-20, 20).filter(lambda d: abs(d) > 0.01))
def test_line_sweep_covers_both_footprints(heading, distance):
    items = trace_route(plan(f"  - line: {distance}", heading=heading), GeometryParams())
    g = items[0]
    swept = shapely.buffer(shapely.union_all(g.hulls), 1e-9)
    for pose in (g.before, g.after):
        assert swept.covers(shapely.Polygon(footprint(pose, 2.2, 1.3)))


def test_turn_sweep_covers_every_footprint_along_it():
    g = trace_route(plan("  - turn: left"), GeometryParams())[0]
    swept = shapely.buffer(shapely.union_all(g.hulls), g.sag_m + 1e-9)
    for phi in [k * math.pi / 2 / 37 for k in range(38)]:
        pose = Pose(1.8 * math.sin(phi), 1.5 * (1 - math.cos(phi)), phi)
        assert swept.covers(shapely.Polygon(footprint(pose, 2.2, 1.3)))


def test_clearance_measured_to_the_centimetre():
    # A box whose edge is 1.0 m left of the line: the footprint edge is 0.65 m from the
    # centre, so the clearance is 0.35 m.
    p = plan(
        "  - line: 6",
        extra="  obstacles:\n    - {name: box, polygon: [[1, 1], [3, 1], [3, 2], [1, 2]]}",
    )
    result = check_plan(p)
    assert result.valid
    assert result.item_clearance_m[0] == pytest.approx(0.35)


def test_wall_thickness_counts():
    # A wall centre line 1.0 m from the route, 0.3 m thick: 0.35 - 0.15 = 0.20 m.
    p = plan("  - line: 6", extra="  walls:\n    - [[0, 1], [6, 1]]\n  wall_thickness: 0.3")
    result = check_plan(p)
    assert result.item_clearance_m[0] == pytest.approx(0.20)


def test_summary_counts():
    p = plan("  - line: 2\n  - station: {id: A, duration: 60}\n  - turn: left\n  - line: -1")
    s = check_plan(p).summary
    assert s.stations == 1 and s.turns == 1
    # The turn's path is a quarter ellipse with semi-axes R_x = 1.8, R_y = 1.5 m; Ramanujan:
    # π/4·(3(a+b) − √((3a+b)(a+3b))) = π/4·(9.9 − √(6.9·6.3)) = 2.597 m.
    quarter = math.pi / 4 * (3 * 3.3 - math.sqrt(6.9 * 6.3))
    assert s.distance_m == pytest.approx(3.0 + quarter, abs=0.005)
    # 60 s of work and two leg strokes of 3 s, plus driving.
    assert s.duration_s > 60 + 6 + 3 / 0.07


def test_many_turns_warn():
    p = plan("  - turn: left\n  - turn: left\n  - turn: left\n  - station: {id: A}")
    warnings = [f for f in check_plan(p).findings if f.severity == "warning"]
    assert any("after 3 turns" in f.message for f in warnings)


def test_reverse_then_turn_warns():
    p = plan("  - line: 2\n  - line: -1\n  - turn: left")
    messages = [f.message for f in check_plan(p).findings if f.severity == "warning"]
    assert any("reverses" in m for m in messages)
    assert any("forward after a reverse" in m for m in messages)
