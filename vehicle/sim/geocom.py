"""A simulated robotic total station that speaks GeoCOM (ASCII RPC, Leica's protocol).

It answers the requests trackpilot's driver sends (mission/instruments/total_station.py, through
geocompy) the way an instrument does: ``%R1Q,<rpc>,<trid>:<params>`` in,
``%R1P,0,<trid>:<rc>,<values>`` out. Behind it stands a prism on the simulated
vehicle (its true position at any time, given by the caller) and fixed control
prisms; it turns, fine-adjusts onto a prism in its field, locks onto the vehicle's
and tracks it, and loses the lock where it is told to (a prism hidden for a while).
Its noise comes from its own generator.

Frames: the instrument measures in its own frame (E, N), horizontal angles clockwise
from its N axis. It stands at ``x_m, y_m`` of the site with its N axis
``orientation_rad`` counter-clockwise from the site's y axis: site = R(θ)·(E, N) + (x, y).
Its clock counts milliseconds from its power-on, which is ``power_on_s`` before the
world's zero: the driver has to find the offset.

The TCP server (:class:`InstrumentServer`) stands in for a serial-to-Ethernet
bridge: one client at a time, lines ending in CR LF, each reply after a delay and
the time the characters take at the emulated baud rate.
"""

from __future__ import annotations

import contextlib
import math
import re
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from vehicle.clients import socket_lines

__all__ = [
    "GeoComCode",
    "InstrumentParams",
    "InstrumentServer",
    "SimulatedInstrument",
    "instrument_angles",
]

# The vehicle's prism at a world time: (the time it is known at, at most the one asked
# for; site x, y), or None when the world cannot say.
PrismAt = Callable[[float], tuple[float, float, float] | None]


class GeoComCode:
    """The return codes this instrument gives (their numbers in the GeoCOM manual)."""

    OK = 0
    IVPARAM = 2
    NOT_IMPL = 5
    TMC_ACCURACY_GUARANTEE = 1284
    TMC_ANGLE_OK = 1285
    TMC_DIST_ERROR = 1292
    TMC_BUSY = 1293
    COM_CANT_DECODE_REQ = 3080
    AUT_NO_TARGET = 8710
    AUT_NOT_ENABLED = 8714


# GeoCOM's EDM modes (TMC_SetEdmMode) and measure programs (TMC_DoMeasure).
EDM_TRACKING = (6, 7, 8)  # continuous standard, dynamic (IR tracking), reflectorless
PROGRAM_STOP, PROGRAM_DISTANCE, PROGRAM_TRACK, PROGRAM_CLEAR = 0, 1, 2, 3
ATR_TARGET = 1

_REQUEST = re.compile(r"^%R1Q,(\d+),(\d+)(?:,\d+)?:(.*)$")


@dataclass(frozen=True, kw_only=True)
class InstrumentParams:
    """Where the instrument stands and how it behaves."""

    x_m: float = 0.0
    y_m: float = 0.0
    orientation_rad: float = 0.0
    control_prisms: tuple[tuple[str, float, float], ...] = ()  # name, site x, y
    sigma_m: float = 0.001  # 1σ per axis of a coordinate
    edm_period_s: float = 0.05  # tracking: a distance every 50 ms ...
    edm_lag_s: float = 0.03  # ... that the coordinate carries this late
    field_rad: float = math.radians(1.5)  # the ATR's field of view (half-width)
    lost_lock: tuple[tuple[float, float], ...] = ()  # (start, seconds): vehicle prism hidden
    busy_every: int = 0  # every Nth coordinate request answers TMC_BUSY (0: never)
    power_on_s: float = 1234.567  # the instrument's clock at the world's zero
    name: str = "TS16-SIM"
    serial: int = 1_600_001


def instrument_angles(
    params: InstrumentParams, x_m: float, y_m: float
) -> tuple[float, float, float]:
    """A site point in the instrument's frame: (E, N, horizontal angle)."""
    dx, dy = x_m - params.x_m, y_m - params.y_m
    c, s = math.cos(params.orientation_rad), math.sin(params.orientation_rad)
    east, north = c * dx + s * dy, -s * dx + c * dy
    return east, north, math.atan2(east, north) % (2 * math.pi)


def _angle_apart(a: float, b: float) -> float:
    return abs((a - b + math.pi) % (2 * math.pi) - math.pi)


@dataclass
class _Aim:
    hz_rad: float = 0.0
    target: str | None = None  # "vehicle" or a control prism's name
    lock_enabled: bool = False
    locked: bool = False
    edm_mode: int = 2
    measuring: bool = False
    measured: tuple[float, float, float] | None = None  # time, E, N of a static prism


