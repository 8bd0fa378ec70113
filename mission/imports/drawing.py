"""A site file from the building's drawing (DXF, through ezdxf): docs/import.md.

The layers the engineer names map onto the plan format: a closed polyline on the
boundary layer is the boundary; lines and open polylines on the wall layer are wall
centre lines, closed outlines there are obstacles (walls drawn by their faces);
closed polylines, circles and block inserts (columns) on the obstacle layers are
obstacles; inserts of the station block on the station layer are stations (``ID``,
``WORK`` and ``DURATION`` attributes, the insert point ``at``, the rotation the
heading); an insert of the start block is the start. Coordinates are scaled from
the drawing's units (its header, or ``--units``) to metres.

Every generated name and line carries the drawing's entity handle (``#2A4``), so a
``validate`` finding points back into the drawing; the file begins with the drawing's
name and SHA-256. Nothing is written from a drawing with an error: a missing or empty
layer (with the layers the drawing has), an open boundary, no start, unknown units,
a file ezdxf cannot read even with its recovery.
"""

from __future__ import annotations

import csv
import hashlib
import json
import math
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import shapely
from ezdxf import recover, units
from ezdxf.document import Drawing
from ezdxf.entities.dxfentity import DXFEntity
from ezdxf.lldxf.const import DXFStructureError

from mission.common.units import DRAWING_UNITS
from vehicle.errors import ExitCode, TrackpilotError

__all__ = ["DrawingError", "ImportOptions", "ImportResult", "import_drawing"]


CLOSED_GAP = 1e-6  # a polyline whose ends meet this closely (in drawing units) is closed
HEADING_SLOP_DEG = 0.5  # a station's rotation this near a multiple of 90° is taken as it


class DrawingError(TrackpilotError):
    """The drawing cannot be imported; the message says what to change."""

    exit_code = ExitCode.FAILED


@dataclass(frozen=True)
class ImportOptions:
    """Which layers and blocks mean what (the command's options)."""

    boundary: str
    stations: str | None = None
    walls: str | None = None
    obstacles: tuple[str, ...] = ()
    station_block: str = "STATION"
    start_block: str = "START"
    units: str | None = None  # overrides the drawing's header
    name: str | None = None
    points: Path | None = None  # the surveyor's CSV: name,x,y,z,description (metres)


@dataclass
class ImportResult:
    """The site file's text and what went into it."""

    text: str
    units: str
    counts: dict[str, int]  # entities on each mapped layer
    walls: int = 0
    obstacles: int = 0
    stations: int = 0
    ignored: Counter[str] = field(default_factory=Counter)


def _handle(entity: DXFEntity) -> str:
    return f"#{entity.dxf.handle}"


def _num(value: float) -> str:
    text = f"{round(value, 4):.4f}".rstrip("0").rstrip(".")
    return "0" if text in ("-0", "") else text


def _points(points: Iterable[tuple[float, float]]) -> str:
    return "[" + ", ".join(f"[{_num(x)}, {_num(y)}]" for x, y in points) + "]"


def _read(path: Path) -> tuple[Drawing, int]:
    try:
        doc, auditor = recover.readfile(path)
    except OSError as exc:
        raise DrawingError(f"{path}: cannot be read: {exc.strerror or exc}") from None
    except DXFStructureError as exc:
        raise DrawingError(
            f"{path}: not a DXF drawing ezdxf can read, even with its recovery ({exc})"
        ) from None
    return doc, len(auditor.errors)


def _scale(doc: Drawing, given: str | None, path: Path) -> tuple[float, str]:
    """Metres per drawing unit, and the unit's name."""
    if given is not None:
        if given not in DRAWING_UNITS:
            raise DrawingError(f"--units must be one of {', '.join(DRAWING_UNITS)}, not {given!r}")
        return DRAWING_UNITS[given].metres, given
    code = int(doc.header.get("$INSUNITS", 0) or 0)
    known = {u.insunits: u for u in DRAWING_UNITS.values()}
    if code not in known:
        said = "unitless (0)" if code == 0 else f"{units.unit_name(code)} ({code})"
        raise DrawingError(
            f"{path}: the drawing's units are {said}, which a site plan cannot take as "
            "they are: give --units mm or --units m"
        )
    return known[code].metres, known[code].name


