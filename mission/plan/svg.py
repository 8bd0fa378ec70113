"""Draw a checked plan as SVG: the site, the swept route, the stations and any violations.

North (+y of the site) is up; a scale bar and a north arrow are drawn; every
obstacle and station is labelled. Plain SVG text, no dependencies.
"""

from __future__ import annotations

import math
from html import escape

import shapely

from mission.plan.check import CheckResult, ThingKind
from mission.plan.landmarks import face_foot
from mission.plan.model import CheckItem, Plan, StationItem

__all__ = ["render_svg"]

WIDTH_PX = 1100
MARGIN_PX = 60
LEGEND_PX = 70


def _nice_length(max_m: float) -> float:
    """A round scale-bar length no longer than ``max_m``."""
    exponent = math.floor(math.log10(max_m))
    for mult in (5, 2, 1):
        length = mult * 10**exponent
        if length <= max_m:
            return float(length)
    return float(10 ** (exponent - 1))


class _Canvas:
    def __init__(self, bounds: tuple[float, float, float, float]) -> None:
        x0, y0, x1, y1 = bounds
        span_x, span_y = max(x1 - x0, 1e-6), max(y1 - y0, 1e-6)
        self.scale = (WIDTH_PX - 2 * MARGIN_PX) / span_x
        self.x0, self.y1 = x0, y1
        self.height = int(span_y * self.scale + 2 * MARGIN_PX + LEGEND_PX)
        self.parts: list[str] = []

    def xy(self, x: float, y: float) -> tuple[float, float]:
        # North up: SVG's y grows downwards.
        return (MARGIN_PX + (x - self.x0) * self.scale, MARGIN_PX + (self.y1 - y) * self.scale)

    def path(self, geometry: shapely.Geometry) -> str:
        out = []
        for poly in getattr(geometry, "geoms", [geometry]):
            if poly.is_empty:
                continue
            if isinstance(poly, shapely.Polygon):
                rings = [poly.exterior, *poly.interiors]
                for ring in rings:
                    pts = [self.xy(x, y) for x, y in ring.coords]
                    out.append("M" + " L".join(f"{a:.1f},{b:.1f}" for a, b in pts) + " Z")
            elif isinstance(poly, shapely.LineString):
                pts = [self.xy(x, y) for x, y in poly.coords]
                out.append("M" + " L".join(f"{a:.1f},{b:.1f}" for a, b in pts))
        return " ".join(out)

    def add(self, element: str) -> None:
        self.parts.append(element)

    def text(
        self,
        x: float,
        y: float,
        text: str,
        *,
        size: int = 13,
        anchor: str = "start",
        weight: str = "normal",
        fill: str = "#222",
    ) -> None:
        self.add(
            f'<text x="{x:.1f}" y="{y:.1f}" font-size="{size}" text-anchor="{anchor}" '
            f'font-weight="{weight}" fill="{fill}" font-family="sans-serif" '
            f'paint-order="stroke" stroke="white" stroke-width="3">{escape(text)}</text>'
        )


Ellipse = tuple[float, float, float, float, float]  # centre x, y; a, b (m); angle (°)


def render_svg(
    plan: Plan,
    result: CheckResult,
    *,
    title: str | None = None,
    ellipses: dict[str, Ellipse] | None = None,
    colours: dict[str, str] | None = None,
) -> str:
    """The SVG document for ``plan`` as checked in ``result``; ``ellipses`` (by station)
    are the predicted 95 % error ellipses, drawn to scale about each station;
    ``colours`` (by station) override the stations' colours (an as-built's verdicts)."""
    site = shapely.Polygon(plan.site.boundary)
    swept_parts = [h for g in result.items for h in g.hulls]
    everything = shapely.union_all([site, *swept_parts])
    c = _Canvas(everything.bounds)
    w, h = WIDTH_PX, c.height
    _draw_background(c, site)
    _draw_route(c, result, swept_parts)
    _draw_zones(c, plan)
    _draw_things(c, result)
    _draw_violations(c, plan, result)
    _draw_landmarks(c, plan)
    _draw_checks(c, plan, result)
    _draw_start(c, plan)
    _draw_stations(c, plan, result, ellipses, colours or {})
    bar_end_x, bar_y = _draw_north_and_scale(c, everything)
    _draw_title(c, plan, result, title)
    _draw_legend(c, plan, bar_end_x + 60, bar_y)
    body = "\n".join(c.parts)
    return (
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" '
        f'viewBox="0 0 {w} {h}">\n<title>{escape(plan.name)}</title>\n{body}\n</svg>\n'
    )


