"""``trackpilot replay RUN_DIR|FILE.rrd``: open, serve, screenshot or summarise a recording."""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console

_err = Console(stderr=True, soft_wrap=True)
_out = Console(soft_wrap=True)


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


def _fail(message: str, code: int = 2) -> typer.Exit:
    _err.print(f"error: {message}", markup=False, highlight=False)
    return typer.Exit(code)


def recordings_in(target: Path) -> list[Path]:
    """The recording files of a run directory (in order), or the file itself."""
    if not target.exists():
        raise _fail(f"{target}: no such file or directory")
    if target.is_dir():
        files = sorted(
            target.glob("recording*.rrd"), key=lambda p: (p.name != "recording.rrd", p.name)
        )
        if not files:
            raise _fail(
                f"{target} holds no recording (recording.rrd): was the run made with --no-record?"
            )
        return files
    if target.suffix != ".rrd":
        raise _fail(f"{target} is not a rerun recording (.rrd)")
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
    try:
        RrdReader(path).stream().to_chunks()
        return path
    except Exception as exc:
        problem = exc
    copy = scratch / path.name
    done = subprocess.run(
        [_viewer(), "rrd", "filter", "--continue-on-error", str(path), "-o", str(copy)],
        capture_output=True,
        env={**os.environ, "RERUN_ANALYTICS": "0"},
    )
    try:
        if done.returncode != 0:
            raise RuntimeError(done.stderr.decode(errors="replace")[-200:])
        RrdReader(copy).stream().to_chunks()
    except Exception:
        raise _fail(f"{path} cannot be read as a recording: {problem}") from None
    _err.print(
        f"note: {path} ends in a half-written frame (the run did not end "
        "cleanly); reading what is complete",
        markup=False,
        highlight=False,
    )
    return copy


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
    for chunk in chunks:
        entity = chunk.entity_path
        entities.add(entity)
        batch = chunk.to_record_batch()
        names = batch.schema.names
        if "vehicle_time" in names:
            times = _seconds(batch.column("vehicle_time"))
            if times:
                summary.duration_s = max(summary.duration_s, max(times))
        if entity == "/site/vehicle/estimated" and not chunk.is_static:
            summary.steps += batch.num_rows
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


