"""Warren's relaxation: the leg, a chain of points, moved downhill in the clearance potential.

The chain is the leg's turn points. They move only in ways that keep the leg
wall-aligned and ending exactly at its station: along the null space of the
leg's two end-point equations (:meth:`Leg.null_space`), so that every step is
already "snapped" to lines and 90° turns. The potential is charged along the
whole leg, sampled every grid cell: a quadratic well that pushes each sample's
clearance up towards the target, a steep wall where the clearance falls below the
plan's requirement, and the length itself. Gradients are finite differences, all
perturbations evaluated in one vectorised batch.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from mission.planner.field import HEADING_UNITS, SiteField
from mission.planner.leg import MIN_LINE_M, Leg
from mission.planner.params import PlannerParams

__all__ = ["LegCost", "relax_leg"]

WALL_WEIGHT = 200.0  # per metre of route per metre of clearance below the requirement


@dataclass
class LegCost:
    """The potential of one leg shape, for a batch of line-length vectors."""

    leg: Leg
    field: SiteField
    params: PlannerParams
    need_m: float

    def __post_init__(self) -> None:
        f, leg = self.field, self.leg
        r = f.params.resolution_m
        self.units = HEADING_UNITS[list(leg.headings)]  # (n, 2)
        self.offsets = leg.turn_offsets(f)  # (k, 2)
        # Samples per line, fixed at the start so that the potential is smooth.
        self.counts = np.maximum(2, np.ceil(np.abs(leg.lengths_m) / r).astype(int) + 1)
        self.t = np.concatenate([np.linspace(0.0, 1.0, c) for c in self.counts])
        self.owner = np.repeat(np.arange(len(self.counts)), self.counts)
        self.line_fields = f.line_clearance_m  # along x, along y
        self.line_field_of = np.array([h % 2 for h in leg.headings])[self.owner]
        hs = leg.headings
        self.turn_fields = [
            (i, f.turn_clearance_m(hs[i], d, leg.radii_m[i])) for i, d in enumerate(leg.turns) if d
        ]

    def _potential(
        self, clearance: np.ndarray, spacing: np.ndarray, *, wall_only: bool
    ) -> np.ndarray:
        below = np.maximum(self.need_m - clearance, 0.0)
        if wall_only:
            return np.asarray(below * spacing)
        p = self.params
        short = np.maximum(self.need_m + p.clearance_target_m - clearance, 0.0)
        return np.asarray((p.clearance_weight * short**2 + WALL_WEIGHT * below) * spacing)

    def __call__(self, lengths: np.ndarray, *, wall_only: bool = False) -> np.ndarray:
        """Cost of each row of ``lengths`` (b, n); ``wall_only``: only the metres of leg
        times metres below the required clearance, without weights or length."""
        b, n = lengths.shape
        steps = lengths[:, :, None] * self.units[None]  # (b, n, 2)
        turn = np.zeros((n, 2))
        turn[1:] = self.offsets
        # Start of line i: start + Σ_{j<i} (line_j + turn_j).
        starts = np.array(self.leg.start_xy)[None, None] + np.cumsum(
            np.concatenate([np.zeros((b, 1, 2)), steps[:, :-1]], axis=1) + turn[None], axis=1
        )
        pts = starts[:, self.owner] + self.t[None, :, None] * steps[:, self.owner]  # (b, m, 2)
        flat = pts.reshape(-1, 2)
        clear = np.empty(flat.shape[0])
        which = np.tile(self.line_field_of, b)
        for o in (0, 1):
            sel = which == o
            if sel.any():
                clear[sel] = self.field.sample(self.line_fields[o], flat[sel])
        clear = clear.reshape(b, -1)
        spacing = (np.abs(lengths) / (self.counts - 1)[None])[:, self.owner]
        cost = self._potential(clear, np.maximum(spacing, 1e-3), wall_only=wall_only).sum(axis=1)
        ends = starts + steps  # (b, n, 2): end of line i = start of turn i
        for i, tf in self.turn_fields:
            c = self.field.sample(tf, ends[:, i])
            arc = np.full(b, self.leg.radii_m[i] * np.pi / 2)
            cost += self._potential(c, arc, wall_only=wall_only)
        if wall_only:
            return np.asarray(cost)
        return np.asarray(cost + self.params.length_weight * np.abs(lengths).sum(axis=1))

    def clearance_short_m(self, lengths: np.ndarray) -> float:
        """How far below the requirement the leg comes anywhere (0: it keeps clear)."""
        return float(self(lengths[None], wall_only=True)[0])


def relax_leg(
    leg: Leg, field: SiteField, params: PlannerParams, need_m: float, iterations: int = 40
) -> Leg:
    """Move the leg's free lengths downhill in the potential; signs of lines are kept."""
    basis = leg.null_space()
    if basis.shape[1] == 0:
        return leg
    cost = LegCost(leg, field, params, need_m)
    lengths = leg.lengths_m.astype(float)
    # A line of (almost) nothing, e.g. between two turns, may grow forward only.
    signs = np.where(np.abs(lengths) < MIN_LINE_M, 1.0, np.sign(lengths))
    current = float(cost(lengths[None])[0])
    h = field.params.resolution_m / 2
    m = basis.shape[1]
    steps = np.array([2.0, 1.0, 0.5, 0.25, 0.12, 0.06, 0.03])

    def keeps_signs(candidates: np.ndarray) -> np.ndarray:
        # A line may shrink to nothing but not reverse: that would add a reversal.
        ok = (np.sign(candidates) == signs) | (np.abs(candidates) < MIN_LINE_M)
        return np.asarray(ok.all(axis=1))

    for _ in range(iterations):
        probes = np.concatenate([lengths + h * basis.T, lengths - h * basis.T])
        values = cost(probes)
        grad = (values[:m] - values[m:]) / (2 * h)
        norm = float(np.linalg.norm(grad))
        if norm < 1e-6:
            break
        direction = -(basis @ grad) / norm
        candidates = lengths[None] + steps[:, None] * direction[None]
        values = np.where(keeps_signs(candidates), cost(candidates), np.inf)
        best = int(np.argmin(values))
        if not values[best] < current - 1e-6:
            break
        lengths, current = candidates[best], float(values[best])
    return replace(leg, lengths_m=lengths)
