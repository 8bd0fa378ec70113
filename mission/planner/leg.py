"""A leg of a route: the lines and 90° turns from one pose to the next station.

The turns' directions and radii fix the leg's shape; the lines' lengths are free.
Where the leg ends is then linear in the lengths, ``end = start + Σ Lᵢ·u(hᵢ) + Σ D_turn``,
so reaching a station exactly is two linear equations, and what is left free (the
null space of those equations) is where the leg runs: the part the potential
field moves.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from mission.planner.field import HEADING_UNITS, SiteField

__all__ = ["Leg", "count_reversals"]

MIN_LINE_M = 0.001  # shorter lines are dropped: plan-format.md refuses zero-length lines


@dataclass(frozen=True)
class Leg:
    """Lines and turns from ``start`` (x, y, heading index): ``lengths`` has one more entry
    than ``turns``; line i is driven at ``headings[i]``."""

    start_xy: tuple[float, float]
    start_heading: int
    # +1 left, -1 right; 0 joins two lines on the same heading (an operator's two moves
    # in a row: kept apart, since a short one may be there to take up the slack).
    turns: tuple[int, ...]
    radii_m: tuple[float, ...]  # each turn's radius
    explicit_radius: tuple[bool, ...]  # whether the plan named the radius
    lengths_m: np.ndarray  # (k + 1,) signed

    @property
    def headings(self) -> tuple[int, ...]:
        h = [self.start_heading]
        for d in self.turns:
            h.append((h[-1] + d) % 4)
        return tuple(h)

    @property
    def end_heading(self) -> int:
        return self.headings[-1]

    def turn_offsets(self, field: SiteField) -> np.ndarray:
        """(k, 2): each turn's displacement."""
        hs = self.headings
        return np.array(
            [
                field.turn_displacement_m(hs[i], d, self.radii_m[i]) if d else np.zeros(2)
                for i, d in enumerate(self.turns)
            ]
        ).reshape(-1, 2)

    def vertices(self, field: SiteField, lengths_m: np.ndarray | None = None) -> np.ndarray:
        """(k + 1, 2, 2): each line's start and end point."""
        lengths = self.lengths_m if lengths_m is None else lengths_m
        units = HEADING_UNITS[list(self.headings)]
        offsets = self.turn_offsets(field)
        out = np.empty((len(lengths), 2, 2))
        p = np.array(self.start_xy, dtype=float)
        for i, length in enumerate(lengths):
            out[i, 0] = p
            p = p + length * units[i]
            out[i, 1] = p
            if i < len(offsets):
                p = p + offsets[i]
        return out

    def end_xy(self, field: SiteField) -> np.ndarray:
        return np.asarray(self.vertices(field)[-1, 1])

    def constraints(self) -> np.ndarray:
        """(2, k + 1): how each line's length moves the end point."""
        return HEADING_UNITS[list(self.headings)].T

    def snapped(self, field: SiteField, goal_xy: tuple[float, float]) -> Leg | None:
        """The same shape with the lengths changed least (least squares) to end exactly at
        ``goal_xy``; ``None`` when the shape cannot reach it (all lines on one axis)."""
        residual = np.asarray(goal_xy) - self.end_xy(field)
        a = self.constraints()
        delta = np.linalg.pinv(a) @ residual
        snapped = replace(self, lengths_m=self.lengths_m + delta)
        if np.hypot(*(np.asarray(goal_xy) - snapped.end_xy(field))) > MIN_LINE_M / 2:
            return None
        return snapped

    def null_space(self) -> np.ndarray:
        """(k + 1, m): directions in which the lengths change without moving the end."""
        a = self.constraints()
        _, s, vt = np.linalg.svd(a)
        rank = int(np.sum(s > 1e-9))
        return vt[rank:].T

    def length_m(self) -> float:
        """Lines plus turns (a quarter circle at each turn's radius)."""
        turns = sum(r * math.pi / 2 for r, d in zip(self.radii_m, self.turns, strict=True) if d)
        return float(np.sum(np.abs(self.lengths_m)) + turns)

    @property
    def turn_count(self) -> int:
        return sum(1 for d in self.turns if d)


def count_reversals(leg: Leg, last_direction: float) -> tuple[int, float]:
    """Changes of driving direction in the leg (turns drive forward), and the last one."""
    reversals = 0
    direction = last_direction
    for i, length in enumerate(leg.lengths_m):
        if abs(length) >= MIN_LINE_M:
            d = math.copysign(1.0, length)
            if direction and d != direction:
                reversals += 1
            direction = d
        if i < len(leg.turns) and leg.turns[i]:
            if direction < 0:
                reversals += 1
            direction = 1.0
    return reversals, direction
