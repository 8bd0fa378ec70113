"""The site as solid matter: what the simulated vehicle's true footprint may touch.

A real carrier has a bumper wired into its emergency circuit; the simulated one
checks its true footprint (a rectangle centred between the tracks) against the
site's walls, obstacles and boundary after every step it moves, and a contact
opens the circuit and holds the vehicle where it touched, naming what it touched.
The geometry crosses the link as GeoJSON (shapely reads and writes it).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import shapely

from vehicle.errors import ExitCode, TrackpilotError

__all__ = ["SiteSolids", "Solid", "SolidsError"]

BOUNDARY_NAME = "the site boundary"


class SolidsError(TrackpilotError, ValueError):
    """A site description that cannot be read, saying what is wrong."""

    exit_code = ExitCode.USAGE


@dataclass(frozen=True, slots=True)
class Solid:
    """One thing the footprint may not enter: its name as the plan's findings give it."""

    name: str
    geometry: shapely.Geometry


class SiteSolids:
    """The site's solids, queried by footprint (see the module docstring)."""

    def __init__(
        self,
        solids: Sequence[Solid],
        boundary: shapely.Polygon | None,
        *,
        length_m: float,
        width_m: float,
    ) -> None:
        self.solids = tuple(solids)
        self.boundary = boundary
        self.length_m, self.width_m = length_m, width_m
        # The boundary's rings are solid too: a footprint crossing one leaves the floor.
        geometries = [s.geometry for s in self.solids]
        self._names = [s.name for s in self.solids]
        if boundary is not None:
            geometries.append(boundary.boundary)
            self._names.append(BOUNDARY_NAME)
        self._tree = shapely.STRtree(geometries)
        hl, hw = length_m / 2, width_m / 2
        self._corners = ((hl, hw), (-hl, hw), (-hl, -hw), (hl, -hw))
        self.half_diagonal_m = math.hypot(hl, hw)

    def _body(self, x_m: float, y_m: float, heading_rad: float) -> shapely.Polygon:
        c, s = math.cos(heading_rad), math.sin(heading_rad)
        return shapely.Polygon(
            [(x_m + c * a - s * b, y_m + s * a + c * b) for a, b in self._corners]
        )

    def clear_m(self, x_m: float, y_m: float, heading_rad: float) -> float:
        """How far the footprint at this pose stands from the nearest solid or the
        boundary's ring (0 when touching): no point of it can reach one by moving less."""
        _, distances = self._tree.query_nearest(
            self._body(x_m, y_m, heading_rad), return_distance=True
        )
        return float(distances.min()) if len(distances) else math.inf

    def touching(self, x_m: float, y_m: float, heading_rad: float) -> str | None:
        """The name of what the footprint at this pose touches (the first in the
        site's order), or None when it stands clear; outside the boundary altogether
        counts as touching it."""
        body = self._body(x_m, y_m, heading_rad)
        hits = self._tree.query(body, predicate="intersects")
        if len(hits):
            return self._names[int(min(hits))]
        if self.boundary is not None and not self.boundary.contains(body):
            return BOUNDARY_NAME
        return None

    # --- across the link ------------------------------------------------------

    def to_messages(self, max_bytes: int) -> list[dict[str, Any]]:
        """The site as ``sim_site`` message bodies (docs/protocol.md), each under
        ``max_bytes`` of JSON: the first gives the footprint and the boundary and
        replaces what the simulator had, the rest append solids. Coordinates go at
        1 mm. :class:`SolidsError` when one geometry alone is too large to send."""
        first: dict[str, Any] = {
            "length_m": self.length_m,
            "width_m": self.width_m,
            "append": False,
            "boundary": None if self.boundary is None else _geojson(self.boundary),
            "solids": [],
        }
        messages = [first]
        room = max_bytes - 100  # the type, the id and the framing
        for solid in self.solids:
            item = {"name": solid.name, "geometry": _geojson(solid.geometry)}
            size = len(json.dumps(item, separators=(",", ":")))
            current = messages[-1]
            if len(json.dumps(current, separators=(",", ":"))) + size + 1 > room:
                current = {"append": True, "solids": []}
                messages.append(current)
                if len(json.dumps(current)) + size > room:
                    raise SolidsError(
                        f"{solid.name} has too many corners to send to the simulator "
                        f"({size} bytes; at most {room}): simplify its outline"
                    )
            current["solids"].append(item)
        if len(json.dumps(first, separators=(",", ":"))) > room:
            raise SolidsError(
                f"the site boundary has too many corners to send to the simulator (at most "
                f"{room} bytes): simplify its outline"
            )
        return messages

    def merged(self, data: object) -> SiteSolids:
        """These solids with a ``sim_site`` message's read in (it replaces them unless
        it appends); :class:`SolidsError` saying what is wrong."""
        if not isinstance(data, dict):
            raise SolidsError("a sim_site message must be an object")
        if data.get("append") is True:
            more = _solids(data.get("solids", []))
            return SiteSolids(
                (*self.solids, *more), self.boundary, length_m=self.length_m, width_m=self.width_m
            )
        return SiteSolids.from_message(data)

    @staticmethod
    def from_message(data: object) -> SiteSolids:
        """The first ``sim_site`` message read; :class:`SolidsError` saying what is wrong."""
        if not isinstance(data, dict):
            raise SolidsError("a sim_site message must be an object")
        size = [data.get(k) for k in ("length_m", "width_m")]
        if not all(
            isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) and v > 0
            for v in size
        ):
            raise SolidsError("sim_site needs length_m and width_m, positive numbers (metres)")
        boundary = None if data.get("boundary") is None else _geometry(data["boundary"], "boundary")
        if boundary is not None and not isinstance(boundary, shapely.Polygon):
            raise SolidsError("sim_site's boundary must be a GeoJSON Polygon")
        length, width = (float(v) for v in size)  # type: ignore[arg-type]
        solids = _solids(data.get("solids", []))
        return SiteSolids(solids, boundary, length_m=length, width_m=width)


def _geojson(geometry: shapely.Geometry) -> Any:
    return json.loads(shapely.to_geojson(shapely.set_precision(geometry, 0.001)))


def _solids(listed: object) -> list[Solid]:
    if not isinstance(listed, list):
        raise SolidsError("sim_site's solids must be a list of {name, geometry}")
    solids = []
    for k, item in enumerate(listed):
        if not isinstance(item, dict) or not isinstance(item.get("name"), str):
            raise SolidsError(f"sim_site's solids[{k}] must be an object with a name, a geometry")
        solids.append(Solid(item["name"], _geometry(item.get("geometry"), f"solids[{k}]")))
    return solids


def _geometry(data: object, what: str) -> shapely.Geometry:
    try:
        geometry = shapely.from_geojson(json.dumps(data))
    except (shapely.errors.GEOSException, TypeError, ValueError) as exc:
        raise SolidsError(f"sim_site's {what} is not GeoJSON geometry: {exc}") from None
    if geometry is None or geometry.is_empty or not shapely.is_valid(geometry):
        raise SolidsError(f"sim_site's {what} is empty or not a valid geometry")
    return geometry
