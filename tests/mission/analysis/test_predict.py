"""trackpilot predict: Monte Carlo accuracy of each station, against the runs of the same seeds."""

import json
import math
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from mission.analysis.predict import predict_plan
from mission.cli import app
from mission.plan import check_plan, compile_plan, load_plan

ROOT = Path(__file__).parents[3]
SMALL = ROOT / "tests" / "plans" / "small-room.yaml"
runner = CliRunner()


def test_predict_json_has_the_documented_fields():
    result = runner.invoke(
        app, ["predict", str(SMALL), "--controller", "paper", "--runs", "60", "--json"]
    )
    assert result.exit_code == 0, result.output
    out = json.loads(result.output)
    assert out["runs"] == 60 and out["vehicle_steps_per_s"] > 0
    assert [s["id"] for s in out["stations"]] == ["A", "B", "C"]
    for s in out["stations"]:
        e = s["ellipse"]
        assert e["a_m"] >= e["b_m"] >= 0.0 and -90.0 <= e["angle_deg"] <= 90.0
        assert 0.0 <= s["p_within_tolerance"] <= 1.0
        assert s["p95_error_m"] > 0.0


def test_predict_table_and_a_refused_plan(tmp_path):
    result = runner.invoke(app, ["predict", str(SMALL), "--controller", "paper", "--runs", "30"])
    assert result.exit_code == 0 and "simulated missions" in result.output
    bad = tmp_path / "bad.yaml"
    bad.write_text(SMALL.read_text().replace("line: 2.0", "line: 20.0"))
    result = runner.invoke(app, ["predict", str(bad)])
    assert result.exit_code == 1 and "not valid" in result.output


def test_errors_grow_along_the_route_and_the_ellipse_fits_them():
    plan = load_plan(SMALL).plan
    prediction = predict_plan(plan, check_plan(plan), runs=400)
    a, b, _ = prediction.stations
    assert a.p95_error_m < b.p95_error_m  # the turn costs accuracy
    for s in prediction.stations:
        # About 95 % of the units fall inside their own 95 % ellipse.
        centred = s.errors_m - np.array(s.mean_error_m)
        rot = math.radians(s.angle_deg)
        u = centred @ np.array([[math.cos(rot), -math.sin(rot)], [math.sin(rot), math.cos(rot)]])
        inside = (u[:, 0] / s.a_m) ** 2 + (u[:, 1] / max(s.b_m, 1e-9)) ** 2 <= 1.0
        assert 0.9 <= inside.mean() <= 0.99, s.id


def test_prediction_agrees_with_runs_of_the_same_seeds(tmp_path):
    plan = load_plan(SMALL).plan
    checked = check_plan(plan)
    seeds = range(1, 31)
    prediction = predict_plan(plan, checked, runs=len(seeds), seed=1)
    nominal = {
        s.station.id: s.pose_after for s in compile_plan(plan, checked.items) if s.kind == "work"
    }
    errors = {sid: [] for sid in nominal}
    for seed in seeds:
        out = tmp_path / f"r{seed}"
        result = runner.invoke(
            app,
            [
                "run",
                str(SMALL),
                "--seed",
                str(seed),
                "--controller",
                "paper",  # the controller the prediction models
                "--no-record",
                "--json",
                "--out",
                str(out),
            ],
        )
        assert result.exit_code in (0, 5), result.output
        for st in json.loads(result.output)["stations"]:
            errors[st["id"]].append(st["error_m"])  # the run's: estimated against measured
    for s in prediction.stations:
        measured = float(np.quantile(errors[s.id], 0.95))
        assert s.p95_error_m == pytest.approx(measured, rel=0.25), s.id


def test_validate_warns_from_the_prediction(tmp_path):
    tight = tmp_path / "tight.yaml"
    tight.write_text(SMALL.read_text().replace("tolerance: 0.20", "tolerance: 0.02"))
    result = runner.invoke(
        app, ["validate", str(tight), "--predict", "100", "--controller", "paper"]
    )
    assert result.exit_code == 0
    assert "simulated missions" in result.output
    desk = runner.invoke(app, ["validate", str(tight)])
    assert "simulated missions" not in desk.output


