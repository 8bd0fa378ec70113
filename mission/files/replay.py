"""Recordings read back: which files a run left, a torn file's whole frames, summaries,
content fingerprints, and headless screenshots through rerun's own viewer."""

from __future__ import annotations

import itertools
import math
import os
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mission.files.rundir import RunDir
from vehicle.errors import ExitCode, TrackpilotError

__all__ = [
    "RecordingSummary",
    "ReplayError",
    "TornRecording",
    "fingerprint",
    "readable",
    "recordings_in",
    "screenshot",
    "summarise",
    "viewer",
]


@dataclass
class RecordingSummary:
    """What a recording holds, read back from the file."""

    path: Path
    duration_s: float = 0.0
    steps: int = 0
    stations: list[dict[str, Any]] = field(default_factory=list)
    events: list[tuple[float, str, str]] = field(default_factory=list)
    entities: list[str] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        return {
            "recording": str(self.path),
            "duration_s": round(self.duration_s, 3),
            "steps": self.steps,
            "stations": self.stations,
            "events": [{"t": round(t, 3), "level": lv, "text": x} for t, lv, x in self.events],
            "entities": self.entities,
        }


class TornRecording(UserWarning):
    """A recording whose last frame was torn by a crash: what is whole is read."""


class ReplayError(TrackpilotError):
    """A recording that cannot be read or shown; the message says why and what to do."""

    exit_code = ExitCode.USAGE


def recordings_in(target: Path) -> list[Path]:
    """The recording files of a run directory (in order), or the file itself."""
    if not target.exists():
        raise ReplayError(f"{target}: no such file or directory")
    if target.is_dir():
        files = RunDir(target).recordings()
        if not files:
            raise ReplayError(
                f"{target} holds no recording (recording.rrd): was the run made with --no-record?"
            )
        return files
    if target.suffix != ".rrd":
        raise ReplayError(f"{target} is not a rerun recording (.rrd)")
    return [target]


def readable(path: Path, scratch: Path) -> Path:
    """``path``, or when its last frame was torn by a crash, a copy of its whole frames.

    A run that died leaves a recording without its footer (rerun reads those) and
    possibly with a half-written last frame (rerun's reader refuses those). rerun's own
    ``rrd filter --continue-on-error`` copies what is whole.
    """
    import warnings

    from rerun.chunk import RrdReader

    warnings.filterwarnings("ignore", message="RRD file has no footer")
    # First in a child process: a damaged file can crash the SDK's native reader
    # (an abort, not an exception), and that must not take the command with it.
    probe = subprocess.run(
        [sys.executable, "-c", _PROBE, str(path)],
        capture_output=True,
        env={**os.environ, "RERUN_ANALYTICS": "0"},
    )
    if probe.returncode == 0:
        return path
    if probe.returncode != 1:
        raise ReplayError(
            f"{path} is damaged: the recording reader crashed on it (exit {probe.returncode})"
        )
    problem = probe.stderr.decode(errors="replace").strip().splitlines()[-1:] or ["unreadable"]
    copy = scratch / path.name
    done = subprocess.run(
        [viewer(), "rrd", "filter", "--continue-on-error", str(path), "-o", str(copy)],
        capture_output=True,
        env={**os.environ, "RERUN_ANALYTICS": "0"},
    )
    try:
        if done.returncode != 0:
            raise RuntimeError(done.stderr.decode(errors="replace")[-200:])
        RrdReader(copy).stream().to_chunks()
    except Exception:
        raise ReplayError(f"{path} cannot be read as a recording: {problem[0]}") from None
    warnings.warn(
        f"{path} ends in a half-written frame (the run did not end cleanly); "
        "reading what is complete",
        TornRecording,
        stacklevel=2,
    )
    return copy


_PROBE = """
import sys, warnings
warnings.filterwarnings("ignore")
from rerun.chunk import RrdReader
try:
    RrdReader(sys.argv[1]).stream().to_chunks()
except Exception as exc:
    print(exc, file=sys.stderr)
    sys.exit(1)
"""
MAX_STEP_GAP_S = 5.0  # the control loop logs every 50 ms step; a longer gap is a hole
MAX_RUN_S = 7 * 86400.0  # a mission of a week is beyond any site's
SPAN_MARGIN_S = 60.0  # events this far beyond the steps' span are still plausible
MAX_PERIOD_S = 0.06  # the loop's longest period (50 ms and its jitter), with margin


