"""The vehicle server under hostile or broken clients: every message a reply or a close,
bounded connections, slow readers dropped, the accept loop surviving exhaustion."""

import errno
import logging
import socket
import time

import pytest

from mission.links.tcp import TcpLink
from tests.mission.links.test_tcp_link import SECRET, Raw, simulated_server
from vehicle import Line

HUGE = "9" * 400  # an integer far beyond a float's range


@pytest.fixture
def serve():
    """A server with the given ServerConfig settings; closed after the test."""
    made = []

    def start(**settings):
        server, runtime, vehicle = simulated_server(**settings)
        made.append((server, runtime))
        return server, runtime, vehicle

    yield start
    for server, runtime in made:
        server.close()
        runtime.stop()


def running(start, **settings):
    server, runtime, vehicle = start(**settings)
    runtime.start()
    server.start()
    deadline = time.monotonic() + 5
    while runtime.status is None and time.monotonic() < deadline:
        time.sleep(0.01)
    return server, runtime, vehicle


def closed(client: Raw) -> bool:
    """True when the server has closed the connection (whatever it sent first)."""
    client.sock.settimeout(20)
    while True:
        try:
            msg = client.read()
        except TimeoutError:
            return False  # still open
        except (OSError, ValueError):
            return True
        if msg is None:
            return True


def sleeper(port: int) -> socket.socket:
    """A client that authenticates, subscribes to the telemetry and reads nothing more
    (a 4 kB receive buffer, so that the server's sends back up soon)."""
    s = socket.socket()
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    s.connect(("127.0.0.1", port))
    s.sendall(b'{"type": "auth"}\n{"type": "subscribe", "telemetry": true}\n')
    return s


@pytest.mark.parametrize(
    "line",
    [b"[]\n", b"null\n", b"42\n", b'{"type": 5}\n', b"[" * 2000 + b"]" * 2000 + b"\n", b"\xff\n"],
    ids=["list", "null", "number", "type-not-a-string", "deep", "not-utf8"],
)
def test_an_unauthenticated_client_is_closed_on_its_first_bad_message(serve, line):
    server, _, _ = running(serve)
    c = Raw(server.port)
    c.send(line)
    reply = c.read()
    assert reply["type"] == "error" and "closed" in reply["reason"]
    assert closed(c)


def test_a_non_ascii_mac_is_a_failed_login_not_a_dead_thread(serve):
    server, _, _ = running(serve, secret=SECRET)
    c = Raw(server.port)
    c.send({"type": "auth", "mac": "é" * 64})
    assert c.read()["reason"] == "authentication failed"
    assert closed(c)
    assert Raw(server.port).auth(SECRET)["type"] == "auth_ok"  # the server goes on


def test_malformed_messages_of_an_authenticated_client_are_refused_with_reasons(serve):
    server, runtime, vehicle = running(serve)
    c = Raw(server.port)
    assert c.auth()["type"] == "auth_ok"
    assert c.acquire()["type"] == "accepted"
    c.send(b"[" * 2000 + b"]" * 2000 + b"\n")
    assert "nested too deep" in c.read_until("error")["reason"]
    for n, command in enumerate(
        (
            f'{{"kind": "line", "distance_m": {HUGE}}}',
            f'{{"kind": "set_pose", "x_m": {HUGE}, "y_m": 0, "heading_rad": 0}}',
            f'{{"kind": "turn", "angle_rad": 1, "radius_m": -{HUGE}}}',
        )
    ):
        c.send(b'{"type": "command", "id": %d, "command": %s}\n' % (n, command.encode()))
        refused = c.read_until("refused")
        assert refused["id"] == n and "finite number" in refused["reason"]
    c.send(
        b'{"type": "sim_place", "id": 9, "x_m": %s, "y_m": 0, "heading_rad": 0}\n' % HUGE.encode()
    )
    assert "finite numbers" in c.read_until("refused")["reason"]
    # Still served: a status request is answered, and nothing moved.
    c.send({"type": "status"})
    assert c.read_until("status")["state"] == "idle"
    assert vehicle.truth.x_m == 0.0 and runtime.status.state.value == "idle"


