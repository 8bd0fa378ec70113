"""The global seed path: fewest turns from a pose to a station, by wavefronts on the grid.

A wavefront of "reachable with k turns" has no local minima: layer 0 is every
grid point the vehicle reaches from its start by one line (forward or back, as far
as the footprint fits); layer k + 1 adds, for each of the eight turns, the points
where that turn ends when it starts anywhere in layer k where its swept area fits,
and then every line from those. Each layer is a few whole-array operations (a
shift, an and, and a lookup of the free runs of grid points along each axis), so a
leg costs milliseconds whatever the clutter. The first layer that holds the
station is the fewest turns; walking the layers back gives the turn points, which
the leg then snaps to the station exactly and the potential field improves.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import NamedTuple

import numpy as np

from mission.planner.field import HEADING_UNITS, SiteField
from mission.planner.leg import MIN_LINE_M, Leg

__all__ = ["Masks", "SearchFailure", "search_leg"]

NEVER = np.int16(32767)


def _runs(free: np.ndarray, axis: int) -> np.ndarray:
    """Label every free grid point with its run of consecutive free points along ``axis``."""
    f = free if axis == 1 else free.T
    prev = np.zeros_like(f)
    prev[:, 1:] = f[:, :-1]
    starts = f & ~prev
    ids = np.cumsum(starts.ravel()).reshape(f.shape) * f
    return np.asarray(ids if axis == 1 else ids.T)


class Masks:
    """Where each shape fits with a required clearance, and the free runs along each axis."""

    def __init__(self, field: SiteField, need_m: float, radius_m: float) -> None:
        self.field = field
        self.need_m = need_m
        self.radius_m = radius_m
        along_x, along_y = field.line_clearance_m
        self.line_free = (along_x >= need_m, along_y >= need_m)
        self.runs = (_runs(self.line_free[0], 1), _runs(self.line_free[1], 0))
        self._run_count = tuple(int(ids.max()) for ids in self.runs)
        # Grid points of each run, for the walk back: sorted by run, with offsets.
        self._run_index: list[tuple[np.ndarray, np.ndarray]] = []
        for ids, count in zip(self.runs, self._run_count, strict=True):
            flat = ids.ravel()
            order = np.argsort(flat, kind="stable")
            bounds = np.searchsorted(flat[order], np.arange(count + 2))
            self._run_index.append((order, bounds))
        self.turn_free: dict[tuple[int, int], np.ndarray] = {}
        self.turn_cells: dict[tuple[int, int], tuple[int, int]] = {}
        r = field.params.resolution_m
        for h in range(4):
            for d in (1, -1):
                self.turn_free[(h, d)] = field.turn_clearance_m(h, d, radius_m) >= need_m
                dx, dy = field.turn_displacement_m(h, d, radius_m)
                self.turn_cells[(h, d)] = (round(dy / r), round(dx / r))

    def run_cells(self, axis: int, cell: tuple[int, int]) -> np.ndarray:
        """(n, 2) grid points of the run through ``cell`` along x (0) or y (1)."""
        run = int(self.runs[axis][cell])
        order, bounds = self._run_index[axis]
        flat = order[bounds[run] : bounds[run + 1]]
        return np.column_stack(np.unravel_index(flat, self.runs[axis].shape))

    def slide(self, arrivals: np.ndarray, heading: int) -> np.ndarray:
        """Every point one line away from ``arrivals`` along ``heading``'s axis."""
        ids = self.runs[heading % 2]
        hit = np.zeros(self._run_count[heading % 2] + 1, dtype=bool)
        hit[ids[arrivals]] = True
        hit[0] = False
        return np.asarray(hit[ids])


@dataclass(frozen=True)
class SearchFailure:
    """Why no leg was found: what an operator reads."""

    reason: str


