"""``trackpilot validate`` and ``trackpilot plan ...``: check and show site plans."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Annotated

import typer
from rich import box
from rich.table import Table

from mission.cli.common import err as _err
from mission.cli.common import fail, load_and_check, predict_option
from mission.cli.common import out as _out
from mission.execution.vehicles import CONTROLLERS
from mission.plan import (
    CheckResult,
    Finding,
    Plan,
    compile_plan,
)
from mission.plan.compile import LegsUpStep, WorkStep
from mission.plan.svg import render_svg
from vehicle.pose import wrap_angle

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
    if controller not in CONTROLLERS:
        raise fail(f"--controller must be 'paper' or 'improved', not {controller!r}")
    loaded, checked = load_and_check(plan, desk_accuracy=not predict)
    if predict and checked is not None and loaded.plan is not None and checked.valid:
        _use_prediction(loaded.plan, checked, predict, controller)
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
            _out.print(f.format(str(plan)), markup=False, highlight=False)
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
        _out.print(line, markup=False, highlight=False)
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
    loaded, checked = load_and_check(plan)
    if checked is None or loaded.plan is None:
        for f in loaded.findings:
            _err.print(f.format(str(plan)), markup=False, highlight=False)
        raise fail(f"{plan} does not load; fix the errors above (trackpilot validate)", 1)
    p = loaded.plan
    steps = compile_plan(p, checked.items)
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
        try:
            ellipses = None
            if predict and checked.valid:
                from mission.analysis.predict import predict_plan

                stations = predict_plan(p, checked, runs=predict).stations
                ellipses = {s.id: s.ellipse() for s in stations}
                # The stations' colours then say what the prediction says.
                checked.predicted_error_m.update({s.id: s.p95_error_m for s in stations})
            svg.write_text(render_svg(p, checked, ellipses=ellipses), encoding="utf-8")
        except OSError as exc:
            raise fail(f"cannot write {svg}: {exc.strerror or exc}") from None
        _out.print(f"drawn to {svg}", markup=False, highlight=False)
    if errors:
        raise typer.Exit(1)


CONTACT_WARNING_SHARE = 0.01  # a leg where 1 % of the simulated units touch is worth a warning


def _use_prediction(p: Plan, checked: CheckResult, runs: int, controller: str) -> None:
    """The stations' accuracy warnings from the Monte Carlo prediction (the check was
    made without the desk estimate's)."""
    from mission.analysis.predict_missions import predict_for
    from mission.execution.executor import missing_capability
    from mission.execution.vehicles import controller_params
    from vehicle.protocol import Capabilities

    steps = compile_plan(p, checked.items)
    missing = missing_capability(p.name, steps, Capabilities.of(controller_params(controller)))
    if missing is not None:
        raise fail(
            f"--predict: {p.name!r} has landmark checks, which the paper's controller "
            "cannot fuse (neither can it run the plan): use --controller improved"
        )
    prediction = predict_for(p, checked, controller=controller, runs=runs)
    how = (
        "the paper's controller, driving on"
        if controller == "paper"
        else "the improved controller, stopped by its bumper"
    )
    marks = {s.id: s.mark for s in p.stations}
    for s in prediction.stations:
        checked.predicted_error_m[s.id] = s.p95_error_m
        if s.p_within_tolerance < 0.95:
            checked.findings.append(
                Finding.at(
                    marks[s.id],
                    "warning",
                    f"station {s.id} may miss its ±{p.tolerance_m * 1000:.0f} mm tolerance: "
                    f"in {runs} simulated missions {s.p_within_tolerance * 100:.0f} % stood "
                    f"within it, p95 placement {s.placement_p95_m * 1000:.0f} mm; add a "
                    "landmark check or shorten the route to it",
                )
            )
    for leg in prediction.legs:
        if leg.p_contact >= CONTACT_WARNING_SHARE:
            checked.findings.append(
                Finding.at(
                    leg.mark,
                    "warning",
                    f"{leg.what}: in {runs} simulated missions {leg.p_contact * 100:.0f} % of "
                    f"the units that began it touch {leg.touched} in it ({how}); add a "
                    "landmark check before it or route it with more clearance",
                )
            )
    checked.findings.sort(key=lambda f: (f.line, f.column, f.severity))


def _count(n: int, noun: str) -> str:
    return f"{n} {noun}{'' if n == 1 else 's'}"
