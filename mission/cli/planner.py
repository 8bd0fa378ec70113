"""``trackpilot plan optimise`` and ``trackpilot plan route``: the potential-field planner."""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from mission.cli.common import ExitCode, fail
from mission.cli.common import out as _out
from mission.planner.params import PlannerParams

if TYPE_CHECKING:
    from mission.plan import Plan

if TYPE_CHECKING:
    from mission.planner.planner import Outcome


_DEFAULTS = PlannerParams()

Output = Annotated[
    Path, typer.Option("--output", "-o", help="Write the new plan here.", show_default=False)
]
AsJson = Annotated[bool, typer.Option("--json", help="Print the report as JSON.")]
TurnWeight = Annotated[
    float | None,
    typer.Option(
        "--turn-weight",
        min=0.0,
        help=f"Cost of a turn in metres of line [default: {_DEFAULTS.turn_weight_m:g}, "
        "from the paper's ±30 mm per turn against ±10 mm per 1.5 m line].",
        show_default=False,
    ),
]
ReversalWeight = Annotated[
    float | None,
    typer.Option(
        "--reversal-weight",
        min=0.0,
        help=f"Cost of a change of direction in metres of line "
        f"[default: {_DEFAULTS.reversal_weight_m:g}: slack triples a line's error].",
        show_default=False,
    ),
]
ClearanceWeight = Annotated[
    float | None,
    typer.Option(
        "--clearance-weight",
        min=0.0,
        help=f"Cost per metre of route per metre² of clearance short of "
        f"{_DEFAULTS.clearance_target_m:g} m above the plan's "
        f"[default: {_DEFAULTS.clearance_weight:g}].",
        show_default=False,
    ),
]
Resolution = Annotated[
    float | None,
    typer.Option(
        "--resolution",
        min=0.02,
        max=1.0,
        help=f"Grid cell of the planner's fields in metres [default: "
        f"{_DEFAULTS.resolution_m:g}]; finer finds narrower passages, slower.",
        show_default=False,
    ),
]


def _load(path: Path) -> tuple[Plan, str]:
    from mission.common.yaml_source import read_text
    from mission.plan import PlanFileError, parse_plan

    try:
        source = read_text(path)
    except PlanFileError as exc:
        raise fail(f"{exc}") from None
    loaded = parse_plan(source)
    if loaded.plan is None:
        raise fail(
            f"{path} does not load; fix the errors above (trackpilot validate)",
            ExitCode.FAILED,
            details=tuple(f.format(str(path)) for f in loaded.findings),
        )
    return loaded.plan, source


def _fmt(value: object, unit: str = "") -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.2f}{unit}"
    return f"{value}{unit}"


def _print(outcome: Outcome, out: Path, source: Path, seconds: float, as_json: bool) -> None:
    report = outcome.report()
    report["output"] = str(out)
    report["seconds"] = round(seconds, 3)
    if as_json:
        typer.echo(json.dumps(report))
        return
    for lp in outcome.legs:
        _out.print(
            f"  to {lp.target.name}: {lp.action}, {lp.leg.turn_count} turns, "
            f"{lp.leg.length_m():.1f} m",
            markup=False,
            highlight=False,
        )
    b, a = outcome.before, outcome.after
    if "min_clearance_m" in b:
        _out.print(
            f"before: {_fmt(b['errors'])} errors, least clearance "
            f"{_fmt(b['min_clearance_m'], ' m')}, {_fmt(b['length_m'], ' m')}, "
            f"{b['turns']} turns, {b['reversals']} reversals",
            markup=False,
            highlight=False,
        )
    _out.print(
        f"after:  valid, least clearance {_fmt(a['min_clearance_m'], ' m')}, "
        f"{_fmt(a['length_m'], ' m')}, {a['turns']} turns, {a['reversals']} reversals",
        markup=False,
        highlight=False,
    )
    _out.print(
        f"wrote {out} (from {source}, in {seconds:.2f} s); check it with "
        f"`trackpilot validate {out}`",
        markup=False,
        highlight=False,
    )


def _options(
    turn_weight: float | None,
    reversal_weight: float | None,
    clearance_weight: float | None,
    resolution: float | None,
) -> PlannerParams:
    """The planner's parameters with the options a user gave."""
    changes: dict[str, Any] = {
        "turn_weight_m": turn_weight,
        "reversal_weight_m": reversal_weight,
        "clearance_weight": clearance_weight,
        "resolution_m": resolution,
    }
    return replace(_DEFAULTS, **{k: v for k, v in changes.items() if v is not None})


def _carry_out(
    path: Path,
    output: Path,
    planning: Callable[[Plan, str, PlannerParams], Outcome],
    params: PlannerParams,
    as_json: bool,
    *,
    show_order: bool = False,
) -> None:
    """Load, plan, write and report; a plan that cannot be made valid exits 1."""
    from mission.common.textfile import write_atomically
    from mission.planner.planner import PlanningError

    p, source = _load(path)
    began = time.perf_counter()
    try:
        outcome = planning(p, source, params)
    except PlanningError as exc:
        raise fail(f"{path}: {exc}", ExitCode.FAILED) from None
    write_atomically(output, outcome.text)
    if show_order and not as_json:
        _out.print(f"order: {' -> '.join(outcome.order)}", markup=False, highlight=False)
    _print(outcome, output, path, time.perf_counter() - began, as_json)


