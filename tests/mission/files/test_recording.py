"""Recordings read back: entities, one point per step, stations, reproducibility, pictures."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rerun.chunk import RrdReader
from typer.testing import CliRunner

from mission.cli import app
from mission.files.replay import ReplayError, fingerprint, summarise
from tests.mission.png_helpers import read_png as _read_png
from tests.system_packages import needs_vulkan

ROOT = Path(__file__).parents[3]
SMALL = ROOT / "tests" / "plans" / "small-room.yaml"
runner = CliRunner()


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("rec") / "run"
    result = runner.invoke(app, ["run", str(SMALL), "--seed", "3", "--out", str(out), "--json"])
    assert result.exit_code == 0, result.output
    return out, json.loads(result.stdout)


def chunks(path, entity):
    return RrdReader(path).stream().filter(content=entity).to_chunks()


def test_the_documented_entities_are_there(run_dir):
    out, _ = run_dir
    entities = set(summarise(out / "recording.rrd").entities)
    for required in (
        "/site",
        "/site/plan/boundary",
        "/site/plan/route",
        "/site/plan/stations",
        "/site/vehicle/estimated",
        "/site/vehicle/measured",
        "/site/vehicle/footprint",
        "/events",
        "/signals/tracks/left/order",
        "/signals/valves/right",
        "/signals/heading/true",
        "/signals/gyro/bias",
    ):
        assert required in entities, required
    assert any(e.startswith("/site/stations/") for e in entities)


def test_one_point_per_control_step_in_each_path(run_dir):
    out, _ = run_dir
    path = out / "recording.rrd"
    for entity in ("/site/vehicle/estimated", "/site/vehicle/measured"):
        got = [c for c in chunks(path, entity) if not c.is_static]
        steps = np.concatenate(
            [np.asarray(c.to_record_batch().column("step").to_pylist()) for c in got]
        )
        assert steps.size > 2000
        assert np.array_equal(np.sort(steps), np.arange(steps.size))  # each step exactly once
        positions = [
            p for c in got for p in c.to_record_batch().column("Points2D:positions").to_pylist()
        ]
        assert all(len(p) == 1 for p in positions)  # one point per row, not a growing path


def test_station_errors_equal_the_report(run_dir):
    out, report = run_dir
    summary = summarise(out / "recording.rrd")
    recorded = {s["id"]: s["error_m"] for s in summary.stations}
    for s in report["stations"]:
        assert recorded[s["id"]] == pytest.approx(s["error_m"], abs=1e-4)


def test_the_site_is_drawn_the_right_way_up(run_dir):
    out, _ = run_dir
    batch = chunks(out / "recording.rrd", "/site")[0].to_record_batch()
    scale = [c for c in batch.schema.names if "scale" in c.lower()]
    assert scale and batch.column(scale[0]).to_pylist()[0][0] == [1.0, -1.0, 1.0]


def _run_in_own_process(out: Path, seed: int) -> Path:
    # Its own interpreter: rerun's row ids and hash orders differ from process to process.
    code = "import sys; from mission.cli import main; sys.argv[0] = 'trackpilot'; main()"
    args = ["run", str(SMALL), "--seed", str(seed), "--out", str(out), "--json"]
    done = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    return out / "recording.rrd"


def test_a_seeded_run_records_the_same_content(tmp_path, run_dir):
    out, _ = run_dir
    first = fingerprint(_run_in_own_process(tmp_path / "first", 3))
    second = fingerprint(_run_in_own_process(tmp_path / "second", 3))
    assert first == second
    assert first == fingerprint(out / "recording.rrd")  # and the same in this process
    other = fingerprint(_run_in_own_process(tmp_path / "other", 4))
    assert other != first


def test_the_fingerprint_sees_one_changed_value(run_dir, tmp_path):
    # The content test must be able to fail: one value changed in a copy of the
    # recording (the station table's error), the fingerprint differs.
    import rerun as rr

    out, _ = run_dir
    original = out / "recording.rrd"
    copy = tmp_path / "changed.rrd"
    shutil.copy(original, copy)
    store = RrdReader(copy).recordings()[0]
    rec = rr.RecordingStream("trackpilot", recording_id=store.recording_id)
    rec.set_log_time_enabled(False)
    rec.set_log_tick_enabled(False)
    rec.save(copy.with_name("extra.rrd"))
    rec.set_time("vehicle_time", duration=1.0)
    rec.log("site/stations/A", rr.AnyValues(error_m=123.0))
    rec.disconnect()
    merged = tmp_path / "merged.rrd"
    done = subprocess.run(
        [
            str(Path(sys.executable).with_name("rerun")),
            "rrd",
            "merge",
            str(copy),
            str(copy.with_name("extra.rrd")),
            "-o",
            str(merged),
        ],
        capture_output=True,
        env={**os.environ, "RERUN_ANALYTICS": "0"},
    )
    assert done.returncode == 0, done.stderr
    assert fingerprint(merged) != fingerprint(original)


def test_no_wall_clock_timeline(run_dir):
    out, _ = run_dir
    for chunk in RrdReader(out / "recording.rrd").stream().to_chunks():
        assert set(chunk.timeline_names) <= {"vehicle_time", "step"}


def test_summary_command(run_dir):
    out, report = run_dir
    result = runner.invoke(app, ["replay", str(out), "--summary", "--json"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)[0]
    assert data["duration_s"] == pytest.approx(report["duration_s"], abs=1.0)
    assert [s["id"] for s in data["stations"]] == ["A", "B", "C"]
    assert any("mission_end" in e["text"] for e in data["events"])
    text = runner.invoke(app, ["replay", str(out / "recording.rrd"), "--summary"])
    assert "station A: error" in text.stdout and "within tolerance" in text.stdout


def test_a_crashed_recording_can_be_summarised(run_dir, tmp_path):
    # A run killed mid-way leaves a file without its footer: cut one short.
    out, _ = run_dir
    data = (out / "recording.rrd").read_bytes()
    torn = tmp_path / "crashed.rrd"
    torn.write_bytes(data[: len(data) * 2 // 3])
    summary = summarise(torn)
    assert summary.steps > 100 and summary.duration_s > 10
    shutil.copy(torn, tmp_path / "recording.rrd")
    result = runner.invoke(app, ["replay", str(tmp_path / "recording.rrd"), "--summary"])
    assert result.exit_code == 0 and "control steps" in result.stdout


def test_replay_errors(tmp_path):
    assert runner.invoke(app, ["replay", str(tmp_path / "nope")]).exit_code == 2
    assert "holds no recording" in runner.invoke(app, ["replay", str(tmp_path)]).output
    (tmp_path / "x.txt").write_text("x")
    assert runner.invoke(app, ["replay", str(tmp_path / "x.txt")]).exit_code == 2
    bad = runner.invoke(app, ["replay", str(tmp_path), "--at", "5"])
    assert bad.exit_code == 2


def test_no_record(tmp_path):
    out = tmp_path / "r"
    result = runner.invoke(app, ["run", str(SMALL), "--out", str(out), "--no-record"])
    assert result.exit_code == 0
    assert not list(out.glob("*.rrd"))


def _headless_viewers() -> int:
    """Headless rerun viewers running on this machine (from /proc)."""
    count = 0
    for cmdline in Path("/proc").glob("[0-9]*/cmdline"):
        try:
            args = cmdline.read_bytes().split(b"\0")
        except OSError:
            continue
        if any(a.endswith(b"rerun") for a in args[:1]) and b"--headless" in args:
            count += 1
    return count


@needs_vulkan
def test_headless_screenshot_shows_the_site(run_dir, tmp_path):
    out, _ = run_dir
    png = tmp_path / "shot.png"
    before = _headless_viewers()
    result = runner.invoke(app, ["replay", str(out), "--screenshot", str(png)])
    assert result.exit_code == 0, result.output
    assert _headless_viewers() == before  # the viewer and its children are gone
    image = _read_png(png)
    h, w, _ = image.shape
    site = image[int(0.06 * h) : int(0.72 * h), : int(0.58 * w)]  # the site view, left

    def blue(im):  # the estimated trail and the route
        r, _g, b = (im[..., k].astype(int) for k in range(3))
        return int(((b > 150) & (r < 90)).sum())

    def green(im):  # stations within their tolerance
        r, g, b = (im[..., k].astype(int) for k in range(3))
        return int(((g > 110) & (r < 90) & (b < 110)).sum())

    # Not blank: many distinct colours; the route and the trail are blue, and the three
    # stations of the small plan (within its 0.20 m tolerance) are green.
    assert len(np.unique(site.reshape(-1, site.shape[-1])[:, :3], axis=0)) > 200
    assert blue(site) > 2000
    assert green(site) > 50
    # 20 s into the run the trail has only begun: less blue, and no station yet.
    early = tmp_path / "early.png"
    result = runner.invoke(app, ["replay", str(out), "--screenshot", str(early), "--at", "20"])
    assert result.exit_code == 0, result.output
    early_site = _read_png(early)[int(0.06 * h) : int(0.72 * h), : int(0.58 * w)]
    assert blue(early_site) < blue(site)
    assert green(early_site) < green(site) / 4


def test_live_serving_keeps_the_file_complete(tmp_path):
    out = tmp_path / "live"
    result = runner.invoke(app, ["run", str(SMALL), "--seed", "3", "--out", str(out), "--serve"])
    assert result.exit_code == 0, result.output
    assert "rerun --connect rerun+http://127.0.0.1:" in result.output
    summary = summarise(out / "recording.rrd")
    assert summary.steps > 2000 and len(summary.stations) == 3
    assert "/site/plan/boundary" in summary.entities  # the scenery reached the file too


@needs_vulkan  # the stand-in viewer is rerun's headless one
def test_view_streams_to_the_viewer_and_keeps_the_file(tmp_path, monkeypatch):
    # A headless viewer already listening stands in for the spawned one: rerun's spawn
    # finds the port taken and connects to what is there.
    import socket
    import time

    from rerun.experimental import ViewerClient

    import mission.files.recording as recording

    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    binary = str(Path(sys.executable).with_name("rerun"))
    viewer = subprocess.Popen(
        [binary, "--headless", "--port", str(port), "--bind", "127.0.0.1", "--hide-welcome-screen"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env=dict(os.environ, RERUN_ANALYTICS="0"),
        start_new_session=True,
    )
    try:
        client = None
        for _ in range(300):
            try:
                client = ViewerClient(f"rerun+http://127.0.0.1:{port}/proxy")
                client.get_state()
                break
            except Exception:
                client = None
                time.sleep(0.2)
        assert client is not None, "the headless viewer did not start"
        view_live = recording.Recorder.view_live
        monkeypatch.setattr(
            recording.Recorder, "view_live", lambda self, port_=0: view_live(self, port)
        )
        monkeypatch.setenv("DISPLAY", ":99")
        out = tmp_path / "v"
        result = runner.invoke(app, ["run", str(SMALL), "--seed", "3", "--out", str(out), "--view"])
        assert result.exit_code == 0, result.output
        summary = summarise(out / "recording.rrd")
        assert summary.steps > 2000 and len(summary.stations) == 3  # the file, whole
        ends: dict = {}
        for _ in range(100):  # the viewer has every step too
            ends = {t.name: t.end for r in client.get_state().recordings for t in r.timelines}
            if (ends.get("step") or 0) >= summary.steps - 1:
                break
            time.sleep(0.2)
        assert (ends.get("step") or 0) >= summary.steps - 1
    finally:
        os.killpg(viewer.pid, 15)
        viewer.wait(timeout=30)


def test_view_without_a_display_creates_nothing(tmp_path, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    out = tmp_path / "v"
    result = runner.invoke(app, ["run", str(SMALL), "--out", str(out), "--view"])
    assert result.exit_code == 2 and "--view needs a display" in result.output
    assert not out.exists()


def test_two_recordings_in_one_file_are_reported(run_dir, tmp_path):
    out, _ = run_dir
    data = (out / "recording.rrd").read_bytes()
    double = tmp_path / "double.rrd"
    double.write_bytes(data + data)
    result = runner.invoke(app, ["replay", str(double), "--summary"])
    assert result.exit_code == 2 and "the same control steps twice" in result.output


def test_a_bit_flip_gives_the_true_figures_or_is_reported(run_dir, tmp_path):
    # Rerun's files carry no checksum, so a flip inside a value goes unseen; what the
    # summary states (duration, steps, events) must be the true figures or an error.
    import random

    out, _ = run_dir
    original = summarise(out / "recording.rrd")
    data = (out / "recording.rrd").read_bytes()
    rng = random.Random(11)
    damaged = tmp_path / "recording.rrd"
    reported = 0
    for _ in range(6):
        flipped = bytearray(data)
        position = rng.randrange(len(data))
        flipped[position] ^= 1 << rng.randrange(8)
        damaged.write_bytes(bytes(flipped))
        result = runner.invoke(app, ["replay", str(damaged), "--summary", "--json"])
        if result.exit_code != 0:
            assert result.exit_code == 2 and "Traceback" not in result.output, result.output
            reported += 1
            continue
        (summary,) = json.loads(result.stdout)
        assert summary["duration_s"] == pytest.approx(original.duration_s, abs=0.01), position
        assert summary["steps"] == original.steps, position
        assert len(summary["events"]) == len(original.events), position


def test_an_event_lost_or_a_time_out_of_place_is_reported(tmp_path):
    from mission.files.recording import Recorder
    from mission.plan import check_plan, load_plan

    plan = load_plan(SMALL).plan
    checked = check_plan(plan)
    for name, damage, says in (
        ("lost.rrd", "lose", "1 of its 4 events are missing"),
        ("late.rrd", "late", "longer than any run"),
    ):
        path = tmp_path / name
        rec = Recorder(path, run_key=name, plan=plan, checked=checked)
        rec.log_event(0.0, "mission_start")
        if damage == "lose":
            rec._events += 1  # as if that event's chunk were lost
        rec.log_event(1e7 if damage == "late" else 1.0, "work_start: station=A")
        rec.log_event(2.0, "mission_end: completed=True")
        rec.close()
        with pytest.raises(ReplayError, match=says):
            summarise(path)


def test_a_screenshot_into_a_missing_folder_is_refused_before_the_viewer_starts(run_dir):
    out, _ = run_dir
    result = runner.invoke(app, ["replay", str(out), "--screenshot", "/nonexistent-dir/s.png"])
    assert result.exit_code == 2 and "does not exist" in result.output


def test_without_a_vulkan_driver_the_screenshot_names_the_package(run_dir, tmp_path, monkeypatch):
    # The Vulkan loader reads its drivers from here: none, as on a machine without one.
    monkeypatch.setenv("VK_ICD_FILENAMES", str(tmp_path / "no-driver.json"))
    out, _ = run_dir
    result = runner.invoke(app, ["replay", str(out), "--screenshot", str(tmp_path / "s.png")])
    assert result.exit_code == 2, result.output
    assert "needs a Vulkan driver" in result.output and "mesa-vulkan-drivers" in result.output


def test_a_crash_of_the_native_reader_is_reported_not_suffered(run_dir, monkeypatch):
    import mission.files.replay as replay

    # Stands in for the SDK aborting on a damaged file (a Rust panic ends in abort).
    monkeypatch.setattr(replay, "_PROBE", "import os; os.abort()")
    out, _ = run_dir
    result = runner.invoke(app, ["replay", str(out), "--summary"])
    assert result.exit_code == 2 and "the recording reader crashed on it" in result.output
