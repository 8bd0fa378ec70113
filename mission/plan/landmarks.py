"""Landmarks: what the robot can measure from a pose, and what the measurements fix.

A wall face gives the distance to its line and the vehicle's angle to it (models.md:
"a fix in one axis per wall and a heading"); a mark gives a point in the vehicle's
frame. :func:`sight_problem` says why a landmark cannot be measured from a pose
(too far, not in front of its face, blocked); :func:`unfixed_axis` says whether a
set of landmarks leaves a direction of the position unmeasured; :func:`sightings`
simulates the robot's measurements from the true pose.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import shapely

from mission.plan.model import Landmark
from vehicle.fusion import FaceSighting, MarkSighting, Measurement
from vehicle.pose import wrap_angle

__all__ = [
    "SightingParams",
    "check_covariance",
    "choose_landmarks",
    "face_foot",
    "position_sigma_m",
    "sight_problem",
    "sightings",
    "unfixed_axis",
]


@dataclass(frozen=True, kw_only=True)
class SightingParams:
    """The robot's measuring (assumptions: a laser distance meter or a camera on the arm)."""

    max_range_m: float = 8.0
    distance_sigma_m: float = 0.001  # "millimetre noise" (issue 8)
    # Two points of a face 0.5 m apart, each to 1 mm: √2·1 mm / 0.5 m.
    angle_sigma_rad: float = 0.0028
    mark_sigma_m: float = 0.001


def face_foot(landmark: Landmark, x_m: float, y_m: float) -> tuple[float, float, float]:
    """Foot of the perpendicular from (x, y) on the face's line, and where along the
    segment it falls (0 at its first point, 1 at its second)."""
    (ax, ay), (bx, by) = landmark.points
    dx, dy = bx - ax, by - ay
    t = ((x_m - ax) * dx + (y_m - ay) * dy) / (dx * dx + dy * dy)
    return ax + t * dx, ay + t * dy, t


def _target(landmark: Landmark, x_m: float, y_m: float) -> tuple[float, float]:
    if landmark.kind == "face":
        fx, fy, _ = face_foot(landmark, x_m, y_m)
        return fx, fy
    return landmark.points[0]


def sight_problem(
    landmark: Landmark,
    x_m: float,
    y_m: float,
    blockers: Sequence[tuple[str, shapely.Geometry]],
    params: SightingParams,
) -> str | None:
    """Why the robot at (x, y) cannot measure ``landmark``, or ``None`` when it can."""
    if landmark.kind == "face":
        _, _, t = face_foot(landmark, x_m, y_m)
        if not 0.0 <= t <= 1.0:
            return (
                f"the vehicle is not in front of face '{landmark.id}' (its perpendicular "
                "falls outside the face's two points)"
            )
    tx, ty = _target(landmark, x_m, y_m)
    reach = math.hypot(tx - x_m, ty - y_m)
    if reach > params.max_range_m:
        return (
            f"'{landmark.id}' is {reach:.1f} m away; the robot measures up to "
            f"{params.max_range_m:g} m"
        )
    if reach < 1e-6:
        return None
    # The sight line stops 5 cm short: a face's own wall must not count as blocking it.
    short = max(0.0, reach - 0.05) / reach
    sight = shapely.LineString([(x_m, y_m), (x_m + (tx - x_m) * short, y_m + (ty - y_m) * short)])
    for name, geometry in blockers:
        if geometry.intersects(sight):
            return f"the sight line to '{landmark.id}' is blocked by {name}"
    return None


def unfixed_axis(landmarks: Sequence[Landmark]) -> str | None:
    """A direction of the position that the landmarks do not measure, or ``None``.

    Each face measures along its normal, a mark in both axes: the position is fixed
    when the normals span the plane (two faces at least 30° apart) or a mark is seen.
    """
    if any(lm.kind == "mark" for lm in landmarks):
        return None
    normals = []
    for lm in landmarks:
        angle = lm.face_angle_rad
        normals.append((-math.sin(angle), math.cos(angle)))
    if not normals:
        return "both axes"
    n = np.array(normals)
    smallest = float(np.linalg.eigvalsh(n.T @ n)[0])
    if smallest > math.sin(math.radians(30.0)) ** 2:
        return None
    # The unmeasured direction is along the faces.
    along = math.degrees(landmarks[0].face_angle_rad) % 180.0
    return "x" if min(along, 180.0 - along) < 45.0 else "y"


