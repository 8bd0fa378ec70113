"""Whole missions on the simulated vehicle: completion, e-stops, robot failures, kills, resume."""

import json
import math
import os
import random
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from mission.cli import app
from mission.common.errors import ExitCode
from mission.execution.executor import Executor
from mission.execution.vehicles import open_simulated
from mission.files.records import StopCause
from mission.files.rundir import RunDir, RunDirError, plan_hash, read_log
from mission.plan import check_plan, compile_plan, load_plan
from mission.robot.link import SimulatedRobot
from mission.usecases.run import RunHooks, RunRequest, run_mission
from vehicle.legs import LegPosition
from vehicle.status import State

ROOT = Path(__file__).parents[3]
SMALL = ROOT / "tests" / "plans" / "small-room.yaml"
EXAMPLES = sorted((ROOT / "plans").glob("*.yaml"))
runner = CliRunner()


class Killed(Exception):
    """A simulated kill of the process."""


def executor(
    path,
    run_dir,
    *,
    seed=1,
    checkpoint=None,
    resumes=0,
    link=None,
    fail=(),
    skip_failed=False,
    hook=None,
    stop=None,
):
    plan = load_plan(path).plan
    steps = compile_plan(plan, check_plan(plan).items)
    link = link or open_simulated(plan, seed, checkpoint, resumes)
    robot = SimulatedRobot(run_dir.robot_journal, frozenset(fail))
    ex = Executor(
        plan,
        plan_hash(path),
        steps,
        link,
        robot,
        run_dir,
        skip_failed=skip_failed,
        boundary_hook=hook,
        should_stop=stop or (lambda: False),
    )
    return ex, link


def robot_done(run_dir):
    lines = run_dir.robot_journal.read_text(encoding="utf-8").splitlines()
    return [json.loads(line)["station"] for line in lines if '"done"' in line]


@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: p.stem)
def test_every_example_plan_completes(tmp_path, path):
    run = RunDir(tmp_path)
    ex, _ = executor(path, run)
    report = ex.run_mission()
    assert report.completed, report.reason
    plan = load_plan(path).plan
    assert [s.id for s in report.stations] == [s.id for s in plan.stations]
    assert all(s.work == "done" and s.measured is not None for s in report.stations)
    assert sorted(robot_done(run)) == sorted(s.id for s in plan.stations)
    # The executor brings the vehicle to each station where the vehicle believes the plan
    # puts it (dead reckoning's own error, which grows with the route, is the simulator's
    # business and issue 8's), and the first station, reached by a short move, is accurate.
    steps = compile_plan(plan, check_plan(plan).items)
    nominal = {s.station.id: s.pose_after for s in steps if s.kind == "work"}
    # Stations reached by a line (a turn's end is where the turn ends).
    by_line = {
        steps[k + 1].station.id
        for k in range(len(steps) - 1)
        if steps[k].kind == "line" and steps[k + 1].kind == "legs_down"
    }
    for s in report.stations:
        if s.id not in by_line:
            continue
        n = nominal[s.id]
        c, si = math.cos(n.heading_rad), math.sin(n.heading_rad)
        dx, dy = s.estimated[0] - n.x_m, s.estimated[1] - n.y_m
        # Along the line the executor sends what is left to the nominal end: millimetres.
        # Across it nothing can be done with lines: eq. (8) holds each line's starting
        # heading, and every stop adds a few hundredths of a degree to the track-based
        # estimate (0.5 m off the row after 23 stations of the hall plan). Holding the
        # plan's heading instead is issue 8's work.
        assert abs(dx * c + dy * si) < 0.005, (s.id, dx, dy)
    first = next(k for k, st in enumerate(steps) if st.kind == "legs_down")
    if not any(st.kind == "turn" for st in steps[:first]):
        # Reached by lines alone: well within the paper's ±50 mm (a turn costs more).
        assert report.stations[0].error_m < 0.05
    records = list(read_log(run.log_path))
    assert records[0]["event"] == "mission_start" and records[-1]["event"] == "mission_end"


def test_robot_failure_stops_the_mission(tmp_path):
    run = RunDir(tmp_path)
    ex, _ = executor(SMALL, run, fail={"B"})
    report = ex.run_mission()
    assert not report.completed and report.cause is StopCause.ROBOT
    assert "station B: robot reported a failure" in report.reason
    assert [s.id for s in report.stations] == ["A", "B"]
    assert robot_done(run) == ["A"]


def test_skip_failed_goes_on(tmp_path):
    run = RunDir(tmp_path)
    ex, _ = executor(SMALL, run, fail={"B"}, skip_failed=True)
    report = ex.run_mission()
    assert report.completed
    assert {s.id: s.work for s in report.stations} == {"A": "done", "B": "failed", "C": "done"}


