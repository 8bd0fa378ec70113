"""Writing a planned route back into the operator's plan file.

Everything but the route is kept as the operator wrote it, comments included: the
top-level ``route:`` (or ``stations:``) block is replaced by the new route, in
the plan format's own style, one item per line.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

from mission.plan.model import StationItem

__all__ = ["RouteLine", "RouteStation", "RouteTurn", "render_route", "splice_route"]

_PLAIN = re.compile(r"^[A-Za-z_][A-Za-z0-9_.\-/]*$")
_YAML_WORDS = {"yes", "no", "true", "false", "null", "on", "off", "y", "n", "~"}
_TOP_KEY = re.compile(r"^[A-Za-z_\"'][^:#]*:")


@dataclass(frozen=True, slots=True)
class RouteLine:
    distance_m: float


@dataclass(frozen=True, slots=True)
class RouteTurn:
    direction: int
    radius_m: float | None  # None: the vehicle's own radius


@dataclass(frozen=True, slots=True)
class RouteStation:
    station: StationItem
    x_m: float
    y_m: float
    heading_rad: float
    checks: tuple[tuple[str, ...], ...] = ()  # landmark checks right before the station


RouteEntry = RouteLine | RouteTurn | RouteStation


def _text(value: str) -> str:
    if _PLAIN.match(value) and value.lower() not in _YAML_WORDS:
        return value
    return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _number(value: float, places: int = 4) -> str:
    text = f"{value:.{places}f}".rstrip("0").rstrip(".")
    return "0" if text in ("", "-0") else text


def render_route(entries: list[RouteEntry], comment: str = "") -> str:
    """The ``route:`` block."""
    lines = [f"# {line}" for line in comment.splitlines()]
    lines.append("route:")
    for e in entries:
        match e:
            case RouteLine(distance_m=d):
                lines.append(f"  - line: {_number(d)}")
            case RouteTurn(direction=direction, radius_m=radius):
                side = "left" if direction > 0 else "right"
                if radius is None:
                    lines.append(f"  - turn: {side}")
                else:
                    lines.append(f"  - turn: {{direction: {side}, radius: {_number(radius)}}}")
            case RouteStation(station=s, x_m=x, y_m=y, heading_rad=h, checks=checks):
                for ids in checks:
                    names = ", ".join(_text(i) for i in ids)
                    lines.append(f"  - check: {{landmarks: [{names}]}}")
                at = s.at if s.at is not None else (x, y)
                heading = round(math.degrees(h) / 90.0) * 90 % 360
                parts = [
                    f"id: {_text(s.id)}",
                    f"at: [{_number(at[0])}, {_number(at[1])}]",
                    f"heading: {heading}",
                ]
                if s.work:
                    parts.append(f"work: {_text(s.work)}")
                if s.duration_s:
                    parts.append(f"duration: {_number(s.duration_s, 3)}")
                lines.append(f"  - station: {{{', '.join(parts)}}}")
    return "\n".join(lines) + "\n"


def splice_route(source: str, block: str, key: str) -> str:
    """``source`` with its top-level ``key:`` block (``route`` or ``stations``) replaced.

    The block runs from the key's line to the next top-level key; comments in
    column 1 just before that key stay with it.
    """
    lines = source.splitlines(keepends=True)
    begin = next(
        (i for i, line in enumerate(lines) if re.match(rf"^{key}\s*:", line)),
        None,
    )
    if begin is None:
        raise ValueError(f"the plan has no top-level '{key}:' to replace")
    end = len(lines)
    for i in range(begin + 1, len(lines)):
        if _TOP_KEY.match(lines[i]) or lines[i].startswith(("---", "...")):
            end = i
            break
    # Column-1 comments right before the next key belong to it.
    while end > begin + 1 and lines[end - 1].startswith("#"):
        end -= 1
    head = "".join(lines[:begin])
    if head and not head.endswith("\n"):
        head += "\n"
    tail = "".join(lines[end:])
    return head + block + tail
