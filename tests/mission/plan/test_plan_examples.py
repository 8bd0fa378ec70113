"""The bundled example plans: valid, compiled to commands, drawn."""

import json
import math
import re
from pathlib import Path

import pytest
from typer.testing import CliRunner

from mission.cli import app
from mission.plan import check_plan, compile_plan, load_plan
from mission.plan.svg import render_svg

PLANS = sorted((Path(__file__).parents[3] / "plans").glob("*.yaml"))
runner = CliRunner()


def test_four_examples_at_least():
    assert {p.stem for p in PLANS} >= {
        "office-floor",
        "corridor-reversal",
        "hall-drilling",
        "tight-room-door",
    }


@pytest.mark.parametrize("path", PLANS, ids=lambda p: p.stem)
def test_example_is_valid(path):
    loaded = load_plan(path)
    assert loaded.plan is not None, [f.format(str(path)) for f in loaded.findings]
    result = check_plan(loaded.plan)
    assert result.valid, [f.format(str(path)) for f in result.findings]
    assert result.summary.min_clearance_m >= loaded.plan.vehicle.clearance_m


@pytest.mark.parametrize("path", PLANS, ids=lambda p: p.stem)
def test_example_compiles_station_by_station(path):
    plan = load_plan(path).plan
    result = check_plan(plan)
    steps = compile_plan(plan, result.items)
    assert steps[0].kind == "set_pose"
    kinds = [s.kind for s in steps]
    # Every station is legs down, work, legs up, in that order.
    for k, kind in enumerate(kinds):
        if kind == "work":
            assert kinds[k - 1] == "legs_down" and kinds[k + 1] == "legs_up"
    assert kinds.count("work") == len(plan.stations)
    # The nominal pose at each station is where the plan says it is.
    for step in steps:
        if step.kind == "work" and step.station.at is not None:
            assert (
                math.hypot(
                    step.pose_after.x_m - step.station.at[0],
                    step.pose_after.y_m - step.station.at[1],
                )
                < 1e-3
            )


@pytest.mark.parametrize("path", PLANS, ids=lambda p: p.stem)
def test_example_draws(path):
    plan = load_plan(path).plan
    svg = render_svg(plan, check_plan(plan))
    assert svg.startswith("<svg") and svg.rstrip().endswith("</svg>")
    for station in plan.stations:
        assert f">{station.id}</text>" in svg
    assert ">N</text>" in svg and re.search(r">\d+ m</text>", svg)
    assert "valid" in svg


def test_validate_json_shape():
    result = runner.invoke(app, ["validate", str(PLANS[0]), "--json"])
    assert result.exit_code == 0
    data = json.loads(result.stdout)
    assert data["valid"] is True
    assert set(data["summary"]) == {
        "stations",
        "distance_m",
        "turns",
        "duration_s",
        "min_clearance_m",
    }
    for f in data["findings"]:
        assert set(f) == {"severity", "line", "column", "path", "message"}


def test_plan_show_table_and_svg(tmp_path):
    out = tmp_path / "hall.svg"
    result = runner.invoke(app, ["plan", "show", "plans/hall-drilling.yaml", "--svg", str(out)])
    assert result.exit_code == 0, result.output
    assert "legs down at A1" in result.stdout and "turn left" in result.stdout
    assert out.read_text(encoding="utf-8").startswith("<svg")


def test_plan_show_of_an_invalid_plan_exits_1(tmp_path):
    bad = Path(__file__).parents[2] / "plans" / "invalid" / "hits-wall.yaml"
    result = runner.invoke(app, ["plan", "show", str(bad), "--svg", str(tmp_path / "x.svg")])
    assert result.exit_code == 1
    assert "hits wall 1" in result.stdout
    svg = (tmp_path / "x.svg").read_text(encoding="utf-8")
    assert "#e0301e" in svg  # the violation is drawn


def test_plan_show_of_a_plan_that_does_not_load():
    bad = Path(__file__).parents[2] / "plans" / "invalid" / "wrong-type.yaml"
    result = runner.invoke(app, ["plan", "show", str(bad)])
    assert result.exit_code == 1
    assert "does not load" in result.output


def test_svg_to_an_unwritable_place():
    result = runner.invoke(app, ["plan", "show", str(PLANS[0]), "--svg", "/nonexistent/dir/x.svg"])
    assert result.exit_code == 2
    assert "cannot write" in result.output