def _draw_background(c: _Canvas, site: shapely.Polygon) -> None:
    """The hatch and arrow definitions, the page, and the free floor."""
    c.add(
        '<defs><pattern id="hatch" width="8" height="8" patternUnits="userSpaceOnUse" '
        'patternTransform="rotate(45)"><line x1="0" y1="0" x2="0" y2="8" stroke="#8a6d3b" '
        'stroke-width="3"/></pattern>'
        '<marker id="arrow" viewBox="0 0 10 10" refX="5" refY="5" markerWidth="5" '
        'markerHeight="5" orient="auto-start-reverse"><path d="M0,0 L10,5 L0,10 z" '
        'fill="#1f5fa8"/></marker></defs>'
    )
    c.add(f'<rect x="0" y="0" width="{WIDTH_PX}" height="{c.height}" fill="#f4f4f1"/>')
    # The free floor.
    c.add(f'<path d="{c.path(site)}" fill="white" stroke="#333" stroke-width="3"/>')


def _draw_route(c: _Canvas, result: CheckResult, swept_parts: list[shapely.Geometry]) -> None:
    # The swept footprint, then the centre path with direction arrows.
    swept = shapely.union_all(swept_parts) if swept_parts else None
    if swept is not None:
        c.add(
            f'<path d="{c.path(swept)}" fill="#9cc3e6" fill-opacity="0.45" stroke="#5b8fc7" '
            'stroke-width="1"/>'
        )
    for g in result.items:
        if len(g.path) >= 2:
            path_pts = " ".join("{:.1f},{:.1f}".format(*c.xy(x, y)) for x, y in g.path)
            c.add(
                f'<polyline points="{path_pts}" fill="none" stroke="#1f5fa8" stroke-width="2" '
                'marker-end="url(#arrow)"/>'
            )


ZONE_STYLE = {  # fill, stroke: keep-out red, slow amber, no-legs blue
    "keep-out": ("#e0301e", "#b0180c"),
    "slow": ("#e0a800", "#9a7400"),
    "no-legs": ("#2f6fd0", "#1d4f9a"),
}


def _draw_zones(c: _Canvas, plan: Plan) -> None:
    # Zones: translucent, dashed, labelled with their kind (and a slow zone's speed).
    for zone in plan.site.zones:
        if len(set(zone.polygon)) < 3:
            continue
        polygon = shapely.Polygon(zone.polygon)
        fill, stroke = ZONE_STYLE.get(zone.kind, ("#888", "#555"))
        c.add(
            f'<path d="{c.path(polygon)}" fill="{fill}" fill-opacity="0.18" stroke="{stroke}" '
            'stroke-width="1.5" stroke-dasharray="6 4"/>'
        )
        speed = f" {zone.speed_mps:g} m/s" if zone.speed_mps is not None else ""
        px, py = c.xy(polygon.centroid.x, polygon.centroid.y)
        c.text(
            px, py + 4, f"{zone.name} ({zone.kind}{speed})", size=11, anchor="middle", fill=stroke
        )


def _draw_things(c: _Canvas, result: CheckResult) -> None:
    # Walls and obstacles (keep-out zones are drawn as zones).
    for thing in result.things:
        if thing.kind is ThingKind.KEEP_OUT:
            continue
        is_wall = thing.kind is ThingKind.WALL
        fill = "#555" if is_wall else "url(#hatch)"
        c.add(
            f'<path d="{c.path(thing.geometry)}" fill="{fill}" stroke="#333" stroke-width="1.5"/>'
        )
        if not is_wall:
            cx = thing.geometry.centroid.x
            px, top = c.xy(cx, thing.geometry.bounds[3])
            label_y = top - 6
            if label_y < MARGIN_PX + 14:  # no room above at the top edge: label below
                label_y = c.xy(cx, thing.geometry.bounds[1])[1] + 15
            c.text(
                px,
                label_y,
                thing.name.removeprefix("obstacle ").strip("'"),
                size=12,
                anchor="middle",
                fill="#6b4f1d",
            )


def _draw_violations(c: _Canvas, plan: Plan, result: CheckResult) -> None:
    # Violations in red, on top.
    if result.violating_hulls:
        bad = shapely.union_all(result.violating_hulls)
        c.add(
            f'<path d="{c.path(bad)}" fill="#e0301e" fill-opacity="0.35" stroke="#b0180c" '
            'stroke-width="2"/>'
        )
        for thing in result.things:
            if shapely.intersects(thing.geometry, shapely.buffer(bad, plan.vehicle.clearance_m)):
                c.add(
                    f'<path d="{c.path(thing.geometry)}" fill="none" stroke="#e0301e" '
                    'stroke-width="3"/>'
                )