@settings(max_examples=8, deadline=None)
@given(st.integers(100, 3200))
def test_estop_at_a_random_moment_then_reset_and_resume(tmp_path_factory, at_tick):
    run = RunDir(tmp_path_factory.mktemp("estop"))
    ex, link = executor(SMALL, run)
    ticks = {"n": 0}

    def press(_t, _status):
        ticks["n"] += 1
        if ticks["n"] == at_tick:
            link.vehicle.estop_closed = False

    link.observers.append(press)
    first = ex.run_mission()
    link.observers.clear()
    if first.completed:  # the button was pressed after the end
        assert ticks["n"] < at_tick
        return
    assert first.cause is StopCause.VEHICLE and "estop" in first.reason
    assert link.status().state is State.ESTOPPED
    # Nothing moves while latched; the operator closes the circuit and resets.
    assert link.reset() is not None  # refused: the circuit is still open
    link.vehicle.estop_closed = True
    assert link.reset() is None
    resumed, _ = executor(SMALL, run, link=link)
    report = resumed.run_mission(run.read_checkpoint())
    assert report.completed, report.reason
    assert sorted(robot_done(run)) == ["A", "B", "C"]  # each station exactly once
    assert [s.work for s in report.stations] == ["done", "done", "done"]


def test_resume_after_a_kill_at_every_step_boundary(tmp_path):
    plan = load_plan(SMALL).plan
    steps = compile_plan(plan, check_plan(plan).items)
    for k in range(1, len(steps)):
        run = RunDir(tmp_path / f"kill-{k}")
        run.path.mkdir()

        def kill(index, at=k):
            if index == at:
                raise Killed

        ex, _ = executor(SMALL, run, hook=kill)
        with pytest.raises(Killed):
            ex.run_mission()
        checkpoint = run.read_checkpoint()
        assert checkpoint.next_step == k
        resumed, _ = executor(SMALL, run, checkpoint=checkpoint, resumes=1)
        report = resumed.run_mission(checkpoint)
        assert report.completed, (k, report.reason)
        assert sorted(robot_done(run)) == ["A", "B", "C"], k  # none repeated, none skipped
        assert [s.id for s in report.stations] == ["A", "B", "C"]


def test_kill_during_work_redoes_only_unfinished_work(tmp_path):
    run = RunDir(tmp_path)
    plan = load_plan(SMALL).plan
    steps = compile_plan(plan, check_plan(plan).items)
    work_b = next(s.index for s in steps if s.kind == "work" and s.station.id == "B")
    ex, link = executor(SMALL, run)
    calls = {"n": 0}

    def kill_mid_work(_t, status):
        if ex.robot._order is not None and ex.robot._order.station_id == "B":
            calls["n"] += 1
            if calls["n"] == 40:
                raise Killed

    link.observers.append(kill_mid_work)
    with pytest.raises(Killed):
        ex.run_mission()
    checkpoint = run.read_checkpoint()
    assert checkpoint.next_step == work_b and checkpoint.legs is LegPosition.DOWN
    resumed, relink = executor(SMALL, run, checkpoint=checkpoint, resumes=1)
    assert relink.status().legs is LegPosition.DOWN  # the legs were re-read, still down
    report = resumed.run_mission(checkpoint)
    assert report.completed
    assert sorted(robot_done(run)) == ["A", "B", "C"]


def test_controlled_stop_and_resume(tmp_path):
    run = RunDir(tmp_path)
    flag = {"stop": False}
    ex, link = executor(SMALL, run, stop=lambda: flag["stop"])
    link.observers.append(lambda t, s: flag.__setitem__("stop", flag["stop"] or t > 20.0))
    report = ex.run_mission()
    assert report.cause is StopCause.OPERATOR
    link.observers.clear()
    resumed, _ = executor(SMALL, run, link=link)
    final = resumed.run_mission(run.read_checkpoint())
    assert final.completed and sorted(robot_done(run)) == ["A", "B", "C"]


# --- through the command line ----------------------------------------------------------


def test_run_json(tmp_path):
    result = runner.invoke(
        app, ["run", str(SMALL), "--seed", "2", "--out", str(tmp_path / "r"), "--json"]
    )
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    assert data["completed"] and data["plan"] == "Small room"
    assert [s["id"] for s in data["stations"]] == ["A", "B", "C"]
    for s in data["stations"]:
        assert set(s) >= {"id", "estimated", "measured", "error_m", "heading_error_deg", "work"}
        assert s["work"] == "done" and s["measured"] is not None
    assert data["run_dir"] == str(tmp_path / "r")
    assert (tmp_path / "r" / "report.json").exists()


def _run(plan, **options):
    """``trackpilot run``'s job through its use case (no recording: not what is tested)."""
    return run_mission(RunRequest(plan=plan, record=False, **options), RunHooks())


