"""The route's geometry: nominal poses, the centre path, and the footprint swept along it.

Lines run along the heading. A turn follows the vehicle's calibrated turn
displacement, not an ideal circle (plan-format.md): in the frame of the vehicle at
the start of the turn, eq. (15)-(16) of the paper integrate to
``x' = R_x·sin φ``, ``y' = ±R_y·(1 − cos φ)`` for φ from 0 to 90°, with
``(R_x, R_y)`` the vehicle's displacement scaled with the radius. The footprint (a
rectangle centred on the midpoint between the tracks) is swept along that path:
for a line the swept area is exactly the hull of the first and last footprints;
for a turn it is the union of the hulls of consecutive footprints at 5° steps,
which is short of the true swept area by at most the chord sag of the outermost
corner (returned, so that the checker can count it against the clearance).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely

from mission.plan.model import LineItem, Plan, RouteItem, TurnItem
from vehicle.params import GeometryParams
from vehicle.pose import Pose, wrap_angle

__all__ = ["ItemGeometry", "footprint", "trace_route"]

TURN_STEP_RAD = math.radians(5.0)


@dataclass(frozen=True, slots=True)
class ItemGeometry:
    """One route item: poses before and after, its centre path and swept footprint."""

    item: RouteItem
    before: Pose
    after: Pose
    path: np.ndarray  # (k, 2) centre points
    hulls: np.ndarray  # shapely polygons whose union is the swept footprint
    sag_m: float  # how much the hulls may fall short of the true swept area
    length_m: float  # length of the centre path


def footprint(pose: Pose, length_m: float, width_m: float) -> np.ndarray:
    """The four corners of the footprint at ``pose`` (counter-clockwise), shape (4, 2)."""
    return np.asarray(
        footprints(np.array([[pose.x_m, pose.y_m, pose.heading_rad]]), length_m, width_m)[0]
    )


def footprints(poses: np.ndarray, length_m: float, width_m: float) -> np.ndarray:
    """Corners of the footprints at ``poses`` (n, 3: x, y, heading): shape (n, 4, 2)."""
    hl, hw = length_m / 2, width_m / 2
    local = np.array([[hl, hw], [-hl, hw], [-hl, -hw], [hl, -hw]])
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    x = poses[:, None, 0] + c[:, None] * local[:, 0] - s[:, None] * local[:, 1]
    y = poses[:, None, 1] + s[:, None] * local[:, 0] + c[:, None] * local[:, 1]
    return np.stack([x, y], axis=-1)


def _turn_path(
    before: Pose, direction: int, along_m: float, cross_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """Centre points and headings of a turn, at ``TURN_STEP_RAD`` steps."""
    n = max(2, math.ceil((math.pi / 2) / TURN_STEP_RAD))
    phi = np.linspace(0.0, math.pi / 2, n + 1)
    local_x = along_m * np.sin(phi)
    local_y = direction * cross_m * (1.0 - np.cos(phi))
    c, s = math.cos(before.heading_rad), math.sin(before.heading_rad)
    xs = before.x_m + c * local_x - s * local_y
    ys = before.y_m + s * local_x + c * local_y
    return np.column_stack([xs, ys]), before.heading_rad + direction * phi


def trace_route(plan: Plan, geometry: GeometryParams) -> list[ItemGeometry]:
    """The geometry of every route item, from the start pose.

    Two passes: the poses along each item first (plain arithmetic), then every
    footprint and every hull of the whole route in one vectorised shapely call.
    """
    v = plan.vehicle
    pose = plan.start.pose
    hl, hw = v.length_m / 2, v.width_m / 2
    samples: list[np.ndarray] = []  # per item: (k, 3) poses along it
    partial: list[tuple[RouteItem, Pose, Pose, np.ndarray, float, float]] = []
    for item in plan.route:
        before = pose
        if isinstance(item, LineItem):
            c, s = math.cos(pose.heading_rad), math.sin(pose.heading_rad)
            pose = Pose(
                pose.x_m + c * item.distance_m, pose.y_m + s * item.distance_m, pose.heading_rad
            )
            poses = np.array(
                [
                    [before.x_m, before.y_m, before.heading_rad],
                    [pose.x_m, pose.y_m, pose.heading_rad],
                ]
            )
            partial.append((item, before, pose, poses[:, :2], 0.0, abs(item.distance_m)))
        elif isinstance(item, TurnItem):
            radius = item.radius_m if item.radius_m is not None else v.turn_radius_m
            along, cross = geometry.turn_displacement_m(radius)
            path, headings = _turn_path(before, item.direction, along, cross)
            poses = np.column_stack([path, headings])
            pose = Pose(
                float(path[-1, 0]),
                float(path[-1, 1]),
                wrap_angle(before.heading_rad + item.angle_rad),
            )
            # The outermost corner moves on a radius of at most R_max + the footprint's
            # half-diagonal; between two samples its chord falls short by r·(1 − cos(Δ/2)).
            reach = max(along, cross) + math.hypot(hl, hw)
            step = (math.pi / 2) / (len(headings) - 1)
            sag = reach * (1.0 - math.cos(step / 2))
            length = float(np.sum(np.hypot(*np.diff(path, axis=0).T)))
            partial.append((item, before, pose, path, sag, length))
        else:
            # A station or a check: the vehicle stands.
            poses = np.array([[pose.x_m, pose.y_m, pose.heading_rad]])
            partial.append((item, before, pose, poses[:, :2], 0.0, 0.0))
        samples.append(poses)
    if not samples:
        return []
    counts = np.array([len(p) for p in samples])
    corners = footprints(np.concatenate(samples), v.length_m, v.width_m)  # (N, 4, 2)
    # Moving items: hulls of consecutive footprints; stations: the footprint itself.
    firsts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    pair_a: list[np.ndarray] = []
    owner: list[np.ndarray] = []
    for k, (start, n) in enumerate(zip(firsts.tolist(), counts.tolist(), strict=True)):
        if n == 1:
            pair_a.append(np.array([start]))
            owner.append(np.array([k]))
        else:
            pair_a.append(np.arange(start, start + n - 1))
            owner.append(np.full(n - 1, k))
    a = np.concatenate(pair_a)
    own = np.concatenate(owner)
    single = counts[own] == 1
    b = np.where(single, a, a + 1)
    pts = np.concatenate([corners[a], corners[b]], axis=1)  # (H, 8, 2)
    hulls = shapely.convex_hull(
        shapely.multipoints(pts.reshape(-1, 2), indices=np.repeat(np.arange(len(a)), 8))
    )
    split = np.split(np.asarray(hulls), np.cumsum(np.bincount(own, minlength=len(samples)))[:-1])
    return [
        ItemGeometry(item, before, after, path, item_hulls, sag, length)
        for (item, before, after, path, sag, length), item_hulls in zip(partial, split, strict=True)
    ]
