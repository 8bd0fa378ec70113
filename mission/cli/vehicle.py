"""``trackpilot vehicle ...``: serve the controller core, and the operator's hand controls."""

from __future__ import annotations

import json
import math
import signal
import threading
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

from mission.hosting.io_kind import IoKind

if TYPE_CHECKING:
    import can

    from mission.hosting.hardware import ServedIO
    from mission.links.tcp import TcpLink
    from mission.links.vehicle_link import LinkStatus
    from vehicle.drivers.canopen import CanopenConfig
import typer

from mission.cli.common import err as _err
from mission.cli.common import fail, say
from mission.cli.common import out as _out

app = typer.Typer(
    help="The vehicle: serve its controller core, and hand controls.", no_args_is_help=True
)

DEFAULT_VEHICLE = "tcp://127.0.0.1:7400"
VehicleOpt = Annotated[str, typer.Option("--vehicle", help="tcp://HOST:PORT of the vehicle.")]
SecretOpt = Annotated[
    Path | None, typer.Option(help="File with the shared secret.", show_default=False)
]


IO_KINDS = tuple(k.value for k in IoKind)
IoOpt = Annotated[
    str | None,
    typer.Option(
        "--io",
        help="The vehicle's I/O: 'sim' (the simulated vehicle in this process), 'canopen' "
        "(the real vehicle's CANopen bus, --config), 'canopen-sim' (the same driver against "
        "simulated CANopen devices on a virtual bus).",
        show_default=False,
    ),
]
ConfigOpt = Annotated[
    Path | None,
    typer.Option(
        "--config", help="The vehicle configuration (docs/hardware.md).", show_default=False
    ),
]
CanLogOpt = Annotated[
    Path | None,
    typer.Option(
        "--can-log",
        help="Record the bus traffic to this file (python-can's formats by extension: "
        ".asc, .blf, .log, .csv, .trc); put it in the run directory.",
        show_default=False,
    ),
]


def _vehicle_config(path: Path | None, io: IoKind) -> CanopenConfig:
    """The ``--config`` file, or exit 2 with every problem at its line."""
    from mission.common.reader import usable_file
    from mission.hosting.vehicle_config import load_vehicle_config

    if path is None:
        raise fail(
            f"--io {io.value} needs --config VEHICLE.yaml (config/canopen-sim.yaml to try it)"
        )
    loaded = usable_file(path, load_vehicle_config, "vehicle configuration", say)
    assert loaded.config is not None
    return loaded.config


def _can_log(path: Path | None) -> can.Listener | None:
    import can

    if path is None:
        return None
    try:
        return can.Logger(str(path))
    except (OSError, ValueError) as exc:
        raise fail(f"cannot write the CAN log {path}: {exc}") from None


def _io_kind(io: str | None, sim: bool) -> IoKind:
    kind = io or ("sim" if sim else None)
    if kind is None:
        raise fail("give --io canopen --config VEHICLE.yaml for the vehicle, or --io sim")
    if kind not in IO_KINDS:
        raise fail(f"--io must be one of {', '.join(IO_KINDS)}, not {kind!r}")
    if sim and kind != "sim":
        raise fail(f"--sim and --io {kind} contradict each other: give one")
    return IoKind(kind)


