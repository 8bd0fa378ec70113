"""``trackpilot plan import DRAWING.dxf``: a site file from the building's drawing."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from mission.cli.common import say
from mission.cli.planner import Output

__all__ = ["import_command"]


def import_command(
    drawing: Annotated[Path, typer.Argument(help="The drawing (DXF).", show_default=False)],
    boundary: Annotated[
        str, typer.Option(help="Layer of the site's boundary (a closed polyline).")
    ],
    output: Output,
    stations: Annotated[
        str | None, typer.Option(help="Layer of the station blocks.", show_default=False)
    ] = None,
    walls: Annotated[
        str | None,
        typer.Option(help="Layer of the walls (centre lines; closed outlines: obstacles)."),
    ] = None,
    obstacles: Annotated[
        str | None,
        typer.Option(help="Layers of obstacles, comma-separated (outlines, circles, blocks)."),
    ] = None,
    station_block: Annotated[str, typer.Option(help="The station block's name.")] = "STATION",
    start_block: Annotated[str, typer.Option(help="The start block's name.")] = "START",
    units: Annotated[
        str | None,
        typer.Option(
            help="The drawing's units, mm or m (default: its header's).", show_default=False
        ),
    ] = None,
    name: Annotated[
        str | None, typer.Option(help="The plan's name (default: the file's).", show_default=False)
    ] = None,
    points: Annotated[
        Path | None,
        typer.Option(
            help="The surveyor's points (CSV: name,x,y,z,description, metres): stations, "
            "and control points (description 'control...') as landmarks.",
            show_default=False,
        ),
    ] = None,
) -> None:
    """Make a stations-only site file from a DXF drawing, for `plan route`."""
    from mission.imports.drawing import ImportOptions
    from mission.usecases.imports import import_site

    layers = tuple(part.strip() for part in (obstacles or "").split(",") if part.strip())
    opts = ImportOptions(
        boundary=boundary,
        stations=stations,
        walls=walls,
        obstacles=layers,
        station_block=station_block,
        start_block=start_block,
        units=units,
        name=name,
        points=points,
    )
    result = import_site(drawing, opts, output)
    for layer, count in result.counts.items():
        say(f"layer {layer}: {count} entities")
    for what, count in sorted(result.ignored.items()):
        say(f"  ignored: {count} {what}")
    say(
        f"wrote {output}: {result.stations} stations, {result.walls} walls, "
        f"{result.obstacles} obstacles (units {result.units}); route it with "
        f"`trackpilot plan route {output} -o PLAN.yaml`"
    )
