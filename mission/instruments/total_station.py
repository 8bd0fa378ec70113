"""A robotic total station over GeoCOM (geocompy): set-up, tracking, fixes with their time.

The station measures the vehicle's prism in its own frame; the set-up (a resection
on control points, or a given set-up checked on them) turns its frame into the
site's, with a residual per control point as layout instruments report them. Each
poll asks for the coordinate and the time the instrument took it; the instrument's
clock is tied to the host's by the round trips (the continuous coordinate's time is
the instrument's clock at the request: the exchange with the shortest round trip of
the last ones gives the offset, within half that round trip). A poll that finds no
prism is lost lock; recovery (aiming at the vehicle's estimate and locking again) is
the feed's, outside the control loop (mission/instruments/feed.py).

docs/instruments.md documents the set-up file, the commands and what the run log holds.
"""

from __future__ import annotations

import contextlib
import math
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from enum import Enum
from typing import Any, Literal, Protocol
from urllib.parse import parse_qs, urlsplit

from geocompy.communication import Connection, open_serial, open_socket
from geocompy.data import Coordinate
from geocompy.geo import GeoCom
from geocompy.geo.gcdata import ATR, EDMModeV2, Inclination, Measurement, Position
from geocompy.geo.gctypes import GeoComCode, GeoComResponse

from vehicle.errors import ExitCode, TrackpilotError

__all__ = [
    "ClockOffset",
    "ControlPoint",
    "ControlResidual",
    "GeoComTotalStation",
    "LockState",
    "Poll",
    "SetupReport",
    "SiteFrame",
    "StationFix",
    "StationSetup",
    "TotalStation",
    "TotalStationError",
    "connect_geocom",
    "parse_instrument_address",
    "resection",
]

# Replies that still carry coordinates (GeoCOM warnings), and the ones that say the
# line, not the instrument, failed.
_WARNINGS = (GeoComCode.TMC_ACCURACY_GUARANTEE, GeoComCode.TMC_NO_FULL_CORRECTION)
_SILENT = (
    GeoComCode.COM_TIMEDOUT,
    GeoComCode.COM_CANT_SEND,
    GeoComCode.COM_FAILED,
    GeoComCode.COM_CANT_DECODE,
    GeoComCode.COM_TR_ID_MISMATCH,
    GeoComCode.COM_CLNT_RX_CHECKSUM_ERROR,
)
LEVEL_RAD = math.pi / 2  # zenith angle of a horizontal sight: the prisms stand about level
SEARCH_RAD = math.radians(10.0)  # half the window searched around a control point
BUSY_TRIES = 3  # a control point's measurement asked again while the instrument is busy


class TotalStationError(TrackpilotError):
    """The instrument cannot be opened or set up; the message says what to change."""

    exit_code = ExitCode.FAILED


class LockState(Enum):
    LOCKED = "locked"
    LOST = "lost"  # the instrument answers but sees no prism
    SILENT = "silent"  # the instrument does not answer (the line, a timeout)


@dataclass(frozen=True, slots=True)
class SiteFrame:
    """The instrument's frame in the site's: it stands at ``x_m, y_m``, its N axis
    ``orientation_rad`` counter-clockwise from the site's y axis; horizontal angles
    count clockwise from N."""

    x_m: float
    y_m: float
    orientation_rad: float

    def to_site(self, east_m: float, north_m: float) -> tuple[float, float]:
        c, s = math.cos(self.orientation_rad), math.sin(self.orientation_rad)
        return self.x_m + c * east_m - s * north_m, self.y_m + s * east_m + c * north_m

    def hz_to(self, x_m: float, y_m: float) -> float:
        """The horizontal angle at which the instrument sees a site point."""
        dx, dy = x_m - self.x_m, y_m - self.y_m
        c, s = math.cos(self.orientation_rad), math.sin(self.orientation_rad)
        return math.atan2(c * dx + s * dy, -s * dx + c * dy) % (2 * math.pi)


@dataclass(frozen=True, slots=True)
class ControlPoint:
    """A surveyed point with a prism on it, in the site frame."""

    name: str
    x_m: float
    y_m: float