def test_a_client_that_keeps_sending_garbage_is_closed(serve):
    server, _, _ = running(serve, max_bad_messages=3)
    c = Raw(server.port)
    assert c.auth()["type"] == "auth_ok"
    c.send(b"[]\n" * 4)
    reasons = [c.read_until("error")["reason"] for _ in range(4)]
    assert "closed after 3 bad messages" in reasons[-1]
    assert closed(c)


def test_a_flood_of_messages_is_closed_and_the_vehicle_keeps_its_line(serve):
    server, runtime, vehicle = running(serve)
    link = TcpLink.connect("127.0.0.1", server.port, holder="mission")
    try:
        flooder = Raw(server.port)
        assert flooder.auth()["type"] == "auth_ok"
        flooder.send(b'{"type": "status"}\n' * 400)
        assert "more than 50 messages a second" in flooder.read_until("error")["reason"]
        assert closed(flooder)
        outcome = link.execute(Line(0.5))
        assert outcome.kind == "done", outcome
        assert vehicle.truth.x_m == pytest.approx(0.5, abs=0.02)
    finally:
        link.close()
    assert runtime.status.state.value == "idle"


def test_idle_connections_make_room_and_the_estop_gets_through(serve):
    server, runtime, _ = running(serve, max_clients=4)
    idle = [Raw(server.port) for _ in range(4)]  # connect, never authenticate
    operator = Raw(server.port)
    assert operator.auth()["type"] == "auth_ok"
    operator.send({"type": "estop", "id": 1})
    assert operator.read_until("accepted")["status"]["state"] == "estopped"
    assert "server is full" in idle[0].read()["reason"] and closed(idle[0])
    # Full of authenticated clients, a new connection is told so and closed.
    for c in idle[1:]:
        assert c.auth()["type"] == "auth_ok"
    late = Raw(server.port)
    assert "has 4 clients already" in late.hello["reason"] and closed(late)
    assert runtime.status.state.value == "estopped"


def test_a_client_that_does_not_authenticate_in_time_is_closed(serve):
    server, _, _ = running(serve, auth_deadline_s=0.3, line_deadline_s=0.3)
    silent = Raw(server.port)
    reply = silent.read()
    assert "not authenticated within 0.3 s" in reply["reason"] and closed(silent)
    slow = Raw(server.port)
    assert slow.auth()["type"] == "auth_ok"
    slow.send(b'{"type": "sta')  # and never the rest
    reply = slow.read_until("error")
    assert "did not end within 0.3 s" in reply["reason"] and closed(slow)


def test_clients_that_do_not_read_are_dropped_and_the_others_still_served(serve):
    server, _runtime, _ = running(serve, send_queue_messages=8, send_buffer_bytes=4096)
    sleepers = [sleeper(server.port) for _ in range(4)]
    observer = Raw(server.port)
    assert observer.auth()["type"] == "auth_ok"
    observer.sock.settimeout(30)
    # The observer keeps getting the status while the sleepers' queues fill up...
    statuses = 0
    while len(server.dropped_clients) < len(sleepers):
        msg = observer.read()
        assert msg is not None
        statuses += msg["type"] == "status"
    # ...and after they are dropped.
    assert observer.read_until("status")["type"] == "status"
    assert statuses > 0
    # E-stop from the observer gets through.
    observer.send({"type": "estop", "id": 3})
    assert observer.read_until("accepted")["status"]["state"] == "estopped"
    for s in sleepers:
        s.close()


class Exhausted:
    """A listening socket whose first accepts fail as with too many open files."""

    def __init__(self, sock, failures):
        self.sock, self.failures = sock, failures

    def accept(self):
        if self.failures:
            self.failures -= 1
            raise OSError(errno.EMFILE, "Too many open files")
        return self.sock.accept()

    def __getattr__(self, name):
        return getattr(self.sock, name)


def test_the_accept_loop_survives_running_out_of_descriptors(serve, caplog):
    server, runtime, _ = serve()
    server._sock = Exhausted(server._sock, failures=3)
    runtime.start()
    server.start()
    with caplog.at_level(logging.WARNING, logger="trackpilot.server"):
        c = Raw(server.port)
        assert c.auth()["type"] == "auth_ok"
    text = caplog.text
    assert "cannot accept connections: Too many open files" in text
    assert "accepting connections again" in text