def _check_consistent(
    path: Path, steps: list[float], times: list[float], seqs: list[int], *, ended: bool
) -> None:
    """ReplayError when what was read cannot be one run's recording: times running
    backwards or jumping, the same steps twice (two recordings in one file), events
    missing from their numbering."""
    if any(not math.isfinite(t) or t < 0 for t in times):
        raise ReplayError(f"{path} is damaged: a time that is negative or not a number")
    beyond = [t for t in times if t > MAX_RUN_S]
    if beyond:
        raise ReplayError(
            f"{path} is damaged: a time of {max(beyond):.0f} s, longer than any run "
            f"({MAX_RUN_S / 86400:.0f} days)"
        )
    if steps:
        ordered = sorted(steps)
        if len(set(ordered)) != len(ordered):
            raise ReplayError(
                f"{path} holds the same control steps twice: two recordings in one file, "
                "or a damaged one; replay each run's own recording"
            )
        gap = max((b - a for a, b in itertools.pairwise(ordered)), default=0.0)
        if gap > MAX_STEP_GAP_S:
            raise ReplayError(f"{path} is damaged: its control steps break off for {gap:.1f} s")
        # A run that ended flushed every step; one that crashed may have left the last
        # FLUSH_EVERY steps unwritten while its events went out.
        from mission.files.recording import FLUSH_EVERY

        unflushed = 0.0 if ended else FLUSH_EVERY * MAX_PERIOD_S
        # Over TCP the last events may follow the last telemetry row by seconds.
        low, high = ordered[0] - SPAN_MARGIN_S, ordered[-1] + SPAN_MARGIN_S + unflushed
        outside = [t for t in times if not low <= t <= high]
        if outside:
            raise ReplayError(
                f"{path} is damaged: a time of {max(outside, key=abs):.1f} s lies outside "
                f"its control steps ({ordered[0]:.1f}-{ordered[-1]:.1f} s)"
            )
    if seqs:
        if len(set(seqs)) != len(seqs):
            raise ReplayError(f"{path} holds the same events twice: two recordings in one file")
        missing = sorted(set(range(max(seqs) + 1)) - set(seqs))
        if missing:
            raise ReplayError(
                f"{path} is damaged: {len(missing)} of its {max(seqs) + 1} events are missing"
            )


def _seconds(column: Any) -> list[float]:
    import pyarrow as pa

    return [v / 1e9 for v in column.cast(pa.int64()).to_pylist()]


def summarise(path: Path) -> RecordingSummary:
    """Read the recording back (also one whose run crashed and left no footer)."""
    from rerun.chunk import RrdReader

    summary = RecordingSummary(path)
    with tempfile.TemporaryDirectory(prefix="trackpilot-read-") as scratch:
        chunks = RrdReader(readable(path, Path(scratch))).stream().to_chunks()
    entities: set[str] = set()
    last: dict[str, dict[str, Any]] = {}
    step_times: list[float] = []
    all_times: list[float] = []
    seqs: list[int] = []
    for chunk in chunks:
        entity = chunk.entity_path
        entities.add(entity)
        batch = chunk.to_record_batch()
        names = batch.schema.names
        times = []
        if "vehicle_time" in names:
            times = _seconds(batch.column("vehicle_time"))
            all_times += times
        if entity == "/site/vehicle/estimated" and not chunk.is_static:
            summary.steps += batch.num_rows
            step_times += times
        if entity == "/events" and "event_seq" in names:
            seqs += [int((v or [-1])[0]) for v in batch.column("event_seq").to_pylist()]
        if entity == "/events" and "TextLog:text" in names:
            texts = batch.column("TextLog:text").to_pylist()
            levels = (
                batch.column("TextLog:level").to_pylist()
                if "TextLog:level" in names
                else [None] * len(texts)
            )
            for t, level, text in zip(times, levels, texts, strict=True):
                summary.events.append((t, (level or ["INFO"])[0], (text or [""])[0]))
        if entity.startswith("/site/stations/") and "error_m" in names:
            ids = batch.column("station_id").to_pylist()
            errors = batch.column("error_m").to_pylist()
            tols = batch.column("tolerance_m").to_pylist()
            for t, sid, err, tol in zip(times, ids, errors, tols, strict=True):
                error = (err or [math.nan])[0]
                last[(sid or ["?"])[0]] = {
                    "id": (sid or ["?"])[0],
                    "error_m": None if error is None or math.isnan(error) else round(error, 4),
                    "tolerance_m": (tol or [None])[0],
                    "t": round(t, 3),
                }
    ended = any(
        text.startswith(("mission_end", "mission_stopped", "mission_refused"))
        for _, _, text in summary.events
    )
    _check_consistent(path, step_times, all_times, seqs, ended=ended)
    summary.duration_s = max(all_times, default=0.0)
    summary.events.sort(key=lambda e: e[0])
    summary.stations = sorted(last.values(), key=lambda s: s["t"])
    summary.entities = sorted(entities)
    return summary


