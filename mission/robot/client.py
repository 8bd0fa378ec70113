"""The robot over the wire: the executor's side of the robot protocol (docs/robot-protocol.md).

Every poll is a round trip: the vehicle's state goes out (legs, moving, its time) and
the robot's state comes back (the arm, the job). A robot that does not answer within
``silence_s`` has failed, whatever it was doing: the executor's station fails, and
the run can be resumed once the robot answers again. The arm's last reported state
is the vehicle's half of the interlock (mission/execution/work.py): nothing moves until it
is ``stowed``.
"""

from __future__ import annotations

import contextlib
import json
import queue
import socket
import threading
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from mission.links.handshake import HandshakeError, handshake
from mission.links.vehicle_link import tracks_still
from mission.plan.model import Landmark
from mission.robot.link import SightingFailed, WorkOrder, WorkState
from mission.robot.server import ROBOT_PROTOCOL_VERSION
from vehicle.clients import socket_lines
from vehicle.errors import ExitCode, TrackpilotError
from vehicle.fusion import Measurement
from vehicle.protocol import encode_line

if TYPE_CHECKING:
    from mission.links.vehicle_link import LinkStatus

__all__ = ["RobotRefused", "TcpRobot"]


class RobotRefused(TrackpilotError):
    """The robot could not be reached or refused the connection; the message says why."""

    exit_code = ExitCode.FAILED


class TcpRobot:
    """A robot controller speaking the robot protocol over TCP."""

    def __init__(self, sock: socket.socket, name: str, silence_s: float) -> None:
        self.name = name
        self._sock = sock
        self._silence_s = silence_s
        self._replies: queue.SimpleQueue[dict[str, Any]] = queue.SimpleQueue()
        self._send_lock = threading.Lock()
        self._closed = threading.Event()
        self._next_id = 0
        self.arm = "unknown"
        self.reason = ""  # why the last job failed
        self._job: dict[str, Any] | None = None
        self._station: str | None = None
        self._refused: str | None = None
        self._silent = False
        threading.Thread(target=self._read_loop, name="robot-in", daemon=True).start()

    @staticmethod
    def connect(
        host: str,
        port: int,
        *,
        secret: bytes | None = None,
        timeout_s: float = 5.0,
        silence_s: float = 5.0,
    ) -> TcpRobot:
        try:
            sock = socket.create_connection((host, port), timeout=timeout_s)
        except OSError as exc:
            raise RobotRefused(
                f"cannot reach the robot at {host}:{port}: {exc.strerror or exc}"
            ) from None
        try:
            greeting = handshake(
                sock,
                peer="the robot",
                is_peer=lambda h: h.get("role") == "robot",
                not_peer=f"{host}:{port} is not a robot speaking the robot protocol",
                protocol=ROBOT_PROTOCOL_VERSION,
                secret=secret,
                lines_after=1,  # the robot says how its arm stands right after the welcome
            )
        except HandshakeError as exc:
            raise RobotRefused(str(exc)) from None
        except (OSError, ValueError) as exc:
            raise RobotRefused(f"the robot at {host}:{port} did not say hello: {exc}") from None
        hello, (state,) = greeting.hello, greeting.after
        sock.settimeout(0.5)
        robot = TcpRobot(sock, str((hello.get("robot") or {}).get("name", "robot")), silence_s)
        if isinstance(state, dict) and state.get("type") == "state":
            robot.arm = str(state.get("arm"))
        return robot

    # --- plumbing ---------------------------------------------------------------------

    def _read_loop(self) -> None:
        for line in socket_lines(self._sock, self._closed):
            with contextlib.suppress(ValueError):
                message = json.loads(line)
                if isinstance(message, dict) and message.get("id") is not None:
                    self._replies.put(message)
        self._closed.set()

    def _request(self, message: dict[str, Any]) -> dict[str, Any] | None:
        """Send and wait for the answer with the same id; None after ``silence_s``."""
        if self._silent or self._closed.is_set():
            return None
        self._next_id += 1
        message["id"] = self._next_id
        with self._send_lock:
            try:
                self._sock.sendall(encode_line(message))
            except OSError:
                self._closed.set()
                return None
        while True:
            try:
                reply = self._replies.get(timeout=self._silence_s)
            except queue.Empty:
                self._silent = True
                return None
            if reply.get("id") == message["id"]:
                return reply

    def _vehicle(self, status: LinkStatus) -> dict[str, Any] | None:
        moving = not tracks_still(status)
        reply = self._request(
            {
                "type": "vehicle",
                "legs": status.legs.value,
                "moving": moving,
                "time_s": round(status.time_s, 3),
            }
        )
        if reply is not None and reply.get("type") == "state":
            self.arm = str(reply.get("arm"))
            job = reply.get("job")
            self._job = job if isinstance(job, dict) else None
        return reply

    # --- RobotLink ----------------------------------------------------------------------

    def start(self, order: WorkOrder, status: LinkStatus) -> None:
        self._station, self._refused, self.reason = order.station_id, None, ""
        if self._vehicle(status) is None:
            return  # poll says the robot is silent
        reply = self._request(
            {
                "type": "work",
                "station": order.station_id,
                "work": order.work,
                "duration_s": order.duration_s,
                "pose": {"x_m": order.x_m, "y_m": order.y_m, "heading_rad": order.heading_rad},
                "uncertainty_m": order.uncertainty_m,
            }
        )
        if reply is not None and reply.get("type") != "accepted":
            self._refused = str(reply.get("reason"))

    def poll(self, status: LinkStatus) -> WorkState:
        if self._refused is not None:
            self.reason = f"the robot refused the work: {self._refused}"
            return "failed"
        if self._vehicle(status) is None:
            self.reason = self._silence()
            return "failed"
        job = self._job
        if job is None or job.get("station") != self._station:
            return "working"
        if job.get("state") == "done":
            return "done"
        if job.get("state") == "failed":
            self.reason = f"the robot reported a failure: {job.get('reason', 'no reason given')}"
            return "failed"
        return "working"

    def _silence(self) -> str:
        if self._closed.is_set():
            return "the robot closed the connection"
        return f"the robot stopped answering (nothing for {self._silence_s:g} s)"

    def finished(self, station_id: str) -> bool:
        reply = self._request({"type": "query", "station": station_id})
        return reply is not None and reply.get("state") == "done"

    def stowed(self, status: LinkStatus) -> bool | None:
        """Whether the arm is stowed (None: the robot does not answer)."""
        if self._vehicle(status) is None:
            return None
        return self.arm == "stowed"

    def sight(self, landmarks: Sequence[Landmark], status: LinkStatus) -> tuple[Measurement, ...]:
        raise SightingFailed(
            f"the robot {self.name} is reached over the robot protocol, which has no landmark "
            "sightings (protocol version 1): run checked plans with the simulated robot"
        )

    def close(self) -> None:
        self._closed.set()
        with contextlib.suppress(OSError):
            self._sock.close()