def _shift(mask: np.ndarray, di: int, dj: int) -> np.ndarray:
    out = np.zeros_like(mask)
    ny, nx = mask.shape
    src = mask[max(0, -di) : ny - max(0, di), max(0, -dj) : nx - max(0, dj)]
    out[max(0, di) : max(0, di) + src.shape[0], max(0, dj) : max(0, dj) + src.shape[1]] = src
    return out


class _Ends(NamedTuple):
    """A leg's two ends: grid cells, site coordinates and headings (quarter turns)."""

    start: tuple[int, int]
    start_xy: tuple[float, float]
    h0: int
    goal: tuple[int, int]
    goal_xy: tuple[float, float]
    goal_headings: tuple[int, ...]


def _ends_blocked(masks: Masks, ends: _Ends) -> SearchFailure | None:
    """Why no leg can begin at the start or end at the goal, or None."""
    start, start_xy, h0, goal, goal_xy, goal_headings = ends
    if not masks.line_free[h0 % 2][start]:
        return SearchFailure(
            f"the vehicle cannot leave ({start_xy[0]:.2f}, {start_xy[1]:.2f}): its footprint "
            f"there is closer than {masks.need_m:.2f} m to something"
        )
    if not any(masks.line_free[h % 2][goal] for h in goal_headings):
        return SearchFailure(
            f"its footprint at ({goal_xy[0]:.2f}, {goal_xy[1]:.2f}) is closer than "
            f"{masks.need_m:.2f} m to a wall, an obstacle or the boundary"
        )
    return None


def _straight_leg(masks: Masks, ends: _Ends) -> Leg | None:
    """One line, if the station is exactly ahead or behind and the line is free."""
    start, start_xy, h0, goal, goal_xy, goal_headings = ends
    u = (math.cos(h0 * math.pi / 2), math.sin(h0 * math.pi / 2))
    dx, dy = goal_xy[0] - start_xy[0], goal_xy[1] - start_xy[1]
    along = dx * u[0] + dy * u[1]
    across = -dx * u[1] + dy * u[0]
    runs = masks.runs[h0 % 2]
    if h0 in goal_headings and abs(across) < MIN_LINE_M / 2 and runs[start] == runs[goal] != 0:
        return Leg(start_xy, h0, (), (), (), np.array([along]))
    return None


def search_leg(
    masks: Masks,
    start_xy: tuple[float, float],
    start_heading: int,
    goal_xy: tuple[float, float],
    goal_headings: tuple[int, ...],
    max_turns: int,
) -> list[Leg] | SearchFailure:
    """Legs with the fewest turns from the start pose to the goal, snapped to it exactly.

    Walking the wavefronts back gives a few different legs with those turns; the
    caller relaxes and scores them.
    """
    field = masks.field
    start = field.cell(*start_xy)
    goal = field.cell(*goal_xy)
    if start is None or goal is None:
        return SearchFailure("it is outside the site")
    h0 = start_heading
    ends = _Ends(start, start_xy, h0, goal, goal_xy, goal_headings)
    refused = _ends_blocked(masks, ends)
    if refused is not None:
        return refused
    straight = _straight_leg(masks, ends)
    if straight is not None:
        return [straight]

    ny, nx = field.ny, field.nx
    first_reach = np.full((4, ny, nx), NEVER, dtype=np.int16)
    first_arrival = np.full((4, ny, nx), NEVER, dtype=np.int16)
    arrivals = np.zeros((4, ny, nx), dtype=bool)
    arrivals[h0][start] = True
    first_arrival[h0][start] = 0
    reached = np.zeros((4, ny, nx), dtype=bool)
    for k in range(max_turns + 1):
        grew = _slide_all(masks, arrivals, reached, first_reach, k)
        if k > 0:
            legs = [
                leg
                for h in goal_headings
                if reached[h][goal]
                for leg in _walk_back(masks, first_reach, first_arrival, start_xy, h0, goal, h, k)
            ]
            snapped = _distinct_snapped(legs, field, goal_xy)
            if snapped:
                return snapped
        if not grew and k > 0:
            break
        turned = _turned(masks, reached)
        for h in range(4):
            turned[h] &= masks.line_free[h % 2]
            new = turned[h] & ~arrivals[h]
            first_arrival[h][new] = k + 1
            arrivals[h] |= new
    if np.asarray(reached[list(goal_headings)].any(axis=0))[goal]:
        return SearchFailure(f"no route with at most {max_turns} turns reaches it exactly")
    return SearchFailure(
        "nothing the vehicle can drive from the previous stop reaches it: it is walled off, "
        f"or the passages to it are narrower than the footprint with {masks.need_m:.2f} m "
        "clearance"
    )


