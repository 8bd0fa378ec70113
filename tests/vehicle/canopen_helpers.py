"""The CAN path for tests: the real driver against simulated devices on a private channel."""

from __future__ import annotations

import itertools
from dataclasses import replace

import numpy as np

from vehicle.drivers.canopen.config import (
    BusConfig,
    CanopenConfig,
    CountingDirection,
    EncoderConfig,
    TimingConfig,
)
from vehicle.sim.canopen_devices import CanFault
from vehicle.sim.canopen_vehicle import CanopenSimVehicle
from vehicle.sim.model import PhysicalVehicle
from vehicle.sim.profile import paper_profile

_channels = itertools.count()

# Generous: only a frame that was never sent waits this long, so a loaded machine
# cannot turn a slow thread switch into a missing frame.
TEST_DEADLINE_S = 0.5


def config(**timing: float) -> CanopenConfig:
    """config/canopen-sim.yaml's wiring on a channel of its own."""
    return CanopenConfig(
        bus=BusConfig(interface="virtual", channel=f"test-{next(_channels)}"),
        right_encoder=EncoderConfig(node_id=3, direction=CountingDirection.CCW),
        timing=replace(TimingConfig(read_deadline_s=TEST_DEADLINE_S), **timing),
    )


def physical(seed: int = 7) -> PhysicalVehicle:
    return PhysicalVehicle(paper_profile(), np.random.default_rng(seed))


def can_vehicle(
    vehicle: PhysicalVehicle | None = None,
    faults: tuple[CanFault, ...] = (),
    cfg: CanopenConfig | None = None,
) -> CanopenSimVehicle:
    return CanopenSimVehicle(cfg or config(), vehicle or physical(), faults=faults)