@dataclass(frozen=True, slots=True)
class StationSetup:
    """How the instrument is set up (the set-up file, docs/instruments.md)."""

    method: Literal["resection", "given"]
    frame: SiteFrame  # given: the set-up; resection: where it roughly stands, to aim
    control_points: tuple[ControlPoint, ...]
    max_residual_m: float = 0.005
    sigma_m: float = 0.0015  # 1σ per axis the filter gives each fix
    poll_hz: float = 10.0
    timeout_s: int = 2  # a request unanswered this long: the instrument is silent


@dataclass(frozen=True, slots=True)
class ControlResidual:
    """A control point as measured, against where the survey has it."""

    name: str
    measured_x_m: float
    measured_y_m: float
    residual_m: float


@dataclass(frozen=True, slots=True)
class SetupReport:
    """The set-up the fixes are turned into the site frame with, and its evidence."""

    method: str
    frame: SiteFrame
    residuals: tuple[ControlResidual, ...]
    instrument: str

    def lines(self) -> list[str]:
        f = self.frame
        out = [
            f"total station {self.instrument}: {self.method} set-up at "
            f"({f.x_m:.4f}, {f.y_m:.4f}) m, orientation {math.degrees(f.orientation_rad):.4f}°"
        ]
        out += [
            f"  control {r.name}: residual {r.residual_m * 1000:.1f} mm" for r in self.residuals
        ]
        if not self.residuals:
            out.append("  no control point measured: the set-up is not checked")
        return out

    def to_json(self) -> dict[str, object]:
        f = self.frame
        return {
            "method": self.method,
            "instrument": self.instrument,
            "x_m": round(f.x_m, 5),
            "y_m": round(f.y_m, 5),
            "orientation_deg": round(math.degrees(f.orientation_rad), 5),
            "residuals_mm": {r.name: round(r.residual_m * 1000, 2) for r in self.residuals},
        }


@dataclass(frozen=True, slots=True)
class StationFix:
    """A fix of the vehicle's prism in the site frame, taken at ``host_s`` (the host's
    clock), with the instrument's own time of it and the poll's round trip."""

    x_m: float
    y_m: float
    sigma_m: float
    host_s: float
    instrument_ms: int
    round_trip_s: float


@dataclass(frozen=True, slots=True)
class Poll:
    """One poll's answer: the lock, a fix when there is one, and what the instrument said."""

    lock: LockState
    fix: StationFix | None = None
    detail: str = ""


class TotalStation(Protocol):
    """The instrument as the feed uses it."""

    def poll(self) -> Poll: ...

    def relock(self, x_m: float, y_m: float) -> str | None:
        """Aim at a site point and lock onto the prism there; why not, or None."""
        ...

    @property
    def offset_s(self) -> float | None:
        """The instrument's clock less the host's, when estimated."""
        ...

    @property
    def offset_bound_s(self) -> float | None:
        """How far ``offset_s`` may be off."""
        ...

    def close(self) -> None: ...


def resection(observed: Sequence[tuple[ControlPoint, float, float]]) -> SiteFrame:
    """The instrument's set-up from control points measured in its frame (E, N): the
    rotation and translation that fit them best (least squares; two points at least)."""
    if len(observed) < 2:
        raise ValueError("a resection needs two control points at least")
    n = len(observed)
    ex = sum(e for _, e, _ in observed) / n
    nx = sum(no for _, _, no in observed) / n
    sx = sum(p.x_m for p, _, _ in observed) / n
    sy = sum(p.y_m for p, _, _ in observed) / n
    # The 2-D Procrustes rotation: atan2 of the cross and dot sums about the centroids.
    dot = cross = 0.0
    for p, e, no in observed:
        a, b = e - ex, no - nx
        c, d = p.x_m - sx, p.y_m - sy
        dot += a * c + b * d
        cross += a * d - b * c
    theta = math.atan2(cross, dot)
    c, s = math.cos(theta), math.sin(theta)
    return SiteFrame(sx - (c * ex - s * nx), sy - (s * ex + c * nx), theta)


def residuals_of(
    frame: SiteFrame, observed: Sequence[tuple[ControlPoint, float, float]]
) -> tuple[ControlResidual, ...]:
    out = []
    for p, e, no in observed:
        x, y = frame.to_site(e, no)
        out.append(ControlResidual(p.name, x, y, math.hypot(x - p.x_m, y - p.y_m)))
    return tuple(out)


