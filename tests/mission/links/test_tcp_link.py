"""The network link against a real server on loopback: auth, bad input, heartbeat, control."""

import hashlib
import hmac
import json
import math
import socket
import time
from pathlib import Path

import numpy as np
import pytest

from mission.links.tcp import TcpLink, parse_address
from vehicle import Controller, Line, Turn
from vehicle.commands import Fix
from vehicle.fusion import PositionFix
from vehicle.params import ControllerParams, improved_params
from vehicle.pose import Pose
from vehicle.runtime import MonotonicClock, Runtime
from vehicle.server import ServerConfig, VehicleServer, is_loopback
from vehicle.sim.model import PhysicalVehicle
from vehicle.sim.profile import paper_profile
from vehicle.status import State

SECRET = b"correct horse battery staple"


def simulated_server(profile=None, **settings):
    """A server (not started) of a simulated vehicle (the paper profile unless given) at
    20x real time, with the
    given ServerConfig settings; 1.5 s of heartbeat silence stops it unless given (a
    loaded machine can starve a client's heartbeat thread for half a second)."""
    settings.setdefault("heartbeat_timeout_s", 1.5)
    vehicle = PhysicalVehicle(
        profile or paper_profile(), np.random.default_rng(2), slack_engagement=(1, 1)
    )
    runtime = Runtime(
        Controller(),
        vehicle,
        clock=MonotonicClock(20.0),
        advance=vehicle.advance,
        periods=vehicle.periods(),
    )
    server = VehicleServer(
        runtime,
        ServerConfig(port=0, **settings),
        simulated=vehicle,
    )
    return server, runtime, vehicle


@pytest.fixture
def served(request):
    server, runtime, vehicle = simulated_server(secret=getattr(request, "param", None))
    runtime.start()
    server.start()
    deadline = time.monotonic() + 2
    while runtime.status is None and time.monotonic() < deadline:
        time.sleep(0.01)
    yield server, runtime, vehicle
    server.close()
    runtime.stop()


class Raw:
    """A hand-written client: exactly the bytes we choose."""

    def __init__(self, port):
        self.sock = socket.create_connection(("127.0.0.1", port), timeout=3)
        self.file = self.sock.makefile("rb")
        self.hello = self.read()

    def send(self, obj):
        data = obj if isinstance(obj, bytes) else (json.dumps(obj) + "\n").encode()
        self.sock.sendall(data)

    def read(self):
        line = self.file.readline()
        return json.loads(line) if line else None

    def read_until(self, kind, limit=200):
        for _ in range(limit):
            msg = self.read()
            if msg is None or msg.get("type") == kind:
                return msg
        return None

    def auth(self, secret=None):
        msg = {"type": "auth"}
        if secret:
            msg["mac"] = hmac.new(secret, self.hello["nonce"].encode(), hashlib.sha256).hexdigest()
        self.send(msg)
        return self.read()

    def acquire(self, holder="raw test client"):
        self.send({"type": "acquire", "id": 1000, "holder": holder})
        return self.read_until("accepted")


def test_addresses():
    assert parse_address("tcp://127.0.0.1:7400") == ("127.0.0.1", 7400)
    for bad in ("127.0.0.1:7400", "tcp://host", "tcp://host:0", "tcp://:80"):
        with pytest.raises(ValueError):
            parse_address(bad)
    assert is_loopback("127.0.0.2") and is_loopback("::1") and not is_loopback("0.0.0.0")


def test_non_loopback_bind_needs_a_secret(served):
    _, runtime, _ = served
    with pytest.raises(ValueError, match="shared secret"):
        VehicleServer(runtime, ServerConfig(bind="0.0.0.0", port=0))


def test_a_mission_step_over_the_link(served):
    server, _, vehicle = served
    link = TcpLink.connect("127.0.0.1", server.port, holder="test")
    try:
        assert link.simulated
        assert link.place_simulated(Pose(1.0, 2.0, 0.0)) is None
        outcome = link.execute(Line(0.3))
        assert outcome.kind == "done"
        assert outcome.status.x_m == pytest.approx(0.3, abs=0.01)
        assert vehicle.truth.x_m == pytest.approx(1.3, abs=0.02)
        assert link.status().truth is not None
    finally:
        link.close()


