"""The vehicle's network link: JSON lines over TCP to the controller core (docs/protocol.md).

Safety rules, all enforced here:

- it binds to loopback unless told otherwise, and a non-loopback bind needs a
  shared secret with which every connection authenticates (HMAC-SHA256 over a
  fresh random challenge, so a recorded login cannot be replayed);
- malformed, oversized or unauthenticated messages are refused without effect;
- one client at a time holds control (the lease): it alone may move the vehicle,
  set its pose or reset it, from its first command to its release, robot work with
  the legs down included; every other client observes; an e-stop is accepted from
  every authenticated client;
- the holder's heartbeat must keep arriving, with increasing sequence numbers:
  when it stops, the lease lapses and a moving vehicle ramps to a stop and holds;
- the hello names the vehicle (its unit and a session that changes on every start)
  and what its controller can do, so that a client never resumes on another
  vehicle or sends a plan the controller cannot carry out.

Threads: one accepts connections; per client one reads its lines and one writes
from a bounded queue, so a client that does not read is dropped instead of
holding up the others; one broadcasts the runtime's events and status; one
watches the heartbeat and touches no socket, so no client can delay it. None of
them ever blocks the runtime: it only ever puts into queues. The network side is
bounded: a connection limit (the oldest unauthenticated connection makes room for
a new one), a deadline to authenticate and for each line, the first bad message
closes an unauthenticated connection, and a message rate per client
(docs/protocol.md argues the choice).
"""

from __future__ import annotations

import contextlib
import ipaddress
import json
import queue
import secrets
import socket
import threading
import time
from dataclasses import dataclass
from typing import Any, Protocol

from vehicle.clients import Client, Limits, accept_loop, mac_matches, make_room, read_lines
from vehicle.commands import Command, EStop, Fix, Reset, Stop
from vehicle.io import Outputs
from vehicle.pose import Pose
from vehicle.protocol import (
    PROTOCOL_VERSION,
    Capabilities,
    ProtocolError,
    VehicleStatus,
    decode_command,
    encode_command,
    encode_status,
    finite_number,
)
from vehicle.runtime import Runtime
from vehicle.sim.contact import SiteSolids, SolidsError
from vehicle.status import Event, EventKind, State, Status

__all__ = [
    "TELEMETRY_COLUMNS",
    "ServerConfig",
    "SimulatedWorld",
    "VehicleServer",
    "is_loopback",
    "telemetry_row",
]


class SimulatedWorld(Protocol):
    """What a served simulator shows beyond the vehicle's own I/O: the truth, what its
    bumper touched, and a place on a site (``sim_place``)."""

    site: SiteSolids | None

    @property
    def truth(self) -> Pose: ...

    @property
    def contact(self) -> str | None: ...

    def place(self, pose: Pose, legs_down: bool) -> None: ...


TELEMETRY_PERIOD_S = 0.1  # telemetry rows go out in batches this often
WATCH_PERIOD_S = 0.02  # the heartbeat watch's period

TELEMETRY_COLUMNS = [
    "time_s",
    "x_m",
    "y_m",
    "heading_rad",
    "cov_xx_m2",
    "cov_xy_m2",
    "cov_yy_m2",
    "cov_heading_rad2",
    "true_x_m",
    "true_y_m",
    "true_heading_rad",
    "left_order_mps",
    "right_order_mps",
    "left_speed_mps",
    "right_speed_mps",
    "left_volts",
    "right_volts",
    "gyro_rate_radps",
    "gyro_bias_radps",
]


