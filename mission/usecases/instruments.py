"""The machines a run talks to besides the vehicle, opened for it: the total station set up
from its file and locked onto the prism, and the robot over the robot protocol."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from mission.common.errors import Refused, UsageError
from mission.common.reader import usable_file
from mission.common.secret import read_secret
from mission.instruments.feed import InstrumentRig
from mission.instruments.setup import InstrumentConfig, load_instrument_config
from mission.instruments.total_station import (
    GeoComTotalStation,
    TotalStationError,
    connect_geocom,
    parse_instrument_address,
)
from mission.links.tcp import TcpLink, parse_address
from mission.links.vehicle_link import VehicleLink
from mission.robot.client import RobotRefused, TcpRobot

__all__ = ["Say", "open_instrument", "open_robot", "usable_setup"]

Say = Callable[[str], None]


def usable_setup(path: Path, say: Say) -> InstrumentConfig:
    """The set-up file, its warnings said; UsageError with every error at its line."""
    return usable_file(path, load_instrument_config, "total-station set-up", say)


def open_instrument(
    address: str, setup_file: Path | None, link: VehicleLink, aim: tuple[float, float], say: Say
) -> InstrumentRig:
    """The total station at ``address`` set up from ``setup_file`` and locked onto the
    vehicle's prism near ``aim``; Refused (UsageError for a bad address or file) saying
    why."""
    try:
        parse_instrument_address(address)
    except ValueError as exc:
        raise UsageError(f"--total-station: {exc}") from None
    if setup_file is None:
        raise UsageError(
            f"--total-station {address} needs --setup FILE: how the instrument is set up "
            "(config/total-station-sim.yaml for the simulated one; docs/instruments.md)"
        )
    setup = usable_setup(setup_file, say).setup
    assert setup is not None
    try:
        connection, where = connect_geocom(address, setup.timeout_s)
        if isinstance(link, TcpLink):
            link.ensure_telemetry()  # the vehicle's clock, from every step's row
        # The host's clock counted in the vehicle's seconds: a served simulator's runs
        # faster than the wall's, and its simulated instrument keeps the vehicle's.
        clock = link.vehicle_time_now
        station = GeoComTotalStation(connection, setup, clock)
        report = station.set_up(*aim)
    except TotalStationError as exc:
        raise Refused(f"total station: {exc}; nothing moved") from None
    for line in report.lines():
        say(line)
    say(f"total station {station.instrument} at {where}: tracking the vehicle's prism")
    return InstrumentRig(station, report, setup.poll_hz, clock)


def open_robot(address: str, secret_file: Path | None, say: Say) -> TcpRobot:
    """The robot at ``tcp://HOST:PORT``; Refused when it does not take the connection."""
    try:
        host, port = parse_address(address)
    except ValueError as exc:
        raise UsageError(f"--robot: {exc}") from None
    try:
        robot = TcpRobot.connect(host, port, secret=read_secret(secret_file))
    except RobotRefused as exc:
        raise Refused(f"{exc}; nothing moved") from None
    say(f"robot {robot.name} at {host}:{port}: arm {robot.arm}")
    return robot
