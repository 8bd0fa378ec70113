"""``trackpilot report``'s job: the as-built of a run, written where it was asked for."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from mission.common.errors import Refused
from mission.common.textfile import write_atomically
from mission.reports.as_built import AsBuilt, ReportError, drawing_of, read_as_built

__all__ = ["Reported", "report_run"]


@dataclass
class Reported:
    """The as-built, and what was written of it (each with what to say of it)."""

    built: AsBuilt
    written: list[str] = field(default_factory=list)


def report_run(
    run_dir: Path,
    plan: Path | None = None,
    *,
    csv_file: Path | None = None,
    dxf_file: Path | None = None,
    html_file: Path | None = None,
) -> Reported:
    """Read the run's as-built and write each output asked for (Refused saying why)."""
    built = read_as_built(run_dir, plan)
    done = Reported(built)
    if csv_file is not None:
        write_atomically(csv_file, built.csv_text())
        done.written.append(f"wrote {csv_file}: {len(built.stations)} stations")
    if dxf_file is not None:
        over, why_not = drawing_of(built.plan_file, built.plan)
        try:
            built.write_dxf(dxf_file, over)
        except (ReportError, OSError) as exc:
            raise Refused(f"cannot write {dxf_file}: {exc}") from None
        ref = built.plan.drawing
        layer = "layer TRACKPILOT-AS-BUILT"
        if ref is None:
            said = f": {layer}, in metres (the plan was not imported from a drawing)"
        elif over is not None:
            said = f" over {over}, {layer}, in the drawing's units ({ref.units})"
        else:
            said = f": {layer}, in the drawing's units ({ref.units}) as a new drawing: {why_not}"
        done.written.append(f"wrote {dxf_file}{said}")
    if html_file is not None:
        write_atomically(html_file, built.html_text())
        done.written.append(f"wrote {html_file}")
    return done
