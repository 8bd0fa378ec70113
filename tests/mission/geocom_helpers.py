"""A geocompy connection to a simulated GeoCOM instrument in this process (no port)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest
from geocompy.communication import Connection

from mission.instruments.total_station import GeoComTotalStation, StationSetup
from vehicle.sim.geocom import InstrumentParams, PrismAt, SimulatedInstrument


class LocalConnection(Connection):
    """Each request straight to the instrument's ``handle``; ``silent`` makes it time
    out as a dead line does, ``garble`` answers what no instrument says."""

    def __init__(self, instrument: SimulatedInstrument) -> None:
        self.instrument = instrument
        self.silent = False
        self.garble = False
        self.sent: list[str] = []
        self.closed = False

    def is_open(self) -> bool:
        return not self.closed

    def send_binary(self, data: bytes) -> None:
        pass

    def send(self, message: str) -> None:
        pass

    def receive_binary(self) -> bytes:
        return b""

    def receive(self) -> str:
        return ""

    def exchange_binary(self, data: bytes) -> bytes:
        return self.exchange(data.decode()).encode()

    def exchange(self, cmd: str) -> str:
        self.sent.append(cmd)
        if self.silent:
            raise TimeoutError("no answer")
        if self.garble:
            return "%R1P,0,9999:0"
        return self.instrument.handle(cmd)

    def close(self) -> None:
        self.closed = True

    def reset(self) -> None:
        pass


@pytest.fixture(autouse=True)
def _no_geocom_wait(monkeypatch: pytest.MonkeyPatch) -> None:
    # geocompy waits a second of wall time after its first null request: not here.
    monkeypatch.setattr("geocompy.geo.sleep", lambda _s: None)
    # ... and two seconds after a port it could not open.
    monkeypatch.setattr("geocompy.communication.sleep", lambda _s: None)


def instrument(
    params: InstrumentParams, clock: Callable[[], float], prism: PrismAt, seed: int = 1
) -> SimulatedInstrument:
    return SimulatedInstrument(params, clock, prism, np.random.default_rng(seed))


def station(
    sim: SimulatedInstrument, setup: StationSetup, clock: Callable[[], float]
) -> tuple[GeoComTotalStation, LocalConnection]:
    conn = LocalConnection(sim)
    return GeoComTotalStation(conn, setup, clock), conn
