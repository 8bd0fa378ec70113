"""A run an operator can trust (issue 16): one client in control, resume only on a vehicle
that knows where it stands, capabilities before the first move, verdicts, endings.

Servers run on loopback with the simulated vehicle at a speeded-up clock; what is
asserted never depends on how fast this machine is (only on order and outcome)."""

import json
import math
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from mission.cli import app
from mission.execution.session import MissionRun, carry_out
from mission.execution.vehicles import controller_params, open_vehicle
from mission.files.records import RunMeta, StopCause, Verdict
from mission.files.replay import summarise
from mission.files.rundir import plan_hash, read_log, resume_run, start_run
from mission.links.tcp import ControlRefused, TcpLink
from mission.plan import compile_plan, load_plan
from mission.plan.check import check_plan
from vehicle import Controller
from vehicle.commands import LegsDown, SetPose
from vehicle.legs import LegPosition
from vehicle.runtime import MonotonicClock, Runtime
from vehicle.server import ServerConfig, VehicleServer
from vehicle.sim.experiments import seeded_unit
from vehicle.sim.model import PhysicalVehicle
from vehicle.status import State

ROOT = Path(__file__).parents[3]
SMALL = ROOT / "tests" / "plans" / "small-room.yaml"
runner = CliRunner()


class Served:
    """One start of a vehicle server: a new session each time, the same unit."""

    def __init__(self, controller="improved", unit="unit-7", speedup=40.0, seed=3):
        unit_profile, rng = seeded_unit(seed)
        self.vehicle = PhysicalVehicle(unit_profile, rng)
        self.runtime = Runtime(
            Controller(controller_params(controller)),
            self.vehicle,
            clock=MonotonicClock(speedup),
            advance=self.vehicle.advance,
            periods=self.vehicle.periods(),
        )
        self.server = VehicleServer(
            self.runtime,
            # 1.5 s of silence ends the lease: a loaded machine can starve the client's
            # heartbeat thread for a good part of a second.
            ServerConfig(port=0, unit=unit, heartbeat_timeout_s=1.5),
            simulated=self.vehicle,
        )
        self.runtime.start()
        self.server.start()
        deadline = time.monotonic() + 5
        while self.runtime.status is None and time.monotonic() < deadline:
            time.sleep(0.01)

    @property
    def address(self):
        return f"tcp://127.0.0.1:{self.server.port}"

    def kill(self):
        self.server.close()
        self.runtime.stop()


@pytest.fixture
def served():
    s = Served()
    yield s
    s.kill()


def _mission(plan_path, run_dir, link, meta, checkpoint=None, should_stop=lambda: False):
    plan = load_plan(plan_path).plan
    checked = check_plan(plan)
    run = MissionRun(
        plan=plan,
        checked=checked,
        steps=compile_plan(plan, checked.items),
        run_dir=run_dir,
        meta=meta,
        checkpoint=checkpoint,
        link=link,
        record=False,
    )
    return carry_out(run, should_stop=should_stop)


def _meta(plan_path, address):
    return RunMeta(str(plan_path), plan_hash(plan_path), seed=1, vehicle=address)


def _new_run(served, tmp_path, plan_path=SMALL):
    """A new run directory and a link to ``served`` holding control, as `run` opens them."""
    plan = load_plan(plan_path).plan
    meta = _meta(plan_path, served.address)
    run_dir = start_run(tmp_path / "run", plan.name, meta)
    return run_dir, meta, open_vehicle(served.address, plan, checkpoint=None, meta=meta)


def _in_background(run_dir, meta, link):
    """The mission in a thread; its report lands in the dict under "r"."""
    report = {}
    thread = threading.Thread(
        target=lambda: report.setdefault("r", _mission(SMALL, run_dir, link, meta))
    )
    thread.start()
    return thread, report


def _resume(served, run_dir, plan_path=SMALL):
    """Resume the run in ``run_dir`` on ``served``, as `run --resume` does; the report."""
    plan = load_plan(plan_path).plan
    steps = len(compile_plan(plan, check_plan(plan).items))
    again, meta, checkpoint = resume_run(run_dir.path, plan_hash(plan_path), steps, seed=1)
    link = open_vehicle(served.address, plan, checkpoint=checkpoint, meta=meta)
    return _mission(plan_path, again, link, meta, checkpoint)


