"""Landmarks, checks, `plan optimise --accuracy` and corrected runs (issue 8, items 4-5)."""

import json
import math
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from mission.analysis.predict import predict_plan
from mission.cli import app
from mission.plan import check_plan, compile_plan, parse_plan
from mission.plan.landmarks import (
    SightingParams,
    check_covariance,
    choose_landmarks,
    position_sigma_m,
    sightings,
    unfixed_axis,
)
from mission.planner.planner import PlanningError, optimise_plan

ROOT = Path(__file__).parents[3]
runner = CliRunner()

ROOM = """\
plan: 1
name: landmark room
site:
  boundary: [[0, 0], [12, 0], [12, 8], [0, 8]]
  obstacles:
    - {name: pillar, polygon: [[4.8, 5.8], [5.2, 5.8], [5.2, 6.2], [4.8, 6.2]]}
  landmarks:
    - {id: south, face: [[0, 0], [12, 0]]}
    - {id: west, face: [[0, 0], [0, 8]]}
    - {id: M1, mark: [4, 0]}
    - {id: behind, mark: [5, 7.9]}
tolerance: 0.05
start: {x: 2, y: 2, heading: 0}
route:
  - line: 3
CHECK
  - station: {id: S1, at: [5, 2]}
  - line: 2
  - station: {id: S2, at: [7, 2]}
"""


def room(check: str = "") -> str:
    return ROOM.replace("CHECK\n", check)


def findings(text: str) -> list[str]:
    loaded = parse_plan(text)
    if loaded.plan is None:
        return [f"{f.line}:{f.column}: {f.severity}: {f.message}" for f in loaded.findings]
    return [
        f"{f.line}:{f.column}: {f.severity}: {f.message}" for f in check_plan(loaded.plan).findings
    ]


def test_landmarks_and_checks_load_and_validate():
    text = room("  - check: {landmarks: [south, west]}\n")
    loaded = parse_plan(text)
    assert loaded.plan is not None
    assert [lm.id for lm in loaded.plan.site.landmarks] == ["south", "west", "M1", "behind"]
    assert not [f for f in findings(text) if "error" in f]


@pytest.mark.parametrize(
    ("check", "where", "says"),
    [
        ("  - check: {landmarks: [nowhere]}\n", "16:", "no landmark 'nowhere'"),
        ("  - check: {landmarks: [behind]}\n", "16:", "blocked by obstacle 'pillar'"),
        ("  - check: {landmarks: []}\n", "16:", "at least 1"),
        ("  - check: {marks: [south]}\n", "16:", "landmarks"),
    ],
)
def test_a_bad_check_is_an_error_at_its_place(check, where, says):
    out = findings(room(check))
    assert any(f.startswith(where) and says in f for f in out), out


def test_a_check_of_one_face_warns_that_an_axis_stays_unmeasured():
    out = findings(room("  - check: {landmarks: [south]}\n"))
    assert any("warning" in f and "across x" in f for f in out), out


@pytest.mark.parametrize(
    ("landmarks", "says"),
    [
        ("    - {id: a, face: [[0, 0]]}\n", "at least 2"),
        ("    - {id: a, face: [[0, 0], [0.05, 0]]}\n", "at least 0.1 m apart"),
        ("    - {id: a, mark: [1, 1]}\n    - {id: a, mark: [2, 2]}\n", "used twice"),
        ("    - {id: a, mark: [1, 1], face: [[0, 0], [1, 0]]}\n", "exactly one of"),
    ],
)
def test_bad_landmarks_are_errors(landmarks, says):
    text = ROOM.replace("    - {id: south, face: [[0, 0], [12, 0]]}\n", landmarks).replace(
        "CHECK\n", ""
    )
    out = findings(text)
    assert any(says in f for f in out), out


def test_sightings_fix_the_position_that_the_covariance_promises():
    plan = parse_plan(room()).plan
    marks = [plan.site.landmark("M1"), plan.site.landmark("south")]
    cov = check_covariance(marks, 5.0, 2.0, 0.0, SightingParams())
    # The face's angle (±2.8 mrad) over the mark's 2.2 m lever: about 3 mm across.
    assert 0.001 < position_sigma_m(cov) < 0.004
    with_west = check_covariance(
        [*marks, plan.site.landmark("west")], 5.0, 2.0, 0.0, SightingParams()
    )
    assert position_sigma_m(with_west) < position_sigma_m(cov)
    assert unfixed_axis([plan.site.landmark("south")]) == "x"
    assert unfixed_axis(marks) is None
    rng = np.random.default_rng(3)
    ms = sightings(marks, 5.0, 2.0, 0.01, rng, SightingParams())
    assert ms[0].forward_m == pytest.approx(
        math.cos(0.01) * -1.0 + math.sin(0.01) * -2.0, abs=0.005
    )


