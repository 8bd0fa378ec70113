"""The other machines on site: ``sim total-station`` and ``robot serve``."""

from __future__ import annotations

import math
import signal
import threading
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Annotated

import typer

from mission.cli.common import ExitCode, fail, say

__all__ = ["robot_app", "sim_total_station"]

robot_app = typer.Typer(help="The robot's side of the robot protocol.", no_args_is_help=True)


# --- sim total-station -----------------------------------------------------------------


def sim_total_station(
    vehicle: Annotated[
        str,
        typer.Option(
            help="The simulated vehicle whose prism the instrument sees: tcp://HOST:PORT "
            "of trackpilot vehicle serve --sim.",
        ),
    ],
    port: Annotated[int, typer.Option(min=1, max=65535, help="GeoCOM port on loopback.")] = 7480,
    config: Annotated[
        Path, typer.Option(help="The set-up file; its 'simulated' section places the instrument.")
    ] = Path("config/total-station-sim.yaml"),
    lose_lock_at: Annotated[
        float | None,
        typer.Option(help="Hide the prism at this vehicle time (s).", show_default=False),
    ] = None,
    lose_lock_for: Annotated[float, typer.Option(help="For this long (s of vehicle time).")] = 10.0,
    delay_ms: Annotated[float, typer.Option(help="Each reply this much later (ms).")] = 0.0,
    noise_mm: Annotated[
        float | None, typer.Option(help="1σ per axis (mm; default: the file's).")
    ] = None,
    baud: Annotated[
        int, typer.Option(help="Emulate a serial line at this baud rate (0: none).")
    ] = 0,
    seed: Annotated[int, typer.Option(min=0, help="Seed of the instrument's noise.")] = 1,
) -> None:
    """Serve a simulated robotic total station (GeoCOM, TCP) tracking the simulated vehicle."""
    import numpy as np

    from mission.instruments.simulated import VehicleWorld
    from mission.links.tcp import TcpLink, parse_address
    from mission.usecases.instruments import usable_setup
    from vehicle.sim.geocom import InstrumentServer, SimulatedInstrument

    loaded = usable_setup(config, say)
    params = loaded.simulated
    if params is None:
        raise fail(f"{config} has no 'simulated' section: it sets up a real instrument")
    if not (math.isfinite(delay_ms) and 0 <= delay_ms <= 5000):
        raise fail(f"--delay-ms must be 0 to 5000, got {delay_ms}")
    if baud not in (0, 9600, 19200, 38400, 57600, 115200):
        raise fail(f"--baud must be 0 or one of 9600, 19200, 38400, 57600, 115200, not {baud}")
    if lose_lock_at is not None:
        if not (math.isfinite(lose_lock_at) and lose_lock_at >= 0 and lose_lock_for > 0):
            raise fail("--lose-lock-at must be a time from 0 and --lose-lock-for positive")
        params = replace(params, lost_lock=(*params.lost_lock, (lose_lock_at, lose_lock_for)))
    if noise_mm is not None:
        if not (math.isfinite(noise_mm) and 0 <= noise_mm <= 100):
            raise fail(f"--noise-mm must be 0 to 100, got {noise_mm}")
        params = replace(params, sigma_m=noise_mm / 1000)
    try:
        host, vport = parse_address(vehicle)
        link = TcpLink.connect(host, vport)
        world = VehicleWorld(link)
    except (OSError, ValueError) as exc:
        raise fail(f"--vehicle {vehicle}: {exc}", ExitCode.LINK_LOST) from None
    rng = np.random.default_rng(seed)

    def instrument() -> SimulatedInstrument:
        # A new connection finds the instrument as switched on: nothing aimed or locked.
        return SimulatedInstrument(params, world.now, world.prism, rng)

    try:
        server = InstrumentServer(instrument, "127.0.0.1", port, delay_s=delay_ms / 1000, baud=baud)
    except OSError as exc:
        link.close()
        raise fail(f"cannot serve on 127.0.0.1:{port}: {exc.strerror or exc}") from None
    server.start()
    say(
        f"simulated total station {params.name} (GeoCOM) on 127.0.0.1:{server.port}, "
        f"tracking the simulated vehicle at {vehicle}; Ctrl-C to stop"
    )
    _serve_until_stopped(link.lost, "the vehicle stopped answering")
    server.close()
    link.close()
    say(f"stopped: {server.served} requests answered")


def _serve_until_stopped(gone: Callable[[], bool] | None, why: str) -> None:
    done = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: done.set())
    try:
        while not done.wait(0.5):
            if gone is not None and gone():
                raise fail(why, ExitCode.LINK_LOST)
    except KeyboardInterrupt:
        pass


# --- robot serve ---------------------------------------------------------------------


@robot_app.command("serve")
def robot_serve(
    sim: Annotated[
        bool, typer.Option("--sim", help="Serve the simulated reference robot (the only one).")
    ] = False,
    port: Annotated[int, typer.Option(min=1, max=65535, help="TCP port.")] = 7490,
    bind: Annotated[str, typer.Option(help="Address to listen on.")] = "127.0.0.1",
    secret_file: Annotated[
        Path | None,
        typer.Option(help="Shared secret (required beyond loopback).", show_default=False),
    ] = None,
    fail_station: Annotated[
        list[str] | None,
        typer.Option(help="The job at this station fails (repeatable).", show_default=False),
    ] = None,
    silent_at: Annotated[
        list[str] | None,
        typer.Option(
            help="Told to work at this station, the robot stops answering (repeatable).",
            show_default=False,
        ),
    ] = None,
    never_stow: Annotated[
        bool, typer.Option("--never-stow", help="After its work the arm never reports stowed.")
    ] = False,
) -> None:
    """Serve a robot over the robot protocol (docs/robot-protocol.md) to try a run or a driver."""
    from mission.common.secret import read_secret
    from mission.robot.server import RobotFaults, RobotServer
    from vehicle.server import is_loopback

    if not sim:
        raise fail(
            "robot serve needs --sim: trackpilot drives a real robot through its controller's "
            "own server speaking docs/robot-protocol.md"
        )
    secret = read_secret(secret_file)
    if not is_loopback(bind) and secret is None:
        raise fail(f"serving beyond loopback ({bind}) needs --secret-file")
    faults = RobotFaults(frozenset(fail_station or ()), frozenset(silent_at or ()), never_stow)
    try:
        server = RobotServer(bind, port, secret=secret, faults=faults)
    except OSError as exc:
        raise fail(f"cannot serve on {bind}:{port}: {exc.strerror or exc}") from None
    server.start()
    said = [f"fails at {', '.join(sorted(faults.fail_stations))}"] if faults.fail_stations else []
    if faults.silent_at:
        said.append(f"goes silent at {', '.join(sorted(faults.silent_at))}")
    if never_stow:
        said.append("never reports stowed")
    extra = f" ({'; '.join(said)})" if said else ""
    say(f"simulated robot on {bind}:{server.port}{extra}; Ctrl-C to stop")
    _serve_until_stopped(None, "")
    server.close()
    say("stopped")
