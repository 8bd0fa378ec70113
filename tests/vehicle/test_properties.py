"""Invariants as property tests: volts within ±5 V, zero while e-stopped, no motion on legs."""

import contextlib
import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from vehicle import Controller, LegsDown, LegsUp, Line, Reset, State, Turn
from vehicle.sim import IdealVehicle, ideal_params, run_commands
from vehicle.status import CommandRefused

from .helpers import readings

COMMANDS = st.sampled_from(
    [Line(0.5), Line(-0.3), Turn(math.pi / 2), Turn(-math.pi / 2), LegsDown(), LegsUp(), Reset()]
)


def drive(ctl, veh, steps, *, estop_at=None, release_at=None, record=None):
    for k in range(steps):
        if estop_at is not None and k == estop_at:
            veh.estop_closed = False
        if release_at is not None and k == release_at:
            veh.estop_closed = True
        r = veh.read()
        result = ctl.step(r, 0.05)
        veh.write(result.outputs)
        veh.advance(0.05)
        if record is not None:
            record(k, r, result)


def new():
    params = ideal_params()
    ctl, veh = Controller(params), IdealVehicle(params)
    run_commands(ctl, veh, [])
    return ctl, veh


@given(st.lists(st.tuples(COMMANDS, st.integers(1, 400)), min_size=1, max_size=6))
def test_invariants_under_random_command_streams(script):
    ctl, veh = new()

    def check(_k, r, result):
        o = result.outputs
        assert abs(o.left_volts) <= 5.0 and abs(o.right_volts) <= 5.0
        if not r.legs_up or r.legs_down or result.status.state is not State.MOVING:
            # Tracks move only in a move with the legs confirmed up.
            assert o.left_volts == 0.0 and o.right_volts == 0.0
        assert not (o.legs_lower and o.legs_raise)
        if o.legs_lower or o.legs_raise:
            assert o.left_volts == 0.0 and o.right_volts == 0.0

    for command, steps in script:
        with contextlib.suppress(CommandRefused):
            ctl.submit(command)
        drive(ctl, veh, steps, record=check)


@given(st.integers(0, 600), st.integers(1, 200))
def test_estop_at_any_step_of_a_move_zeroes_and_latches(at, hold):
    # Open the circuit at any step of a 1.5 m line (about 470 steps) or after it:
    # in that same step the orders and volts are zero, and they stay zero after the
    # circuit closes until an explicit reset.
    ctl, veh = new()
    ctl.submit(Line(1.5))
    seen = []

    def check(k, _r, result):
        if k >= at:
            seen.append(k)
            o, s = result.outputs, result.status
            assert o.left_volts == 0.0 and o.right_volts == 0.0
            assert s.left_order_mps == 0.0 and s.right_order_mps == 0.0
            assert s.state is State.ESTOPPED

    drive(ctl, veh, at + hold + 50, estop_at=at, release_at=at + hold, record=check)
    assert seen and seen[0] == at
    try:
        ctl.submit(Line(0.5))
    except CommandRefused as refused:
        assert "reset" in str(refused)
    else:
        raise AssertionError("a move was accepted while e-stopped")
    ctl.submit(Reset())
    drive(ctl, veh, 1)
    assert ctl.state is State.IDLE


@given(st.integers(0, 2000))
def test_estop_at_any_step_of_a_turn(at):
    ctl, veh = new()
    ctl.submit(Turn(math.pi / 2))

    def check(k, _r, result):
        if k >= at:
            assert result.outputs.left_volts == 0.0 and result.outputs.right_volts == 0.0
            assert result.status.state is State.ESTOPPED

    drive(ctl, veh, at + 20, estop_at=at, record=check)


def test_bias_at_rest_is_removed():
    # A constant gyro offset of 0.01 V (0.2 °/s) seen at rest is estimated and removed.
    ctl = Controller(ideal_params())
    for _ in range(40):
        ctl.step(readings(gyro=0.01), 0.05)
    status = ctl.step(readings(gyro=0.01), 0.05).status
    assert status.gyro_bias_radps == pytest.approx(math.radians(0.2))
    assert abs(status.gyro_rate_radps) < 1e-15
