"""The vehicle link's messages: movement commands and status as JSON (docs/protocol.md)."""

from __future__ import annotations

import json
import math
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
from vehicle.fusion import FaceSighting, MarkSighting, Measurement, PositionFix
from vehicle.pose import Pose
from vehicle.status import Status

__all__ = [
    "MAX_LINE_BYTES",
    "PROTOCOL_VERSION",
    "ProtocolError",
    "decode_command",
    "encode_command",
    "encode_line",
    "encode_status",
]

PROTOCOL_VERSION = 1
MAX_LINE_BYTES = 4096


class ProtocolError(Exception):
    """A message that does not follow the protocol; the text says what is wrong."""


def encode_line(message: dict[str, Any]) -> bytes:
    """One message as it goes on the wire: compact JSON and a newline."""
    return (json.dumps(message, separators=(",", ":")) + "\n").encode()


def encode_command(command: Command) -> dict[str, Any]:
    match command:
        case Line(distance_m=d, reference=None):
            return {"kind": "line", "distance_m": d}
        case Line(distance_m=d, reference=ref):
            assert ref is not None
            return {
                "kind": "line",
                "distance_m": d,
                "reference": {"x_m": ref.x_m, "y_m": ref.y_m, "heading_rad": ref.heading_rad},
            }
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


def _number(data: dict[str, Any], key: str, *, optional: bool = False) -> float | None:
    value = data.get(key)
    if value is None and optional:
        return None
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ProtocolError(f"'{key}' must be a finite number")
    return float(value)


def decode_command(data: object) -> Command:
    """A command from its JSON form; :class:`ProtocolError` saying what is wrong."""
    if not isinstance(data, dict):
        raise ProtocolError("'command' must be an object")
    kind = data.get("kind")
    if kind == "line":
        d = _number(data, "distance_m")
        assert d is not None
        ref = data.get("reference")
        if ref is None:
            return Line(d)
        if not isinstance(ref, dict):
            raise ProtocolError("'reference' must be an object with x_m, y_m, heading_rad")
        x, y, h = (_number(ref, k) for k in ("x_m", "y_m", "heading_rad"))
        assert x is not None and y is not None and h is not None
        return Line(d, Pose(x, y, h))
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
        x, y, h = (_number(data, k) for k in ("x_m", "y_m", "heading_rad"))
        assert x is not None and y is not None and h is not None
        return SetPose(Pose(x, y, h))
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


def encode_status(status: Status, time_s: float) -> dict[str, Any]:
    return {
        "state": status.state.value,
        "x_m": status.pose.x_m,
        "y_m": status.pose.y_m,
        "heading_rad": status.pose.heading_rad,
        "legs": status.legs.value,
        "left_speed_mps": status.left_speed_mps,
        "right_speed_mps": status.right_speed_mps,
        "faults": [f.value for f in status.faults],
        "command": None if status.command is None else encode_command(status.command),
        "time_s": time_s,
    }
