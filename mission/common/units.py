"""The units of a building's drawing: one table, for the import (ezdxf's $INSUNITS codes)
and for everything that goes back into the drawing (the as-built)."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["DRAWING_UNITS", "DrawingUnit", "drawing_unit"]


@dataclass(frozen=True)
class DrawingUnit:
    """A length unit a drawing may be in: its name in site files, its DXF $INSUNITS
    code, and how many metres one of it is."""

    name: str
    insunits: int
    metres: float


# The units a site file records for its drawing (DXF header $INSUNITS codes).
DRAWING_UNITS = {
    u.name: u
    for u in (
        DrawingUnit("mm", 4, 0.001),
        DrawingUnit("cm", 5, 0.01),
        DrawingUnit("m", 6, 1.0),
    )
}


def drawing_unit(name: str) -> DrawingUnit:
    """The unit called ``name``; KeyError for one the table does not have."""
    return DRAWING_UNITS[name]
