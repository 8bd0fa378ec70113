"""The vehicle link over TCP: the client side of docs/protocol.md."""

from __future__ import annotations

import contextlib
import json
import math
import queue
import socket
import threading
import time
from collections.abc import Callable
from typing import Any

from mission.links.handshake import handshake
from mission.links.vehicle_link import (
    Capabilities,
    LinkEvent,
    LinkStatus,
    Outcome,
    Progress,
    SampleObserver,
    StepSample,
    VehicleIdentity,
    follow,
)
from vehicle.clients import socket_lines
from vehicle.commands import Command, EStop, Stop
from vehicle.errors import ExitCode, TrackpilotError
from vehicle.pose import Pose, PoseCovariance
from vehicle.protocol import (
    MAX_LINE_BYTES,
    PROTOCOL_VERSION,
    ProtocolError,
    decode_status,
    encode_command,
    encode_line,
)
from vehicle.server import TELEMETRY_COLUMNS
from vehicle.sim.contact import SiteSolids, SolidsError
from vehicle.status import EventKind

__all__ = ["ControlRefused", "TcpLink", "VehicleIdentity", "parse_address", "sample_of_row"]

HEARTBEAT_S = 0.2
SILENCE_S = 3.0  # no message from the vehicle for this long: the link is lost


class ControlRefused(TrackpilotError):
    """Another client holds control of the vehicle; the message names it."""

    exit_code = ExitCode.FAILED


def sample_of_row(row: list[float | None]) -> StepSample:
    """A telemetry row (vehicle.server.TELEMETRY_COLUMNS) as the recorder's sample."""
    v = [math.nan if x is None else float(x) for x in row]
    if len(v) != len(TELEMETRY_COLUMNS):
        raise ValueError(f"a telemetry row has {len(TELEMETRY_COLUMNS)} columns")
    t, x, y, h, cxx, cxy, cyy, chh, tx, ty, th = v[:11]
    cov = PoseCovariance(cxx, cxy, cyy, chh)
    radius = math.nan if math.isnan(cxx) else cov.radius95_m
    lo, ro, ls, rs, lv, rv, rate, bias = v[11:]
    return StepSample(t, x, y, h, tx, ty, th, lo, ro, ls, rs, lv, rv, rate, bias, radius)


def parse_address(text: str) -> tuple[str, int]:
    """``tcp://HOST:PORT`` to (host, port); ValueError saying what is wrong."""
    if not text.startswith("tcp://"):
        raise ValueError(f"{text!r} is not tcp://HOST:PORT")
    rest = text.removeprefix("tcp://")
    host, sep, port = rest.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"{text!r} is not tcp://HOST:PORT with a port from 1 to 65535")
    return host.strip("[]"), int(port)