@dataclass(frozen=True)
class _Partial:
    """A leg being walked back from the goal: its turn points so far, latest first."""

    target: tuple[int, int]
    heading: int
    layer: int
    turns: tuple[int, ...]
    points: tuple[tuple[tuple[int, int], tuple[int, int]], ...]  # (arrival, turn start)
    cost: float


def _distinct_snapped(legs: list[Leg], field: SiteField, goal_xy: tuple[float, float]) -> list[Leg]:
    """The legs snapped to the goal exactly, each shape of leg once."""
    out: list[Leg] = []
    for leg in legs:
        snapped = leg.snapped(field, goal_xy)
        if snapped is not None and not any(
            s.turns == snapped.turns and np.allclose(s.lengths_m, snapped.lengths_m) for s in out
        ):
            out.append(snapped)
    return out


def _turned(masks: Masks, reached: np.ndarray) -> np.ndarray:
    """Where a 90° turn from anywhere reached so far ends, per heading."""
    turned = np.zeros_like(reached)
    for h in range(4):
        for d in (1, -1):
            m = reached[h] & masks.turn_free[(h, d)]
            if m.any():
                turned[(h + d) % 4] |= _shift(m, *masks.turn_cells[(h, d)])
    return turned


def _walk_back(
    masks: Masks,
    first_reach: np.ndarray,
    first_arrival: np.ndarray,
    start_xy: tuple[float, float],
    h0: int,
    goal: tuple[int, int],
    goal_heading: int,
    k: int,
    beam: int = 12,
    keep: int = 6,
) -> list[Leg]:
    """Legs from the goal back to the start through the wavefronts, by a small beam search.

    On each line the walk picks where the line began: an arrival (of a turn, or the
    start) on the same run, in no later a wavefront. A few choices are kept per line
    (forward or backward, nearest or farthest, fewest turns) and partial legs are
    ranked by turns, reversals and length in the planner's units, so that a leg
    with the fewest turns is also one that avoids reversing where it can.
    """
    field = masks.field
    p = field.params
    r = p.resolution_m
    start = field.cell(*start_xy)
    assert start is not None
    done: list[_Partial] = []
    frontier = [_Partial(goal, goal_heading, k, (), (), 0.0)]
    for _ in range(k + 2):
        grown: list[_Partial] = []
        for part in frontier:
            heading = part.heading
            cells = masks.run_cells(heading % 2, part.target)
            ok = first_arrival[heading][cells[:, 0], cells[:, 1]] <= part.layer
            if not part.turns:
                # The top line must follow a turn: the single line was tried first.
                ok &= ~((cells[:, 0] == start[0]) & (cells[:, 1] == start[1]))
            cand = cells[ok]
            if cand.size == 0:
                continue
            unit = HEADING_UNITS[heading]
            ahead = (part.target[1] - cand[:, 1]) * unit[0] + (part.target[0] - cand[:, 0]) * unit[
                1
            ]
            layers = first_arrival[heading][cand[:, 0], cand[:, 1]].astype(int)
            for c in _picks(ahead, layers):
                a = (int(cand[c, 0]), int(cand[c, 1]))
                backward = ahead[c] < 0
                line_cost = p.length_weight * abs(float(ahead[c])) * r
                # A backward line costs a reversal into it and, before a turn, out of it.
                rev = (1 + int(bool(part.turns))) if backward else 0
                cost = part.cost + line_cost + p.reversal_weight_m * rev
                if a == start and heading == h0:
                    done.append(replace(part, target=a, cost=cost))
                    continue
                layer_a = int(first_arrival[heading][a])
                grown += _turns_into(masks, first_reach, part, a, layer_a, cost)
        grown.sort(key=lambda q: q.cost)
        unique: dict[tuple[object, ...], _Partial] = {}
        for q in grown:
            unique.setdefault((q.target, q.heading, q.turns), q)
        frontier = list(unique.values())[:beam]
        if not frontier:
            break
    done.sort(key=lambda q: q.cost)
    return [_leg_of(masks, start_xy, h0, goal, q) for q in done[:keep]]