class _Drawing:
    """The model space, by layer (DXF layer names are not case-sensitive)."""

    def __init__(self, doc: Drawing, path: Path) -> None:
        self.path = path
        self.by_layer: dict[str, list[DXFEntity]] = {}
        for e in doc.modelspace():
            self.by_layer.setdefault(e.dxf.layer.lower(), []).append(e)
        self.layers = sorted({layer.dxf.name for layer in doc.layers} | set(self._named()))

    def _named(self) -> Iterable[str]:
        for entities in self.by_layer.values():
            yield entities[0].dxf.layer

    def entities(self, layer: str) -> list[DXFEntity]:
        found = self.by_layer.get(layer.lower())
        if found is None:
            counts = ", ".join(
                f"{name} ({len(self.by_layer.get(name.lower(), []))})" for name in self.layers
            )
            raise DrawingError(
                f"{self.path}: no layer {layer!r}; the drawing's layers (entities): "
                f"{counts or 'none'}"
            )
        return found


def _outline(e: DXFEntity, scale: float) -> tuple[list[tuple[float, float]], bool] | None:
    """A polyline's points in metres and whether it is closed; None for other types."""
    kind = e.dxftype()
    if kind == "LWPOLYLINE":
        pts = [(float(x), float(y)) for x, y in e.get_points("xy")]  # type: ignore[attr-defined]
        closed = bool(e.closed)  # type: ignore[attr-defined]
    elif kind == "POLYLINE" and e.is_2d_polyline:  # type: ignore[attr-defined]
        pts = [(float(v.x), float(v.y)) for v in e.points()]  # type: ignore[attr-defined]
        closed = bool(e.is_closed)  # type: ignore[attr-defined]
    else:
        return None
    if len(pts) > 2 and math.dist(pts[0], pts[-1]) <= CLOSED_GAP:
        pts, closed = pts[:-1], True
    return [(x * scale, y * scale) for x, y in pts], closed


def _circle(e: DXFEntity, scale: float) -> list[tuple[float, float]]:
    cx, cy, r = float(e.dxf.center.x), float(e.dxf.center.y), float(e.dxf.radius)
    return [
        (
            (cx + r * math.cos(2 * math.pi * k / 16)) * scale,
            (cy + r * math.sin(2 * math.pi * k / 16)) * scale,
        )
        for k in range(16)
    ]


def _block_outline(e: DXFEntity, scale: float) -> list[tuple[float, float]] | None:
    """An insert's footprint: the convex hull of its geometry, placed (a column)."""
    points: list[tuple[float, float]] = []
    for part in e.virtual_entities():  # type: ignore[attr-defined]
        outline = _outline(part, scale)
        if outline is not None:
            points += outline[0]
        elif part.dxftype() == "LINE":
            points += [(p.x * scale, p.y * scale) for p in (part.dxf.start, part.dxf.end)]
        elif part.dxftype() == "CIRCLE":
            points += _circle(part, scale)
    if len(points) < 3:
        return None
    hull = shapely.MultiPoint(points).convex_hull
    if not isinstance(hull, shapely.Polygon) or hull.area <= 0.0:
        return None
    return [(float(x), float(y)) for x, y in list(hull.exterior.coords)[:-1]]


def _heading(e: DXFEntity, what: str) -> int:
    rotation = float(e.dxf.get("rotation", 0.0)) % 360.0
    nearest = round(rotation / 90.0) * 90 % 360
    if abs((rotation - nearest + 180) % 360 - 180) > HEADING_SLOP_DEG:
        raise DrawingError(
            f"{what} is rotated {rotation:g}°: the vehicle arrives at stations and starts "
            "on multiples of 90°; rotate the block to one"
        )
    return int(nearest if nearest <= 180 else nearest - 360)


def _attribs(e: DXFEntity) -> dict[str, str]:
    return {a.dxf.tag.upper(): str(a.dxf.text) for a in e.attribs}  # type: ignore[attr-defined]


@dataclass
class _Site:
    boundary: list[str] = field(default_factory=list)
    walls: list[str] = field(default_factory=list)
    obstacles: list[str] = field(default_factory=list)
    stations: list[str] = field(default_factory=list)
    start: str = ""
    landmarks: list[str] = field(default_factory=list)
    ignored: Counter[str] = field(default_factory=Counter)


def _boundary(d: _Drawing, layer: str, scale: float, site: _Site) -> None:
    closed, open_ = [], []
    for e in d.entities(layer):
        outline = _outline(e, scale)
        if outline is None:
            site.ignored[f"{e.dxftype()} on {layer}"] += 1
        elif outline[1]:
            closed.append((e, outline[0]))
        else:
            open_.append((e, outline[0]))
    if not closed:
        if open_:
            e, pts = open_[0]
            gap = math.dist(pts[0], pts[-1]) * 1000
            raise DrawingError(
                f"{d.path}: the boundary on layer {layer!r} ({_handle(e)}) is open, its ends "
                f"{gap:.0f} mm apart: close the polyline"
            )
        raise DrawingError(
            f"{d.path}: layer {layer!r} has no closed polyline for the boundary "
            f"({len(d.entities(layer))} entities of other kinds)"
        )
    if len(closed) > 1:
        handles = ", ".join(_handle(e) for e, _ in closed)
        raise DrawingError(
            f"{d.path}: layer {layer!r} has {len(closed)} closed polylines ({handles}); the "
            "site has one boundary: move the others to another layer"
        )
    e, pts = closed[0]
    site.boundary = [f"  boundary: {_points(pts)}   # {_handle(e)}"]