@app.command("serve")
def serve(
    io: IoOpt = None,
    sim: Annotated[bool, typer.Option("--sim", help="The same as --io sim.")] = False,
    config_file: ConfigOpt = None,
    can_log: CanLogOpt = None,
    bind: Annotated[str, typer.Option(help="Address to listen on.")] = "127.0.0.1",
    port: Annotated[int, typer.Option(min=0, max=65535, help="TCP port (0: any free one).")] = 7400,
    speedup: Annotated[
        float, typer.Option(help="Run this many times faster than real time (simulation).")
    ] = 1.0,
    seed: Annotated[int, typer.Option(min=0, help="Seed of the simulated vehicle.")] = 1,
    controller_name: Annotated[
        str,
        typer.Option(
            "--controller",
            help="'improved' (slack take-up, cross-track, fusion of fixes), or 'paper' "
            "(the paper's controller, as published).",
        ),
    ] = "improved",
    calibration: Annotated[
        Path | None,
        typer.Option(
            help="The unit's calibration (trackpilot calibrate) for its controller core.",
            show_default=False,
        ),
    ] = None,
    secret_file: SecretOpt = None,
    unit_id: Annotated[
        str | None,
        typer.Option(
            "--unit",
            help="The vehicle's unit id, announced to clients (default: sim-SEED, or the "
            "configuration's file name).",
            show_default=False,
        ),
    ] = None,
) -> None:
    """Run the controller core in real time and serve it over TCP (docs/protocol.md)."""
    from mission.cli.common import read_calibration as load_calibration
    from mission.common.secret import read_secret
    from mission.execution.vehicles import CONTROLLERS, controller_params
    from vehicle import Controller
    from vehicle.runtime import MonotonicClock, Runtime
    from vehicle.server import ServerConfig, VehicleServer, is_loopback

    kind = _io_kind(io, sim)
    if controller_name not in CONTROLLERS:
        raise fail(f"--controller must be 'paper' or 'improved', not {controller_name!r}")
    params = controller_params(controller_name, load_calibration(calibration))
    if not (math.isfinite(speedup) and 0 < speedup <= 100):
        raise fail(f"--speedup must be between 0 and 100, got {speedup}")
    if kind is IoKind.CANOPEN and speedup != 1.0:
        raise fail("--speedup is for simulation: the real vehicle runs in real time")
    if kind is IoKind.SIM and (config_file is not None or can_log is not None):
        raise fail("--config and --can-log are for --io canopen and --io canopen-sim")
    cfg = _vehicle_config(config_file, kind) if kind is not IoKind.SIM else None
    served = _open_io(kind, cfg, seed, _can_log(can_log))
    controller = Controller(params)
    runtime = Runtime(
        controller,
        served.io,
        clock=MonotonicClock(speedup),
        advance=served.advance,
        periods=served.periods,
    )
    default_unit = (
        f"sim-{seed}" if kind is not IoKind.CANOPEN else (config_file or Path("vehicle")).stem
    )
    try:
        config = ServerConfig(
            bind=bind,
            port=port,
            secret=read_secret(secret_file),
            unit=unit_id or default_unit,
            speedup=speedup,
        )
        server = VehicleServer(runtime, config, simulated=served.simulated)
    except (ValueError, OSError) as exc:
        served.close()
        raise fail(f"cannot serve on {bind}:{port}: {exc}") from None
    if not is_loopback(bind):
        _err.print(
            f"warning: serving beyond loopback ({bind}): every client must authenticate with "
            "the shared secret, but the link is not encrypted (anyone on the network can read "
            "it); run it through a VPN or an SSH tunnel",
            markup=False,
        )
    runtime.start()
    server.start()
    done = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: done.set())
    _err.print(
        f"serving {served.label} {config.unit} ({controller_name} controller) on "
        f"{bind}:{server.port} ({speedup:g}x real time), session {server.session}; its pose "
        "is not known until set (trackpilot vehicle set-pose, or a run's start); Ctrl-C to stop",
        markup=False,
    )
    try:
        while not done.wait(0.5):
            pass
    except KeyboardInterrupt:
        pass
    finally:
        server.close()
        runtime.stop()
        served.close()
        _err.print(f"stopped: {runtime.ticks} ticks, {runtime.overruns} overruns")


def _open_io(
    kind: IoKind, cfg: CanopenConfig | None, seed: int, log: can.Listener | None
) -> ServedIO:
    """The I/O the runtime drives, configured and active; exit 1 when the devices refuse."""
    from mission.hosting.hardware import open_served_io
    from vehicle.drivers.canopen import ConfigureRefused

    try:
        return open_served_io(kind, cfg, seed, log)
    except ConfigureRefused as exc:
        for problem in exc.problems:
            say(f"  {problem}")
        raise fail(
            "the CANopen devices refused their set-up (above); nothing was started", 1
        ) from None


@app.command("probe")
def probe_command(
    config_file: ConfigOpt = None,
    io: Annotated[
        str, typer.Option("--io", help="'canopen' (the real bus) or 'canopen-sim'.")
    ] = "canopen",
    can_log: CanLogOpt = None,
    seed: Annotated[int, typer.Option(min=0, help="Seed of the simulated vehicle.")] = 1,
) -> None:
    """The commissioning check: nodes, device types, identities, safe state as read back,
    one reading of every signal, and a verdict. Nothing moves."""
    from mission.hosting.hardware import probe_lines, probe_vehicle

    if io not in ("canopen", "canopen-sim"):
        raise fail(f"--io must be 'canopen' or 'canopen-sim', not {io!r}")
    kind = IoKind(io)
    cfg = _vehicle_config(config_file, kind)
    result = probe_vehicle(kind, cfg, seed, _can_log(can_log))
    for line in probe_lines(cfg, result):
        _out.print(line, markup=False, highlight=False)
    if not result.ready:
        raise typer.Exit(1)


def _connect(vehicle: str, secret_file: Path | None, *, control: str | None = None) -> TcpLink:
    """Connect; with ``control``, take control under that name (refused, naming the
    holder, while another client holds it)."""
    from mission.common.secret import read_secret
    from mission.links.tcp import ControlRefused, TcpLink, parse_address

    try:
        host, port = parse_address(vehicle)
        return TcpLink.connect(host, port, secret=read_secret(secret_file), holder=control)
    except ControlRefused as exc:
        raise fail(f"not now: {exc}", 1) from None
    except (OSError, ValueError) as exc:
        raise fail(f"cannot reach the vehicle at {vehicle}: {exc}", 4) from None


def _where(s: LinkStatus | None) -> str:
    if s is None:
        return ""
    return f" at ({s.x_m:.3f} m, {s.y_m:.3f} m, {math.degrees(s.heading_rad):.1f}°)"


