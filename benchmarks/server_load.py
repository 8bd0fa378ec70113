"""The control loop and the watchdog under hostile network load (not a test; about 2 min).

A served simulated vehicle in real time (speedup 1) drives a line for a mission
client while other clients load the server. For each load: the navigator's
largest gap between two steps and how many ticks it missed (overruns), whether
the stall watchdog cut the valves, the time from the mission client's last
heartbeat to the lease's lapse (goal 1.0 s), and how long an e-stop sent from a
fresh connection took to be accepted. Prints one JSON line per load.

    python benchmarks/server_load.py [--clients 32] [--seconds 6]
"""

from __future__ import annotations

import argparse
import json
import socket
import threading
import time
from collections.abc import Callable

import numpy as np

from mission.links.tcp import TcpLink
from vehicle import Controller, Line
from vehicle.pose import Pose
from vehicle.runtime import MonotonicClock, Runtime
from vehicle.server import ServerConfig, VehicleServer
from vehicle.sim.model import PhysicalVehicle
from vehicle.sim.profile import paper_profile


def _connect(port: int) -> socket.socket:
    s = socket.create_connection(("127.0.0.1", port), timeout=5)
    s.settimeout(5)
    return s


def flood_unauthenticated(port: int, stop: threading.Event) -> None:
    """Connect, send `[]`, again and again (each is closed on its first bad message)."""
    while not stop.is_set():
        try:
            with _connect(port) as s:
                s.sendall(b"[]\n" * 64)
                s.recv(4096)
        except OSError:
            pass


def _flood_authenticated(port: int, stop: threading.Event, line: bytes) -> None:
    """Authenticate, then send ``line`` as fast as the socket takes it until closed;
    reconnect."""
    while not stop.is_set():
        try:
            with _connect(port) as s:
                s.recv(4096)
                s.sendall(b'{"type": "auth"}\n')
                while not stop.is_set():
                    s.sendall(line * 32)
        except OSError:
            pass


def flood_garbage(port: int, stop: threading.Event) -> None:
    """Malformed lines (each refused; ten close the connection)."""
    _flood_authenticated(port, stop, b'{"type": 5}\n')


def flood_status(port: int, stop: threading.Event) -> None:
    """Status requests (beyond 50 a second the connection is closed)."""
    _flood_authenticated(port, stop, b'{"type": "status"}\n')


def slow_reader(port: int, stop: threading.Event) -> None:
    """Subscribe to telemetry and never read."""
    s = socket.socket()
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    try:
        s.connect(("127.0.0.1", port))
        s.sendall(b'{"type": "auth"}\n{"type": "subscribe", "telemetry": true}\n')
        stop.wait()
    except OSError:
        pass
    finally:
        s.close()


def churn(port: int, stop: threading.Event) -> None:
    """Open connections and leave them idle until the server closes them."""
    held: list[socket.socket] = []
    while not stop.is_set():
        try:
            held.append(_connect(port))
        except OSError:
            time.sleep(0.05)
        if len(held) > 40:
            held.pop(0).close()
    for s in held:
        s.close()


LOADS: dict[str, Callable[[int, threading.Event], None] | None] = {
    "none": None,
    "unauthenticated flood": flood_unauthenticated,
    "authenticated garbage": flood_garbage,
    "status flood": flood_status,
    "slow readers": slow_reader,
    "connection churn": churn,
}


def measure(load: str, clients: int, seconds: float) -> dict[str, object]:
    vehicle = PhysicalVehicle(paper_profile(), np.random.default_rng(2), slack_engagement=(1, 1))
    runtime = Runtime(
        Controller(),
        vehicle,
        clock=MonotonicClock(1.0),
        advance=vehicle.advance,
        periods=vehicle.periods(),
    )
    server = VehicleServer(
        runtime,
        ServerConfig(port=0),
        simulated=vehicle,
    )
    steps: list[float] = []
    telemetry = runtime.step_observer

    def observe(*args: object) -> None:
        steps.append(time.monotonic())
        if telemetry is not None:
            telemetry(*args)  # type: ignore[arg-type]

    runtime.step_observer = observe
    runtime.start()
    server.start()
    stop = threading.Event()
    target = LOADS[load]
    # Slow readers authenticate and hold their connections: 16 of them (the issue's
    # case) leave room under the 32-connection limit for the e-stop's.
    count = 0 if target is None else min(clients, 16) if target is slow_reader else clients
    threads = [
        threading.Thread(target=target, args=(server.port, stop), daemon=True) for _ in range(count)
    ]
    link = TcpLink.connect("127.0.0.1", server.port, holder="benchmark")
    try:
        link.place_simulated(Pose(0.0, 0.0, 0.0))
        for t in threads:
            t.start()
        moving = threading.Thread(target=link.execute, args=(Line(5.0),), daemon=True)
        began = len(steps)
        moving.start()
        time.sleep(seconds)
        gaps = np.diff(np.array(steps[began:]))
        # The e-stop from a fresh connection, under the load, while moving.
        fresh = TcpLink.connect("127.0.0.1", server.port)  # an observer
        sent = time.monotonic()
        fresh.estop()
        estop_s = time.monotonic() - sent
        fresh.close()
        # The watchdog: a holder that sends one heartbeat and falls silent, its
        # connection open; how long until its lease lapses (goal: 1.0 s)?
        link.release()
        holder = _connect(server.port)
        holder.recv(4096)
        holder.sendall(b'{"type": "auth"}\n{"type": "acquire", "id": 1, "holder": "silent"}\n')
        time.sleep(0.2)
        holder.sendall(b'{"type": "heartbeat", "seq": 1}\n')
        silent_from = time.monotonic()
        while server.heartbeat_stops == 0 and time.monotonic() - silent_from < 30:
            time.sleep(0.005)
        lapse_s = time.monotonic() - silent_from
        holder.close()
    finally:
        stop.set()
        link.close()
        server.close()
        runtime.stop()
    return {
        "load": load,
        "clients": len(threads),
        "navigator_steps": int(gaps.size),
        "max_step_gap_ms": round(float(gaps.max()) * 1000, 1) if gaps.size else None,
        "p99_step_gap_ms": round(float(np.quantile(gaps, 0.99)) * 1000, 1) if gaps.size else None,
        "overruns": runtime.overruns,
        "stall_trips": runtime.stall_trips,
        "estop_accepted_s": round(estop_s, 3),
        "lease_lapse_after_s": round(lapse_s, 2),
        "dropped_slow_readers": len(server.dropped_clients),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--clients", type=int, default=32)
    parser.add_argument("--seconds", type=float, default=6.0)
    args = parser.parse_args()
    for load in LOADS:
        print(json.dumps(measure(load, args.clients, args.seconds)), flush=True)


if __name__ == "__main__":
    main()
