"""``trackpilot validate`` and ``trackpilot plan ...``: check and show site plans."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Annotated

import typer

from mission.cli.common import out as _out
from mission.cli.common import predict_option

app = typer.Typer(help="Show and improve site plans.", no_args_is_help=True)


PlanArg = Annotated[Path, typer.Argument(help="The site plan (YAML).", show_default=False)]


def validate(
    plan: PlanArg,
    as_json: Annotated[bool, typer.Option("--json", help="Print the findings as JSON.")] = False,
    predict: Annotated[
        int,
        predict_option(
            "Warn from N simulated missions (trackpilot predict) in place of the "
            "desk estimate of each station's accuracy; 0: the desk estimate."
        ),
    ] = 0,
    controller: Annotated[
        str,
        typer.Option(
            help="With --predict: the controller core to predict, as `run --controller` "
            "('improved' runs each mission whole; 'paper' is the fast batch).",
        ),
    ] = "improved",
) -> None:
    """Check a site plan: every error and warning at file:line:column, then a summary."""
    from mission.usecases.validate import validate_plan

    loaded, checked = validate_plan(plan, predict=predict, controller=controller)
    findings = checked.findings if checked is not None else loaded.findings
    summary = checked.summary if checked is not None else None
    valid = not any(f.severity == "error" for f in findings)
    if as_json:
        typer.echo(
            json.dumps(
                {
                    "valid": valid,
                    "findings": [f.to_json() for f in findings],
                    "summary": summary.to_json() if summary is not None else None,
                }
            )
        )
    else:
        for f in findings:
            typer.echo(f.format(str(plan)))
        errors = sum(1 for f in findings if f.severity == "error")
        warnings = len(findings) - errors
        verdict = "valid" if valid else "invalid"
        line = (
            f"{plan}: {verdict}: {errors} error{'s' * (errors != 1)}, "
            f"{warnings} warning{'s' * (warnings != 1)}"
        )
        if summary is not None:
            clear = "-" if summary.min_clearance_m is None else f"{summary.min_clearance_m:.2f} m"
            line += (
                f"; {_count(summary.stations, 'station')}, {summary.distance_m:.1f} m, "
                f"{_count(summary.turns, 'turn')}, about {summary.duration_s / 60:.0f} min, "
                f"least clearance {clear}"
            )
        typer.echo(line)
    if not valid:
        raise typer.Exit(1)


@app.command("show")
def show(
    plan: PlanArg,
    svg: Annotated[
        Path | None,
        typer.Option("--svg", help="Also draw the plan to this SVG file.", show_default=False),
    ] = None,
    predict: Annotated[
        int,
        predict_option("Draw each station's 95 % error ellipse from N simulated missions."),
    ] = 0,
) -> None:
    """The plan's movement commands with nominal poses and clearances; --svg draws it."""
    from rich import box
    from rich.table import Table

    from mission.plan.compile import LegsUpStep, WorkStep
    from mission.usecases.plans import show_plan
    from vehicle.pose import wrap_angle

    shown = show_plan(plan, svg, predict)
    p, checked, steps = shown.plan, shown.checked, shown.steps
    clearance = checked.clearance_by_item()
    table = Table(title=f"{p.name} ({plan})", box=box.SIMPLE_HEAD, pad_edge=False)
    table.add_column("#", justify="right", no_wrap=True)
    table.add_column("line", justify="right", no_wrap=True)
    table.add_column("command", ratio=1)
    for col in ("x m", "y m", "θ", "clear m"):
        table.add_column(col, justify="right", no_wrap=True)
    for step in steps:
        pose = step.pose_after
        cl = clearance.get(step.item.index) if step.item is not None else None
        flag = ""
        if cl is not None and cl < p.vehicle.clearance_m:
            flag = " !"
        table.add_row(
            str(step.index),
            str(step.item.mark.line) if step.item else "",
            step.describe(),
            f"{pose.x_m:.3f}",
            f"{pose.y_m:.3f}",
            f"{math.degrees(wrap_angle(pose.heading_rad)):.0f}°",
            ""
            if cl is None or isinstance(step, WorkStep | LegsUpStep)
            else f"{max(cl, 0.0):.2f}{flag}",
        )
    _out.print(table)
    errors = [f for f in checked.findings if f.severity == "error"]
    for f in checked.findings:
        _out.print(f.format(str(plan)), markup=False, highlight=False)
    if svg is not None:
        _out.print(f"drawn to {svg}", markup=False, highlight=False)
    if errors:
        raise typer.Exit(1)


def _count(n: int, noun: str) -> str:
    return f"{n} {noun}{'' if n == 1 else 's'}"