def is_loopback(host: str) -> bool:
    """True for 127.0.0.0/8, ::1 and 'localhost'."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


@dataclass(frozen=True, kw_only=True)
class ServerConfig:
    """Where and how the server listens, and which vehicle it serves."""

    bind: str = "127.0.0.1"
    port: int = 7400
    secret: bytes | None = None
    unit: str = "unnamed"  # the vehicle's unit id, announced in the hello
    speedup: float = 1.0  # a simulator's clock against the wall's, announced in the hello
    heartbeat_timeout_s: float = 1.0  # ros2_control stops 0.5 s after its last command
    status_period_s: float = 0.25
    client_send_timeout_s: float = 1.0
    max_clients: int = 32  # connections at once, authenticated or not
    auth_deadline_s: float = 5.0  # to authenticate after the hello
    line_deadline_s: float = 10.0  # for a started line to end
    max_messages_per_s: float = 50.0  # per client, averaged over a second
    max_bad_messages: int = 10  # malformed messages an authenticated client may send
    send_queue_messages: int = 256  # about 20 s of status and telemetry; beyond: dropped
    # Each connection's send buffer: a client that stops reading fills it in seconds,
    # and is dropped when a send then blocks for client_send_timeout_s.
    send_buffer_bytes: int | None = 65536


class _FixIds:
    """The ids of the fixes the controller has not answered yet, by the command itself
    (the object its ``done`` event carries back)."""

    def __init__(self) -> None:
        self._ids: dict[int, tuple[Fix, int | None]] = {}
        self._lock = threading.Lock()

    def add(self, fix: Fix, cid: int | None) -> None:
        with self._lock:
            self._ids[id(fix)] = (fix, cid)

    def pop(self, fix: Command) -> int | None:
        with self._lock:
            entry = self._ids.pop(id(fix), None)
        return None if entry is None else entry[1]


class VehicleServer:
    """Serves one runtime (already started in real time) to network clients."""

    def __init__(
        self,
        runtime: Runtime,
        config: ServerConfig,
        simulated: SimulatedWorld | None = None,
    ) -> None:
        """``simulated`` only for a simulated vehicle."""
        if not is_loopback(config.bind) and not config.secret:
            raise ValueError(
                f"binding to {config.bind} (not loopback) needs a shared secret: give --secret-file"
            )
        self.runtime = runtime
        self.config = config
        self._sim = simulated
        self._clients: list[Client] = []
        self._lock = threading.Lock()
        self._controller: Client | None = None  # the lease's holder
        self._current_id: int | None = None
        self._fix_ids = _FixIds()
        # Changes on every start: a client that finds another session knows the vehicle
        # was restarted (and may not know where it stands).
        self.session = secrets.token_hex(8)
        self._rows: queue.SimpleQueue[list[float | None]] = queue.SimpleQueue()
        runtime.step_observer = self._telemetry_row
        self._stop = threading.Event()
        self._sock = socket.create_server((config.bind, config.port), reuse_port=False)
        self.port = self._sock.getsockname()[1]
        self._threads: list[threading.Thread] = []
        self.heartbeat_stops = 0  # leases lapsed
        self.dropped_clients: list[str] = []  # dropped for not reading, by address

    # --- lifecycle -------------------------------------------------------------

    def start(self) -> None:
        for target, name in (
            (self._accept_loop, "accept"),
            (self._broadcast_loop, "broadcast"),
            (self._watch_loop, "watch"),
        ):
            t = threading.Thread(target=target, name=name, daemon=True)
            t.start()
            self._threads.append(t)

    def close(self) -> None:
        self._stop.set()
        with contextlib.suppress(OSError):
            self._sock.close()
        with self._lock:
            clients = list(self._clients)
        for c in clients:
            c.close()

    # --- connections -------------------------------------------------------------

    def _accept_loop(self) -> None:
        accept_loop(self._sock, self._stop, self._admit)

    def _admit(self, sock: socket.socket, address: str) -> None:
        cfg = self.config
        if cfg.send_buffer_bytes:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, cfg.send_buffer_bytes)
        client = Client(
            sock,
            address,
            secrets.token_hex(16),
            send_timeout_s=cfg.client_send_timeout_s,
            outbox=queue.Queue(cfg.send_queue_messages),
            out=sock.dup(),
        )
        with self._lock:
            self._clients = [c for c in self._clients if c.alive]
            full = len(self._clients) >= self.config.max_clients
            evicted = make_room(self._clients, self._controller) if full else None
            if evicted is not None:
                self._clients.remove(evicted)
            if not full or evicted is not None:
                self._clients.append(client)
        if evicted is not None:
            evicted.send({"type": "error", "reason": "the server is full: closed to make room"})
            evicted.close()
        client.reading = not (full and evicted is None)
        threading.Thread(target=client.write_loop, name="client-out", daemon=True).start()
        if full and evicted is None:
            n = self.config.max_clients
            client.send({"type": "error", "reason": f"the server has {n} clients already"})
            client.close()
            return
        client.send(
            {
                "type": "hello",
                "protocol": PROTOCOL_VERSION,
                "auth": "hmac-sha256" if self.config.secret else "none",
                "nonce": client.nonce,
                "simulated": self._sim is not None,
                "speedup": self.config.speedup,
                "vehicle": {"unit": self.config.unit, "session": self.session},
                "capabilities": Capabilities.of(self.runtime.controller.params).to_json(),
            }
        )
        threading.Thread(
            target=self._client_loop, args=(client,), name="client-in", daemon=True
        ).start()

    def _client_loop(self, client: Client) -> None:
        cfg = self.config
        limits = Limits(cfg.auth_deadline_s, cfg.line_deadline_s, cfg.max_messages_per_s)
        try:
            read_lines(client, limits, self._stop, self._handle_line)
        finally:
            with self._lock:
                if client in self._clients:
                    self._clients.remove(client)
                if client.dropped:
                    self.dropped_clients.append(client.address)
            # A holder's lease is left to the watch: it lapses there, stopping a move.

    def _refuse(self, client: Client, reason: str) -> None:
        """A malformed message: refused; an unauthenticated client, or one that keeps
        sending them, is closed."""
        client.bad_messages += 1
        if not client.authenticated:
            client.send({"type": "error", "reason": f"{reason}: closed (authenticate first)"})
            client.close()
        elif client.bad_messages > self.config.max_bad_messages:
            n = self.config.max_bad_messages
            client.send({"type": "error", "reason": f"{reason}: closed after {n} bad messages"})
            client.close()
        else:
            client.send({"type": "error", "reason": reason})

    def _handle_line(self, client: Client, line: bytes) -> bool:
        """Handle one message; False when the connection is to be closed."""
        self._dispatch(client, line)
        return client.alive

    def _dispatch(self, client: Client, line: bytes) -> None:
        message = _parse(line)
        if isinstance(message, str):
            self._refuse(client, message)
            return
        kind = message["type"]
        if not client.authenticated:
            self._authenticate(client, message)
        elif kind == "heartbeat":
            _heartbeat(client, message)
        elif kind == "status":
            client.send(self._status_message())
        elif kind == "estop":
            self._estop(client, message)
        elif kind == "subscribe":
            client.telemetry = message.get("telemetry") is True
            client.send({"type": "accepted", "id": message.get("id")})
        elif kind in ("acquire", "release"):
            self._lease(client, message, kind)
        elif kind in ("command", "reset", "sim_place", "sim_site"):
            self._holders_message(client, message, kind)
        else:
            self._refuse(client, f"unknown message type {kind[:40]!r}")

    def _holders_message(self, client: Client, message: dict[str, Any], kind: str) -> None:
        """A command, reset or simulator order: only from the client holding control."""
        refused = self._not_holder(client)
        if refused is not None:
            client.send({"type": "refused", "id": message.get("id"), "reason": refused})
        elif kind == "sim_place":
            self._sim_place(client, message)
        elif kind == "sim_site":
            self._sim_site(client, message)
        else:
            self._command(client, message, kind)

    def _authenticate(self, client: Client, message: dict[str, Any]) -> None:
        if message.get("type") != "auth":
            client.send({"type": "error", "reason": "authenticate first"})
            client.close()
            return
        secret = self.config.secret
        if secret and not mac_matches(secret, client.nonce, message.get("mac")):
            client.send({"type": "error", "reason": "authentication failed"})
            client.close()
            return
        client.authenticated = True
        client.last_heartbeat = time.monotonic()
        client.send({"type": "auth_ok"})

    # --- the lease ------------------------------------------------------------------

    def _lease(self, client: Client, message: dict[str, Any], kind: str) -> None:
        cid = message.get("id")
        with self._lock:
            holder = self._controller
            if kind == "release":
                if holder is client:
                    self._controller = None
                    reply = {"type": "accepted", "id": cid}
                else:
                    reply = {"type": "refused", "id": cid, "reason": "this client holds no control"}
            elif holder is not None and holder is not client:
                reply = {"type": "refused", "id": cid, "reason": self._held_by(holder)}
            else:
                name = message.get("holder")
                client.name = name[:80] if isinstance(name, str) and name.isprintable() else ""
                client.last_heartbeat = time.monotonic()
                self._controller = client
                reply = {"type": "accepted", "id": cid}
        client.send(reply)

    @staticmethod
    def _held_by(holder: Client) -> str:
        return (
            f"{holder.holder} controls the vehicle: only it may command it; e-stop is open to all"
        )

    def _not_holder(self, client: Client) -> str | None:
        """Why ``client`` may not command the vehicle, or None when it holds control."""
        holder = self._controller
        if holder is client:
            return None
        if holder is None:
            return "take control first (acquire): nobody holds it"
        return self._held_by(holder)

    @property
    def holder(self) -> str | None:
        """Who holds control, as the status names it."""
        holder = self._controller
        return None if holder is None else holder.holder

    def _estop(self, client: Client, message: dict[str, Any]) -> None:
        """From anyone, at any time; the answer carries the pose at the moment of the stop."""
        ticket = self.runtime.submit(EStop())
        ticket.wait(1.0)
        client.send({"type": "accepted", "id": message.get("id"), "status": self._status_message()})

    def _command(self, client: Client, message: dict[str, Any], kind: str) -> None:
        cid = message.get("id")
        try:
            command = Reset() if kind == "reset" else decode_command(message.get("command"))
        except ProtocolError as exc:
            client.send({"type": "refused", "id": cid, "reason": str(exc)})
            return
        # The id is set before the navigator sees the command: a quick command's "done"
        # can be broadcast before this thread wakes up again.
        previous = self._current_id
        # A fix ends on its own "done", beside the move it may be sent during.
        is_move = not isinstance(command, Stop | Reset | EStop | Fix)
        if is_move:
            self._current_id = cid if isinstance(cid, int) else None
        elif isinstance(command, Fix):
            self._fix_ids.add(command, cid if isinstance(cid, int) else None)
        ticket = self.runtime.submit(command)
        if not ticket.wait(2.0) or ticket.refused is not None:
            if is_move:
                self._current_id = previous
            self._fix_ids.pop(command)
            reason = ticket.refused or "the navigator did not answer"
            client.send({"type": "refused", "id": cid, "reason": reason})
            return
        client.send({"type": "accepted", "id": cid})

    def _sim_place(self, client: Client, message: dict[str, Any]) -> None:
        """Simulator only: put the simulated vehicle at a site pose, at rest, legs up."""
        client.send(sim_place(self._sim, self.runtime.status, message))

    def _sim_site(self, client: Client, message: dict[str, Any]) -> None:
        """Simulator only: the site its bumper meets."""
        client.send(sim_site(self._sim, message))

    # --- out -------------------------------------------------------------------

    def _status_message(self) -> dict[str, Any]:
        status = self.runtime.status
        body: dict[str, Any] = {"type": "status"}
        if status is not None:
            sim = self._sim
            truth, contact = (None, None) if sim is None else (sim.truth, sim.contact)
            report = VehicleStatus.of(status, self.runtime.time_s, truth, contact)
            body.update(encode_status(report, status.command))
        body["controlled_by"] = self.holder
        return body

    def _telemetry_row(self, time_s: float, status: Status, outputs: Outputs) -> None:
        """The navigator's every step, queued for the subscribers (never blocks)."""
        truth = self._sim.truth if self._sim is not None else None
        self._rows.put(telemetry_row(time_s, status, outputs, truth))

    def _send_telemetry(self) -> None:
        rows = []
        while not self._rows.empty():
            rows.append(self._rows.get())
        with self._lock:
            subscribers = [c for c in self._clients if c.telemetry and c.alive]
        if rows and subscribers:
            message = {"type": "telemetry", "rows": rows}
            for c in subscribers:
                c.send(message)

    def _broadcast(self, message: dict[str, Any]) -> None:
        with self._lock:
            clients = [c for c in self._clients if c.authenticated and c.alive]
        for c in clients:
            c.send(message)

    def _broadcast_loop(self) -> None:
        next_status = next_telemetry = time.monotonic()
        while not self._stop.is_set():
            while not self.runtime.outbox.empty():
                msg = self.runtime.outbox.get()
                for event in msg.events:
                    if event.kind is EventKind.ACCEPTED:
                        continue
                    self._broadcast(
                        {
                            "type": "event",
                            "kind": event.kind.value,
                            "detail": event.detail,
                            "id": self._event_id(event),
                            "command": None
                            if event.command is None
                            else encode_command(event.command),
                            "time_s": msg.time_s,
                        }
                    )
            now = time.monotonic()
            if now >= next_telemetry:
                self._send_telemetry()
                next_telemetry = now + TELEMETRY_PERIOD_S
            if now >= next_status:
                self._broadcast(self._status_message())
                next_status = now + self.config.status_period_s
            time.sleep(0.01)

    def _event_id(self, event: Event) -> int | None:
        """The id of the command an event ends: a fix's own, else the current move's."""
        if event.kind not in (EventKind.DONE, EventKind.ABORTED):
            return None
        if isinstance(event.command, Fix):
            return self._fix_ids.pop(event.command)
        return self._current_id

    def _watch_loop(self) -> None:
        """The heartbeat watch, in a thread of its own that touches no socket."""
        while not self._stop.wait(WATCH_PERIOD_S):
            self._watch_heartbeat(time.monotonic())

    def _watch_heartbeat(self, now: float) -> None:
        """The holder's heartbeat: when it stops (or its connection goes), the lease
        lapses; a moving vehicle ramps to a stop and holds, nothing restarts it."""
        holder = self._controller
        if holder is None:
            return
        silent_s = now - holder.last_heartbeat
        if holder.alive and silent_s <= self.config.heartbeat_timeout_s:
            return
        with self._lock:
            if self._controller is holder:
                self._controller = None
        status = self.runtime.status
        moving = status is not None and status.state is State.MOVING
        if moving:
            self.runtime.submit(Stop())
        self.heartbeat_stops += 1
        why = "its connection closed" if not holder.alive else f"no heartbeat for {silent_s:.1f} s"
        self._broadcast(
            {
                "type": "event",
                "kind": "heartbeat_lost",
                "detail": f"control of {holder.holder} lapsed ({why})"
                + (": ramping to a stop and holding" if moving else ": the vehicle holds"),
                "id": None,
                "command": None,
                "time_s": self.runtime.time_s,
            }
        )


