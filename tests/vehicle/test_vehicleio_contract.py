"""The ``VehicleIO`` contract: what the controller core relies on, held against every
implementation of the hardware boundary (the ideal plant, the physical model, and next
the CANopen driver over simulated nodes). One set of tests, parametrised by a harness
that knows how to make time pass and open the emergency circuit for its implementation.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np
import pytest

from vehicle.io import Outputs, Readings, VehicleIO
from vehicle.sim.ideal import IdealVehicle, ideal_params
from vehicle.sim.model import PhysicalVehicle
from vehicle.sim.profile import paper_profile

from .canopen_helpers import can_vehicle

COUNTS_PER_TURN = 4096  # the paper's 12-bit absolute encoders
GYRO_RANGE_VOLTS = 2.5
VALVE_LIMIT_VOLTS = 5.0
PERIOD_S = 0.05


@dataclass
class Harness:
    """One implementation, with what the contract needs besides ``VehicleIO``."""

    io: VehicleIO
    advance: Callable[[float], None]  # let time pass on the implementation's clock
    set_estop_closed: Callable[[bool], None]  # the hardwired circuit, opened or closed
    valve_volts: Callable[[], tuple[float, float]]  # what reaches the valves now
    kind: str = ""
    close: Callable[[], None] = lambda: None


def _ideal() -> Harness:
    v = IdealVehicle(ideal_params())

    def set_estop(closed: bool) -> None:
        v.estop_closed = closed

    return Harness(v, v.advance, set_estop, lambda: (v.outputs.left_volts, v.outputs.right_volts))


def _physical() -> Harness:
    v = PhysicalVehicle(paper_profile(), np.random.default_rng(7))

    def set_estop(closed: bool) -> None:
        v.estop_closed = closed

    return Harness(v, v.advance, set_estop, lambda: (v.outputs.left_volts, v.outputs.right_volts))


def _canopen() -> Harness:
    """The CANopen driver over simulated devices around the physical model."""
    v = PhysicalVehicle(paper_profile(), np.random.default_rng(7))
    can = can_vehicle(v)
    # The driver writes only safe outputs until a reading has shown the circuit closed
    # (the controller core always reads once at power-up).
    can.read()

    def set_estop(closed: bool) -> None:
        v.estop_closed = closed

    def valve_volts() -> tuple[float, float]:
        can.read()  # a SYNC after the write: the module has acted on it by its answer
        return (can.outputs.left_volts, can.outputs.right_volts)

    return Harness(can, can.advance, set_estop, valve_volts, close=can.close)


IMPLEMENTATIONS = {"ideal": _ideal, "physical": _physical, "canopen": _canopen}


@pytest.fixture(params=sorted(IMPLEMENTATIONS))
def h(request: pytest.FixtureRequest) -> Iterator[Harness]:
    harness = IMPLEMENTATIONS[request.param]()
    harness.kind = request.param
    yield harness
    harness.close()


def _drive(h: Harness, outputs: Outputs, seconds: float) -> Iterator[Readings]:
    """Write ``outputs`` every period for ``seconds``; each period's readings."""
    for _ in range(round(seconds / PERIOD_S)):
        h.io.write(outputs)
        h.advance(PERIOD_S)
        yield h.io.read()


def _volts(left: float, right: float) -> Outputs:
    return Outputs(left_volts=left, right_volts=right, legs_lower=False, legs_raise=False)


def test_counts_stay_within_12_bits_and_wrap(h):
    # Forward at full valve for long enough that each encoder passes its end of range
    # (a wheel turn is well under the distance driven).
    readings = list(_drive(h, _volts(5.0, 5.0), 60.0))
    for side in ("left_counts", "right_counts"):
        counts = [getattr(r, side) for r in readings]
        assert all(c is not None and 0 <= c < COUNTS_PER_TURN for c in counts)
        steps = np.diff(np.array(counts, dtype=int))
        # Forward motion counts up; a wrap shows as one step down by almost a turn.
        assert (steps < -COUNTS_PER_TURN // 2).any(), f"{side} never wrapped"
        unwrapped = np.where(steps < -COUNTS_PER_TURN // 2, steps + COUNTS_PER_TURN, steps)
        assert (unwrapped >= 0).all() and unwrapped.sum() > COUNTS_PER_TURN


def test_gyro_volts_stay_within_its_range(h):
    # A pivot as hard as the valves allow, both ways.
    for sign in (1.0, -1.0):
        for r in _drive(h, _volts(-5.0 * sign, 5.0 * sign), 5.0):
            assert math.isfinite(r.gyro_volts)
            assert abs(r.gyro_volts) <= GYRO_RANGE_VOLTS


def test_outputs_are_clamped_to_the_valve_range(h):
    for asked, limit in ((7.5, 5.0), (-12.0, -5.0), (math.nan, 0.0)):
        h.io.write(_volts(asked, asked))
        assert h.valve_volts() == (limit, limit)
    h.io.write(_volts(3.2, -1.4))
    # Within range: as written (a driver's counts resolve well under 1 mV).
    assert h.valve_volts() == pytest.approx((3.2, -1.4), abs=1e-3)
    # Driving at 12 V asked is no faster than at the 5 V limit.
    fast = IMPLEMENTATIONS[h.kind]()
    at_limit = IMPLEMENTATIONS[h.kind]()
    try:
        a = [r.left_counts for r in _drive(fast, _volts(12.0, 12.0), 1.0)]
        b = [r.left_counts for r in _drive(at_limit, _volts(5.0, 5.0), 1.0)]
    finally:
        fast.close()
        at_limit.close()
    assert a == b


def test_leg_switches_are_consistent(h):
    r = h.io.read()
    assert r.legs_up and not r.legs_down  # powered up with the legs up
    lower = Outputs(left_volts=0.0, right_volts=0.0, legs_lower=True, legs_raise=False)
    readings = list(_drive(h, lower, 20.0))
    assert not any(x.legs_up and x.legs_down for x in readings)
    assert readings[-1].legs_down and not readings[-1].legs_up
    assert any(not x.legs_up and not x.legs_down for x in readings)  # between, on the way
    raise_ = Outputs(left_volts=0.0, right_volts=0.0, legs_lower=False, legs_raise=True)
    readings = list(_drive(h, raise_, 20.0))
    assert not any(x.legs_up and x.legs_down for x in readings)
    assert readings[-1].legs_up and not readings[-1].legs_down


def test_the_estop_input_is_honoured(h):
    assert h.io.read().estop_closed and h.io.read_estop()
    h.set_estop_closed(False)
    assert not h.io.read().estop_closed
    assert not h.io.read_estop()
    h.set_estop_closed(True)
    assert h.io.read().estop_closed and h.io.read_estop()


def test_a_zero_output_holds_the_vehicle_still(h):
    moving = list(_drive(h, _volts(4.0, 3.0), 3.0))
    assert moving[0].left_counts != moving[-1].left_counts  # it was moving
    list(_drive(h, Outputs.safe(), 2.0))  # the valves' lag and the tracks' coast
    held = list(_drive(h, Outputs.safe(), 10.0))
    for side in ("left_counts", "right_counts"):
        assert len({getattr(r, side) for r in held}) == 1, f"{side} moved at zero output"