def _walls(d: _Drawing, layer: str, scale: float, site: _Site) -> None:
    for e in d.entities(layer):
        outline = _outline(e, scale)
        if e.dxftype() == "LINE":
            pts = [(p.x * scale, p.y * scale) for p in (e.dxf.start, e.dxf.end)]
            site.walls.append(f"    - {_points(pts)}   # {_handle(e)}")
        elif outline is not None and not outline[1]:
            site.walls.append(f"    - {_points(outline[0])}   # {_handle(e)}")
        elif outline is not None:
            name = json.dumps(f"{layer} outline {_handle(e)}")
            site.obstacles.append(f"    - {{name: {name}, polygon: {_points(outline[0])}}}")
        else:
            site.ignored[f"{e.dxftype()} on {layer}"] += 1


def _obstacles(d: _Drawing, layer: str, scale: float, site: _Site) -> None:
    for e in d.entities(layer):
        kind = e.dxftype()
        outline = _outline(e, scale)
        pts: list[tuple[float, float]] | None = None
        label = layer
        if outline is not None and outline[1]:
            pts = outline[0]
        elif kind == "CIRCLE":
            pts = _circle(e, scale)
        elif kind == "INSERT":
            pts, label = _block_outline(e, scale), e.dxf.name
        if pts is None:
            site.ignored[f"{kind} on {layer}"] += 1
            continue
        name = json.dumps(f"{label} {_handle(e)}")
        site.obstacles.append(f"    - {{name: {name}, polygon: {_points(pts)}}}")


def _stations(d: _Drawing, opts: ImportOptions, scale: float, site: _Site) -> None:
    seen: dict[str, str] = {}
    assert opts.stations is not None
    for e in d.entities(opts.stations):
        if e.dxftype() != "INSERT" or e.dxf.name.lower() != opts.station_block.lower():
            site.ignored[f"{e.dxftype()} on {opts.stations}"] += 1
            continue
        what = f"station block {_handle(e)} on layer {opts.stations!r}"
        tags = _attribs(e)
        sid = tags.get("ID", "").strip()
        if not sid:
            raise DrawingError(f"{d.path}: {what} has no ID attribute: give it one")
        if sid in seen:
            raise DrawingError(
                f"{d.path}: station {sid!r} twice ({seen[sid]} and {_handle(e)}): give each "
                "station its own ID"
            )
        seen[sid] = _handle(e)
        x, y = e.dxf.insert.x * scale, e.dxf.insert.y * scale
        parts = [
            f"id: {json.dumps(sid)}",
            f"at: [{_num(x)}, {_num(y)}]",
            f"heading: {_heading(e, f'station {sid!r} ({_handle(e)})')}",
        ]
        if tags.get("WORK", "").strip():
            parts.append(f"work: {json.dumps(tags['WORK'].strip())}")
        if tags.get("DURATION", "").strip():
            try:
                duration = float(tags["DURATION"])
            except ValueError:
                raise DrawingError(
                    f"{d.path}: station {sid!r} ({_handle(e)}) has DURATION "
                    f"{tags['DURATION']!r}: give seconds, a number"
                ) from None
            parts.append(f"duration: {_num(duration)}")
        site.stations.append(f"  - {{{', '.join(parts)}}}   # {_handle(e)}")
    if not seen:
        raise DrawingError(
            f"{d.path}: layer {opts.stations!r} has no insert of the station block "
            f"{opts.station_block!r}: name the block with --station-block"
        )