def _viewer() -> str:
    """The rerun viewer binary that came with rerun-sdk."""
    candidate = Path(sys.executable).with_name("rerun")
    if candidate.exists():
        return str(candidate)
    found = shutil.which("rerun")
    if found is None:
        raise _fail("the rerun viewer is not installed (it comes with rerun-sdk)")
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
    import socket
    import time

    from rerun.experimental import ViewerClient

    with tempfile.TemporaryDirectory(prefix="trackpilot-shot-") as scratch:
        sources = [readable(f, Path(scratch)) for f in files]
        expected = max(summarise(f).steps for f in sources) - 1
        with socket.socket() as probe:
            probe.bind(("127.0.0.1", 0))
            port = probe.getsockname()[1]
        env = dict(os.environ, RERUN_ANALYTICS="0")
        proc = subprocess.Popen(
            [
                _viewer(),
                "--headless",
                "--port",
                str(port),
                "--bind",
                "127.0.0.1",
                "--hide-welcome-screen",
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            env=env,
            start_new_session=True,  # a process group of its own: see _stop_group
        )
        started = time.monotonic()
        deadline = started + timeout_s
        try:
            client = None
            while client is None:
                if proc.poll() is not None:
                    err = proc.stderr.read() if proc.stderr is not None else b""
                    detail = err.decode(errors="replace").strip().splitlines()[-2:]
                    text = " ".join(detail).lower()
                    hint = (
                        (
                            " (headless rendering needs a Vulkan driver: apt-get install "
                            "mesa-vulkan-drivers)"
                        )
                        if "vulkan" in text or "adapter" in text
                        else ""
                    )
                    raise _fail(f"the headless viewer did not start{hint}: {' | '.join(detail)}")
                try:
                    client = ViewerClient(f"rerun+http://127.0.0.1:{port}/proxy")
                    client.get_state()
                except Exception:
                    client = None
                    if time.monotonic() > deadline:
                        raise _fail("the headless viewer did not answer") from None
                    time.sleep(0.2)
            client.open([str(f) for f in sources])
            end_s = 0.0
            while True:
                # A timeline's end is None while the viewer has nothing on it yet.
                ends = {
                    t.name: t.end
                    for r in client.get_state().recordings
                    for t in r.timelines
                    if t.end is not None
                }
                if ends.get("step", -1) >= expected:
                    end_s = float(ends.get("vehicle_time", 0)) / 1e9
                    break
                if time.monotonic() > deadline:
                    raise _fail(f"the viewer had not loaded the recording after {timeout_s:.0f} s")
                time.sleep(0.2)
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
                raise _fail("the viewer did not write the screenshot")
        finally:
            _stop_group(proc)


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


def replay(
    target: Annotated[
        Path, typer.Argument(help="A run directory or a .rrd recording.", show_default=False)
    ],
    web: Annotated[
        bool, typer.Option("--web", help="Serve the web viewer on loopback and print its address.")
    ] = False,
    port: Annotated[int, typer.Option(help="Port of the web viewer (--web).")] = 9090,
    screenshot_to: Annotated[
        Path | None,
        typer.Option("--screenshot", help="Render a PNG without a display.", show_default=False),
    ] = None,
    at: Annotated[
        float | None,
        typer.Option(
            help="With --screenshot: the moment of the run, in seconds of vehicle time.",
            show_default=False,
        ),
    ] = None,
    summary: Annotated[
        bool, typer.Option("--summary", help="Print what the recording holds.")
    ] = False,
    as_json: Annotated[bool, typer.Option("--json", help="With --summary: as JSON.")] = False,
) -> None:
    """Open a run's recording in the viewer; or serve it, screenshot it, summarise it."""
    files = recordings_in(target)
    if at is not None and (screenshot_to is None or not math.isfinite(at) or at < 0):
        raise _fail("--at needs --screenshot and a time of zero or more seconds")
    if summary:
        results = [summarise(f) for f in files]
        if as_json:
            typer.echo(json.dumps([r.to_json() for r in results]))
        else:
            for r in results:
                _print_summary(r)
        return
    if screenshot_to is not None:
        screenshot(files, screenshot_to, at)
        _out.print(f"screenshot written to {screenshot_to}", markup=False)
        return
    viewer = _viewer()
    if web:
        cmd = [
            viewer,
            "--serve-web",
            "--bind",
            "127.0.0.1",
            "--web-viewer-port",
            str(port),
            *map(str, files),
        ]
        _err.print(
            f"web viewer on http://127.0.0.1:{port} (loopback only); Ctrl-C to stop", markup=False
        )
        raise typer.Exit(subprocess.call(cmd, env=dict(os.environ, RERUN_ANALYTICS="0")))
    if not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
        raise _fail(
            "no display to open the viewer on: use --web (a browser on this machine), "
            "--screenshot PNG or --summary"
        )
    raise typer.Exit(subprocess.call([viewer, *map(str, files)]))


def _print_summary(r: RecordingSummary) -> None:
    _out.print(
        f"{r.path}: {r.duration_s:.1f} s of vehicle time, {r.steps} control steps, "
        f"{len(r.stations)} stations, {len(r.events)} events",
        markup=False,
    )
    for s in r.stations:
        error = "-" if s["error_m"] is None else f"{s['error_m'] * 1000:.1f} mm"
        tol = s["tolerance_m"]
        verdict = (
            ""
            if s["error_m"] is None or tol is None
            else ("  within tolerance" if s["error_m"] <= tol else "  OUT of tolerance")
        )
        _out.print(f"  station {s['id']}: error {error} at t={s['t']:.1f} s{verdict}", markup=False)
    for t, level, text in r.events:
        if level != "INFO" or text.startswith(("mission", "work")):
            _out.print(f"  {t:8.1f} s  {level:5}  {text}", markup=False)
