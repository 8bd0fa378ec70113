"""The planner's options, light to import (the command line reads their defaults)."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["PlannerParams"]


@dataclass(frozen=True, kw_only=True)
class PlannerParams:
    """The planner's grid and objective.

    The objective is in metres of line: the paper measured about ±10 mm of error per
    1.5 m line and ±30 mm per 90° curve, and three times a line's error after a
    reversal (slack), so a turn costs as much accuracy as about 4.5 m of line and a
    reversal about 3 m (section 3.5; ``turn_weight_m``, ``reversal_weight_m``).
    Clearance short of ``clearance_target_m`` above the plan's required clearance is
    charged per metre of route, so that the route moves away from walls where it can.
    """

    resolution_m: float = 0.10
    # Extra clearance the grid search keeps, for the grid's own error (about one cell).
    margin_m: float = 0.10
    turn_weight_m: float = 4.5
    reversal_weight_m: float = 3.0
    length_weight: float = 1.0
    clearance_weight: float = 4.0
    clearance_target_m: float = 0.5
    max_turns_per_leg: int = 16
    max_cells: int = 4_000_000  # a 200 m x 200 m floor at 0.1 m