@dataclass
class SimulatedInstrument:
    """The instrument: ``handle`` answers one GeoCOM request at ``clock()`` (seconds of
    the world), seeing the vehicle's prism where ``prism(t)`` has it."""

    params: InstrumentParams
    clock: Callable[[], float]
    prism: PrismAt
    rng: np.random.Generator
    aim: _Aim = field(default_factory=_Aim)
    requests: int = 0
    _coordinate_requests: int = 0

    def handle(self, request: str) -> str:
        """The reply to one request line (without its CR LF)."""
        match = _REQUEST.match(request.strip())
        if match is None:
            return f"%R1P,{GeoComCode.COM_CANT_DECODE_REQ},0:0"
        rpc, trid, raw = int(match[1]), match[2], match[3]
        self.requests += 1
        params = [p for p in raw.split(",") if p != ""] if raw else []
        try:
            rc, values = self._call(rpc, params)
        except (ValueError, IndexError):
            rc, values = GeoComCode.IVPARAM, []
        tail = "".join(f",{v}" for v in values)
        return f"%R1P,0,{trid}:{rc}{tail}"

    # --- the RPCs ------------------------------------------------------------------

    def _about(self, rpc: int) -> list[str] | None:
        """The replies that only describe the instrument, or None for another RPC."""
        return {
            0: [],  # COM_NullProc
            108: ["7"],  # COM_GetDoublePrecision
            5004: [f'"{self.params.name}"'],  # CSV_GetInstrumentName
            5003: [str(self.params.serial)],  # CSV_GetInstrumentNo
            110: ["1", "0", "0"],  # COM_GetSWVersion
            5034: ["1", "0", "0"],  # CSV_GetSWVersion
        }.get(rpc)

    def _call(self, rpc: int, p: list[str]) -> tuple[int, list[str]]:
        about = self._about(rpc)
        if about is not None:
            return GeoComCode.OK, about
        a = self.aim
        match rpc:
            case 9020:  # AUT_SetLockStatus
                a.lock_enabled = int(p[0]) == 1
                a.locked = a.locked and a.lock_enabled
                return GeoComCode.OK, []
            case 2020:  # TMC_SetEdmMode
                a.edm_mode = int(p[0])
                return GeoComCode.OK, []
            case 9027:  # AUT_MakePositioning: hz, v, posmode, atrmode, 0
                a.hz_rad, a.locked, a.measured = float(p[0]) % (2 * math.pi), False, None
                a.target = None
                if int(p[3]) == ATR_TARGET:
                    return self._fine_adjust(self.params.field_rad), []
                return GeoComCode.OK, []
            case 9037:  # AUT_FineAdjust: search window width, height, 0
                return self._fine_adjust(max(float(p[0]) / 2, self.params.field_rad)), []
            case 9013:  # AUT_LockIn
                return self._lock_in(), []
            case 6021:  # MOT_ReadLockStatus: 0 none, 1 locked, 2 predicting
                return GeoComCode.OK, ["1" if self._still_locked() else "0"]
            case 2008:  # TMC_DoMeasure: program, inclination mode
                return self._do_measure(int(p[0])), []
            case 2082:  # TMC_GetCoordinate: wait ms, inclination mode
                return self._coordinate()
        return GeoComCode.NOT_IMPL, []

    def _targets(self, now_s: float) -> list[tuple[str, float]]:
        """Every prism in sight with its horizontal angle."""
        seen = [
            (name, instrument_angles(self.params, x, y)[2])
            for name, x, y in self.params.control_prisms
        ]
        at = self.prism(now_s)
        if at is not None and not self._hidden(now_s):
            seen.append(("vehicle", instrument_angles(self.params, at[1], at[2])[2]))
        return seen

    def _hidden(self, now_s: float) -> bool:
        return any(start <= now_s < start + span for start, span in self.params.lost_lock)

    def _fine_adjust(self, half_width_rad: float) -> int:
        a = self.aim
        near = [
            (_angle_apart(hz, a.hz_rad), name, hz)
            for name, hz in self._targets(self.clock())
            if _angle_apart(hz, a.hz_rad) <= half_width_rad
        ]
        if not near:
            a.target = None
            return GeoComCode.AUT_NO_TARGET
        _, a.target, a.hz_rad = min(near)
        return GeoComCode.OK

    def _lock_in(self) -> int:
        a = self.aim
        if not a.lock_enabled:
            return GeoComCode.AUT_NOT_ENABLED
        if a.target != "vehicle" and self._fine_adjust(self.params.field_rad) != GeoComCode.OK:
            return GeoComCode.AUT_NO_TARGET
        if a.target != "vehicle":
            return GeoComCode.AUT_NO_TARGET
        a.locked = True
        return GeoComCode.OK

    def _still_locked(self) -> bool:
        """The lock holds while the prism stays in sight; once lost it stays lost."""
        a = self.aim
        now = self.clock()
        if a.locked and (self._hidden(now) or self.prism(now) is None):
            a.locked = False
            a.target = None
        return a.locked

    def _do_measure(self, program: int) -> int:
        a = self.aim
        if program in (PROGRAM_STOP, PROGRAM_CLEAR):
            a.measuring, a.measured = False, None
            return GeoComCode.OK
        if a.target is None:
            return GeoComCode.TMC_DIST_ERROR
        a.measuring = True
        if a.target != "vehicle":
            name = a.target
            x, y = next((px, py) for n, px, py in self.params.control_prisms if n == name)
            east, north = self._noisy(x, y)
            a.measured = (self.clock(), east, north)
        return GeoComCode.OK

    def _noisy(self, x_m: float, y_m: float) -> tuple[float, float]:
        east, north, _ = instrument_angles(self.params, x_m, y_m)
        noise = self.rng.standard_normal(2) * self.params.sigma_m
        return east + float(noise[0]), north + float(noise[1])

    def _ms(self, t_s: float) -> str:
        return str(round((t_s + self.params.power_on_s) * 1000.0))

    def _coordinate(self) -> tuple[int, list[str]]:
        a = self.aim
        now = self.clock()
        self._coordinate_requests += 1
        busy = self.params.busy_every
        if busy and self._coordinate_requests % busy == 0:
            return GeoComCode.TMC_BUSY, []
        if a.target == "vehicle":
            if not (a.locked and self._still_locked()) or not a.measuring:
                return GeoComCode.TMC_DIST_ERROR, []
            if a.edm_mode not in EDM_TRACKING:
                return GeoComCode.TMC_ANGLE_OK, []
            # The latest tracking distance, taken on the EDM's beat and a lag ago.
            period = self.params.edm_period_s
            at = self.prism(math.floor((now - self.params.edm_lag_s) / period) * period)
            if at is None:
                return GeoComCode.TMC_DIST_ERROR, []
            taken, x, y = at
            east, north = self._noisy(x, y)
            a.hz_rad = instrument_angles(self.params, x, y)[2]
        elif a.measured is not None:
            taken, east, north = a.measured
        else:
            return GeoComCode.TMC_ANGLE_OK, []
        point = [f"{east:.4f}", f"{north:.4f}", "0.0000"]
        # Then the continuous coordinate: the same point, at the time of this request.
        return GeoComCode.OK, [*point, self._ms(taken), *point, self._ms(now)]