def fingerprint(path: Path) -> str:
    """A digest of what the recording holds, independent of row ids and chunking.

    Each entity's rows, every component, every timeline: what a viewer or a script
    reads: two runs of the same plan and seed give the same fingerprint, whatever
    process made them and however rerun chunked and numbered their rows.
    """
    import hashlib

    from rerun.chunk import RrdReader

    reader = RrdReader(path)
    store = reader.recordings()[0]
    rows: dict[str, list[str]] = {}
    for chunk in reader.stream(store=store).to_chunks():
        batch = chunk.to_record_batch()
        keep = [n for n in batch.schema.names if n != "rerun.controls.RowId"]
        table = batch.select(keep)
        columns = {
            n: table.column(n).cast("int64").to_pylist()
            if str(table.column(n).type).startswith(("duration", "timestamp"))
            else table.column(n).to_pylist()
            for n in keep
        }
        key = f"{chunk.entity_path}|{'static' if chunk.is_static else 'temporal'}"
        for k in range(table.num_rows):
            rows.setdefault(key, []).append(repr([columns[n][k] for n in keep]))
    digest = hashlib.sha256()
    for key in sorted(rows):
        digest.update(key.encode())
        for row in sorted(rows[key]):
            digest.update(row.encode())
    return digest.hexdigest()


def viewer() -> str:
    """The rerun viewer binary that came with rerun-sdk."""
    candidate = Path(sys.executable).with_name("rerun")
    if candidate.exists():
        return str(candidate)
    found = shutil.which("rerun")
    if found is None:
        raise ReplayError("the rerun viewer is not installed (it comes with rerun-sdk)")
    return found


NOTICES_S = 9.0  # how long rerun's headless viewer shows its start-up notices, and more


def screenshot(files: list[Path], png: Path, at_s: float | None, timeout_s: float = 180.0) -> None:
    """Render the recording without a display, at ``at_s`` (default: the end), to ``png``.

    rerun's headless viewer (on the CPU through Vulkan) is started on loopback and
    driven through its client API: the files are opened, and the picture is taken only
    once the viewer holds every step of them, with the time cursor set where asked.
    (The viewer's own ``--screenshot-to`` takes its picture before a large recording
    has loaded.)
    """
    import time

    with tempfile.TemporaryDirectory(prefix="trackpilot-shot-") as scratch:
        sources = [readable(f, Path(scratch)) for f in files]
        expected = max(summarise(f).steps for f in sources) - 1
        started = time.monotonic()
        deadline = started + timeout_s
        port, proc = _start_headless_viewer()
        try:
            client = _connect_viewer(proc, port, deadline)
            client.open([str(f) for f in sources])
            end_s = _wait_loaded(client, expected, deadline, timeout_s)
            client.set_time(
                "vehicle_time",
                duration=end_s if at_s is None else min(at_s, end_s),
                play_state="paused",
            )
            # A few frames at the new time, and the viewer's start-up notices (drawn over
            # the top right view for the first seconds) gone.
            time.sleep(max(1.5, started + NOTICES_S - time.monotonic()))
            client.save_screenshot(str(png))
            wait_until = time.monotonic() + 30
            while not png.exists() and time.monotonic() < wait_until:
                time.sleep(0.1)
            if not png.exists():
                raise ReplayError("the viewer did not write the screenshot")
        except ReplayError:
            raise
        except Exception as exc:  # the viewer client's errors are not part of its API
            # However far the viewer got (it may answer, then fail to render), what the
            # user needs is the same: why, and the package when the driver is missing.
            raise _viewer_failed(proc, f"the viewer could not render {png}", exc) from None
        finally:
            _stop_group(proc)


