"""The site as the planner sees it: a grid, and clearance fields for each way the vehicle moves.

Warren's potential-field planning (ICRA 1989) needs the distance to obstacles
grown by the vehicle's shape. On a wall-aligned route the vehicle has only a few
shapes: the footprint along x (headings 0° and 180°), along y (90° and 270°), and
the area swept by each of the eight 90° turns (four headings, left or right). For
each shape the obstacles are grown by it (a Minkowski sum, on the grid: a
maximum filter for the rectangles, an FFT correlation for the turns), and a
Euclidean distance transform of what is left gives, at every grid point, how far
that shape can be moved before it touches anything: its clearance there.
Everything is numpy (and scipy.ndimage) over whole arrays; nothing loops over cells in
Python.
"""

from __future__ import annotations

import math
from functools import cached_property

import numpy as np
import shapely

from mission.plan.geometry import footprints
from mission.plan.model import VehicleSpec
from mission.planner.params import PlannerParams
from vehicle.params import GeometryParams
from vehicle.pose import Pose

__all__ = ["HEADING_UNITS", "PlannerParams", "SiteField", "heading_index"]

# Unit vectors of the four wall-aligned headings: 0°, 90°, 180°, 270°.
HEADING_UNITS = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])


def heading_index(heading_rad: float) -> int:
    """0..3 for a heading that is a multiple of 90°."""
    return round(heading_rad / (math.pi / 2)) % 4


class SiteField:
    """Grid, occupancy and clearance fields of one site for one vehicle."""

    def __init__(
        self,
        boundary: shapely.Polygon,
        things: list[shapely.Geometry],
        vehicle: VehicleSpec,
        geometry: GeometryParams,
        params: PlannerParams,
    ) -> None:
        self.params = params
        self.vehicle = vehicle
        self.geometry = geometry
        r = params.resolution_m
        minx, miny, maxx, maxy = boundary.bounds
        self.x0, self.y0 = minx, miny
        self.nx = math.ceil((maxx - minx) / r) + 1
        self.ny = math.ceil((maxy - miny) / r) + 1
        if self.nx * self.ny > params.max_cells:
            raise ValueError(
                f"the site is {maxx - minx:.0f} m x {maxy - miny:.0f} m: at "
                f"{r:g} m per cell that is {self.nx * self.ny:,} cells, more than the "
                f"planner's {params.max_cells:,}; give a coarser --resolution"
            )
        xs = self.x0 + r * np.arange(self.nx)
        ys = self.y0 + r * np.arange(self.ny)
        gx, gy = np.meshgrid(xs, ys)
        # A grid point is blocked if anything lies within half a cell of it, so that
        # nothing thinner than a cell slips between the points.
        blocked = shapely.union_all([shapely.buffer(t, r / 2) for t in things] or [shapely.Point()])
        inner = shapely.buffer(boundary, -r / 2)
        shapely.prepare(blocked)
        shapely.prepare(inner)
        occupied = shapely.contains_xy(blocked, gx, gy) | ~shapely.contains_xy(inner, gx, gy)
        self.occupied = np.asarray(occupied, dtype=bool)
        self._turns: dict[tuple[int, int, float], np.ndarray] = {}

    # --- coordinates ---------------------------------------------------------------

    def cell(self, x_m: float, y_m: float) -> tuple[int, int] | None:
        """The grid point nearest (x, y) as (row, column); ``None`` off the grid."""
        r = self.params.resolution_m
        i = round((y_m - self.y0) / r)
        j = round((x_m - self.x0) / r)
        if 0 <= i < self.ny and 0 <= j < self.nx:
            return i, j
        return None

    def point(self, i: int, j: int) -> tuple[float, float]:
        r = self.params.resolution_m
        return self.x0 + j * r, self.y0 + i * r

    def sample(self, field: np.ndarray, xy: np.ndarray) -> np.ndarray:
        """Bilinear interpolation of a field at points (n, 2); 0 off the grid."""
        r = self.params.resolution_m
        fx = (xy[:, 0] - self.x0) / r
        fy = (xy[:, 1] - self.y0) / r
        j0 = np.floor(fx).astype(int)
        i0 = np.floor(fy).astype(int)
        inside = (j0 >= 0) & (i0 >= 0) & (j0 < self.nx - 1) & (i0 < self.ny - 1)
        j0c = np.clip(j0, 0, self.nx - 2)
        i0c = np.clip(i0, 0, self.ny - 2)
        tx = np.clip(fx - j0c, 0.0, 1.0)
        ty = np.clip(fy - i0c, 0.0, 1.0)
        f00 = field[i0c, j0c]
        f01 = field[i0c, j0c + 1]
        f10 = field[i0c + 1, j0c]
        f11 = field[i0c + 1, j0c + 1]
        value = (f00 * (1 - tx) + f01 * tx) * (1 - ty) + (f10 * (1 - tx) + f11 * tx) * ty
        return np.where(inside, value, 0.0)

    # --- the shapes ------------------------------------------------------------------

    def _distance(self, hit: np.ndarray) -> np.ndarray:
        from scipy import ndimage

        if not hit.any():
            return np.full(hit.shape, 1e3, dtype=np.float32)
        # Signed: negative inside, by how deep, so that a colliding route still has a
        # downhill way out (a flat zero inside would leave the relaxation stuck).
        outside = ndimage.distance_transform_edt(~hit)
        inside = ndimage.distance_transform_edt(hit)
        return np.asarray((outside - inside) * self.params.resolution_m, dtype=np.float32)

    @cached_property
    def line_clearance_m(self) -> tuple[np.ndarray, np.ndarray]:
        """Clearance of the footprint along x (index 0) and along y (index 1)."""
        from scipy import ndimage

        r = self.params.resolution_m
        hl = round(self.vehicle.length_m / 2 / r + 0.5)
        hw = round(self.vehicle.width_m / 2 / r + 0.5)
        along_x = ndimage.maximum_filter(self.occupied, size=(2 * hw + 1, 2 * hl + 1))
        along_y = ndimage.maximum_filter(self.occupied, size=(2 * hl + 1, 2 * hw + 1))
        return self._distance(along_x), self._distance(along_y)

    def turn_displacement_m(self, heading: int, direction: int, radius_m: float) -> np.ndarray:
        """Where a turn ends relative to where it starts, in the site frame."""
        along, cross = self.geometry.turn_displacement_m(radius_m)
        return np.asarray(
            along * HEADING_UNITS[heading] + direction * cross * HEADING_UNITS[(heading + 1) % 4]
        )

    def turn_clearance_m(self, heading: int, direction: int, radius_m: float) -> np.ndarray:
        """Clearance of the area swept by a turn, indexed by the point where it starts."""
        key = (heading, direction, round(radius_m, 6))
        if key not in self._turns:
            self._turns[key] = self._distance(self._turn_hits(heading, direction, radius_m))
        return self._turns[key]

    def _turn_hits(self, heading: int, direction: int, radius_m: float) -> np.ndarray:
        r = self.params.resolution_m
        swept = turn_sweep(
            Pose(0.0, 0.0, heading * math.pi / 2),
            direction,
            self.vehicle,
            self.geometry.turn_displacement_m(radius_m),
        )
        reach = math.ceil(max(abs(c) for c in swept.bounds) / r) + 1
        offsets = r * np.arange(-reach, reach + 1)
        kx, ky = np.meshgrid(offsets, offsets)
        kernel = shapely.contains_xy(shapely.buffer(swept, r / 2), kx, ky).astype(np.float32)
        # hit[p] = any occupied p + k for k in the kernel: a correlation, done as an FFT
        # convolution with the flipped kernel (odd-sized and centred on the turn's start).
        return np.asarray(_correlate(self.occupied, kernel) > 0.5)