def optimise(
    plan: Annotated[Path, typer.Argument(help="The site plan (YAML).", show_default=False)],
    output: Output,
    fewer_turns: Annotated[
        bool, typer.Option("--fewer-turns", help="Also merge needless turns between stations.")
    ] = False,
    accuracy: Annotated[
        bool,
        typer.Option(
            "--accuracy",
            help="Keep the moves; insert landmark checks before the stations that the "
            "prediction says would miss the tolerance (or --within).",
        ),
    ] = False,
    within: Annotated[
        float | None,
        typer.Option(
            min=0.0001,
            max=1.0,
            help="With --accuracy: the p95 error to reach at each station, metres "
            "[default: the plan's tolerance].",
            show_default=False,
        ),
    ] = None,
    runs: Annotated[
        int,
        typer.Option(min=20, max=100_000, help="With --accuracy: simulated missions to predict."),
    ] = 300,
    turn_weight: TurnWeight = None,
    reversal_weight: ReversalWeight = None,
    clearance_weight: ClearanceWeight = None,
    resolution: Resolution = None,
    as_json: AsJson = False,
) -> None:
    """Remove collisions and raise clearance; start, stations and their order are kept.

    With --accuracy: keep the route and add landmark checks where they are needed."""
    from mission.planner.planner import optimise_plan

    if accuracy:
        if fewer_turns:
            raise fail(
                "--accuracy keeps the moves as they are; run --fewer-turns first, "
                "then --accuracy on its output"
            )
        _accuracy(plan, output, within, runs, as_json)
        return
    if within is not None:
        raise fail("--within goes with --accuracy")

    _carry_out(
        plan,
        output,
        lambda p, source, params: optimise_plan(p, source, fewer_turns=fewer_turns, params=params),
        _options(turn_weight, reversal_weight, clearance_weight, resolution),
        as_json,
    )


def _accuracy(path: Path, output: Path, within: float | None, runs: int, as_json: bool) -> None:
    from mission.common.textfile import write_atomically
    from mission.planner.accuracy import insert_checks
    from mission.planner.planner import PlanningError

    p, source = _load(path)
    began = time.perf_counter()
    try:
        outcome = insert_checks(p, source, within_m=within, runs=runs)
    except PlanningError as exc:
        raise fail(f"{path}: {exc}", ExitCode.FAILED) from None
    write_atomically(output, outcome.text)
    seconds = time.perf_counter() - began
    report = outcome.report()
    report["output"] = str(output)
    report["seconds"] = round(seconds, 3)
    if as_json:
        typer.echo(json.dumps(report))
        return
    goal_mm = outcome.within_m * 1000
    for row in report["stations"]:  # type: ignore[attr-defined]
        check = row["check"]
        what = f"check {', '.join(check)}" if check else "no check needed"
        if not check and row["p95_before_m"] > outcome.within_m:
            what = "not helped"
        _out.print(
            f"  {row['id']}: predicted p95 {row['p95_before_m'] * 1000:.1f} mm -> "
            f"{row['p95_after_m'] * 1000:.1f} mm ({what})",
            markup=False,
            highlight=False,
        )
    for note in outcome.notes:
        _out.print(f"note: {note}", markup=False, highlight=False)
    missed = [s.id for s in outcome.after.stations if s.p95_error_m > outcome.within_m]
    _out.print(
        f"{len(outcome.added)} checks added; goal p95 <= {goal_mm:g} mm "
        + ("met at every station" if not missed else f"still missed at {', '.join(missed)}")
        + f" ({runs} simulated missions each way, {seconds:.1f} s)",
        markup=False,
        highlight=False,
    )
    _out.print(
        f"wrote {output}; run it with `trackpilot run {output} --controller improved`",
        markup=False,
        highlight=False,
    )


def route(
    site: Annotated[
        Path,
        typer.Argument(help="A plan that gives `stations:` by coordinates.", show_default=False),
    ],
    output: Output,
    order: Annotated[
        str,
        typer.Option(
            "--order",
            help="'given': visit the stations in the file's order; 'best': in the order "
            "that makes the mission shortest and with fewest turns.",
        ),
    ] = "given",
    turn_weight: TurnWeight = None,
    reversal_weight: ReversalWeight = None,
    clearance_weight: ClearanceWeight = None,
    resolution: Resolution = None,
    as_json: AsJson = False,
) -> None:
    """Route lines and 90° turns through stations given by coordinates."""
    from mission.planner.planner import route_plan

    if order not in ("given", "best"):
        raise fail(f"--order must be 'given' or 'best', not {order!r}")
    _carry_out(
        site,
        output,
        lambda p, source, params: route_plan(p, source, order=order, params=params),
        _options(turn_weight, reversal_weight, clearance_weight, resolution),
        as_json,
        show_order=True,
    )