def test_the_chooser_takes_landmarks_in_sight_that_fix_both_axes():
    plan = parse_plan(room()).plan
    checked = check_plan(plan)
    blockers = [(t.name, t.geometry) for t in checked.things]
    chosen = choose_landmarks(plan.site.landmarks, 5.0, 2.0, 0.0, blockers, SightingParams())
    assert chosen and unfixed_axis(chosen) is None
    assert "behind" not in [lm.id for lm in chosen]  # the pillar hides it


def test_the_prediction_of_a_checked_station_is_the_checks_accuracy():
    plain = parse_plan(room()).plan
    checked_plan = parse_plan(room("  - check: {landmarks: [M1, south, west]}\n")).plan
    before = predict_plan(plain, check_plan(plain), runs=100)
    after = predict_plan(checked_plan, check_plan(checked_plan), runs=100)
    assert after.stations[0].p95_error_m < 0.004 < before.stations[0].p95_error_m


def test_optimise_accuracy_inserts_checks_and_keeps_the_file(tmp_path):
    source = tmp_path / "tight.yaml"
    source.write_text((ROOT / "plans" / "tight-room-door.yaml").read_text(encoding="utf-8"))
    out = tmp_path / "checked.yaml"
    result = runner.invoke(
        app,
        [
            "plan",
            "optimise",
            str(source),
            "-o",
            str(out),
            "--accuracy",
            "--within",
            "0.005",
            "--runs",
            "100",
            "--json",
        ],
    )
    assert result.exit_code == 0, result.output
    report = json.loads(result.output)
    assert report["checks_added"] == 3
    assert all(s["p95_after_m"] <= 0.005 for s in report["stations"])
    text = out.read_text(encoding="utf-8")
    # The operator's lines are all still there, in order; only checks were added.
    original = source.read_text(encoding="utf-8").splitlines()
    kept = [line for line in text.splitlines() if "- check:" not in line]
    assert kept == original
    assert text.count("- check: {landmarks: [") == 3
    assert runner.invoke(app, ["validate", str(out)]).exit_code == 0


def test_optimise_accuracy_says_when_no_landmark_is_in_sight(tmp_path):
    source = tmp_path / "bare.yaml"
    source.write_text(
        room().replace(
            "  landmarks:\n    - {id: south, face: [[0, 0], [12, 0]]}\n"
            "    - {id: west, face: [[0, 0], [0, 8]]}\n    - {id: M1, mark: [4, 0]}\n"
            "    - {id: behind, mark: [5, 7.9]}\n",
            "",
        ),
        encoding="utf-8",
    )
    out = tmp_path / "o.yaml"
    result = runner.invoke(
        app,
        [
            "plan",
            "optimise",
            str(source),
            "-o",
            str(out),
            "--accuracy",
            "--within",
            "0.001",
            "--runs",
            "40",
        ],
    )
    assert result.exit_code == 0, result.output
    assert "no landmark is in sight" in result.output and "still missed" in result.output


def test_the_planner_keeps_checks_before_stations_and_refuses_others():
    text = room("  - check: {landmarks: [M1, south]}\n")
    plan = parse_plan(text).plan
    outcome = optimise_plan(plan, text)
    assert "- check: {landmarks: [M1, south]}" in outcome.text
    stray = text.replace(
        "  - line: 2\n", "  - line: 1\n  - check: {landmarks: [south]}\n  - line: 1\n"
    )
    with pytest.raises(PlanningError, match="not right before a station"):
        optimise_plan(parse_plan(stray).plan, stray)