def _draw_landmarks(c: _Canvas, plan: Plan) -> None:
    # Landmarks (purple: faces as bars, marks as crosses) and the checks that sight them.
    for lm in plan.site.landmarks:
        ends = [c.xy(x, y) for x, y in lm.points]
        if lm.kind == "face":
            (ax, ay), (fx, fy) = ends
            c.add(
                f'<line x1="{ax:.1f}" y1="{ay:.1f}" x2="{fx:.1f}" y2="{fy:.1f}" '
                'stroke="#7b3fa0" stroke-width="5" stroke-linecap="round"/>'
            )
            mx, my = (ax + fx) / 2, (ay + fy) / 2
        else:
            mx, my = ends[0]
            c.add(
                f'<path d="M{mx - 6:.1f},{my - 6:.1f} L{mx + 6:.1f},{my + 6:.1f} '
                f'M{mx - 6:.1f},{my + 6:.1f} L{mx + 6:.1f},{my - 6:.1f}" stroke="#7b3fa0" '
                'stroke-width="3"/>'
            )
        c.text(mx + 8, my - 8, lm.id, size=11, anchor="start", fill="#7b3fa0")


def _draw_checks(c: _Canvas, plan: Plan, result: CheckResult) -> None:
    """Each check's sight lines to its landmarks, and its mark."""
    for g in result.items:
        if isinstance(g.item, CheckItem):
            px, py = c.xy(g.after.x_m, g.after.y_m)
            for landmark_id in g.item.landmarks:
                sighted = plan.site.landmark(landmark_id)
                if sighted is None:
                    continue
                if sighted.kind == "face":
                    tx, ty, _ = face_foot(sighted, g.after.x_m, g.after.y_m)
                else:
                    tx, ty = sighted.points[0]
                qx, qy = c.xy(tx, ty)
                c.add(
                    f'<line x1="{px:.1f}" y1="{py:.1f}" x2="{qx:.1f}" y2="{qy:.1f}" '
                    'stroke="#7b3fa0" stroke-width="1.2" stroke-dasharray="4 3"/>'
                )
            # The check's mark beside the point (a station often stands on it).
            c.add(
                f'<rect x="{px + 6:.1f}" y="{py + 6:.1f}" width="8" height="8" '
                f'transform="rotate(45 {px + 10:.1f} {py + 10:.1f})" fill="#7b3fa0" '
                'stroke="#222"/>'
            )


def _draw_start(c: _Canvas, plan: Plan) -> None:
    # Start and stations.
    sx, sy = c.xy(plan.start.pose.x_m, plan.start.pose.y_m)
    hd = plan.start.pose.heading_rad
    tip = (sx + 16 * math.cos(hd), sy - 16 * math.sin(hd))
    left = (sx + 9 * math.cos(hd + 2.5), sy - 9 * math.sin(hd + 2.5))
    right = (sx + 9 * math.cos(hd - 2.5), sy - 9 * math.sin(hd - 2.5))
    c.add(
        f'<polygon points="{tip[0]:.1f},{tip[1]:.1f} {left[0]:.1f},{left[1]:.1f} '
        f'{right[0]:.1f},{right[1]:.1f}" fill="#2e8b3e" stroke="#1b5e27"/>'
    )
    c.text(sx, sy + 22, "start", size=12, anchor="middle", fill="#1b5e27", weight="bold")


def _draw_stations(
    c: _Canvas,
    plan: Plan,
    result: CheckResult,
    ellipses: dict[str, Ellipse] | None,
    colours: dict[str, str],
) -> None:
    """Each station, coloured by its predicted error, with its ellipse and its label."""
    placed: list[tuple[float, float]] = []
    # A stations-only plan (for `plan route`) has its stations at their coordinates.
    marks = [(g.item, g.after.x_m, g.after.y_m) for g in result.items] + [
        (s, s.at[0], s.at[1]) for s in plan.targets if s.at is not None
    ]
    for item, x_m, y_m in marks:
        if not isinstance(item, StationItem):
            continue
        px, py = c.xy(x_m, y_m)
        error = result.predicted_error_m.get(item.id, 0.0)
        colour = colours.get(item.id) or ("#2e8b3e" if error <= plan.tolerance_m else "#d98c00")
        c.add(
            f'<circle cx="{px:.1f}" cy="{py:.1f}" r="7" fill="{colour}" stroke="#222" '
            'stroke-width="1.5"/>'
        )
        if ellipses and item.id in ellipses:
            ex, ey, a, b, angle = ellipses[item.id]
            cx, cy = c.xy(ex, ey)
            c.add(
                f'<ellipse cx="{cx:.1f}" cy="{cy:.1f}" rx="{max(a * c.scale, 1):.1f}" '
                f'ry="{max(b * c.scale, 1):.1f}" transform="rotate({-angle:.1f} {cx:.1f} '
                f'{cy:.1f})" fill="{colour}" fill-opacity="0.25" stroke="{colour}" '
                'stroke-width="1.5"/>'
            )
        # Keep labels of stations that stand close together from overlapping.
        dy = -12
        while any(abs(px - qx) < 40 and abs(py + dy - qy) < 14 for qx, qy in placed):
            dy -= 14
        placed.append((px, py + dy))
        c.text(px, py + dy, item.id, size=13, anchor="middle", weight="bold")