class ClockOffset:
    """The instrument's clock less the host's, from request round trips: each exchange
    bounds it within half its round trip; the shortest of the last ``window`` wins."""

    def __init__(self, window: int = 32) -> None:
        self._samples: deque[tuple[float, float]] = deque(maxlen=window)

    def add(self, sent_s: float, received_s: float, instrument_s: float) -> None:
        round_trip = max(0.0, received_s - sent_s)
        self._samples.append((round_trip, instrument_s - (sent_s + received_s) / 2))

    @property
    def offset_s(self) -> float | None:
        return min(self._samples)[1] if self._samples else None

    @property
    def bound_s(self) -> float | None:
        """Half the shortest round trip: how far the offset can be off."""
        return min(self._samples)[0] / 2 if self._samples else None


def parse_instrument_address(text: str) -> tuple[str, str, int]:
    """``geocom://HOST:PORT`` or ``serial:///dev/ttyUSB0?baud=115200`` to (kind,
    where, port or baud); ValueError saying what is wrong."""
    parts = urlsplit(text)
    if parts.scheme == "geocom":
        if not parts.hostname or parts.port is None:
            raise ValueError(f"{text!r} is not geocom://HOST:PORT")
        return "tcp", parts.hostname, parts.port
    if parts.scheme == "serial":
        if not parts.path:
            raise ValueError(f"{text!r} is not serial:///dev/PORT?baud=N")
        query = parse_qs(parts.query)
        baud_text = (query.get("baud") or ["9600"])[0]
        if not baud_text.isdigit() or int(baud_text) not in (9600, 19200, 38400, 57600, 115200):
            raise ValueError(
                f"{text!r}: baud must be one of 9600, 19200, 38400, 57600, 115200, "
                f"not {baud_text!r}"
            )
        return "serial", parts.path, int(baud_text)
    raise ValueError(
        f"{text!r} is not an instrument address: use geocom://HOST:PORT or "
        "serial:///dev/ttyUSB0?baud=115200"
    )


def connect_geocom(address: str, timeout_s: int) -> tuple[Connection, str]:
    """Open the line to the instrument; the connection and how it was reached."""
    kind, where, number = parse_instrument_address(address)
    try:
        if kind == "tcp":
            return open_socket(where, number, "tcp", timeout=timeout_s, sync_after_timeout=True), (
                f"{where}:{number}"
            )
        return open_serial(where, speed=number, timeout=timeout_s, sync_after_timeout=True), (
            f"{where} at {number} baud"
        )
    except (ConnectionRefusedError, OSError) as exc:
        raise TotalStationError(
            f"cannot reach the total station at {address}: {exc} (is it on, and is the "
            "address right?)"
        ) from exc


