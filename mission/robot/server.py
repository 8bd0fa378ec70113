"""The reference robot server: a simulated robot behind the robot protocol (docs/robot-protocol.md).

A robot integrator reads this as the specification and tests their driver against
it; ``trackpilot robot serve --sim`` runs it. It keeps the protocol's rules:

- the hello, then authentication as on the vehicle link (HMAC-SHA256 over a fresh
  nonce when a secret is set; a secret is required beyond loopback);
- the interlock, the robot's half: it works only while the vehicle it is told about
  has its legs down and its tracks at zero speed; told otherwise during work, it
  stops, stows and reports the job failed;
- the arm's state (``stowed``, ``working``, ``stowing``) goes to every client every
  ``state_period_s`` and on every change: the vehicle moves only after ``stowed``;
- work runs on the vehicle's clock (the ``vehicle`` messages' ``time_s``), so a
  simulated vehicle's speed-up is the robot's too.

Faults to order, for trying a driver: a station whose job fails, a station at which
the robot goes silent (no answer, no state, the connection open), and an arm that
never reports stowed after its work.
"""

from __future__ import annotations

import contextlib
import json
import secrets
import socket
import threading
from dataclasses import dataclass, field
from typing import Any

from vehicle.clients import Client, Limits, accept_loop, mac_matches, read_lines

__all__ = ["ROBOT_PROTOCOL_VERSION", "RobotFaults", "RobotServer"]

ROBOT_PROTOCOL_VERSION = 1
STOW_S = 3.0  # vehicle seconds the simulated arm takes to stow after its work


@dataclass(frozen=True)
class RobotFaults:
    """What the simulated robot does wrong, on purpose."""

    fail_stations: frozenset[str] = frozenset()  # the job fails halfway
    silent_at: frozenset[str] = frozenset()  # told to work here, it stops answering
    never_stow: bool = False  # after its work the arm never reports stowed


@dataclass
class _Job:
    station: str
    work: str
    duration_s: float
    started_s: float
    state: str = "working"  # working, done, failed
    reason: str = ""


@dataclass
class _Robot:
    arm: str = "stowed"  # stowed, working, stowing
    job: _Job | None = None
    stow_at_s: float | None = None
    vehicle_time_s: float = 0.0
    legs_down: bool = False
    moving: bool = True
    silent: bool = False
    finished: dict[str, str] = field(default_factory=dict)  # station: done | failed