def telemetry_row(
    time_s: float, status: Status, outputs: Outputs, truth: Pose | None
) -> list[float | None]:
    """One step as a telemetry row (docs/protocol.md gives the columns)."""
    pose, cov = status.pose, status.covariance
    row: list[float | None] = [time_s, pose.x_m, pose.y_m, pose.heading_rad]
    row += [None] * 4 if cov is None else list(cov)
    row += [None] * 3 if truth is None else [truth.x_m, truth.y_m, truth.heading_rad]
    row += [
        status.left_order_mps,
        status.right_order_mps,
        status.left_speed_mps,
        status.right_speed_mps,
        outputs.left_volts,
        outputs.right_volts,
        status.gyro_rate_radps,
        status.gyro_bias_radps,
    ]
    return row


def sim_place(
    sim: SimulatedWorld | None, status: Status | None, message: dict[str, Any]
) -> dict[str, Any]:
    """The reply to ``sim_place``: the simulated vehicle put at a pose, legs up."""
    cid = message.get("id")
    values = [finite_number(message.get(k)) for k in ("x_m", "y_m", "heading_rad")]
    if sim is None:
        reason = "not a simulated vehicle"
    elif status is None or status.state in (State.MOVING, State.LEGS_MOVING):
        # Stopped by its circuit (a bumper against a wall) it may be lifted clear.
        reason = "the vehicle must be at rest to be placed"
    elif any(v is None for v in values):
        reason = "x_m, y_m and heading_rad must be finite numbers"
    else:
        x, y, h = (float(v or 0.0) for v in values)
        sim.place(Pose(x, y, h), legs_down=False)
        return {"type": "accepted", "id": cid}
    return {"type": "refused", "id": cid, "reason": reason}


