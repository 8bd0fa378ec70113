"""``trackpilot report RUN_DIR``: the as-built of a run, as CSV, DXF and HTML."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from mission.cli.common import out, say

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
    from mission.usecases.report import report_run

    done = report_run(run_dir, plan, csv_file=csv_file, dxf_file=dxf_file, html_file=html_file)
    if csv_file is None and dxf_file is None and html_file is None:
        out.print(done.built.csv_text(), end="", markup=False, highlight=False)
    for line in done.written:
        say(line)
