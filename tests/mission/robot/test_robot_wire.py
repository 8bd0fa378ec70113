"""The robot over the wire: the reference robot server and the executor's client, on loopback.

Work runs on the vehicle's clock (the client tells the robot the vehicle's time with
every poll), so these runs are as deterministic as the in-process ones; the only
wall-clock wait is the silence (3 s) a robot that stopped answering is given.
"""

import json
import socket
from pathlib import Path
from types import SimpleNamespace

import pytest
from typer.testing import CliRunner

from mission.cli import app
from mission.execution.executor import Executor
from mission.execution.vehicles import open_simulated
from mission.files.records import StopCause
from mission.files.rundir import RunDir, plan_hash
from mission.plan import check_plan, compile_plan, load_plan
from mission.robot.client import RobotRefused, TcpRobot
from mission.robot.link import WorkOrder
from mission.robot.server import RobotFaults, RobotServer
from vehicle.legs import LegPosition
from vehicle.status import State

ROOT = Path(__file__).parents[3]
SMALL = ROOT / "tests" / "plans" / "small-room.yaml"
runner = CliRunner()


@pytest.fixture
def served():
    servers = []

    def start(faults=None, secret=None):
        server = RobotServer("127.0.0.1", 0, faults=faults, secret=secret)
        server.start()
        servers.append(server)
        return server

    yield start
    for s in servers:
        s.close()


def connect(server, **kw):
    return TcpRobot.connect("127.0.0.1", server.port, silence_s=kw.pop("silence_s", 5.0), **kw)


def executor(run_dir, robot, *, checkpoint=None, resumes=0):
    plan = load_plan(SMALL).plan
    steps = compile_plan(plan, check_plan(plan).items)
    link = open_simulated(plan, 1, checkpoint, resumes)
    return Executor(plan, plan_hash(SMALL), steps, link, robot, run_dir), link


def status(legs="down", state=State.IDLE, speed=0.0, t=0.0):
    return SimpleNamespace(
        legs=LegPosition(legs),
        state=state,
        left_speed_mps=speed,
        right_speed_mps=speed,
        time_s=t,
    )


ORDER = WorkOrder("A", "drill", 10.0, 4.0, 2.0, 0.0, 0.004)


def test_a_mission_with_the_robot_over_the_wire_completes(tmp_path, served):
    server = served()
    robot = connect(server)
    ex, _ = executor(RunDir(tmp_path), robot)
    report = ex.run_mission()
    assert report.completed, report.reason
    assert [s.work for s in report.stations] == ["done", "done", "done"]
    log = (tmp_path / "run.jsonl").read_text()
    assert '"robot_not_stowed"' in log and '"robot_stowed"' in log  # it waited for the arm
    assert all(robot.finished(s) for s in ("A", "B", "C"))


def test_the_robot_refuses_to_work_unless_the_legs_are_down_and_the_tracks_still(served):
    robot = connect(served())
    robot.start(ORDER, status(legs="up"))
    assert robot.poll(status(legs="up")) == "failed"
    assert "legs are not down" in robot.reason
    robot.start(ORDER, status(state=State.MOVING, speed=0.05))
    assert robot.poll(status()) == "failed"


def test_the_robot_stops_and_fails_the_job_when_the_vehicle_moves(served):
    robot = connect(served())
    robot.start(ORDER, status(t=1.0))
    assert robot.poll(status(t=2.0)) == "working"
    assert robot.stowed(status(t=2.0)) is False
    assert robot.poll(status(state=State.MOVING, speed=0.07, t=3.0)) == "failed"
    assert "moved" in robot.reason
    assert robot.poll(status(t=4.0)) == "failed"


def test_work_is_done_on_the_vehicles_clock_and_the_arm_stows_after(served):
    robot = connect(served())
    robot.start(ORDER, status(t=100.0))
    assert robot.poll(status(t=109.9)) == "working"
    assert robot.poll(status(t=110.0)) == "done"
    assert robot.stowed(status(t=111.0)) is False  # stowing
    assert robot.stowed(status(t=113.0)) is True