def _wait_for(predicate, timeout_s=60.0):
    deadline = time.monotonic() + timeout_s
    while not predicate():
        assert time.monotonic() < deadline, "timed out waiting"
        time.sleep(0.01)


def _logged(run_dir, event):
    path = run_dir.log_path
    return path.exists() and any(r.get("event") == event for r in read_log(path))


def test_an_observer_cannot_command_while_a_mission_holds_control_even_during_work(
    served, tmp_path
):
    run_dir, meta, link = _new_run(served, tmp_path)
    mission, report = _in_background(run_dir, meta, link)
    try:
        _wait_for(lambda: _logged(run_dir, "work_start"))
        # The robot works with the legs down and the vehicle idle: nobody may touch it.
        assert served.runtime.status.legs is LegPosition.DOWN
        with pytest.raises(ControlRefused, match="trackpilot run 'Small room'"):
            TcpLink.connect("127.0.0.1", served.server.port, holder="intruder")
        observer = TcpLink.connect("127.0.0.1", served.server.port)
        try:
            assert "trackpilot run 'Small room'" in observer.controlled_by
            before = served.runtime.status.pose
            for message in (
                {"type": "command", "command": {"kind": "legs_up"}},
                {
                    "type": "command",
                    "command": {"kind": "set_pose", "x_m": 3, "y_m": 0, "heading_rad": 0},
                },
                {"type": "reset"},
                {"type": "sim_place", "x_m": 0, "y_m": 0, "heading_rad": 0},
            ):
                reply = observer.send_raw(message)
                assert reply["type"] == "refused", reply
                assert "trackpilot run 'Small room'" in reply["reason"]
            assert served.runtime.status.legs is LegPosition.DOWN
            assert served.runtime.status.pose == before
        finally:
            observer.close()
    finally:
        mission.join(120)
    r = report["r"]
    assert r.completed and [s.work for s in r.stations] == ["done", "done", "done"]


def test_an_observers_estop_is_honoured_and_carries_the_pose(served):
    holder = TcpLink.connect("127.0.0.1", served.server.port, holder="mission")
    observer = TcpLink.connect("127.0.0.1", served.server.port)
    try:
        assert holder.execute(LegsDown()).kind == "done"
        at = observer.estop()
        assert at is not None and at.state is State.ESTOPPED
        assert served.runtime.status.state is State.ESTOPPED
        assert math.hypot(at.x_m - holder.status().x_m, at.y_m - holder.status().y_m) < 1e-6
        # Reset belongs to the holder.
        assert "mission" in observer.send_raw({"type": "reset"})["reason"]
        assert holder.reset() is None
    finally:
        observer.close()
        holder.close()


def test_the_lease_lapses_when_the_heartbeat_stops_and_the_vehicle_stops(served):
    import socket

    sock = socket.create_connection(("127.0.0.1", served.server.port), timeout=3)
    f = sock.makefile("rb")

    def send(obj):
        sock.sendall((json.dumps(obj) + "\n").encode())

    def read_until(kind):
        for _ in range(500):
            msg = json.loads(f.readline())
            if msg.get("type") == kind:
                return msg
        raise AssertionError(kind)

    read_until("hello")
    send({"type": "auth"})
    read_until("auth_ok")
    send({"type": "acquire", "id": 1, "holder": "silent"})
    assert read_until("accepted")["id"] == 1
    send({"type": "heartbeat", "seq": 1})
    send({"type": "command", "id": 2, "command": {"kind": "line", "distance_m": 5.0}})
    read_until("accepted")
    _wait_for(lambda: served.runtime.status.state is State.MOVING, 10)
    # No more heartbeats: the lease lapses, the vehicle ramps to a stop and holds.
    lapsed = read_until("event")
    while lapsed.get("kind") != "heartbeat_lost":
        lapsed = read_until("event")
    assert "silent" in lapsed["detail"] and "ramping to a stop" in lapsed["detail"]
    _wait_for(lambda: served.runtime.status.state is State.IDLE, 10)
    assert served.vehicle.truth.x_m < 4.0
    other = TcpLink.connect("127.0.0.1", served.server.port, holder="next")  # free again
    other.close()
    sock.close()