def test_run_is_reproducible(tmp_path):
    reports = [_run(SMALL, seed=4, out_dir=tmp_path / n).to_json() for n in ("a", "b")]
    strip = [dict(r, run_dir=None) for r in reports]
    assert strip[0] == strip[1]


def test_run_refuses_an_invalid_plan(tmp_path):
    bad = ROOT / "tests" / "plans" / "invalid" / "hits-wall.yaml"
    result = runner.invoke(app, ["run", str(bad), "--out", str(tmp_path / "r")])
    assert result.exit_code == 1
    assert "nothing was sent to the vehicle" in result.output
    assert not (tmp_path / "r").exists()


def test_resume_refuses_a_changed_plan(tmp_path):
    plan = tmp_path / "plan.yaml"
    plan.write_text(SMALL.read_text(encoding="utf-8"), encoding="utf-8")
    first = _run(plan, out_dir=tmp_path / "r", fail_stations=("B",))
    assert first.cause is StopCause.ROBOT
    plan.write_text(
        plan.read_text(encoding="utf-8").replace("duration: 6", "duration: 7"), encoding="utf-8"
    )
    with pytest.raises(RunDirError, match="has changed") as refused:
        _run(plan, resume=tmp_path / "r")
    assert refused.value.exit_code == ExitCode.USAGE


def test_resume_refuses_damaged_run_files(tmp_path):
    out = tmp_path / "r"
    assert _run(SMALL, out_dir=out, fail_stations=("B",)).cause is StopCause.ROBOT
    files = {n: (out / n).read_text(encoding="utf-8") for n in ("run.json", "checkpoint.json")}
    for name, damage, says in (
        ("run.json", "[1, 2]", "run.json holds a JSON list, not an object"),
        ("checkpoint.json", "42", "checkpoint.json holds a JSON int, not an object"),
        ("checkpoint.json", '{"plan_hash": "x"}', "it lacks 'next_step'"),
        ("run.json", "{not json", "cannot be read"),
    ):
        (out / name).write_text(damage, encoding="utf-8")
        with pytest.raises(RunDirError, match=re.escape(says)):
            _run(SMALL, resume=out)
        (out / name).write_text(files[name], encoding="utf-8")
    # Put back, the run resumes.
    assert _run(SMALL, resume=out).completed


def test_resume_after_a_robot_failure(tmp_path):
    out = tmp_path / "r"
    assert _run(SMALL, out_dir=out, fail_stations=("C",)).cause is StopCause.ROBOT
    assert _run(SMALL, resume=out).completed
    assert sorted(robot_done(RunDir(out))) == ["A", "B", "C"]
    with pytest.raises(RunDirError, match="already completed"):
        _run(SMALL, resume=out)


def test_resume_through_the_command_line_says_what_is_wrong(tmp_path):
    out = tmp_path / "r"
    first = runner.invoke(app, ["run", str(SMALL), "--out", str(out), "--fail-station", "C"])
    assert first.exit_code == 1 and "--resume" in first.output
    second = runner.invoke(app, ["run", str(SMALL), "--resume", str(out), "--json"])
    assert second.exit_code == 0, second.output
    assert json.loads(second.stdout)["completed"]
    third = runner.invoke(app, ["run", str(SMALL), "--resume", str(out)])
    assert third.exit_code == 2 and "error: the run in" in third.output
    assert "already completed" in third.output and "Traceback" not in third.output


def test_out_must_be_empty(tmp_path):
    (tmp_path / "r").mkdir()
    (tmp_path / "r" / "x").write_text("x")
    with pytest.raises(RunDirError, match="not empty"):
        _run(SMALL, out_dir=tmp_path / "r")


def test_run_log_survives_random_kills(tmp_path):
    rng = random.Random(7)
    plan = ROOT / "plans" / "hall-drilling.yaml"
    for k in range(3):
        out = tmp_path / f"k{k}"
        proc = subprocess.Popen(
            [sys.executable, "-m", "mission.cli", "run", str(plan), "--out", str(out), "--json"],
            cwd=ROOT,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            env=dict(os.environ),
        )
        # Kill it at a random moment once the mission has begun (start-up time varies).
        log = out / "run.jsonl"
        deadline = time.monotonic() + 60
        while not log.exists() and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.05)
        time.sleep(rng.uniform(0.2, 1.5))
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        log = out / "run.jsonl"
        assert log.exists()
        records = list(read_log(log))  # every complete line parses; a torn last one is skipped
        assert records and records[0]["event"] == "mission_start"
        # The checkpoint is intact JSON (atomic replace) and resumable.
        checkpoint = json.loads((out / "checkpoint.json").read_text(encoding="utf-8"))
        assert checkpoint["next_step"] >= 1
    torn = tmp_path / "torn.jsonl"
    torn.write_text('{"event": "a"}\n{"event": "b"}\n{"eve', encoding="utf-8")
    assert [r["event"] for r in read_log(torn)] == ["a", "b"]