class TcpLink:
    """A connection to ``trackpilot vehicle serve``."""

    def __init__(
        self,
        sock: socket.socket,
        simulated: bool = False,
        capabilities: Capabilities | None = None,
        identity: VehicleIdentity | None = None,
    ) -> None:
        self.simulated = simulated
        self.rate = 1.0  # vehicle seconds per host second (a served simulator's speed-up)
        # Called while a command is followed or the link waits (the total station's feed).
        self.pump: Callable[[], None] | None = None
        # The vehicle's time as last heard, and when (monotonic): its clock from here.
        self._clock_mark: tuple[float, float] | None = None
        self.capabilities = capabilities or Capabilities()
        self.identity = identity or VehicleIdentity("unnamed", "")
        self._telemetry = False  # subscribed to the per-step telemetry (an observer)
        self._holding = False
        # Called (in the reader thread) with every status message's sample: the recorder.
        self._observers: list[SampleObserver] = []
        self._sock = sock
        self._event_queue: queue.SimpleQueue[dict[str, Any]] = queue.SimpleQueue()
        self._command_id: int | None = None
        self._replies: queue.SimpleQueue[dict[str, Any]] = queue.SimpleQueue()
        self._status: LinkStatus | None = None  # the latest status message, decoded
        self.controlled_by: str | None = None  # who holds control, as the status says
        self._last_heard = time.monotonic()
        self._send_lock = threading.Lock()
        self._next_id = 0
        self._seq = 0
        self._closed = threading.Event()
        self._reader = threading.Thread(target=self._read_loop, daemon=True)
        self._beater = threading.Thread(target=self._heartbeat_loop, daemon=True)

    @property
    def holds_line(self) -> bool:
        return self.capabilities.holds_line

    @staticmethod
    def connect(
        host: str,
        port: int,
        *,
        secret: bytes | None = None,
        timeout_s: float = 5.0,
        holder: str | None = None,
    ) -> TcpLink:
        """Connect and authenticate; with ``holder``, take control under that name
        (ControlRefused naming who holds it)."""
        sock = socket.create_connection((host, port), timeout=timeout_s)
        hello = handshake(
            sock,
            peer="the vehicle",
            is_peer=lambda h: h.get("type") == "hello",
            not_peer="the peer is not a trackpilot vehicle",
            protocol=PROTOCOL_VERSION,
            secret=secret,
        ).hello
        sock.settimeout(0.5)
        vehicle = hello.get("vehicle") or {}
        link = TcpLink(
            sock,
            simulated=bool(hello.get("simulated")),
            capabilities=Capabilities.from_json(hello.get("capabilities")),
            identity=VehicleIdentity(str(vehicle.get("unit")), str(vehicle.get("session"))),
        )
        speedup = hello.get("speedup", 1.0)
        if isinstance(speedup, int | float) and math.isfinite(speedup) and speedup > 0:
            link.rate = float(speedup)
        link._reader.start()
        link._beater.start()
        link._send({"type": "status"})
        deadline = time.monotonic() + timeout_s
        while link._status is None and time.monotonic() < deadline:
            time.sleep(0.01)
        if link._status is None:
            link.close()
            raise ValueError("the vehicle sent no status: is its controller running?")
        if holder is not None:
            reply = link._request({"type": "acquire", "holder": holder})
            if reply.get("type") != "accepted":
                link.close()
                raise ControlRefused(str(reply.get("reason")))
            link._holding = True
        return link

    def release(self) -> None:
        """Give control back (the hand controls, after their move)."""
        if self._holding:
            self._request({"type": "release"})
            self._holding = False

    # --- plumbing --------------------------------------------------------------

    def _send(self, message: dict[str, Any]) -> None:
        data = encode_line(message)
        with self._send_lock:
            try:
                self._sock.sendall(data)
            except OSError:
                self._closed.set()

    def _read_loop(self) -> None:
        for line in socket_lines(self._sock, self._closed):
            try:
                message = json.loads(line)
            except json.JSONDecodeError:
                continue
            self._last_heard = time.monotonic()
            kind = message.get("type")
            if kind == "status":
                # A status without a pose (the vehicle not yet stepped) is skipped.
                with contextlib.suppress(ProtocolError):
                    self._status = decode_status(message)
                    self.controlled_by = message.get("controlled_by")
                    if not self._telemetry:
                        self._mark(self._status.time_s)
            elif kind == "telemetry":
                for row in message.get("rows") or ():
                    with contextlib.suppress(TypeError, ValueError):
                        sample = sample_of_row(row)
                        self._mark(sample.time_s)
                        self._notify(sample)
            elif kind == "event":
                self._event_queue.put(message)
            elif kind in ("accepted", "refused", "error"):
                self._replies.put(message)
        self._closed.set()

    def _mark(self, time_s: float) -> None:
        mark = self._clock_mark
        if mark is None or time_s > mark[0]:
            self._clock_mark = (time_s, time.monotonic())

    def vehicle_time_now(self) -> float:
        """The vehicle's time now, from the last time it was heard and its clock's rate
        since. A served simulator's clock falls behind the wall's when its host is late
        (it skips ticks), so this starts again from every message: off by no more than
        what it lost since the last one. Subscribed, only the telemetry rows count
        (every 0.1 s): a simulated instrument's clock comes from the same rows."""
        mark = self._clock_mark
        if mark is None:
            return self.status().time_s
        return mark[0] + self.rate * (time.monotonic() - mark[1])

    def ensure_telemetry(self) -> None:
        """Subscribe to every control step's row (the clock above, a recorder)."""
        if not self._telemetry:
            self._telemetry = True
            self._request({"type": "subscribe", "telemetry": True})

    def _notify(self, sample: StepSample) -> None:
        for observer in self._observers:
            observer(sample)

    def _heartbeat_loop(self) -> None:
        while not self._closed.wait(HEARTBEAT_S):
            self._seq += 1
            self._send({"type": "heartbeat", "seq": self._seq})

    def _request(self, message: dict[str, Any]) -> dict[str, Any]:
        self._next_id += 1
        message["id"] = self._next_id
        self._send(message)
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline and not self._closed.is_set():
            try:
                reply = self._replies.get(timeout=0.1)
            except queue.Empty:
                continue
            if reply.get("id") == message["id"]:
                return reply
        return {"type": "error", "reason": "no answer from the vehicle"}

    def refresh(self, timeout_s: float = 1.0) -> LinkStatus:
        """Ask for the status now and wait for it (the broadcast comes every 0.25 s)."""
        before = self._status
        self._send({"type": "status"})
        deadline = time.monotonic() + timeout_s
        while self._status is before and time.monotonic() < deadline and not self.lost():
            time.sleep(0.005)
        return self.status()

    def lost(self) -> bool:
        return self._closed.is_set() or time.monotonic() - self._last_heard > SILENCE_S

    # --- VehicleLink -------------------------------------------------------------

    def status(self) -> LinkStatus:
        status = self._status
        assert status is not None  # connect() waits for the first one
        return status

    def execute(
        self,
        command: Command,
        *,
        progress: Progress | None = None,
        should_stop: Callable[[], bool] | None = None,
    ) -> Outcome:
        return follow(self, command, progress=progress, should_stop=should_stop)

    def _submit(self, command: Command) -> str | None:
        while not self._event_queue.empty():
            self._event_queue.get()
        reply = self._request({"type": "command", "command": encode_command(command)})
        if reply.get("type") != "accepted":
            return "the vehicle does not answer" if self.lost() else str(reply.get("reason"))
        self._command_id = reply["id"]
        return None

    def send(self, command: Command) -> str | None:
        reply = self._request({"type": "command", "command": encode_command(command)})
        if reply.get("type") != "accepted":
            return "the vehicle does not answer" if self.lost() else str(reply.get("reason"))
        return None

    def _events(self, command: Command) -> list[LinkEvent]:
        if self.pump is not None:
            self.pump()
        try:
            messages = [self._event_queue.get(timeout=0.1)]
        except queue.Empty:
            return []
        while not self._event_queue.empty():
            messages.append(self._event_queue.get())
        events = []
        for m in messages:
            with contextlib.suppress(ValueError):  # an event kind this client does not know
                kind = EventKind(m.get("kind"))
                ours = m.get("id") == self._command_id
                events.append(LinkEvent(kind, str(m.get("detail")), ours))
        return events

    def _request_stop(self) -> None:
        self._request({"type": "command", "command": encode_command(Stop())})

    def _settled(self) -> LinkStatus:
        return self.refresh()

    def wait(self, seconds: float) -> LinkStatus:
        start = self.status().time_s
        while self.status().time_s - start < seconds and not self.lost():
            time.sleep(0.02)
            if self.pump is not None:
                self.pump()
        return self.status()

    def estop(self) -> LinkStatus | None:
        """E-stop; the vehicle's status at the moment it took the stop."""
        reply = self._request({"type": "estop", "command": encode_command(EStop())})
        self._settle()
        with contextlib.suppress(ProtocolError, TypeError):
            return decode_status(reply["status"])
        return None

    def reset(self) -> str | None:
        reply = self._request({"type": "reset"})
        self._settle()
        return None if reply.get("type") == "accepted" else str(reply.get("reason"))

    def _settle(self) -> None:
        # The navigator takes the command at its next tick: one period, then the status.
        time.sleep(0.06)
        self.refresh()

    def observe(self, observer: SampleObserver) -> None:
        """Every control step's sample, from the telemetry (subscribed on the first)."""
        self._observers.append(observer)
        self.ensure_telemetry()

    def place_simulated(self, pose: Pose, site: SiteSolids | None = None) -> str | None:
        """Put a simulated vehicle at a site pose (its bumper meeting ``site`` from
        then on, when given); the reason when refused."""
        reply = self._request(
            {"type": "sim_place", "x_m": pose.x_m, "y_m": pose.y_m, "heading_rad": pose.heading_rad}
        )
        if reply.get("type") != "accepted":
            return str(reply.get("reason"))
        try:
            parts = [] if site is None else site.to_messages(MAX_LINE_BYTES)
        except SolidsError as exc:
            return str(exc)
        for part in parts:
            reply = self._request({"type": "sim_site", **part})
            if reply.get("type") != "accepted":
                return f"the simulator did not take the site: {reply.get('reason')}"
        return None

    def send_raw(self, message: dict[str, Any]) -> dict[str, Any]:
        """A request as it is (the hand controls)."""
        return self._request(message)

    def close(self) -> None:
        if not self._closed.is_set():
            self.release()
        self._closed.set()
        with contextlib.suppress(OSError):
            self._sock.close()