@pytest.mark.parametrize("served", [SECRET], indirect=True)
def test_authentication(served):
    server, runtime, vehicle = served
    intruder = Raw(server.port)
    assert intruder.hello["auth"] == "hmac-sha256"
    reply = intruder.auth(b"wrong secret, quite long")
    assert reply["type"] == "error" and "authentication failed" in reply["reason"]
    assert intruder.read() is None  # closed
    # Commands without authenticating first: refused, closed, no effect.
    sneaky = Raw(server.port)
    sneaky.send({"type": "command", "id": 1, "command": {"kind": "line", "distance_m": 1.0}})
    assert sneaky.read()["reason"] == "authenticate first"
    assert sneaky.read() is None
    time.sleep(0.2)
    assert runtime.status.state.value == "idle"
    # The right secret works; a replay of another connection's answer does not, since
    # each connection gets a fresh nonce.
    good = Raw(server.port)
    assert good.auth(SECRET)["type"] == "auth_ok"
    other = Raw(server.port)
    replay = hmac.new(SECRET, good.hello["nonce"].encode(), hashlib.sha256).hexdigest()
    other.send({"type": "auth", "mac": replay})
    assert other.read()["type"] == "error"
    with pytest.raises(ValueError, match="shared secret"):
        TcpLink.connect("127.0.0.1", server.port)
    link = TcpLink.connect("127.0.0.1", server.port, secret=SECRET)
    link.close()
    assert vehicle.truth.x_m == 0.0


def test_malformed_and_oversized_input_has_no_effect(served):
    server, runtime, vehicle = served
    c = Raw(server.port)
    assert c.auth()["type"] == "auth_ok"
    c.acquire()
    c.send(b"this is not json\n")
    assert c.read_until("error")["reason"].startswith("not a JSON object")
    c.send({"type": "command", "id": 5, "command": {"kind": "line", "distance_m": "far"}})
    refused = c.read_until("refused")
    assert refused["id"] == 5 and "finite number" in refused["reason"]
    c.send({"type": "command", "id": 6, "command": {"kind": "fly"}})
    assert "unknown command" in c.read_until("refused")["reason"]
    c.send({"type": "teleport"})
    assert "unknown message type" in c.read_until("error")["reason"]
    c.send(b'{"type": "status", "pad": "' + b"x" * 10000 + b'"}\n')
    assert "longer than" in c.read_until("error")["reason"] or c.read() is None
    time.sleep(0.2)
    assert runtime.status.state.value == "idle" and vehicle.truth.x_m == 0.0


def test_heartbeat_loss_during_a_move_ramps_to_a_stop_and_holds(served):
    server, runtime, vehicle = served
    c = Raw(server.port)
    c.auth()
    c.acquire()
    c.send({"type": "heartbeat", "seq": 1})
    c.send({"type": "command", "id": 1, "command": {"kind": "line", "distance_m": 5.0}})
    assert c.read_until("accepted")["id"] == 1
    # No heartbeat at all: after the 1.5 s timeout (+ the ramp) the vehicle stops.
    deadline = time.monotonic() + 5.0
    while runtime.status.state.value == "moving" and time.monotonic() < deadline:
        time.sleep(0.02)
    assert runtime.status.state.value == "idle"
    assert server.heartbeat_stops == 1
    stopped_at = vehicle.truth.x_m
    assert 0.0 < stopped_at < 4.0
    time.sleep(0.5)
    assert vehicle.truth.x_m == pytest.approx(stopped_at, abs=1e-3)  # and holds


def test_a_replayed_heartbeat_does_not_keep_it_alive(served):
    server, runtime, _ = served
    c = Raw(server.port)
    c.auth()
    c.acquire()
    c.send({"type": "heartbeat", "seq": 100})
    c.send({"type": "command", "id": 1, "command": {"kind": "line", "distance_m": 5.0}})
    c.read_until("accepted")
    deadline = time.monotonic() + 4.0
    while runtime.status.state.value == "moving" and time.monotonic() < deadline:
        c.send({"type": "heartbeat", "seq": 100})  # the same old one, over and over
        time.sleep(0.05)
    assert server.heartbeat_stops == 1 and runtime.status.state.value == "idle"