def _draw_north_and_scale(c: _Canvas, everything: shapely.Geometry) -> tuple[float, float]:
    """North arrow (top right) and scale bar (bottom left); where the bar ends."""
    # North arrow (top right) and scale bar (bottom left).
    nx, ny = WIDTH_PX - MARGIN_PX + 25, MARGIN_PX + 10
    c.add(f'<path d="M{nx},{ny} l-9,26 l9,-7 l9,7 z" fill="#222"/>')
    c.text(nx, ny - 6, "N", size=15, anchor="middle", weight="bold")
    site_h_px = (everything.bounds[3] - everything.bounds[1]) * c.scale
    bar_m = _nice_length((WIDTH_PX - 2 * MARGIN_PX) / c.scale / 4)
    bx, by = MARGIN_PX, MARGIN_PX + site_h_px + 30
    bar_px = bar_m * c.scale
    c.add(f'<rect x="{bx}" y="{by}" width="{bar_px / 2:.1f}" height="8" fill="#222"/>')
    c.add(
        f'<rect x="{bx + bar_px / 2:.1f}" y="{by}" width="{bar_px / 2:.1f}" height="8" '
        'fill="white" stroke="#222"/>'
    )
    c.text(bx, by + 24, "0", size=12, anchor="middle")
    c.text(bx + bar_px, by + 24, f"{bar_m:g} m", size=12, anchor="middle")

    return bx + bar_px, by


def _draw_title(c: _Canvas, plan: Plan, result: CheckResult, title: str | None) -> None:
    # Title, status and legend.
    errors = sum(1 for f in result.findings if f.severity == "error")
    warnings = sum(1 for f in result.findings if f.severity == "warning")
    status = "valid" if errors == 0 else f"{errors} error{'s' if errors != 1 else ''}"
    if warnings:
        status += f", {warnings} warning{'s' if warnings != 1 else ''}"
    c.text(MARGIN_PX, 28, title or plan.name, size=18, weight="bold")
    s = result.summary
    if s is not None:
        clear = "-" if s.min_clearance_m is None else f"{s.min_clearance_m:.2f} m"
        c.text(
            MARGIN_PX,
            48,
            f"{status} · {s.stations} stations · {s.distance_m:.1f} m · "
            f"{s.turns} turns · about {s.duration_s / 60:.0f} min · "
            f"least clearance {clear} (needs {plan.vehicle.clearance_m:.2f} m)",
            size=13,
            fill="#b0180c" if errors else "#333",
        )


def _draw_legend(c: _Canvas, plan: Plan, lx: float, y_px: float) -> None:
    ly = y_px
    legend = [
        (
            '<rect width="18" height="12" fill="#9cc3e6" fill-opacity="0.6" stroke="#5b8fc7"/>',
            "swept footprint",
        ),
        ('<line x1="0" y1="6" x2="18" y2="6" stroke="#1f5fa8" stroke-width="2"/>', "route"),
        ('<rect width="18" height="12" fill="url(#hatch)" stroke="#333"/>', "obstacle"),
        ('<rect width="18" height="12" fill="#555"/>', "wall"),
        ('<rect width="18" height="12" fill="#e0301e" fill-opacity="0.45"/>', "too close"),
        ('<circle cx="9" cy="6" r="6" fill="#2e8b3e" stroke="#222"/>', "station"),
        ('<circle cx="9" cy="6" r="6" fill="#d98c00" stroke="#222"/>', "station at risk"),
    ]
    if plan.site.landmarks:
        legend.append(
            (
                '<line x1="0" y1="6" x2="9" y2="6" stroke="#7b3fa0" stroke-width="4"/>'
                '<line x1="11" y1="6" x2="18" y2="6" stroke="#7b3fa0" stroke-width="1.2" '
                'stroke-dasharray="3 2"/>',
                "landmark, sighted at a check",
            )
        )
    x = lx
    for symbol, label in legend:
        if x + 150 > WIDTH_PX:
            x = lx
            ly += 22
        c.add(f'<g transform="translate({x:.1f},{ly - 2:.1f})">{symbol}</g>')
        c.text(x + 24, ly + 9, label, size=12)
        x += 34 + 7 * len(label)