@app.command("status")
def status(
    vehicle: VehicleOpt = DEFAULT_VEHICLE,
    secret_file: SecretOpt = None,
    as_json: Annotated[bool, typer.Option("--json")] = False,
) -> None:
    """The vehicle's position, speed and state."""
    link = _connect(vehicle, secret_file)
    try:
        s = link.status()
    finally:
        link.close()
    if as_json:
        typer.echo(json.dumps(s.to_json()))
        return
    known = (
        f" ±{s.covariance.radius95_m * 1000:.0f} mm (95 %)"
        if s.pose_known and s.covariance is not None
        else ("" if s.pose_known else " (pose NOT known: set it before a run resumes)")
    )
    _out.print(
        f"{s.state.value}: ({s.x_m:.3f} m, {s.y_m:.3f} m, {math.degrees(s.heading_rad):.1f}°)"
        f"{known}, tracks {s.left_speed_mps:+.3f} / {s.right_speed_mps:+.3f} m/s, legs "
        f"{s.legs.value}"
        + (f", faults: {'; '.join(f.value for f in s.faults)}" if s.faults else "")
        + f"; vehicle {link.identity.unit}, session {link.identity.session}"
        + (f"; controlled by {link.controlled_by}" if link.controlled_by else ""),
        markup=False,
    )


@app.command("estop")
def estop(vehicle: VehicleOpt = DEFAULT_VEHICLE, secret_file: SecretOpt = None) -> None:
    """Emergency stop (software; the hard-wired e-stop is the real one). Open to every
    client, whoever holds control."""
    link = _connect(vehicle, secret_file)
    try:
        at = link.estop()
    finally:
        link.close()
    _out.print(
        f"emergency stop taken{_where(at)}: the vehicle is latched until reset", markup=False
    )


@app.command("reset")
def reset(vehicle: VehicleOpt = DEFAULT_VEHICLE, secret_file: SecretOpt = None) -> None:
    """Clear a latched e-stop or fault (refused while the circuit is open, or while
    another client holds control)."""
    link = _connect(vehicle, secret_file, control="trackpilot vehicle reset")
    try:
        refused = link.reset()
    finally:
        link.close()
    if refused:
        raise fail(f"reset refused: {refused}", 1)
    _out.print("reset: the vehicle is ready")


@app.command("set-pose")
def set_pose(
    x_m: Annotated[float, typer.Argument(help="Where the vehicle stands: x (m).")],
    y_m: Annotated[float, typer.Argument(help="y (m).")],
    heading_deg: Annotated[float, typer.Argument(help="Heading (degrees, 0 = +x, left +).")],
    vehicle: VehicleOpt = DEFAULT_VEHICLE,
    secret_file: SecretOpt = None,
) -> None:
    """Tell the vehicle where it stands (from a survey): it re-localises, and a run
    stopped before can be resumed."""
    from vehicle.commands import SetPose
    from vehicle.pose import Pose

    pose = Pose(x_m, y_m, math.radians(heading_deg))
    link = _connect(vehicle, secret_file, control="trackpilot vehicle set-pose")
    try:
        outcome = link.execute(SetPose(pose))
    finally:
        link.close()
    if outcome.kind != "done":
        raise fail(f"set-pose {outcome.kind}: {outcome.detail}", 1)
    _out.print(f"pose set{_where(outcome.status)}: the vehicle knows where it stands", markup=False)


@app.command(
    "move",
    # `move line -1`: a negative distance is a value, not an option.
    context_settings={"ignore_unknown_options": True},
)
def move(
    kind: Annotated[str, typer.Argument(help="line, turn, legs-down or legs-up.")],
    value: Annotated[
        str | None,
        typer.Argument(help="metres for a line; left or right for a turn.", show_default=False),
    ] = None,
    vehicle: VehicleOpt = DEFAULT_VEHICLE,
    secret_file: SecretOpt = None,
) -> None:
    """A manual move, followed to its end: `move line 1.5` (`move line -1` reverses),
    `move turn left`, `move legs-down`. It takes control only while nobody holds it,
    and gives it back after the move."""
    from vehicle.commands import Command, LegsDown, LegsUp, Line, Turn

    command: Command
    try:
        if kind == "line":
            command = Line(float(value or "nan"))
            if not math.isfinite(command.distance_m):
                raise ValueError
        elif kind == "turn" and value in ("left", "right"):
            command = Turn(math.pi / 2 if value == "left" else -math.pi / 2)
        elif kind in ("legs-down", "legs-up") and value is None:
            command = LegsDown() if kind == "legs-down" else LegsUp()
        else:
            raise ValueError
    except ValueError:
        raise fail(
            "use `move line METRES`, `move turn left|right`, `move legs-down` or `move legs-up`"
        ) from None
    link = _connect(vehicle, secret_file, control=f"trackpilot vehicle move {kind}")
    try:
        outcome = link.execute(command)
    finally:
        link.close()
    where = _where(outcome.status)
    if outcome.kind != "done":
        raise fail(f"{outcome.kind}: {outcome.detail}{where}", 1)
    _out.print(f"done: {outcome.detail}{where}", markup=False)