def sightings(
    landmarks: Sequence[Landmark],
    x_m: float,
    y_m: float,
    heading_rad: float,
    rng: np.random.Generator,
    params: SightingParams,
) -> tuple[Measurement, ...]:
    """The robot's measurements of ``landmarks`` from the true pose, with their noise."""
    out: list[Measurement] = []
    c, s = math.cos(heading_rad), math.sin(heading_rad)
    for lm in landmarks:
        if lm.kind == "face":
            (ax, ay) = lm.points[0]
            angle = lm.face_angle_rad
            nx, ny = -math.sin(angle), math.cos(angle)
            distance = nx * (x_m - ax) + ny * (y_m - ay)
            noise = rng.standard_normal(2)
            out.append(
                FaceSighting(
                    face_x_m=ax,
                    face_y_m=ay,
                    face_angle_rad=angle,
                    distance_m=distance + params.distance_sigma_m * float(noise[0]),
                    angle_rad=wrap_angle(heading_rad - angle)
                    + params.angle_sigma_rad * float(noise[1]),
                    sigma_m=params.distance_sigma_m,
                    sigma_rad=params.angle_sigma_rad,
                )
            )
        else:
            mx, my = lm.points[0]
            dx, dy = mx - x_m, my - y_m
            noise = rng.standard_normal(2) * params.mark_sigma_m
            out.append(
                MarkSighting(
                    mark_x_m=mx,
                    mark_y_m=my,
                    forward_m=c * dx + s * dy + float(noise[0]),
                    left_m=-s * dx + c * dy + float(noise[1]),
                    sigma_m=params.mark_sigma_m,
                )
            )
    return tuple(out)


def check_covariance(
    landmarks: Sequence[Landmark],
    x_m: float,
    y_m: float,
    heading_rad: float,
    params: SightingParams,
    *,
    prior_sigma_m: float = 0.5,
    prior_sigma_rad: float = 0.05,
) -> np.ndarray:
    """The (x, y, Ω) covariance after sighting ``landmarks`` from the pose, from a
    vague prior (dead reckoning's metres and degrees): the filter's update, linearised
    at the pose. A direction no landmark measures keeps the prior's spread."""
    c, s = math.cos(heading_rad), math.sin(heading_rad)
    info = np.diag([prior_sigma_m**-2, prior_sigma_m**-2, prior_sigma_rad**-2])
    for lm in landmarks:
        if lm.kind == "face":
            angle = lm.face_angle_rad
            rows = np.array([[-math.sin(angle), math.cos(angle), 0.0], [0.0, 0.0, 1.0]])
            weights = np.array([params.distance_sigma_m**-2, params.angle_sigma_rad**-2])
        else:
            dx, dy = lm.points[0][0] - x_m, lm.points[0][1] - y_m
            forward, left = c * dx + s * dy, -s * dx + c * dy
            rows = np.array([[-c, -s, left], [s, -c, -forward]])
            weights = np.full(2, params.mark_sigma_m**-2)
        info += rows.T @ (weights[:, None] * rows)
    cov: np.ndarray = np.linalg.inv(info)
    return cov


def position_sigma_m(cov: np.ndarray) -> float:
    """1σ of the position along its worst direction."""
    return float(math.sqrt(max(np.linalg.eigvalsh(cov[:2, :2]))))


def choose_landmarks(
    landmarks: Sequence[Landmark],
    x_m: float,
    y_m: float,
    heading_rad: float,
    blockers: Sequence[tuple[str, shapely.Geometry]],
    params: SightingParams,
    *,
    most: int = 3,
    enough_sigma_m: float = 0.0,
) -> list[Landmark]:
    """The landmarks in sight of the pose whose sightings fix the position best.

    Every set of up to ``most`` of them is weighed by the position's worst 1σ after
    the check (:func:`check_covariance`). Each sighting costs the robot time, so the
    smallest set that reaches ``enough_sigma_m`` wins, or else the smallest within
    10 % of the best. Empty when none is in sight.
    """
    seen = sorted(
        (lm for lm in landmarks if sight_problem(lm, x_m, y_m, blockers, params) is None),
        key=lambda lm: lm.id,
    )
    if not seen:
        return []
    best: dict[int, tuple[float, list[Landmark]]] = {}
    for size in range(1, min(most, len(seen)) + 1):
        for subset in itertools.combinations(seen, size):
            cov = check_covariance(subset, x_m, y_m, heading_rad, params)
            sigma = position_sigma_m(cov)
            # Equal sets (mirror images about the pose) differ only by rounding: the
            # first in name order wins, whatever the last bit of the heading.
            if size not in best or sigma < best[size][0] * (1.0 - 1e-9):
                best[size] = (sigma, list(subset))
    overall = min(sigma for sigma, _ in best.values())
    for size in sorted(best):
        if best[size][0] <= max(1.1 * overall, enough_sigma_m):
            return best[size][1]
    return best[max(best)][1]