def test_a_second_client_cannot_take_over_but_can_estop(served):
    server, runtime, _ = served
    first = TcpLink.connect("127.0.0.1", server.port, holder="first")
    second = Raw(server.port)
    second.auth()
    try:
        first._send(
            {"type": "command", "id": 99, "command": {"kind": "turn", "angle_rad": math.pi / 2}}
        )
        deadline = time.monotonic() + 3
        while runtime.status.state.value != "moving" and time.monotonic() < deadline:
            time.sleep(0.01)
        second.send({"type": "command", "id": 1, "command": {"kind": "line", "distance_m": 1}})
        refused = second.read_until("refused")
        assert "first (127.0.0.1:" in refused["reason"] and "controls" in refused["reason"]
        assert runtime.status.state.value == "moving"
        second.send({"type": "estop"})
        assert second.read_until("accepted") is not None
        deadline = time.monotonic() + 2
        while runtime.status.state.value != "estopped" and time.monotonic() < deadline:
            time.sleep(0.01)
        assert runtime.status.state.value == "estopped"
        assert first.reset() is None
    finally:
        first.close()


def test_estop_over_the_link_and_reset(served):
    server, _runtime, _ = served
    link = TcpLink.connect("127.0.0.1", server.port, holder="test")
    try:
        link.estop()
        assert link.status().state is State.ESTOPPED
        assert link.execute(Turn(math.pi / 2)).kind == "refused"
        assert link.reset() is None
        assert link.status().state is State.IDLE
    finally:
        link.close()


def test_a_mission_over_the_link_is_recorded(served, tmp_path):
    # The whole `trackpilot run --vehicle tcp://` path against the server on loopback:
    # the mission completes and its recording holds the path, sampled from the status.
    from typer.testing import CliRunner

    from mission.cli import app
    from mission.files.replay import summarise

    server, _, _ = served
    plan = Path(__file__).parents[2] / "plans" / "small-room.yaml"
    out = tmp_path / "tcp-run"
    result = CliRunner().invoke(
        app,
        [
            "run",
            str(plan),
            "--vehicle",
            f"tcp://127.0.0.1:{server.port}",
            "--out",
            str(out),
            "--json",
        ],
    )
    assert result.exit_code == 0, result.output
    report = json.loads(result.stdout)
    assert report["completed"] and [s["id"] for s in report["stations"]] == ["A", "B", "C"]
    # The served vehicle's covariance crosses the link: every station verified.
    assert [s["verdict"] for s in report["stations"]] == ["within"] * 3
    assert all(s["measured"] is not None for s in report["stations"])  # the sim was placed
    summary = summarise(out / "recording.rrd")
    assert summary.steps >= 10 and len(summary.stations) == 3


def test_a_fix_crosses_the_link_and_the_papers_controller_refuses_it(served):
    server, _, _ = served

    link = TcpLink.connect("127.0.0.1", server.port, holder="test")
    try:
        outcome = link.execute(Fix((PositionFix(0.01, 0.0, 0.001),)))
        assert outcome.kind == "refused" and "improved controller" in outcome.detail
        # The hello says the paper's controller does not hold a line's reference.
        assert link.holds_line is False
    finally:
        link.close()


def test_an_improved_vehicle_fuses_a_fix_sent_over_the_link():
    vehicle = PhysicalVehicle(paper_profile(), np.random.default_rng(2), slack_engagement=(1, 1))
    runtime = Runtime(
        Controller(ControllerParams(improved=improved_params())),
        vehicle,
        clock=MonotonicClock(20.0),
        advance=vehicle.advance,
        periods=vehicle.periods(),
    )
    server = VehicleServer(runtime, ServerConfig(port=0))
    runtime.start()
    server.start()
    try:
        link = TcpLink.connect("127.0.0.1", server.port, holder="test")
        try:
            outcome = link.execute(Fix((PositionFix(0.004, -0.002, 0.0005),)))
            assert outcome.kind == "done", outcome
            assert "1 of 1 measurements used" in outcome.detail
            status = link.status()
            assert math.hypot(status.x_m - 0.004, status.y_m + 0.002) < 0.001
            # It holds lines: the executor sends them with the planned line.
            assert link.holds_line is True
        finally:
            link.close()
    finally:
        server.close()
        runtime.stop()