class InstrumentServer:
    """The instrument on a TCP port (a serial-to-Ethernet bridge stands in the same way):
    one client at a time; each reply after ``delay_s`` and the characters' time at
    ``baud`` (10 bits a character; 0: no line to wait for)."""

    def __init__(
        self,
        instrument: Callable[[], SimulatedInstrument],
        host: str = "127.0.0.1",
        port: int = 0,
        *,
        delay_s: float = 0.0,
        baud: int = 0,
        lock: threading.Lock | None = None,
    ) -> None:
        self._instrument = instrument
        self._delay_s = delay_s
        self._baud = baud
        self._lock = lock or threading.Lock()
        self._sock = socket.create_server((host, port))
        self._sock.settimeout(0.2)
        self.port: int = self._sock.getsockname()[1]
        self._closed = threading.Event()
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self.served = 0

    def start(self) -> None:
        self._thread.start()

    def close(self) -> None:
        self._closed.set()
        with contextlib.suppress(OSError):
            self._sock.close()
        self._thread.join(timeout=2.0)

    def _serve(self) -> None:
        while not self._closed.is_set():
            try:
                conn, _ = self._sock.accept()
            except (TimeoutError, OSError):
                continue
            with conn:
                self._talk(conn, self._instrument())

    def _talk(self, conn: socket.socket, instrument: SimulatedInstrument) -> None:
        conn.settimeout(0.2)
        for line in socket_lines(conn, self._closed, b"\r\n", 4096):
            text = line.decode("ascii", "replace").strip()
            if not text:
                continue  # the wake-up newline a client sends first
            with self._lock:
                reply = instrument.handle(text)
            self.served += 1
            wire = len(text) + len(reply) + 4
            wait = self._delay_s + (wire * 10 / self._baud if self._baud else 0.0)
            if wait > 0:
                time.sleep(wait)
            try:
                conn.sendall(reply.encode("ascii") + b"\r\n")
            except OSError:
                return