def vulkan_drivers() -> list[Path]:
    """The Vulkan drivers the loader will find (their ICD files): none, and nothing can
    render. As the loader does, a driver list in the environment replaces the folders."""
    given = os.environ.get("VK_DRIVER_FILES") or os.environ.get("VK_ICD_FILENAMES")
    if given:
        return sorted(Path(f) for f in given.split(os.pathsep) if Path(f).is_file())
    folders = ("/usr/share/vulkan/icd.d", "/etc/vulkan/icd.d")
    return sorted(icd for folder in folders for icd in Path(folder).glob("*.json"))


VULKAN_HINT = (
    "headless rendering needs a Vulkan driver for the CPU "
    "(Debian/Ubuntu: apt-get install mesa-vulkan-drivers)"
)


def _viewer_failed(proc: subprocess.Popen[bytes], what: str, exc: object) -> ReplayError:
    """The error for a viewer that stopped answering or rendering: the hint when this
    machine has no Vulkan driver or the viewer said it could not render."""
    import time

    deadline = time.monotonic() + 3.0
    while proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.1)
    said = ""
    if proc.poll() is not None and proc.stderr is not None:
        said = proc.stderr.read().decode(errors="replace").lower()
    renders = ("vulkan", "adapter", "render context", "wgpu", "software rasterizer")
    if not vulkan_drivers() or any(w in said for w in renders):
        return ReplayError(f"{what}: {VULKAN_HINT}")
    return ReplayError(f"{what} ({exc})")


def _start_headless_viewer() -> tuple[int, subprocess.Popen[bytes]]:
    """rerun's headless viewer on a free loopback port, in a process group of its own."""
    import socket

    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = int(probe.getsockname()[1])
    args = ["--headless", "--port", str(port), "--bind", "127.0.0.1", "--hide-welcome-screen"]
    proc = subprocess.Popen(
        [viewer(), *args],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        env=dict(os.environ, RERUN_ANALYTICS="0"),
        start_new_session=True,  # see _stop_group
    )
    return port, proc


def _connect_viewer(proc: subprocess.Popen[bytes], port: int, deadline: float) -> Any:
    """The viewer's client once it answers; why it did not start when it died."""
    import time

    from rerun.experimental import ViewerClient

    while True:
        if proc.poll() is not None:
            err = proc.stderr.read() if proc.stderr is not None else b""
            lines = err.decode(errors="replace").strip().splitlines()
            text = "\n".join(lines).lower()
            # The viewer's last lines are its troubleshooting links: say what failed.
            why = next(
                (ln.strip() for ln in lines if "panicked" in ln or " ERROR " in ln),
                " | ".join(lines[-2:]),
            )
            renders = ("vulkan", "adapter", "render context", "wgpu", "software rasterizer")
            hint = f": {VULKAN_HINT}" if any(w in text for w in renders) else ""
            raise ReplayError(f"the headless viewer did not start{hint} ({why})")
        try:
            client = ViewerClient(f"rerun+http://127.0.0.1:{port}/proxy")
            client.get_state()
            return client
        except Exception:
            if time.monotonic() > deadline:
                raise ReplayError("the headless viewer did not answer") from None
            time.sleep(0.2)


def _wait_loaded(client: Any, expected_step: int, deadline: float, timeout_s: float) -> float:
    """Wait until the viewer holds step ``expected_step``; the recording's end, seconds."""
    import time

    while True:
        # A timeline's end is None while the viewer has nothing on it yet.
        ends = {
            t.name: t.end
            for r in client.get_state().recordings
            for t in r.timelines
            if t.end is not None
        }
        if ends.get("step", -1) >= expected_step:
            return float(ends.get("vehicle_time", 0)) / 1e9
        if time.monotonic() > deadline:
            raise ReplayError(f"the viewer had not loaded the recording after {timeout_s:.0f} s")
        time.sleep(0.2)


def _stop_group(proc: subprocess.Popen[bytes]) -> None:
    """End the viewer and everything it started.

    The ``rerun`` in a virtual environment is a wrapper that starts the real viewer as
    a child: ending the wrapper alone would leave the viewer running (and its memory).
    """
    import signal
    import time

    for sig in (signal.SIGTERM, signal.SIGKILL):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            return
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline:
            try:
                os.killpg(proc.pid, 0)  # is anyone of the group still there?
            except ProcessLookupError:
                proc.poll()
                return
            proc.poll()
            time.sleep(0.05)