def test_plan_show_draws_the_ellipses(tmp_path):
    svg = tmp_path / "p.svg"
    result = runner.invoke(app, ["plan", "show", str(SMALL), "--svg", str(svg), "--predict", "50"])
    assert result.exit_code == 0
    assert svg.read_text().count("<ellipse") == 3


def test_run_with_the_improved_controller(tmp_path):
    out = tmp_path / "imp"
    result = runner.invoke(
        app,
        ["run", str(SMALL), "--controller", "improved", "--no-record", "--json", "--out", str(out)],
    )
    assert result.exit_code == 0, result.output
    assert json.loads(result.output)["completed"]
    assert json.loads((out / "run.json").read_text())["controller"] == "improved"
    bad = runner.invoke(app, ["run", str(SMALL), "--controller", "better"])
    assert bad.exit_code == 2 and "--controller must be" in bad.output
    tcp = runner.invoke(
        app, ["run", str(SMALL), "--controller", "improved", "--vehicle", "tcp://127.0.0.1:1"]
    )
    assert tcp.exit_code == 2 and "runs its own" in tcp.output


def test_the_recording_draws_the_predicted_ellipses(tmp_path):
    from rerun.chunk import RrdReader

    out = tmp_path / "rec"
    result = runner.invoke(app, ["run", str(SMALL), "--predict", "40", "--json", "--out", str(out)])
    assert result.exit_code == 0, result.output
    reader = RrdReader(out / "recording.rrd")
    chunks = (
        reader.stream(store=reader.recordings()[0]).filter(content="/site/prediction").to_chunks()
    )
    batch = chunks[0].to_record_batch()
    strips = batch.column("LineStrips2D:strips").to_pylist()[0]
    assert len(strips) == 3 and all(len(s) == 49 for s in strips)


# A corridor 2.1 m wide (0.4 m on either side of the vehicle) and a 27 m line: long
# enough for the paper's controller to drift into the walls in a share of the units.
NARROW = """\
plan: 1
name: Narrow corridor
site:
  boundary: [[0, 0], [32, 0], [32, 2.1], [0, 2.1]]
  obstacles:
    - {name: pallet, polygon: [[12, 1.95], [13, 1.95], [13, 2.1], [12, 2.1]]}
tolerance: 0.10
start: {x: 2, y: 1.05, heading: 0}
route:
  - line: 2.0
  - station: {id: A, work: drill, duration: 5}
  - line: 25.0
  - station: {id: B, work: drill, duration: 5}
"""


def test_predict_gives_each_legs_chance_of_contact_and_validate_warns(tmp_path):
    path = tmp_path / "narrow.yaml"
    path.write_text(NARROW, encoding="utf-8")
    out = json.loads(
        runner.invoke(
            app, ["predict", str(path), "--controller", "paper", "--runs", "40", "--json"]
        ).stdout
    )
    # The short first leg is clear; the long one is not, and names what is touched.
    (leg,) = out["contacts"]
    assert leg["line"] == 12 and leg["leg"] == "line +25 m" and 0.05 < leg["p_contact"] <= 1.0
    assert leg["touched"] in ("the site boundary", "obstacle 'pallet'")
    assert out["p_contact"] == pytest.approx(leg["p_contact"], abs=1e-4)
    result = runner.invoke(app, ["validate", str(path), "--predict", "40", "--controller", "paper"])
    assert result.exit_code == 0  # a warning, not an error: the plan itself is sound
    warning = next(line for line in result.output.splitlines() if ":12:" in line)
    assert "warning: line +25 m" in warning and "% of the units" in warning


def test_a_roomy_plan_has_no_contact():
    plan = load_plan(SMALL).plan
    prediction = predict_plan(plan, check_plan(plan), runs=20, seed=1)
    assert prediction.legs == [] and prediction.p_contact == 0.0
