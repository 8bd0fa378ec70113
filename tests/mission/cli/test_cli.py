"""The command line through typer's CliRunner."""

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from mission.cli import app

runner = CliRunner()


def test_help_lists_commands_with_descriptions():
    result = runner.invoke(app, ["--help"])
    assert result.exit_code == 0
    assert "sim" in result.stdout and "simulated vehicle" in result.stdout
    result = runner.invoke(app, ["sim", "--help"])
    assert "demo" in result.stdout and "Fig. 3" in result.stdout


def test_demo_closes_the_loop_on_the_ideal_vehicle():
    result = runner.invoke(app, ["sim", "demo", "--plant", "ideal", "--json"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    assert data["completed"]
    assert data["commands"][0] == "line +1.500 m"
    assert data["position_error_m"] < 0.005
    assert abs(data["true"]["heading_deg"] - 90.0) < 0.1


def test_demo_on_the_paper_vehicle_is_seeded():
    first = runner.invoke(app, ["sim", "demo", "--seed", "3", "--json"])
    again = runner.invoke(app, ["sim", "demo", "--seed", "3", "--json"])
    other = runner.invoke(app, ["sim", "demo", "--seed", "4", "--json"])
    assert first.exit_code == 0, first.output
    assert first.stdout == again.stdout != other.stdout
    data = json.loads(first.stdout)
    assert data["completed"] and data["plant"] == "paper"
    # Fig. 3 plus a line: errors of the paper's size (±90 mm overall), not of an ideal plant.
    assert 0.001 < data["position_error_m"] < 0.09


def test_demo_unknown_plant():
    result = runner.invoke(app, ["sim", "demo", "--plant", "toy"])
    assert result.exit_code == 2
    assert "use 'paper' or 'ideal'" in result.output


def test_sim_paper_json():
    result = runner.invoke(app, ["sim", "paper", "--runs", "2", "--seed", "1", "--json"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    rows = {(e["name"], e["slack"]): e for e in data["experiments"]}
    assert set(rows) == {
        (n, s) for n in ("linear", "curve", "fig3") for s in ("taken-up", "present")
    }
    for row in rows.values():
        assert row["runs"] == 2
        assert set(row) >= {
            "position_error_p95_m",
            "heading_error_p95_deg",
            "mean_true_end",
            "paper",
        }
    assert rows[("curve", "taken-up")]["paper"]["position_error_m"] == 0.03


def test_sim_paper_table_and_bad_runs():
    result = runner.invoke(app, ["sim", "paper", "--runs", "1"])
    assert result.exit_code == 0
    assert "fig3" in result.stdout and "taken-up" in result.stdout
    result = runner.invoke(app, ["sim", "paper", "--runs", "0"])
    assert result.exit_code == 2 and "at least 1" in result.output


def test_sim_umbmark():
    result = runner.invoke(app, ["sim", "umbmark", "--seed", "2", "--json"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    assert len(data["cw_errors_m"]) == len(data["ccw_errors_m"]) == 5
    assert data["e_max_syst_m"] > 0
    result = runner.invoke(app, ["sim", "umbmark", "--side", "2"])
    assert result.exit_code == 2 and "too small" in result.output
    result = runner.invoke(app, ["sim", "umbmark", "--side", "-1"])
    assert result.exit_code == 2


def test_demo_table():
    result = runner.invoke(app, ["sim", "demo"])
    assert result.exit_code == 0
    assert "turn left 90.0°" in result.stdout and "error" in result.stdout


def test_unknown_command_is_a_usage_error():
    result = runner.invoke(app, ["fly"])
    assert result.exit_code == 2


def test_sim_paper_both_controllers_side_by_side():
    from typer.testing import CliRunner as _Runner

    result = _Runner().invoke(
        app, ["sim", "paper", "--runs", "2", "--controller", "both", "--json"]
    )
    assert result.exit_code == 0, result.output
    out = json.loads(result.output)
    assert set(out["controllers"]) == {"paper", "improved"}
    assert len(out["controllers"]["improved"]) == 6
    bad = _Runner().invoke(app, ["sim", "paper", "--controller", "better"])
    assert bad.exit_code == 2 and "--controller must be" in bad.output


SMALL_PLAN = "tests/plans/small-room.yaml"


@pytest.mark.parametrize(
    "args, says",
    [
        (["run", SMALL_PLAN, "--seed", "-1"], "--seed"),
        (["predict", SMALL_PLAN, "--seed", "-2"], "--seed"),
        (["sim", "paper", "--seed", "-1"], "--seed"),
        (["sim", "demo", "--seed", "-1"], "--seed"),
        (["vehicle", "serve", "--sim", "--port", "99999"], "--port"),
        (["run", SMALL_PLAN, "--vehicle", "tcp://h:99999"], "port from 1 to 65535"),
        (["run", SMALL_PLAN, "--out", "/proc/trackpilot-run"], "cannot create the run directory"),
        (["run", SMALL_PLAN, "--fail-station", "NOPE"], "the plan has no such station"),
        (
            ["run", SMALL_PLAN, "--vehicle", "tcp://127.0.0.1:1", "--secret-file", "/nonexistent"],
            "cannot read the secret file",
        ),
        (
            ["run", SMALL_PLAN, "--vehicle", "tcp://127.0.0.1:1", "--secret-file", "/tmp"],
            "cannot read the secret file",
        ),
        (["replay", "runs", "--screenshot", "/nonexistent-dir/s.png"], "does not exist"),
    ],
)
def test_bad_values_get_one_clear_error_and_exit_2(args, says, monkeypatch):
    monkeypatch.chdir(Path(__file__).parents[3])
    result = runner.invoke(app, [*args])
    assert result.exit_code == 2, result.output
    assert says in result.output and "Traceback" not in result.output
    assert result.exception is None or isinstance(result.exception, SystemExit)