def _correlate(image: np.ndarray, kernel: np.ndarray) -> np.ndarray:
    """``out[p] = Σ_k image[p + k]·kernel[c + k]`` for an odd kernel centred at c, by FFT."""
    ky, kx = kernel.shape
    shape = (image.shape[0] + ky - 1, image.shape[1] + kx - 1)
    spectrum = np.fft.rfft2(image.astype(np.float32), shape) * np.fft.rfft2(
        kernel[::-1, ::-1].astype(np.float32), shape
    )
    full = np.fft.irfft2(spectrum, shape)
    cy, cx = ky // 2, kx // 2
    return np.asarray(full[cy : cy + image.shape[0], cx : cx + image.shape[1]])


def turn_sweep(
    start: Pose, direction: int, vehicle: VehicleSpec, displacement: tuple[float, float]
) -> shapely.Geometry:
    """The area the footprint sweeps in a 90° turn (plan geometry's 5° steps)."""
    along, cross = displacement
    phi = np.linspace(0.0, math.pi / 2, 19)
    c, s = math.cos(start.heading_rad), math.sin(start.heading_rad)
    lx = along * np.sin(phi)
    ly = direction * cross * (1.0 - np.cos(phi))
    poses = np.column_stack(
        [
            start.x_m + c * lx - s * ly,
            start.y_m + s * lx + c * ly,
            start.heading_rad + direction * phi,
        ]
    )
    corners = footprints(poses, vehicle.length_m, vehicle.width_m)
    pairs = np.concatenate([corners[:-1], corners[1:]], axis=1)
    hulls = shapely.convex_hull(
        shapely.multipoints(pairs.reshape(-1, 2), indices=np.repeat(np.arange(len(pairs)), 8))
    )
    return shapely.union_all(hulls)
