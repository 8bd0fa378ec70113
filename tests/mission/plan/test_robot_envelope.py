"""The plan's robot section: each station's work envelope kept clear like the footprint."""

import pytest

from mission.plan import check_plan, parse_plan

PLAN = """plan: 1
name: Small room with a robot
site:
  boundary: [[0, 0], [12, 0], [12, 8], [0, 8]]
  obstacles:
    - {{name: pallet, polygon: [[6.0, 0.0], [6.8, 0.0], [6.8, 0.4], [6.0, 0.4]]}}
robot:
{robot}
tolerance: 0.20
start: {{x: 2, y: 2, heading: 0}}
route:
  - line: 2.0
  - station: {{id: A, at: [4, 2], work: drill, duration: 8}}
  - line: 1.2
  - turn: left
  - line: 1.0
  - station: {{id: B, work: drill, duration: 6}}
"""


def findings(robot):
    loaded = parse_plan(PLAN.format(robot=robot))
    if loaded.plan is None:
        return loaded.findings
    return check_plan(loaded.plan).findings


def test_an_envelope_clear_of_everything_is_valid():
    assert not [f for f in findings("  reach: 0.9\n  base: [0.6, 0]") if f.severity == "error"]


def test_an_envelope_into_an_obstacle_or_beyond_the_boundary_is_an_error_at_its_station():
    # A at (4, 2), base 0.6 m ahead: (4.6, 2); the pallet is 2.13 m off, the boundary 2 m.
    errors = [f for f in findings("  reach: 2.3\n  base: [0.6, 0]") if f.severity == "error"]
    by_line = {(f.line, f.message.split(":")[0]) for f in errors}
    assert (14, "station A") in by_line
    a = [f.message for f in errors if f.line == 14]
    assert any("into obstacle 'pallet'" in m for m in a)
    assert any("beyond the site boundary" in m for m in a)
    assert all("move the station" in m for m in a)


@pytest.mark.parametrize(
    "robot, where, says",
    [
        ("  reach: -1", (8, 10), "robot reach must be greater than 0"),
        ("  base: [0, 0]", (8, 3), "robot is missing the required key 'reach'"),
        ("  reach: 1\n  base: [0, 0, 1]", (9, 9), "robot base must be a point"),
        ("  reach: 1\n  arm: 2", (9, 3), "arm"),
    ],
)
def test_a_bad_robot_section_is_an_error_at_its_place(robot, where, says):
    found = [f for f in findings(robot) if f.severity == "error"]
    assert any((f.line, f.column) == where and says in f.message for f in found), found
