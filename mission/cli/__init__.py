"""The ``trackpilot`` command line (typer). Thin: it parses, calls, prints."""

from __future__ import annotations

import sys

import typer
from typer._click.core import Context as _Context  # typer's own click, which it vendors
from typer.core import TyperGroup

from mission.cli import calibrate as calibrate_command
from mission.cli import imports as import_commands
from mission.cli import instruments as instrument_commands
from mission.cli import plan as plan_commands
from mission.cli import planner as planner_commands
from mission.cli import predict as predict_command
from mission.cli import replay as replay_command
from mission.cli import report as report_command
from mission.cli import run as run_command
from mission.cli import sim as sim_commands
from mission.cli import vehicle as vehicle_commands
from mission.cli.common import exit_on_error
from mission.common.errors import TrackpilotError


class _Commands(TyperGroup):
    """The root of the command tree: every command's typed errors end here, as one line
    and their exit code (the commands themselves pick no exit codes for errors)."""

    def invoke(self, ctx: _Context) -> object:
        try:
            return super().invoke(ctx)
        except TrackpilotError as error:
            raise exit_on_error(error) from None


app = typer.Typer(
    cls=_Commands,
    name="trackpilot",
    help="Plan, check and run the missions of a tracked construction robot vehicle.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    # Plain help: rich's help renderer (markdown, tables) costs more than the rest of
    # `--help` together, and the help reads the same.
    rich_markup_mode=None,
    # On a wide terminal each command's one-line description is shown whole.
    context_settings={"max_content_width": 120},
)
app.command("run")(run_command.run)
app.command("replay")(replay_command.replay)
app.command("validate")(plan_commands.validate)
app.command("predict")(predict_command.predict)
app.command("calibrate")(calibrate_command.calibrate)
app.command("report")(report_command.report)
plan_commands.app.command("optimise")(planner_commands.optimise)
plan_commands.app.command("route")(planner_commands.route)
plan_commands.app.command("import")(import_commands.import_command)
app.add_typer(plan_commands.app, name="plan")
app.add_typer(sim_commands.app, name="sim")
app.add_typer(vehicle_commands.app, name="vehicle")
app.add_typer(instrument_commands.robot_app, name="robot")
sim_commands.app.command("total-station")(instrument_commands.sim_total_station)


def main() -> None:
    """Entry point of the ``trackpilot`` script."""
    try:
        app()
    except KeyboardInterrupt:  # pragma: no cover - an operator's Ctrl-C
        print("interrupted", file=sys.stderr)
        raise SystemExit(130) from None


if __name__ == "__main__":
    main()