def test_a_checked_plan_needs_the_improved_controller(tmp_path):
    plan = tmp_path / "c.yaml"
    plan.write_text(room("  - check: {landmarks: [M1, south]}\n"), encoding="utf-8")
    result = runner.invoke(
        app,
        ["run", str(plan), "--controller", "paper", "--no-record", "--out", str(tmp_path / "r")],
    )
    assert result.exit_code == 2
    assert "landmark checks" in result.output and "improved controller" in result.output
    assert not (tmp_path / "r").exists()  # refused before anything was written


def test_a_checked_run_knows_its_stations_to_millimetres(tmp_path):
    plan = tmp_path / "c.yaml"
    plan.write_text(
        room("  - check: {landmarks: [M1, south, west]}\n").replace(
            "  - station: {id: S2, at: [7, 2]}\n",
            "  - check: {landmarks: [M1, south]}\n  - station: {id: S2, at: [7, 2]}\n",
        ),
        encoding="utf-8",
    )
    out = tmp_path / "r"
    result = runner.invoke(
        app,
        ["run", str(plan), "--controller", "improved", "--no-record", "--json", "--out", str(out)],
    )
    assert result.exit_code == 0, result.output
    report = json.loads(result.output)
    assert all(s["error_m"] < 0.005 for s in report["stations"]), report["stations"]
    checks = [json.loads(line) for line in (out / "run.jsonl").read_text().splitlines()]
    assert sum(1 for r in checks if r["event"] == "check") == 2


def test_a_total_station_run_knows_every_station_to_millimetres(tmp_path):
    result = runner.invoke(
        app,
        [
            "run",
            str(ROOT / "plans" / "tight-room-door.yaml"),
            "--controller",
            "improved",
            "--total-station",
            "sim",
            "--no-record",
            "--json",
            "--out",
            str(tmp_path / "r"),
        ],
    )
    assert result.exit_code == 0, result.output
    assert all(s["error_m"] < 0.005 for s in json.loads(result.output)["stations"])


def test_total_station_options_are_checked(tmp_path):
    plan = str(ROOT / "plans" / "tight-room-door.yaml")
    result = runner.invoke(
        app,
        [
            "run",
            plan,
            "--total-station",
            "sim",
            "--controller",
            "paper",
            "--out",
            str(tmp_path / "a"),
        ],
    )
    assert result.exit_code == 2 and "--controller improved" in result.output
    result = runner.invoke(
        app,
        [
            "run",
            plan,
            "--total-station",
            "sim",
            "--vehicle",
            "tcp://127.0.0.1:1",
            "--out",
            str(tmp_path / "b"),
        ],
    )
    assert result.exit_code == 2 and "TCP" in result.output


def test_the_bundled_checked_plans_are_valid():
    for path in sorted((ROOT / "plans" / "checked").glob("*.yaml")):
        result = runner.invoke(app, ["validate", str(path)])
        assert result.exit_code == 0, (path, result.output)
        assert "- check:" in path.read_text(encoding="utf-8")


def test_a_check_that_contradicts_the_estimate_stops_the_run(tmp_path):
    # The vehicle stands 0.3 m beside the start the plan gives (and its estimate
    # believes, to a few millimetres): every sighting at the check disagrees with the
    # estimate beyond the gate. Driving on would be driving from an unknown pose.
    from mission.execution.executor import Executor
    from mission.execution.vehicles import simulated_link
    from mission.files.records import StopCause
    from mission.files.rundir import RunDir, read_log
    from mission.robot.link import SimulatedRobot
    from vehicle.pose import Pose

    text = room("  - check: {landmarks: [M1, south, west]}\n")
    plan = parse_plan(text).plan
    checked = check_plan(plan)
    start = plan.start.pose
    link = simulated_link(
        1, Pose(start.x_m, start.y_m + 0.3, start.heading_rad), controller="improved"
    )
    (tmp_path / "run").mkdir()
    run = RunDir(tmp_path / "run")
    robot = SimulatedRobot(run.robot_journal, frozenset())
    report = Executor(
        plan, "", compile_plan(plan, checked.items), link, robot, run, hold_line=True
    ).run_mission()
    assert report.cause is StopCause.INTEGRITY, report.reason
    # The west face agrees (the error is along it); the south face and the mark do not.
    assert "2 of the 3 measurements" in report.reason and "filter's gate" in report.reason
    assert not any(s.work == "done" for s in report.stations)  # nothing worked from it
    checks = [r for r in read_log(run.log_path) if r["event"] == "check"]
    assert checks[-1]["used"] == 1