class GeoComTotalStation:
    """A Leica robotic total station through geocompy's GeoCOM client."""

    def __init__(
        self, connection: Connection, setup: StationSetup, clock: Callable[[], float]
    ) -> None:
        """``clock``: the host's seconds (monotonic in a run; the simulated vehicle's
        time in process)."""
        try:
            self._gc = GeoCom(connection, attempts=1)
        except ConnectionRefusedError as exc:
            raise TotalStationError(
                "the instrument does not answer GeoCOM requests (is GeoCOM mode on, "
                "and the baud rate the instrument's?)"
            ) from exc
        self._conn = connection
        self._setup = setup
        self._clock = clock
        self._clocks = ClockOffset()
        self.frame: SiteFrame = setup.frame
        name = self._gc.csv.get_instrument_name().params
        self.instrument = str(name) if name else "unknown"

    @property
    def offset_s(self) -> float | None:
        return self._clocks.offset_s

    @property
    def offset_bound_s(self) -> float | None:
        return self._clocks.bound_s

    def _require(self, response: GeoComResponse[Any], what: str) -> None:
        if not response:
            raise TotalStationError(f"the instrument refused to {what}: {response.error.name}")

    # --- set-up -----------------------------------------------------------------------

    def set_up(self, aim_x_m: float, aim_y_m: float) -> SetupReport:
        """Measure the control points, fix the frame, then lock onto the vehicle's prism
        near (aim_x_m, aim_y_m) and start tracking."""
        s = self._setup
        gc = self._gc
        self._require(gc.aut.switch_lock(False), "leave lock mode")
        self._require(gc.tmc.set_edm_mode_v2(EDMModeV2.SINGLE_STANDARD), "set single distances")
        observed = [self._measure(p) for p in s.control_points]
        if s.method == "resection":
            if len(observed) < 2:
                raise TotalStationError("a resection needs two control points at least")
            self.frame = resection(observed)
        residuals = residuals_of(self.frame, observed)
        worst = max(residuals, key=lambda r: r.residual_m, default=None)
        if worst is not None and worst.residual_m > s.max_residual_m:
            shown = ", ".join(f"{r.name} {r.residual_m * 1000:.1f} mm" for r in residuals)
            raise TotalStationError(
                f"control point {worst.name} is {worst.residual_m * 1000:.1f} mm off after "
                f"the set-up (limit {s.max_residual_m * 1000:g} mm; {shown}): check its "
                "coordinates and its prism, or leave it out"
            )
        report = SetupReport(s.method, self.frame, residuals, self.instrument)
        self._require(gc.tmc.set_edm_mode_v2(EDMModeV2.CONT_DYNAMIC), "set tracking distances")
        self._require(gc.aut.switch_lock(True), "enter lock mode")
        why = self.relock(aim_x_m, aim_y_m)
        if why is not None:
            raise TotalStationError(
                f"cannot lock onto the vehicle's prism near ({aim_x_m:.2f}, {aim_y_m:.2f}): {why}"
            )
        return report

    def _measure(self, point: ControlPoint) -> tuple[ControlPoint, float, float]:
        gc = self._gc
        hz = self.frame.hz_to(point.x_m, point.y_m)
        turned = gc.aut.turn_to(hz, LEVEL_RAD, Position.PRECISE, ATR.POSITION)
        if turned:
            # The set-up's orientation may be rough: the ATR searches a window around.
            turned = gc.aut.fine_adjust(2 * SEARCH_RAD, 2 * SEARCH_RAD)
        if not turned:
            raise TotalStationError(
                f"no prism found at control point {point.name} "
                f"(aimed at {math.degrees(hz):.2f}°: {turned.error.name}); check the "
                "set-up's approximate position and orientation, and the prism"
            )
        self._require(gc.tmc.do_measurement(Measurement.DISTANCE), f"measure {point.name}")
        for _ in range(BUSY_TRIES):
            reply = gc.tmc.get_coordinate(1, Inclination.AUTO)
            if reply.error is not GeoComCode.TMC_BUSY:
                break
        if not (reply or reply.error in _WARNINGS) or reply.params is None:
            raise TotalStationError(
                f"control point {point.name} could not be measured: {reply.error.name}"
            )
        coord: Coordinate = reply.params[0]
        return point, coord.x, coord.y

    def relock(self, x_m: float, y_m: float) -> str | None:
        gc = self._gc
        turned = gc.aut.turn_to(self.frame.hz_to(x_m, y_m), LEVEL_RAD, Position.NORMAL, ATR.TARGET)
        if not turned:
            return f"no prism in sight ({turned.error.name})"
        locked = gc.aut.lock_in()
        if not locked:
            return f"lock refused ({locked.error.name})"
        started = gc.tmc.do_measurement(Measurement.DISTANCE)
        return None if started else f"tracking did not start ({started.error.name})"

    # --- tracking ----------------------------------------------------------------------

    def poll(self) -> Poll:
        sent = self._clock()
        reply = self._gc.tmc.get_coordinate(0, Inclination.AUTO)
        received = self._clock()
        code = reply.error
        if code in _SILENT:
            return Poll(LockState.SILENT, None, code.name)
        if code is GeoComCode.TMC_BUSY:
            return Poll(LockState.LOCKED, None, code.name)
        if not (reply or code in _WARNINGS) or reply.params is None:
            return Poll(LockState.LOST, None, code.name)
        coord, taken_ms, _, now_ms = reply.params
        self._clocks.add(sent, received, now_ms / 1000.0)
        offset = self._clocks.offset_s
        assert offset is not None
        x, y = self.frame.to_site(coord.x, coord.y)
        fix = StationFix(
            x, y, self._setup.sigma_m, taken_ms / 1000.0 - offset, taken_ms, received - sent
        )
        return Poll(LockState.LOCKED, fix, code.name)

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self._gc.tmc.do_measurement(Measurement.STOP)
        with contextlib.suppress(Exception):
            self._conn.close()