def _points_file(path: Path, site: _Site) -> None:
    """The surveyor's points, ``name,x,y,z,description`` in metres: a row described
    ``control ...`` is a control point (a mark the robot can sight: a landmark), any
    other a station, its description the work. A header row is skipped."""
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise DrawingError(f"{path}: cannot be read: {exc}") from None
    known = {line.split("id: ")[1].split(",")[0] for line in site.stations}
    rows = list(csv.reader(text.splitlines()))
    for n, row in enumerate(rows, start=1):
        if not row or not "".join(row).strip() or row[0].lstrip().startswith("#"):
            continue
        if n == 1 and row[0].strip().lower() == "name":
            continue
        if len(row) < 3:
            raise DrawingError(
                f"{path}:{n}: {len(row)} fields; a point is name,x,y[,z,description]"
            )
        name, description = row[0].strip(), (row[4].strip() if len(row) > 4 else "")
        try:
            x, y = float(row[1]), float(row[2])
        except ValueError:
            raise DrawingError(
                f"{path}:{n}: x and y must be numbers (metres), not {row[1:3]}"
            ) from None
        if not name or not (math.isfinite(x) and math.isfinite(y)):
            raise DrawingError(f"{path}:{n}: a point needs a name and finite x, y")
        where = f"# {path.name}:{n}"
        if description.lower().startswith("control"):
            site.landmarks.append(
                f"    - {{id: {json.dumps(name)}, mark: [{_num(x)}, {_num(y)}]}}   {where}"
            )
            continue
        if json.dumps(name) in known:
            raise DrawingError(f"{path}:{n}: station {name!r} is in the drawing too: give it once")
        known.add(json.dumps(name))
        work = f", work: {json.dumps(description)}" if description else ""
        site.stations.append(
            f"  - {{id: {json.dumps(name)}, at: [{_num(x)}, {_num(y)}]{work}}}   {where}"
        )
    if not site.stations:
        raise DrawingError(f"{path}: no station in the points (every row is a control point)")


def _start(d: _Drawing, block: str, scale: float, site: _Site) -> None:
    starts = [
        e
        for entities in d.by_layer.values()
        for e in entities
        if e.dxftype() == "INSERT" and e.dxf.name.lower() == block.lower()
    ]
    if len(starts) != 1:
        raise DrawingError(
            f"{d.path}: the drawing has {len(starts)} inserts of the start block {block!r}; "
            "a site needs one where the vehicle starts (name the block with --start-block)"
        )
    e = starts[0]
    heading = _heading(e, f"the start block ({_handle(e)})")
    x, y = e.dxf.insert.x * scale, e.dxf.insert.y * scale
    site.start = f"start: {{x: {_num(x)}, y: {_num(y)}, heading: {heading}}}   # {_handle(e)}"


def import_drawing(path: Path, opts: ImportOptions) -> ImportResult:
    """The site file for ``path``; DrawingError saying what to change."""
    if opts.stations is None and opts.points is None:
        raise DrawingError("give the stations: --stations LAYER, or --points CSV, or both")
    doc, repaired = _read(path)
    d = _Drawing(doc, path)
    # What the drawing holds comes first: a damaged file recovered empty is said so,
    # not taken for a drawing without units.
    damaged = f" (ezdxf repaired {repaired} flaws in the file: is it damaged?)" if repaired else ""
    if not d.by_layer:
        raise DrawingError(f"{path}: the drawing has no entities at all{damaged}")
    mapped = [opts.boundary, *(x for x in (opts.stations, opts.walls) if x), *opts.obstacles]
    counts = {layer: len(d.entities(layer)) for layer in mapped}
    empty = [layer for layer, n in counts.items() if n == 0]
    if empty:
        raise DrawingError(f"{path}: layer {empty[0]!r} has no entities{damaged}")
    scale, unit = _scale(doc, opts.units, path)
    site = _Site()
    _boundary(d, opts.boundary, scale, site)
    if opts.walls:
        _walls(d, opts.walls, scale, site)
    for layer in opts.obstacles:
        _obstacles(d, layer, scale, site)
    if opts.stations is not None:
        _stations(d, opts, scale, site)
    if opts.points is not None:
        _points_file(opts.points, site)
    _start(d, opts.start_block, scale, site)
    text = _render(path, opts, unit, site)
    return ImportResult(
        text,
        unit,
        counts,
        walls=len(site.walls),
        obstacles=len(site.obstacles),
        stations=len(site.stations),
        ignored=site.ignored,
    )


def _render(path: Path, opts: ImportOptions, unit: str, site: _Site) -> str:
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    lines = [
        f"# Imported from {path.name} (sha256 {digest}) by trackpilot plan import,",
        f"# drawing units {unit}. Each '#HANDLE' is the drawing's entity the line came from.",
        "# Route it: trackpilot plan route THIS.yaml -o PLAN.yaml",
        "plan: 1",
        f"name: {json.dumps(opts.name or path.stem)}",
        # The drawing as data: the as-built goes back into it in its own units.
        "drawing:",
        f"  file: {json.dumps(path.name)}",
        f"  sha256: {digest}",
        f"  units: {unit}",
        "site:",
        *site.boundary,
    ]
    if site.walls:
        lines += ["  walls:", *site.walls]
    if site.obstacles:
        lines += ["  obstacles:", *site.obstacles]
    if site.landmarks:
        lines += ["  landmarks:", *site.landmarks]
    lines += [site.start, "stations:", *site.stations]
    return "\n".join(lines) + "\n"