def test_a_robot_that_stops_answering_fails_the_station_and_the_run_resumes(tmp_path, served):
    silent = served(RobotFaults(silent_at=frozenset({"B"})))
    run = RunDir(tmp_path)
    # 3 s of silence: far beyond any answer of a loaded machine, and what the silent one gets.
    ex, _ = executor(run, connect(silent, silence_s=3.0))
    report = ex.run_mission()
    assert not report.completed and report.cause is StopCause.ROBOT
    assert "station B" in report.reason and "stopped answering (nothing for 3 s)" in report.reason
    assert [s.work for s in report.stations if s.id != "C"] == ["done", "failed"]
    # The robot's controller is restarted; the run goes on from the work at B.
    checkpoint = run.read_checkpoint()
    assert checkpoint is not None
    ex, _ = executor(run, connect(served()), checkpoint=checkpoint, resumes=1)
    report = ex.run_mission(checkpoint)
    assert report.completed, report.reason
    assert [s.work for s in report.stations] == ["done", "done", "done"]


def test_a_robot_that_never_reports_stowed_keeps_the_vehicle_where_it_is(tmp_path, served):
    server = served(RobotFaults(never_stow=True))
    ex, link = executor(RunDir(tmp_path), connect(server))
    report = ex.run_mission()
    assert not report.completed and report.cause is StopCause.ROBOT
    assert "not reported its arm stowed" in report.reason
    assert [s.work for s in report.stations][:1] == ["done"]
    status_now = link.status()
    assert status_now.legs is LegPosition.DOWN  # not even the legs came up
    a = next(s for s in report.stations if s.id == "A")
    assert a.measured is not None and status_now.truth is not None
    assert abs(status_now.truth.x_m - a.measured[0]) < 1e-9
    assert abs(status_now.truth.y_m - a.measured[1]) < 1e-9


def test_the_robot_link_authenticates_as_the_vehicle_link_does(served):
    server = served(secret=b"0123456789abcdef-robot")
    with pytest.raises(RobotRefused, match="requires a shared secret"):
        connect(server)
    with pytest.raises(RobotRefused, match="authentication failed"):
        connect(server, secret=b"not the right secret at all")
    robot = connect(server, secret=b"0123456789abcdef-robot")
    assert robot.stowed(status()) is True


def test_nothing_there_or_something_else_is_a_clear_refusal(served):
    with socket.socket() as free:
        free.bind(("127.0.0.1", 0))
        port = free.getsockname()[1]
    with pytest.raises(RobotRefused, match="cannot reach the robot"):
        TcpRobot.connect("127.0.0.1", port)
    listener = socket.create_server(("127.0.0.1", 0))
    try:
        import threading

        def talk():
            conn, _ = listener.accept()
            conn.sendall(b'{"type": "hello", "protocol": 2, "auth": "none"}\n')
            conn.close()

        threading.Thread(target=talk, daemon=True).start()
        with pytest.raises(RobotRefused, match="not a robot"):
            TcpRobot.connect("127.0.0.1", listener.getsockname()[1])
    finally:
        listener.close()


def test_a_malformed_message_is_answered_and_the_robot_goes_on(served):
    server = served()
    with socket.create_connection(("127.0.0.1", server.port)) as s:
        f = s.makefile("rb")
        assert json.loads(f.readline())["role"] == "robot"
        s.sendall(b'{"type": "auth"}\n')
        assert json.loads(f.readline())["type"] == "auth_ok"
        json.loads(f.readline())  # the robot's state
        s.sendall(b"this is not json\n")
        assert "not a JSON object" in json.loads(f.readline())["reason"]
        s.sendall(b'{"type": "work", "id": 1, "station": "A", "duration_s": "long"}\n')
        reply = json.loads(f.readline())
        while reply.get("id") != 1:
            reply = json.loads(f.readline())
        assert reply["type"] == "refused" and "duration_s" in reply["reason"]


def test_run_refuses_robot_addresses_and_checked_plans_before_anything_moves(tmp_path):
    plan = str(ROOT / "plans" / "office-floor.yaml")
    result = runner.invoke(app, ["run", plan, "--robot", "http://x", "--out", str(tmp_path / "a")])
    assert result.exit_code == 2 and "--robot must be tcp://HOST:PORT" in result.output
    checked = str(ROOT / "plans" / "checked" / "office-floor.yaml")
    result = runner.invoke(
        app, ["run", checked, "--robot", "tcp://127.0.0.1:9", "--out", str(tmp_path / "b")]
    )
    assert result.exit_code == 2 and "no landmark sightings" in result.output
    result = runner.invoke(
        app,
        ["run", plan, "--robot", "tcp://127.0.0.1:9", "--no-record", "--out", str(tmp_path / "c")],
    )
    assert result.exit_code == 1 and "cannot reach the robot" in result.output
    result = runner.invoke(app, ["robot", "serve"])
    assert result.exit_code == 2 and "needs --sim" in result.output
