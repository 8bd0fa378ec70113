"""The vehicle link's messages: movement commands and status as JSON (docs/protocol.md)."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any

from vehicle.commands import (
    Command,
    EStop,
    Fix,
    LegsDown,
    LegsUp,
    Line,
    Reset,
    SetPose,
    Stop,
    Turn,
)
from vehicle.errors import ExitCode, TrackpilotError
from vehicle.fusion import FaceSighting, MarkSighting, Measurement, PositionFix
from vehicle.legs import LegPosition
from vehicle.params import ControllerParams
from vehicle.pose import Pose, PoseCovariance
from vehicle.status import Fault, State, Status

__all__ = [
    "MAX_LINE_BYTES",
    "PROTOCOL_VERSION",
    "Capabilities",
    "ProtocolError",
    "VehicleStatus",
    "decode_command",
    "decode_status",
    "encode_command",
    "encode_line",
    "encode_status",
    "finite_number",
]

PROTOCOL_VERSION = 2
MAX_LINE_BYTES = 4096


class ProtocolError(TrackpilotError):
    """A message that does not follow the protocol; the text says what is wrong."""

    exit_code = ExitCode.FAILED


def encode_line(message: dict[str, Any]) -> bytes:
    """One message as it goes on the wire: compact JSON and a newline."""
    return (json.dumps(message, separators=(",", ":")) + "\n").encode()


def encode_command(command: Command) -> dict[str, Any]:
    match command:
        case Line(distance_m=d, reference=ref, speed_mps=v):
            line: dict[str, Any] = {"kind": "line", "distance_m": d}
            if ref is not None:
                line["reference"] = {"x_m": ref.x_m, "y_m": ref.y_m, "heading_rad": ref.heading_rad}
            if v is not None:
                line["speed_mps"] = v
            return line
        case Fix(measurements=ms):
            return {"kind": "fix", "measurements": [_encode_measurement(m) for m in ms]}
        case Turn(angle_rad=a, radius_m=r):
            return {"kind": "turn", "angle_rad": a, "radius_m": r}
        case LegsDown():
            return {"kind": "legs_down"}
        case LegsUp():
            return {"kind": "legs_up"}
        case SetPose(pose=p):
            return {"kind": "set_pose", "x_m": p.x_m, "y_m": p.y_m, "heading_rad": p.heading_rad}
        case Stop():
            return {"kind": "stop"}
        case EStop():
            return {"kind": "estop"}
        case Reset():
            return {"kind": "reset"}
    raise ProtocolError(f"not a command: {command!r}")


_MEASUREMENTS: dict[str, type[PositionFix] | type[FaceSighting] | type[MarkSighting]] = {
    "position": PositionFix,
    "face": FaceSighting,
    "mark": MarkSighting,
}


def _encode_measurement(m: Measurement) -> dict[str, Any]:
    kind = next(k for k, cls in _MEASUREMENTS.items() if isinstance(m, cls))
    return {"kind": kind, **{f: getattr(m, f) for f in m.__dataclass_fields__}}


def _decode_measurement(data: object) -> Measurement:
    if not isinstance(data, dict):
        raise ProtocolError("each measurement must be an object")
    kind = data.get("kind")
    cls = _MEASUREMENTS.get(kind) if isinstance(kind, str) else None
    if cls is None:
        raise ProtocolError(
            f"unknown measurement kind {kind!r}; known: {', '.join(sorted(_MEASUREMENTS))}"
        )
    values = {}
    for name in cls.__dataclass_fields__:
        value = _number(data, name, optional=name == "age_s")
        values[name] = 0.0 if value is None else value
    return cls(**values)


def finite_number(value: object) -> float | None:
    """``value`` as a float when it is a finite JSON number, else None (an integer
    beyond a float's range included)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    try:
        number = float(value)
    except OverflowError:
        return None
    return number if math.isfinite(number) else None


def _number(data: dict[str, Any], key: str, *, optional: bool = False) -> float | None:
    value = data.get(key)
    if value is None and optional:
        return None
    number = finite_number(value)
    if number is None:
        raise ProtocolError(f"'{key}' must be a finite number")
    return number


def decode_command(data: object) -> Command:
    """A command from its JSON form; :class:`ProtocolError` saying what is wrong."""
    if not isinstance(data, dict):
        raise ProtocolError("'command' must be an object")
    kind = data.get("kind")
    if kind == "line":
        d = _number(data, "distance_m")
        assert d is not None
        ref = data.get("reference")
        speed = _number(data, "speed_mps", optional=True)
        if speed is not None and speed <= 0.0:
            raise ProtocolError("'speed_mps' must be a positive number of m/s")
        return Line(d, None if ref is None else _pose(ref, "reference"), speed)
    if kind == "fix":
        items = data.get("measurements")
        if not isinstance(items, list) or not items:
            raise ProtocolError("'measurements' must be a non-empty list")
        if len(items) > 16:
            raise ProtocolError("at most 16 measurements in one fix")
        return Fix(tuple(_decode_measurement(m) for m in items))
    if kind == "turn":
        a = _number(data, "angle_rad")
        assert a is not None
        return Turn(a, _number(data, "radius_m", optional=True))
    if kind == "set_pose":
        return SetPose(_pose(data, "command"))
    simple: dict[str, Command] = {
        "legs_down": LegsDown(),
        "legs_up": LegsUp(),
        "stop": Stop(),
        "estop": EStop(),
        "reset": Reset(),
    }
    if isinstance(kind, str) and kind in simple:
        return simple[kind]
    raise ProtocolError(f"unknown command kind {kind!r}")


@dataclass(frozen=True, slots=True)
class Capabilities:
    """What the vehicle's controller can do: a plan needing more is refused at once."""

    holds_line: bool = False  # it holds a line's planned line (Line.reference)
    fuses: bool = False  # it fuses fixes: landmark checks, a total station

    @staticmethod
    def from_json(data: object) -> Capabilities:
        if not isinstance(data, dict):
            return Capabilities()
        return Capabilities(data.get("holds_line") is True, data.get("fuses") is True)

    def to_json(self) -> dict[str, bool]:
        return {"holds_line": self.holds_line, "fuses": self.fuses}

    @staticmethod
    def of(params: ControllerParams) -> Capabilities:
        """What a controller core with ``params`` can do."""
        improved = params.improved
        return Capabilities(improved.holds_line, improved.fusion is not None)


@dataclass(frozen=True, slots=True)
class VehicleStatus:
    """The vehicle's status as it crosses the link: what the operator side sees."""

    state: State
    x_m: float
    y_m: float
    heading_rad: float
    legs: LegPosition
    left_speed_mps: float = 0.0
    right_speed_mps: float = 0.0
    faults: tuple[Fault, ...] = ()
    time_s: float = 0.0
    truth: Pose | None = None  # the simulator's truth, when the vehicle is simulated
    covariance: PoseCovariance | None = None  # the estimate's uncertainty
    pose_known: bool = True  # False until the pose was set or measured (power-up)
    contact: str | None = None  # simulator only: what the true footprint touched
    fixes_used: int = 0  # external measurements the filter has used so far

    @property
    def pose(self) -> Pose:
        return Pose(self.x_m, self.y_m, self.heading_rad)

    @staticmethod
    def of(
        status: Status, time_s: float, truth: Pose | None = None, contact: str | None = None
    ) -> VehicleStatus:
        """The controller's status at ``time_s`` (and the simulator's truth and contact)."""
        pose = status.pose
        return VehicleStatus(
            state=status.state,
            x_m=pose.x_m,
            y_m=pose.y_m,
            heading_rad=pose.heading_rad,
            legs=status.legs,
            left_speed_mps=status.left_speed_mps,
            right_speed_mps=status.right_speed_mps,
            faults=status.faults,
            time_s=time_s,
            truth=truth,
            covariance=status.covariance,
            pose_known=status.pose_known,
            contact=contact,
            fixes_used=status.fixes_used,
        )

    def to_json(self) -> dict[str, object]:
        """For people and scripts (``vehicle status --json``): headings in degrees."""
        out: dict[str, object] = {
            "state": self.state.value,
            "x_m": self.x_m,
            "y_m": self.y_m,
            "heading_deg": math.degrees(self.heading_rad),
            "legs": self.legs.value,
            "left_speed_mps": self.left_speed_mps,
            "right_speed_mps": self.right_speed_mps,
            "faults": [f.value for f in self.faults],
            "time_s": self.time_s,
            "pose_known": self.pose_known,
        }
        if self.covariance is not None:
            out["uncertainty_m"] = self.covariance.radius95_m
        if self.truth is not None:
            out["truth"] = {
                "x_m": self.truth.x_m,
                "y_m": self.truth.y_m,
                "heading_deg": math.degrees(self.truth.heading_rad),
            }
        if self.contact is not None:
            out["contact"] = self.contact
        return out


def encode_status(status: VehicleStatus, command: Command | None = None) -> dict[str, Any]:
    """A status message's fields (docs/protocol.md); ``decode_status`` reads them back."""
    body: dict[str, Any] = {
        "state": status.state.value,
        "x_m": status.x_m,
        "y_m": status.y_m,
        "heading_rad": status.heading_rad,
        "legs": status.legs.value,
        "left_speed_mps": status.left_speed_mps,
        "right_speed_mps": status.right_speed_mps,
        "faults": [f.value for f in status.faults],
        "command": None if command is None else encode_command(command),
        "time_s": status.time_s,
        "pose_known": status.pose_known,
        "covariance": None if status.covariance is None else list(status.covariance),
        "fixes_used": status.fixes_used,
    }
    if status.truth is not None:
        t = status.truth
        body["truth"] = {"x_m": t.x_m, "y_m": t.y_m, "heading_rad": t.heading_rad}
    if status.contact is not None:
        body["contact"] = status.contact
    return body


def decode_status(message: dict[str, Any]) -> VehicleStatus:
    """A status message read back; :class:`ProtocolError` saying what is wrong."""
    try:
        state = State(message.get("state"))
        legs = LegPosition(message.get("legs"))
        faults = tuple(Fault(f) for f in message.get("faults") or ())
    except (ValueError, TypeError) as exc:
        raise ProtocolError(f"not a status: {exc}") from None
    x, y, h, t = (_number(message, k) for k in ("x_m", "y_m", "heading_rad", "time_s"))
    left, right = (_number(message, k) for k in ("left_speed_mps", "right_speed_mps"))
    assert x is not None and y is not None and h is not None and t is not None
    assert left is not None and right is not None
    truth = message.get("truth")
    contact = message.get("contact")
    if contact is not None and not isinstance(contact, str):
        raise ProtocolError("'contact' must be the name of what the vehicle touched")
    fixes_used = message.get("fixes_used", 0)  # older servers do not send it
    if isinstance(fixes_used, bool) or not isinstance(fixes_used, int) or fixes_used < 0:
        raise ProtocolError("'fixes_used' must be a count of measurements (0 or more)")
    return VehicleStatus(
        covariance=_covariance(message.get("covariance")),
        pose_known=message.get("pose_known") is not False,
        state=state,
        x_m=x,
        y_m=y,
        heading_rad=h,
        legs=legs,
        left_speed_mps=left,
        right_speed_mps=right,
        faults=faults,
        time_s=t,
        truth=None if truth is None else _pose(truth, "truth"),
        contact=contact,
        fixes_used=fixes_used,
    )


def _covariance(data: object) -> PoseCovariance | None:
    if data is None:
        return None
    if not isinstance(data, list) or len(data) != 4:
        raise ProtocolError("'covariance' must be [xx_m2, xy_m2, yy_m2, heading_rad2]")
    values = [_number({"covariance": v}, "covariance") for v in data]
    return PoseCovariance(*(float(v) for v in values if v is not None))


def _pose(data: object, what: str) -> Pose:
    if not isinstance(data, dict):
        raise ProtocolError(f"'{what}' must be an object with x_m, y_m, heading_rad")
    x, y, h = (_number(data, k) for k in ("x_m", "y_m", "heading_rad"))
    assert x is not None and y is not None and h is not None
    return Pose(x, y, h)
