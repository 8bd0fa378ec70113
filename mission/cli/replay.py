"""``trackpilot replay RUN_DIR|FILE.rrd``: open, serve, screenshot or summarise a recording."""

from __future__ import annotations

import json
import math
import os
import subprocess
import warnings
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from mission.cli.common import fail, out, say

if TYPE_CHECKING:
    from mission.files.replay import RecordingSummary


def replay(
    target: Annotated[
        Path, typer.Argument(help="A run directory or a .rrd recording.", show_default=False)
    ],
    web: Annotated[
        bool, typer.Option("--web", help="Serve the web viewer on loopback and print its address.")
    ] = False,
    port: Annotated[
        int, typer.Option(min=1, max=65535, help="Port of the web viewer (--web).")
    ] = 9090,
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
    from mission.files.replay import ReplayError, TornRecording, recordings_in

    if at is not None and (screenshot_to is None or not math.isfinite(at) or at < 0):
        raise fail("--at needs --screenshot and a time of zero or more seconds")
    if screenshot_to is not None:
        folder = screenshot_to.resolve().parent
        if not folder.is_dir():
            raise fail(f"--screenshot {screenshot_to}: the folder {folder} does not exist")
        if not os.access(folder, os.W_OK):
            raise fail(f"--screenshot {screenshot_to}: the folder {folder} is not writable")
    with warnings.catch_warnings(record=True) as notes:
        warnings.simplefilter("always", TornRecording)
        try:
            _replay(recordings_in(target), web, port, screenshot_to, at, summary, as_json)
        except ReplayError as exc:
            raise fail(str(exc)) from None
        finally:
            for note in notes:
                if issubclass(note.category, TornRecording):
                    say(f"note: {note.message}")


def _replay(
    files: list[Path],
    web: bool,
    port: int,
    screenshot_to: Path | None,
    at: float | None,
    summary: bool,
    as_json: bool,
) -> None:
    from mission.files.replay import screenshot, summarise, viewer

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
        out.print(f"screenshot written to {screenshot_to}", markup=False)
        return
    env = dict(os.environ, RERUN_ANALYTICS="0")
    if web:
        say(f"web viewer on http://127.0.0.1:{port} (loopback only); Ctrl-C to stop")
        cmd = ["--serve-web", "--bind", "127.0.0.1", "--web-viewer-port", str(port)]
        raise typer.Exit(subprocess.call([viewer(), *cmd, *map(str, files)], env=env))
    if not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
        raise fail(
            "no display to open the viewer on: use --web (a browser on this machine), "
            "--screenshot PNG or --summary"
        )
    raise typer.Exit(subprocess.call([viewer(), *map(str, files)]))


def _print_summary(r: RecordingSummary) -> None:
    out.print(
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
        out.print(f"  station {s['id']}: error {error} at t={s['t']:.1f} s{verdict}", markup=False)
    for t, level, text in r.events:
        if level != "INFO" or text.startswith(("mission", "work")):
            out.print(f"  {t:8.1f} s  {level:5}  {text}", markup=False)