@pytest.mark.parametrize("kill_at", ["step_start", "work_start"])
def test_resume_after_a_restart_is_refused_until_relocalised(tmp_path, kill_at):
    first = Served()
    run_dir, meta, link = _new_run(first, tmp_path)
    mission, report = _in_background(run_dir, meta, link)
    # Kill the server at a moment of the mission: after its fourth step began, or
    # during a station's work.
    count = 4 if kill_at == "step_start" else 1
    _wait_for(
        lambda: (
            run_dir.log_path.exists()
            and sum(r.get("event") == kill_at for r in read_log(run_dir.log_path)) >= count
        )
    )
    stood = first.vehicle.truth
    first.kill()
    mission.join(60)
    assert report["r"].cause is StopCause.LINK
    # The vehicle comes back in a new session, not knowing where it stands.
    second = Served()
    try:
        second.vehicle.place(stood, legs_down=first.vehicle.legs_travel >= 1.0)
        kept = run_dir.checkpoint_path.read_text()
        refused = _resume(second, run_dir)
        assert refused.cause is StopCause.REFUSED
        assert "does not know where it stands" in refused.reason
        assert "restarted" in refused.reason and "set-pose" in refused.reason
        assert second.vehicle.truth == stood  # nothing moved
        assert run_dir.checkpoint_path.read_text() == kept  # the checkpoint is kept
        # Re-localise from a survey of where it stands, then resume: it finishes.
        surveyor = TcpLink.connect("127.0.0.1", second.server.port, holder="survey")
        assert surveyor.execute(SetPose(stood)).kind == "done"
        surveyor.close()
        done = _resume(second, run_dir)
        assert done.completed, done.reason
        assert [s.id for s in done.stations] == ["A", "B", "C"]
        assert all(s.work == "done" for s in done.stations)
        assert all(s.placement_error_m < 0.1 for s in done.stations)
        journal = [json.loads(x) for x in run_dir.robot_journal.read_text().splitlines()]
        finished = [j["station"] for j in journal if j.get("event") == "done"]
        assert sorted(finished) == ["A", "B", "C"]  # each worked to its end once
    finally:
        second.kill()


def test_resume_refuses_another_vehicle(tmp_path):
    first = Served(unit="unit-7")
    run_dir, meta, link = _new_run(first, tmp_path)
    r = _mission(SMALL, run_dir, link, meta, should_stop=lambda: _logged(run_dir, "work_done"))
    first.kill()
    assert r.cause is StopCause.OPERATOR and "--resume" in r.reason
    other = Served(unit="unit-9")
    try:
        refused = _resume(other, run_dir)
        assert refused.cause is StopCause.REFUSED and "'unit-9'" in refused.reason
    finally:
        other.kill()


def test_a_plan_with_checks_is_refused_by_a_paper_server_before_the_first_move(tmp_path):
    paper = Served(controller="paper")
    try:
        checked_plan = ROOT / "plans" / "checked" / "tight-room-door.yaml"
        run_dir, meta, link = _new_run(paper, tmp_path, checked_plan)
        at_start = paper.vehicle.truth
        report = _mission(checked_plan, run_dir, link, meta)
        assert report.cause is StopCause.REFUSED
        assert "landmark checks" in report.reason and "improved controller" in report.reason
        assert paper.vehicle.truth == at_start
        # The same words as in process.
        local = runner.invoke(
            app, ["run", str(checked_plan), "--controller", "paper", "--out", str(tmp_path / "l")]
        )
        assert local.exit_code == 2
        assert report.reason.split(";")[0] in local.output.replace("\n", " ")
    finally:
        paper.kill()


def test_a_tcp_recording_holds_the_in_process_entities_at_the_same_rate(served, tmp_path):
    local = tmp_path / "local"
    remote = tmp_path / "remote"
    assert runner.invoke(app, ["run", str(SMALL), "--out", str(local)]).exit_code == 0
    result = runner.invoke(
        app, ["run", str(SMALL), "--vehicle", served.address, "--out", str(remote)]
    )
    assert result.exit_code == 0, result.output
    a, b = summarise(local / "recording.rrd"), summarise(remote / "recording.rrd")
    assert sorted(a.entities) == sorted(b.entities)

    def rate(summary, run):  # steps per second of vehicle time, from the mission's start
        started = next(read_log(run / "run.jsonl"))["t"]
        return summary.steps / (summary.duration_s - started)

    # Every control step, both ways (a served vehicle's clock did not start at the run).
    assert rate(b, remote) == pytest.approx(rate(a, local), rel=0.05)


