"""Run files that survive crashes, edits and signals: torn lines, damaged or edited
checkpoints and journals, early failures, SIGTERM and a second signal."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from mission.cli import app
from mission.files.rundir import read_log

ROOT = Path(__file__).parents[3]
SMALL = str(ROOT / "tests" / "plans" / "small-room.yaml")
runner = CliRunner()


def stopped_at_b(tmp_path: Path) -> Path:
    """A small-room run stopped by the robot failing at B: resumable."""
    out = tmp_path / "r"
    first = runner.invoke(
        app, ["run", SMALL, "--out", str(out), "--no-record", "--fail-station", "B"]
    )
    assert first.exit_code == 1, first.output
    return out


def resume(out: Path, *extra: str):
    return runner.invoke(app, ["run", SMALL, "--resume", str(out), "--no-record", *extra])


def test_a_torn_last_line_is_cut_before_the_resume_appends(tmp_path):
    out = stopped_at_b(tmp_path)
    for name in ("run.jsonl", "robot.jsonl"):
        with (out / name).open("a", encoding="utf-8") as f:
            f.write('{"event": "st')  # what a crash mid-write leaves
    result = resume(out, "--json")
    assert result.exit_code == 0, result.output
    for name in ("run.jsonl", "robot.jsonl"):
        lines = (out / name).read_text(encoding="utf-8").splitlines()
        assert all(json.loads(line) for line in lines), name  # every line whole
    events = [r["event"] for r in read_log(out / "run.jsonl")]
    assert events.count("mission_start") == 1 and events.count("mission_resume") == 1


@pytest.mark.parametrize(
    "edit, says",
    [
        (lambda c: c.update(next_step=-3), "next_step must be a step number"),
        (lambda c: c.update(next_step=999), "beyond the plan's"),
        (lambda c: c.update(next_step=True), "next_step must be a step number"),
        (lambda c: c.update(estimated=[float("nan"), 0, 0]), "estimated must be finite"),
        (lambda c: c.update(estimated=[1, 2]), "estimated must be a list of 3 numbers"),
        (lambda c: c.update(elapsed_s=-5), "elapsed_s must not be negative"),
        (lambda c: c["stations"].update(ZZ=c["stations"]["A"]), "'ZZ' is not in the plan"),
        (lambda c: c["stations"]["A"].update(work="maybe"), "station A: work must be"),
        (lambda c: c["stations"]["A"].update(time_s="late"), "station A: time_s must be"),
        (lambda c: c.update(stations=[1, 2]), "stations must map each station id"),
    ],
)
def test_an_edited_checkpoint_is_refused_and_nothing_is_written(tmp_path, edit, says):
    out = stopped_at_b(tmp_path)
    path = out / "checkpoint.json"
    good = path.read_text(encoding="utf-8")
    meta = (out / "run.json").read_text(encoding="utf-8")
    checkpoint = json.loads(good)
    edit(checkpoint)
    path.write_text(json.dumps(checkpoint), encoding="utf-8")
    result = resume(out)
    assert result.exit_code == 2 and says in result.output, result.output
    assert "Traceback" not in result.output
    assert (out / "run.json").read_text(encoding="utf-8") == meta  # no resume counted
    path.write_text(good, encoding="utf-8")
    assert resume(out).exit_code == 0


@pytest.mark.parametrize(
    "line, says", [("[1]\n", "line 1 is not a robot record"), ("oops\n", "line 1 is not JSON")]
)
def test_a_damaged_robot_journal_is_refused_with_its_line(tmp_path, line, says):
    out = stopped_at_b(tmp_path)
    journal = out / "robot.jsonl"
    journal.write_text(line + journal.read_text(encoding="utf-8"), encoding="utf-8")
    result = resume(out)
    assert result.exit_code == 2 and says in result.output, result.output
    assert "robot's journal is damaged" in result.output


def test_a_run_that_failed_before_its_first_step_can_be_started_again(tmp_path):
    out = tmp_path / "early"
    # Nothing listens on port 1: the link fails before anything is carried out.
    refused = runner.invoke(
        app, ["run", SMALL, "--vehicle", "tcp://127.0.0.1:1", "--out", str(out), "--no-record"]
    )
    assert refused.exit_code == 4, refused.output
    assert (out / "run.json").exists() and not (out / "checkpoint.json").exists()
    again = resume(out)
    assert again.exit_code == 2 and f"start it again with --out {out}" in again.output
    started = runner.invoke(app, ["run", SMALL, "--out", str(out), "--no-record", "--json"])
    assert started.exit_code == 0, started.output
    assert json.loads((out / "run.json").read_text(encoding="utf-8"))["vehicle"] == "sim"
    # A directory with other files in it is never taken over.
    other = tmp_path / "other"
    other.mkdir()
    (other / "run.json").write_text("{}", encoding="utf-8")
    (other / "notes.txt").write_text("mine", encoding="utf-8")
    taken = runner.invoke(app, ["run", SMALL, "--out", str(other), "--no-record"])
    assert taken.exit_code == 2 and "not empty" in taken.output
    assert (other / "notes.txt").read_text(encoding="utf-8") == "mine"


def _started(plan: Path, out: Path) -> subprocess.Popen[bytes]:
    proc = subprocess.Popen(
        [sys.executable, "-m", "mission.cli", "run", str(plan), "--out", str(out), "--json"],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env=dict(os.environ),
    )
    deadline = time.monotonic() + 120
    while not (out / "checkpoint.json").exists() and proc.poll() is None:
        assert time.monotonic() < deadline, "the run did not start"
        time.sleep(0.05)
    return proc


@pytest.mark.parametrize("signals", [[signal.SIGTERM], [signal.SIGTERM, signal.SIGINT]])
def test_sigterm_stops_like_ctrl_c_and_a_second_signal_leaves_the_files_whole(tmp_path, signals):
    plan = ROOT / "plans" / "checked" / "tight-room-door.yaml"
    out = tmp_path / "r"
    proc = _started(plan, out)
    for sig in signals:
        proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err.decode()
    said = err.decode()
    assert ("terminated" in said or "aborted" in said) and "--resume" in said
    # The files are whole: the checkpoint, the report (a single stop) and the odometry.
    json.loads((out / "checkpoint.json").read_text(encoding="utf-8"))
    if len(signals) == 1:
        report = json.loads((out / "report.json").read_text(encoding="utf-8"))
        assert report["cause"] == "operator" and not report["completed"]
    with np.load(out / "odometry.npz") as odometry:
        assert len(odometry.files) > 0
    assert not list(out.glob("*.tmp")) and not list(out.glob("*.tmp.*"))
    resumed = runner.invoke(app, ["run", str(plan), "--resume", str(out), "--json", "--no-record"])
    assert resumed.exit_code in (0, 5), resumed.output
    assert json.loads(resumed.stdout)["completed"]


def _run_with_file_size_limit(limit_bytes: int, *args: str) -> subprocess.CompletedProcess[str]:
    """``trackpilot ARGS`` where no file may grow beyond ``limit_bytes``: a write past it
    fails with EFBIG, as one on a full disk fails with ENOSPC."""
    import resource

    def limited() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit_bytes, limit_bytes))

    return subprocess.run(
        [sys.executable, "-m", "mission.cli", *args],
        cwd=ROOT,
        preexec_fn=limited,
        capture_output=True,
        text=True,
        timeout=600,
    )


def test_a_full_disk_after_the_mission_is_an_error_of_its_own_and_leaves_no_temporaries(
    tmp_path,
):
    out = tmp_path / "r"
    done = _run_with_file_size_limit(65536, "run", SMALL, "--out", str(out))
    assert done.returncode == 6, done.stderr
    assert "Traceback" not in done.stderr
    assert "not written: odometry.npz" in done.stderr
    assert "the mission completed, but the disk is full" in done.stderr
    assert not [p for p in out.iterdir() if ".tmp" in p.name]
    for name in ("run.json", "checkpoint.json", "report.json"):
        json.loads((out / name).read_text(encoding="utf-8"))


def test_a_disk_that_fills_during_the_mission_stops_it_resumably(tmp_path):
    out = tmp_path / "r"
    # run.jsonl outgrows 2.5 kB after a few steps; the checkpoint (2 kB) still fits.
    stopped = _run_with_file_size_limit(2500, "run", SMALL, "--out", str(out), "--no-record")
    assert stopped.returncode == 6, stopped.stderr
    assert "the disk is full at step" in stopped.stderr and "--resume" in stopped.stderr
    assert "Traceback" not in stopped.stderr
    step = json.loads((out / "checkpoint.json").read_text(encoding="utf-8"))["next_step"]
    assert step > 0
    resumed = resume(out, "--json")
    assert resumed.exit_code == 0, resumed.output
    journal = [json.loads(line) for line in (out / "robot.jsonl").read_text().splitlines()]
    done = [r["station"] for r in journal if r["event"] == "done"]
    assert sorted(done) == ["A", "B", "C"]  # each station worked once


def test_a_nearly_full_disk_stops_before_the_first_step_and_records_nothing(tmp_path, monkeypatch):
    import shutil

    real = shutil.disk_usage
    monkeypatch.setattr(shutil, "disk_usage", lambda p: real(p)._replace(free=3_000_000))
    out = tmp_path / "r"
    result = runner.invoke(app, ["run", SMALL, "--out", str(out)])
    assert result.exit_code == 6, result.output
    assert "only 3 MB free on its disk, not recording" in result.output
    assert "the disk is full at step 0: only 3.0 MB are left" in result.output
    monkeypatch.undo()
    assert resume(out).exit_code == 0


def test_a_recording_whose_file_sink_never_starts_does_not_hold_up_the_mission(
    tmp_path, monkeypatch
):
    import threading

    import rerun as rr

    import mission.files.recording as recording

    stuck = threading.Event()
    monkeypatch.setattr(rr.RecordingStream, "save", lambda *a, **k: stuck.wait(30))
    monkeypatch.setattr(recording, "SAVE_TIMEOUT_S", 0.2)
    monkeypatch.setattr(rr, "unregister_shutdown", lambda: None)
    out = tmp_path / "r"
    result = runner.invoke(app, ["run", SMALL, "--out", str(out)])
    stuck.set()
    assert result.exit_code == 6, result.output
    assert "the file sink did not start" in result.output
    assert "the mission goes on" in result.output
    assert json.loads((out / "report.json").read_text(encoding="utf-8"))["completed"]