def sim_site(sim: SimulatedWorld | None, message: dict[str, Any]) -> dict[str, Any]:
    """The reply to ``sim_site``: the site the simulated bumper meets, in parts (the
    first replaces what it had, the rest append)."""
    cid = message.get("id")
    if sim is None:
        return {"type": "refused", "id": cid, "reason": "not a simulated vehicle"}
    try:
        have = sim.site
        if message.get("append") is True and have is None:
            raise SolidsError("sim_site appends to a site that was never begun")
        sim.site = have.merged(message) if have is not None else SiteSolids.from_message(message)
    except SolidsError as exc:
        return {"type": "refused", "id": cid, "reason": str(exc)}
    return {"type": "accepted", "id": cid}


def _parse(line: bytes) -> dict[str, Any] | str:
    """The message on ``line``, or why it is refused."""
    try:
        message = json.loads(line.decode("utf-8"))
    except (UnicodeDecodeError, ValueError):
        return "not a JSON object: ignored"
    except RecursionError:
        return "nested too deep: ignored"
    if not isinstance(message, dict) or not isinstance(message.get("type"), str):
        return "a message is an object with a 'type'"
    return message


def _heartbeat(client: Client, message: dict[str, Any]) -> None:
    seq = message.get("seq")
    # A replayed (old) heartbeat does not keep the vehicle alive.
    if isinstance(seq, int) and not isinstance(seq, bool) and seq > client.last_seq:
        client.last_seq = seq
        client.last_heartbeat = time.monotonic()
