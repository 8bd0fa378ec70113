"""``trackpilot plan import``'s job: a site file from the building's drawing, checked to
load before it is written."""

from __future__ import annotations

from pathlib import Path

from mission.common.errors import Refused, UsageError
from mission.common.textfile import write_atomically
from mission.imports.drawing import DrawingError, ImportOptions, ImportResult, import_drawing
from mission.plan import parse_plan

__all__ = ["import_site"]


def import_site(drawing: Path, opts: ImportOptions, output: Path) -> ImportResult:
    """Import ``drawing`` into the site file ``output``; nothing is written on an error."""
    try:
        result = import_drawing(drawing, opts)
    except DrawingError as exc:
        raise Refused(f"{exc}; nothing was written") from None
    loaded = parse_plan(result.text)
    if loaded.plan is None:
        raise UsageError(
            f"{drawing} gives a site file that does not load (above); nothing was written",
            details=tuple(finding.format(str(output)) for finding in loaded.findings),
        )
    write_atomically(output, result.text)
    return result