def _slide_all(
    masks: Masks, arrivals: np.ndarray, reached: np.ndarray, first_reach: np.ndarray, k: int
) -> bool:
    """Wavefront ``k``: every arrival slid along its heading; whether anything new was
    reached."""
    grew = False
    for h in range(4):
        if arrivals[h].any():
            new = masks.slide(arrivals[h], h) & ~reached[h]
            if new.any():
                grew = True
                first_reach[h][new] = k
                reached[h] |= new
    return grew


def _picks(ahead: np.ndarray, layers: np.ndarray) -> set[int]:
    """The line's beginnings worth trying: forward and backward, each the nearest, the
    farthest, and the one of the earliest wavefront."""
    picks: set[int] = set()
    for subset in (ahead >= 0, ahead < 0):
        idx = np.flatnonzero(subset)
        if idx.size == 0:
            continue
        picks.add(int(idx[np.argmin(np.abs(ahead[idx]))]))
        picks.add(int(idx[np.argmax(np.abs(ahead[idx]))]))
        picks.add(int(idx[np.lexsort((np.abs(ahead[idx]), layers[idx]))[0]]))
    return picks


def _turns_into(
    masks: Masks,
    first_reach: np.ndarray,
    part: _Partial,
    a: tuple[int, int],
    layer_a: int,
    cost: float,
) -> list[_Partial]:
    """The partial legs one turn earlier: each turn that ends where the line began."""
    field = masks.field
    grown = []
    for d in (1, -1):
        hp = (part.heading - d) % 4
        di, dj = masks.turn_cells[(hp, d)]
        s = (a[0] - di, a[1] - dj)
        if not (0 <= s[0] < field.ny and 0 <= s[1] < field.nx):
            continue
        if first_reach[hp][s] <= layer_a - 1 and masks.turn_free[(hp, d)][s]:
            grown.append(
                _Partial(
                    s,
                    hp,
                    layer_a - 1,
                    (d, *part.turns),
                    ((a, s), *part.points),
                    cost + field.params.turn_weight_m,
                )
            )
    return grown


def _leg_of(
    masks: Masks, start_xy: tuple[float, float], h0: int, goal: tuple[int, int], q: _Partial
) -> Leg:
    """Approximate lengths from the grid points; snapping makes them exact."""
    field = masks.field
    hs = [h0]
    for d in q.turns:
        hs.append((hs[-1] + d) % 4)
    lengths = []
    pos = np.array(start_xy, dtype=float)
    for i, h in enumerate(hs):
        end = np.array(field.point(*(q.points[i][1] if i < len(q.points) else goal)))
        lengths.append(float(np.dot(end - pos, HEADING_UNITS[h])))
        if i < len(q.points):
            pos = np.array(field.point(*q.points[i][0]))
    radius = masks.radius_m
    return Leg(
        start_xy,
        h0,
        q.turns,
        tuple(radius for _ in q.turns),
        tuple(False for _ in q.turns),
        np.array(lengths),
    )