class RobotServer:
    """Serves one simulated robot to its clients (the executor, a test, a watcher)."""

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = 0,
        *,
        secret: bytes | None = None,
        faults: RobotFaults | None = None,
        name: str = "sim-robot",
        state_period_s: float = 0.5,
        max_messages_per_s: float = 100_000.0,
    ) -> None:
        self._secret = secret
        self._faults = faults or RobotFaults()
        self._name = name
        self._period_s = state_period_s
        self.session = secrets.token_hex(8)
        self._robot = _Robot()
        self._lock = threading.Lock()
        self._clients: list[Client] = []
        self._stop = threading.Event()
        self._sock = socket.create_server((host, port))
        self.port: int = self._sock.getsockname()[1]
        # Deadlines as on the vehicle link; the rate is high for the simulated vehicle
        # in process, whose clock (and so its polls) runs as fast as its computer allows.
        self._limits = Limits(5.0, 10.0, max_messages_per_s)

    def start(self) -> None:
        threading.Thread(
            target=accept_loop, args=(self._sock, self._stop, self._admit), daemon=True
        ).start()
        threading.Thread(target=self._state_loop, name="robot-state", daemon=True).start()

    def close(self) -> None:
        self._stop.set()
        with contextlib.suppress(OSError):
            self._sock.close()
        with self._lock:
            for c in self._clients:
                c.close()

    # --- connections ----------------------------------------------------------------

    def _admit(self, sock: socket.socket, address: str) -> None:
        client = Client(sock, address, secrets.token_hex(16), out=sock.dup())
        client.reading = True
        with self._lock:
            self._clients = [c for c in self._clients if c.alive][-15:]
            self._clients.append(client)
        threading.Thread(target=client.write_loop, daemon=True).start()
        client.send(
            {
                "type": "hello",
                "protocol": ROBOT_PROTOCOL_VERSION,
                "role": "robot",
                "auth": "hmac-sha256" if self._secret else "none",
                "nonce": client.nonce,
                "simulated": True,
                "robot": {"name": self._name, "session": self.session},
            }
        )
        threading.Thread(
            target=read_lines, args=(client, self._limits, self._stop, self._line), daemon=True
        ).start()

    def _line(self, client: Client, line: bytes) -> bool:
        try:
            message = json.loads(line.decode("utf-8"))
        except (UnicodeDecodeError, ValueError, RecursionError):
            client.send({"type": "error", "reason": "not a JSON object: ignored"})
            return client.authenticated
        if not isinstance(message, dict) or not isinstance(message.get("type"), str):
            client.send({"type": "error", "reason": "a message is an object with a 'type'"})
            return client.authenticated
        if not client.authenticated:
            return self._authenticate(client, message)
        with self._lock:
            if self._robot.silent:
                return True  # a robot that has stopped answering reads and says nothing
            reply = self._handle(message)
        if reply is not None:
            client.send(reply)
        return True

    def _authenticate(self, client: Client, message: dict[str, Any]) -> bool:
        if message.get("type") != "auth":
            client.send({"type": "error", "reason": "authenticate first"})
            return False
        if self._secret and not mac_matches(self._secret, client.nonce, message.get("mac")):
            client.send({"type": "error", "reason": "authentication failed"})
            return False
        client.authenticated = True
        client.send({"type": "auth_ok"})
        client.send(self._state())
        return True

    # --- the robot ------------------------------------------------------------------

    def _handle(self, m: dict[str, Any]) -> dict[str, Any] | None:
        kind, mid = m["type"], m.get("id")
        if kind == "vehicle":
            why = self._vehicle(m)
            if why is not None:
                return {"type": "error", "id": mid, "reason": why}
            return {**self._state(), "id": mid}
        if kind == "work":
            why = self._work(m)
            if why is not None:
                return {"type": "refused", "id": mid, "reason": why}
            return {"type": "accepted", "id": mid}
        if kind == "query":
            station = str(m.get("station"))
            r = self._robot
            state = r.finished.get(station)
            if r.job is not None and r.job.station == station and r.job.state == "working":
                state = "working"
            return {"type": "job", "id": mid, "station": station, "state": state or "none"}
        if kind == "status":
            return self._state()
        return {"type": "error", "reason": f"unknown message type {str(kind)[:40]!r}"}

    def _vehicle(self, m: dict[str, Any]) -> str | None:
        t, legs, moving = m.get("time_s"), m.get("legs"), m.get("moving")
        if not isinstance(t, int | float) or isinstance(t, bool) or not isinstance(moving, bool):
            return "a vehicle message needs time_s (a number), legs and moving (true or false)"
        r = self._robot
        r.vehicle_time_s, r.legs_down, r.moving = float(t), legs == "down", moving
        self._advance()
        return None

    def _work(self, m: dict[str, Any]) -> str | None:
        r = self._robot
        station, duration = m.get("station"), m.get("duration_s")
        if not isinstance(station, str) or not station:
            return "a work order needs a station id"
        if not isinstance(duration, int | float) or isinstance(duration, bool) or duration < 0:
            return "a work order needs duration_s, a number of seconds"
        if r.job is not None and r.job.state == "working":
            return f"busy with station {r.job.station}"
        if r.arm != "stowed":
            return f"the arm is {r.arm}, not stowed"
        if not r.legs_down or r.moving:
            return "the vehicle's legs are not down or its tracks are moving: no work"
        r.job = _Job(station, str(m.get("work", "")), float(duration), r.vehicle_time_s)
        r.arm = "working"
        if station in self._faults.silent_at:
            r.silent = True
        return None

    def _advance(self) -> None:
        r = self._robot
        now = r.vehicle_time_s
        job = r.job
        if job is not None and job.state == "working":
            if not r.legs_down or r.moving:
                self._end(job, "failed", "the vehicle moved or raised its legs during the work")
            elif job.station in self._faults.fail_stations and (
                now - job.started_s >= job.duration_s / 2
            ):
                self._end(job, "failed", "the drill jammed (a simulated fault)")
            elif now - job.started_s >= job.duration_s:
                self._end(job, "done", "")
        if r.arm == "stowing" and r.stow_at_s is not None and now >= r.stow_at_s:
            r.arm, r.stow_at_s = "stowed", None

    def _end(self, job: _Job, state: str, reason: str) -> None:
        r = self._robot
        job.state, job.reason = state, reason
        r.finished[job.station] = state
        r.arm = "stowing"
        r.stow_at_s = None if self._faults.never_stow else r.vehicle_time_s + STOW_S

    def _state(self) -> dict[str, Any]:
        r = self._robot
        job = None
        if r.job is not None:
            j = r.job
            took = r.vehicle_time_s - j.started_s
            progress = min(1.0, took / j.duration_s) if j.duration_s else 1.0
            job = {"station": j.station, "state": j.state, "progress": round(progress, 3)}
            if j.reason:
                job["reason"] = j.reason
        return {"type": "state", "arm": r.arm, "job": job, "time_s": r.vehicle_time_s}

    def _broadcast_state(self) -> None:
        with self._lock:
            if self._robot.silent:
                return
            message = self._state()
            clients = [c for c in self._clients if c.alive and c.authenticated]
        for c in clients:
            c.send(message)

    def _state_loop(self) -> None:
        while not self._stop.wait(self._period_s):
            self._broadcast_state()

    @property
    def arm(self) -> str:
        with self._lock:
            return self._robot.arm
