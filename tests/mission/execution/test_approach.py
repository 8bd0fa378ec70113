"""Getting onto the station: the executor's manoeuvre after a check shows an offset."""

from pathlib import Path

import pytest

from mission.execution.approach import ApproachParams, approach_sign, retrace_m
from mission.execution.executor import Executor
from mission.execution.vehicles import open_simulated
from mission.files.records import Verdict
from mission.files.rundir import RunDir, plan_hash, read_log
from mission.plan import check_plan, compile_plan, load_plan
from mission.plan.check import site_geometry
from mission.plan.compile import LegsDownStep
from mission.robot.link import SimulatedRobot
from vehicle.legs import LegPosition
from vehicle.protocol import VehicleStatus
from vehicle.status import State

ROOT = Path(__file__).parents[3]
HALL = ROOT / "plans" / "checked" / "hall-drilling.yaml"

# The bundled hall's last station of row A and the U-turn into row B, with its checks.
UTURN_ROUTE = """\
start: {x: 29.0, y: 3.0, heading: 0}
route:
  - line: 4.0
  - check: {landmarks: [F31b, S36]}
  - station: {id: A8, at: [33.0, 3.0], work: anchor-M16, duration: 5}
  - turn: left
  - turn: left
  - line: 4.3
  - check: {landmarks: [F27a, F31b]}
  - station: {id: B1, at: [29.0, 6.3], heading: 180, work: anchor-M16, duration: 5}
"""


@pytest.fixture(scope="module")
def uturn(tmp_path_factory):
    text = HALL.read_text(encoding="utf-8")
    path = tmp_path_factory.mktemp("plan") / "uturn.yaml"
    path.write_text(text[: text.index("start:")] + UTURN_ROUTE, encoding="utf-8")
    plan = load_plan(path).plan
    checked = check_plan(plan)
    assert checked.valid
    return path, plan, compile_plan(plan, checked.items)


def run(tmp_path, uturn, seed, approach):
    path, plan, steps = uturn
    folder = tmp_path / f"s{seed}-{approach is not None}"
    folder.mkdir()
    run_dir = RunDir(folder)
    link = open_simulated(plan, seed, None, controller="improved")
    robot = SimulatedRobot(run_dir.robot_journal, frozenset())
    executor = Executor(
        plan, plan_hash(path), steps, link, robot, run_dir, hold_line=True, approach=approach
    )
    report = executor.run_mission()
    assert report.completed, report.reason
    return {s.id: s for s in report.stations}, read_log(run_dir.log_path)


@pytest.mark.parametrize("seed", [2, 3])
def test_a_station_right_after_a_u_turn_lands_within_tolerance(tmp_path, uturn, seed):
    # Without the manoeuvre the check at B1 finds the vehicle beside the station
    # (the U-turn's offset, 4.3 m of line too short to take it out), and it stays
    # there: outside the hall's ±50 mm. With it, the vehicle backs out and in again.
    before, _ = run(tmp_path, uturn, seed, None)
    after, log = run(tmp_path, uturn, seed, ApproachParams())
    tolerance = uturn[1].tolerance_m
    assert before["B1"].placement_error_m > tolerance
    assert after["B1"].placement_error_m <= tolerance / 2
    assert after["B1"].verdict is Verdict.WITHIN and after["B1"].truth_within
    approaches = [r for r in log if r["event"] == "approach" and r["station"] == "B1"]
    assert approaches and approaches[0]["retrace_m"] > 0
    assert all(a["attempt"] <= ApproachParams().attempts for a in approaches)


def test_the_retrace_is_swept_against_the_site_before_it_is_driven(uturn):
    _, plan, _ = uturn
    site = site_geometry(plan)[:2]
    params = ApproachParams()

    def status(x, y, heading):
        return VehicleStatus(State.IDLE, x, y, heading, LegPosition.UP)

    # At B1 facing west, backing out east: the whole 1.5 m is clear of the hall.
    assert retrace_m(site, plan, status(29.0, 6.3, 3.14159), 1.0, params) == 1.5
    # Near the east wall only a shorter retrace keeps the 0.25 m clearance, and
    # against it none.
    assert retrace_m(site, plan, status(37.4, 6.3, 3.14159), 1.0, params) == 0.75
    assert retrace_m(site, plan, status(38.4, 6.3, 3.14159), 1.0, params) == 0.0
    # Came in reversing: it retraces forwards.
    assert retrace_m(site, plan, status(37.4, 6.3, 0.0), -1.0, params) == 0.75


def test_the_direction_it_came_in(uturn):
    _, _, steps = uturn
    downs = [i for i, s in enumerate(steps) if isinstance(s, LegsDownStep)]
    assert approach_sign(steps, downs[0]) == 1.0  # a forward line, then a check
    assert approach_sign(steps, downs[1]) == 1.0
