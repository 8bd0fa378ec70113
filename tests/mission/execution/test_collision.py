"""True collisions in simulation: the simulated vehicle's bumper meets the plan's site."""

import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import shapely
from typer.testing import CliRunner

from mission.cli import app
from mission.execution.executor import Executor
from mission.execution.vehicles import controller_params, site_solids
from mission.files.records import StopCause
from mission.files.rundir import RunDir, plan_hash, read_log
from mission.links.tcp import TcpLink
from mission.links.vehicle_link import InProcessLink
from mission.plan import check_plan, compile_plan, load_plan
from mission.robot.link import SimulatedRobot
from tests.mission.links.test_tcp_link import simulated_server
from vehicle import Controller, Line
from vehicle.calibration import VehicleCalibration
from vehicle.params import ControllerParams
from vehicle.pose import Pose
from vehicle.protocol import MAX_LINE_BYTES
from vehicle.sim.contact import SiteSolids, Solid, SolidsError
from vehicle.sim.experiments import seeded_unit
from vehicle.sim.model import PhysicalVehicle
from vehicle.sim.profile import paper_profile
from vehicle.status import State

# A corridor 3 m wide between the boundary (y = 0) and a partition (y = 3): a valid
# plan, 0.85 m clear on either side of the vehicle, until the vehicle drifts.
CORRIDOR = """\
plan: 1
name: Drift corridor
site:
  boundary: [[0, 0], [30, 0], [30, 5], [0, 5]]
  walls:
    - [[0, 3], [30, 3]]
  obstacles:
    - {name: column K, polygon: [[26, 1], [26.4, 1], [26.4, 1.4], [26, 1.4]]}
tolerance: 0.10
start: {x: 2, y: 1.5, heading: 0}
route:
  - line: 20.0
  - station: {id: A, work: drill, duration: 5}
"""


def corridor(tmp_path: Path) -> Path:
    path = tmp_path / "corridor.yaml"
    path.write_text(CORRIDOR, encoding="utf-8")
    return path


def solids() -> SiteSolids:
    wall = shapely.LineString([(0, 3), (30, 3)]).buffer(0.075, cap_style="flat")
    column = shapely.box(26, 1, 26.4, 1.4)
    return SiteSolids(
        [Solid("wall 1 (line 6)", wall), Solid("column K", column)],
        shapely.box(0, 0, 30, 5),
        length_m=2.2,
        width_m=1.3,
    )


# --- the geometry --------------------------------------------------------------


def test_a_footprint_touches_what_it_overlaps_and_nothing_else():
    site = solids()
    # The half-width is 0.65 m: the wall's face is at y = 2.925.
    assert site.touching(10.0, 1.5, 0.0) is None
    assert site.touching(10.0, 2.27, 0.0) is None
    assert site.touching(10.0, 2.28, 0.0) == "wall 1 (line 6)"
    # Rotated 90°, the half-length (1.1 m) faces the wall.
    assert site.touching(10.0, 1.8, np.pi / 2) is None
    assert site.touching(10.0, 1.83, np.pi / 2) == "wall 1 (line 6)"
    assert site.touching(24.8, 1.2, 0.0) is None
    assert site.touching(24.95, 1.2, 0.0) == "column K"
    assert site.touching(10.0, 0.6, 0.0) == "the site boundary"
    assert site.touching(40.0, 1.5, 0.0) == "the site boundary"  # altogether outside


def test_the_site_crosses_the_link_in_parts_and_arrives_whole():
    site = solids()
    parts = site.to_messages(400)  # small parts: one solid each
    assert len(parts) >= 2 and parts[0]["append"] is False
    assert all(part["append"] is True for part in parts[1:])
    assert all(len(json.dumps({"type": "sim_site", "id": 99, **p})) <= 400 for p in parts)
    received = SiteSolids.from_message(parts[0])
    for part in parts[1:]:
        received = received.merged(part)
    assert [s.name for s in received.solids] == ["wall 1 (line 6)", "column K"]
    for x, y, h in [(10, 2.28, 0), (24.95, 1.2, 0), (10, 0.6, 0), (10, 1.5, 0)]:
        assert received.touching(x, y, h) == site.touching(x, y, h)
    # What one message cannot hold is refused with what to change.
    with pytest.raises(SolidsError, match="too many corners"):
        SiteSolids(
            [Solid("ring", shapely.Point(0, 0).buffer(1.0, 200))], None, length_m=2, width_m=1
        ).to_messages(MAX_LINE_BYTES)


@pytest.mark.parametrize(
    ("message", "words"),
    [
        ({"length_m": 2.2, "width_m": 0}, "positive numbers"),
        (
            {"length_m": 2.2, "width_m": 1.3, "boundary": {"type": "Point", "coordinates": [0, 0]}},
            "Polygon",
        ),
        ({"length_m": 2.2, "width_m": 1.3, "solids": [{"geometry": {}}]}, "name"),
        (
            {
                "length_m": 2.2,
                "width_m": 1.3,
                "solids": [{"name": "x", "geometry": {"type": "Nope"}}],
            },
            "GeoJSON",
        ),
        ({"length_m": 2.2, "width_m": 1.3, "solids": "all of them"}, "list"),
    ],
)
def test_a_site_that_cannot_be_read_is_refused_saying_why(message, words):
    with pytest.raises(SolidsError, match=words):
        SiteSolids.from_message(message)