def test_verdicts_of_a_checked_run_and_of_the_papers_unchecked_one(
    tmp_path, office_floor_prediction
):
    checked = runner.invoke(
        app,
        [
            "run",
            str(ROOT / "plans/checked/office-floor.yaml"),
            "--json",
            "--no-record",
            "--out",
            str(tmp_path / "c"),
        ],
    )
    assert checked.exit_code == 0, checked.output
    assert {s["verdict"] for s in json.loads(checked.stdout)["stations"]} == {"within"}
    paper = runner.invoke(
        app,
        [
            "run",
            str(ROOT / "plans/office-floor.yaml"),
            "--controller",
            "paper",
            "--json",
            "--no-record",
            "--out",
            str(tmp_path / "p"),
        ],
    )
    # Unchecked, the paper's controller cannot hold position integrity to the end: its
    # uncertainty outgrows the room between the columns after N2, and it cannot fuse
    # a check, so the run stops there for the operator to re-localise.
    assert paper.exit_code == 8, paper.output
    report = json.loads(paper.stdout)
    assert report["cause"] == "integrity" and "re-localise" in report["reason"]
    stations = report["stations"]
    assert [s["id"] for s in stations] == ["S1", "S2", "S3", "N1", "N2"]
    _, _, prediction = office_floor_prediction
    misses = {s.id for s in prediction.stations if s.p_within_tolerance < 0.95}
    assert misses
    for s in stations:
        if s["id"] in misses:
            assert s["verdict"] != Verdict.WITHIN.value, s
        # What the vehicle called within really was (the simulator knows).
        if s["verdict"] == "within":
            assert s["truth_within"], s


def test_failed_and_interrupted_endings(tmp_path):
    failed = runner.invoke(
        app,
        [
            "run",
            str(SMALL),
            "--json",
            "--no-record",
            "--out",
            str(tmp_path / "f"),
            "--fail-station",
            "B",
        ],
    )
    assert failed.exit_code == 1
    works = {s["id"]: s["work"] for s in json.loads(failed.stdout)["stations"]}
    assert works["B"] == "failed"
    assert "failed at step" in failed.output and "--resume" in failed.output
    skipped = runner.invoke(
        app,
        [
            "run",
            str(SMALL),
            "--json",
            "--no-record",
            "--out",
            str(tmp_path / "s"),
            "--fail-station",
            "B",
            "--skip-failed",
        ],
    )
    assert skipped.exit_code == 5, skipped.output  # completed, but B is not done
    assert "B failed" in skipped.output


def test_hand_controls(served):
    address = served.address
    reverse = runner.invoke(app, ["vehicle", "move", "line", "-0.5", "--vehicle", address])
    assert reverse.exit_code == 0, reverse.output
    assert served.vehicle.truth.x_m == pytest.approx(-0.5, abs=0.05)
    for command in ("status", "estop", "reset", "move", "set-pose"):
        help_text = runner.invoke(app, ["vehicle", command, "--help"]).output
        assert "--vehicle" in help_text and "tcp://127.0.0.1:7400" in help_text, command
    turns = TcpLink.connect("127.0.0.1", served.server.port, holder="test")
    try:
        reply = turns.send_raw({"type": "command", "command": {"kind": "turn", "angle_rad": 100.0}})
        assert reply["type"] == "refused" and "revolution" in reply["reason"]
    finally:
        turns.close()
    stop = runner.invoke(app, ["vehicle", "estop", "--vehicle", address])
    assert stop.exit_code == 0 and "taken at (" in stop.output
    assert runner.invoke(app, ["vehicle", "reset", "--vehicle", address]).exit_code == 0
    pose = runner.invoke(app, ["vehicle", "set-pose", "2", "3", "90", "--vehicle", address])
    assert pose.exit_code == 0 and served.runtime.status.pose_known
    assert np.isclose(served.runtime.status.pose.y_m, 3.0)