def test_a_full_server_makes_room_by_dropping_a_client_that_does_not_read(serve):
    # A send blocked for 30 s would drop the sleeper anyway; here the newcomer must.
    server, _, _ = running(serve, max_clients=3, send_buffer_bytes=4096, client_send_timeout_s=30.0)
    readers = [Raw(server.port) for _ in range(2)]
    for r in readers:
        assert r.auth()["type"] == "auth_ok"
    behind = sleeper(server.port)
    heard = b""
    while b"auth_ok" not in heard:
        heard += behind.recv(4096)  # then it reads no more
    # Full of clients that read: a new one is told so, in words the link passes on.
    with pytest.raises(ConnectionError, match="the server has 3 clients already"):
        TcpLink.connect("127.0.0.1", server.port)
    # Once the sleeper is behind by 16 messages, it gives its place to a newcomer.
    for _ in range(5000):
        for r in readers:
            r.read()  # keep the readers reading
        with server._lock:
            if any(c.outbox.qsize() >= 16 for c in server._clients):
                break
    else:
        raise AssertionError("the sleeper never fell behind")
    link = TcpLink.connect("127.0.0.1", server.port)
    try:
        assert link.status() is not None
    finally:
        link.close()
        behind.close()


def test_a_crowd_of_unauthenticated_flooders_does_not_stop_a_moving_vehicle(serve):
    import threading

    server, runtime, vehicle = running(serve)
    link = TcpLink.connect("127.0.0.1", server.port, holder="mission")
    stop = threading.Event()

    def flood() -> None:
        while not stop.is_set():
            try:
                with socket.create_connection(("127.0.0.1", server.port), timeout=5) as s:
                    s.sendall(b"[]\n" * 64)
                    s.recv(4096)
            except OSError:
                pass

    flooders = [threading.Thread(target=flood, daemon=True) for _ in range(16)]
    try:
        for t in flooders:
            t.start()
        outcome = link.execute(Line(0.5))
    finally:
        stop.set()
        link.close()
    assert outcome.kind == "done", outcome  # no stall e-stop, no lost link
    assert runtime.stall_trips == 0
    assert vehicle.truth.x_m == pytest.approx(0.5, abs=0.02)


def test_serving_beyond_loopback_warns_that_the_link_is_not_encrypted(tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    secret = tmp_path / "secret"
    secret.write_text("a secret of more than sixteen characters", encoding="utf-8")
    command = [sys.executable, "-m", "mission.cli", "vehicle", "serve", "--sim", "--port", "0"]
    command += ["--bind", "0.0.0.0", "--secret-file", str(secret)]
    proc = subprocess.Popen(
        command, cwd=Path(__file__).parents[3], stderr=subprocess.PIPE, stdout=subprocess.DEVNULL
    )
    try:
        assert proc.stderr is not None
        first = proc.stderr.readline().decode()
    finally:
        proc.terminate()
        proc.wait(timeout=30)
    assert "not encrypted" in first and "VPN or an SSH tunnel" in first


def test_the_lease_lapses_while_clients_that_do_not_read_hold_their_sends(serve):
    # Their writers stay blocked for up to 30 s: had the heartbeat watch to wait for
    # any send, the lapse would come only after them.
    server, _, _ = running(serve, send_buffer_bytes=4096, client_send_timeout_s=30.0)
    sleepers = [sleeper(server.port) for _ in range(4)]
    observer = Raw(server.port)
    assert observer.auth()["type"] == "auth_ok"
    for _ in range(5000):
        observer.read()
        with server._lock:
            if sum(c.outbox.qsize() >= 16 for c in server._clients) == len(sleepers):
                break
    else:
        raise AssertionError("the sleepers never fell behind")
    holder = Raw(server.port)
    assert holder.auth()["type"] == "auth_ok" and holder.acquire()["type"] == "accepted"
    holder.send({"type": "heartbeat", "seq": 1})  # and then nothing
    observer.sock.settimeout(25)
    lapsed = None
    while lapsed is None:
        msg = observer.read()
        assert msg is not None
        if msg.get("type") == "event" and msg.get("kind") == "heartbeat_lost":
            lapsed = msg
    assert "raw test client" in lapsed["detail"]
    assert server.dropped_clients == []  # the sleepers are all still there, blocked
    for s in sleepers:
        s.close()