# --- a run into a wall -------------------------------------------------------------


def drifting_link(plan, left_scale):
    """The simulated vehicle of seed 1 with its left track rolling ``left_scale`` times
    the right's: the encoders see a straight line while it curves."""
    unit, rng = seeded_unit(1)
    unit = replace(unit, left_effective_diameter_m=unit.right_effective_diameter_m * left_scale)
    vehicle = PhysicalVehicle(unit, rng, pose=plan.start.pose, site=site_solids(plan))
    return InProcessLink(Controller(controller_params("paper")), vehicle), vehicle


@pytest.mark.parametrize(
    ("left_scale", "touched"), [(1.005, "the site boundary"), (0.995, "wall 1 (line 6)")]
)
def test_a_run_that_drifts_into_a_wall_ends_with_a_collision_naming_it(
    tmp_path, left_scale, touched
):
    path = corridor(tmp_path)
    plan = load_plan(path).plan
    checked = check_plan(plan)
    assert checked.valid  # the plan is sound: the vehicle drifted
    link, vehicle = drifting_link(plan, left_scale)
    (tmp_path / "run").mkdir()
    run = RunDir(tmp_path / "run")
    robot = SimulatedRobot(run.robot_journal, frozenset())
    report = Executor(
        plan, plan_hash(path), compile_plan(plan, checked.items), link, robot, run
    ).run_mission()
    assert report.cause is StopCause.COLLISION
    assert f"touched {touched}" in report.reason and "step 1" in report.reason
    assert vehicle.contact == touched
    # It stopped where it touched: the footprint overlaps by less than a step's travel.
    at = vehicle.truth
    assert site_solids(plan).touching(at.x_m, at.y_m, at.heading_rad) == touched
    assert vehicle.truth.x_m < 22.0
    assert link.status().state is State.ESTOPPED
    # The bumper holds the vehicle: nothing moves it until it is placed again.
    before = vehicle.truth
    assert link.reset() is not None  # the circuit is open: a reset is refused
    assert link.execute(Line(1.0)).kind in ("refused", "estop")
    assert vehicle.truth == before
    events = [r["event"] for r in read_log(run.log_path)]
    assert "collision" in events and events[-1] == "mission_stopped"


def test_run_says_collision_and_exits_7(tmp_path):
    # A miscalibrated unit (its left track told 5 % larger than it is) curves into the
    # wall faster than any uncertainty the integrity watch allows for: the command line
    # names what it touched, and the exit code is the collision's.
    wrong = replace(VehicleCalibration.of(ControllerParams()), left_wheel_diameter_m=0.315)
    wrong.save(tmp_path / "wrong.json")
    out = tmp_path / "r"
    result = CliRunner().invoke(
        app,
        [
            "run",
            str(corridor(tmp_path)),
            "--calibration",
            str(tmp_path / "wrong.json"),
            "--no-record",
            "--out",
            str(out),
            "--json",
        ],
    )
    assert result.exit_code == 7, result.output
    report = json.loads(result.stdout)
    assert report["cause"] == "collision" and "touched wall 1 (line 6)" in report["reason"]


def test_a_served_simulator_meets_the_site_the_run_sends(tmp_path):
    # Over TCP the run sends the plan's site with the start pose; the served vehicle
    # (its left track 5 % short: it curves faster than its uncertainty grows, so the
    # integrity watch does not see it coming) drifts into the partition and the run
    # names it.
    path = corridor(tmp_path)
    profile = replace(paper_profile(), left_effective_diameter_m=0.3 * 0.95)
    server, runtime, vehicle = simulated_server(profile, heartbeat_timeout_s=2.0)
    runtime.start()
    server.start()
    try:
        while runtime.status is None:
            time.sleep(0.01)
        result = CliRunner().invoke(
            app,
            [
                "run",
                str(path),
                "--vehicle",
                f"tcp://127.0.0.1:{server.port}",
                "--no-record",
                "--out",
                str(tmp_path / "r"),
                "--json",
            ],
        )
        assert result.exit_code == 7, result.output
        report = json.loads(result.stdout)
        assert "touched wall 1 (line 6)" in report["reason"]
        assert vehicle.contact == "wall 1 (line 6)"
        # The link reports what the bumper touched.
        link = TcpLink.connect("127.0.0.1", server.port, holder="test")
        try:
            assert link.status().contact == "wall 1 (line 6)"
            assert link.place_simulated(Pose(2.0, 1.5, 0.0)) is None
            assert link.refresh().contact is None
        finally:
            link.close()
    finally:
        server.close()
        runtime.stop()
