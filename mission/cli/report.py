"""``trackpilot report RUN_DIR``: the as-built of a run, as CSV, DXF and HTML."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from mission.cli.common import ExitCode, fail, out, say
from mission.cli.planner import write_atomically
from mission.reports.as_built import ReportError, drawing_of, read_as_built

__all__ = ["report"]


def report(
    run_dir: Annotated[Path, typer.Argument(help="The run directory.", show_default=False)],
    csv_file: Annotated[
        Path | None,
        typer.Option("--csv", help="Write the station table (CSV).", show_default=False),
    ] = None,
    dxf_file: Annotated[
        Path | None,
        typer.Option(
            "--dxf",
            help="Write the stations as points with attributes (DXF), over the drawing the "
            "plan was imported from when it is beside the plan.",
            show_default=False,
        ),
    ] = None,
    html_file: Annotated[
        Path | None,
        typer.Option("--html", help="Write the page for the site manager.", show_default=False),
    ] = None,
    plan: Annotated[
        Path | None,
        typer.Option(
            help="The run's plan, if it moved since (default: run.json's).", show_default=False
        ),
    ] = None,
) -> None:
    """Where each station really was, against the plan, with its evidence."""
    try:
        built = read_as_built(run_dir, plan)
    except ReportError as exc:
        raise fail(str(exc), ExitCode.FAILED) from None
    text = built.csv_text()
    if csv_file is None and dxf_file is None and html_file is None:
        out.print(text, end="", markup=False, highlight=False)
        return
    if csv_file is not None:
        write_atomically(csv_file, text)
        say(f"wrote {csv_file}: {len(built.stations)} stations")
    if dxf_file is not None:
        over = drawing_of(built.plan_file)
        try:
            built.write_dxf(dxf_file, over)
        except (ReportError, OSError) as exc:
            raise fail(f"cannot write {dxf_file}: {exc}", ExitCode.FAILED) from None
        say(f"wrote {dxf_file}" + (f" over {over}" if over else "") + ", layer TRACKPILOT-AS-BUILT")
    if html_file is not None:
        write_atomically(html_file, built.html_text())
        say(f"wrote {html_file}")
