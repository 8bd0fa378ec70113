"""Fault injection: each fault changes the signal, and the controller flags it and stops."""

import math
from dataclasses import dataclass

import numpy as np
import pytest

from vehicle import Controller, LegsDown, Line, State, Turn
from vehicle.sim.model import FaultKind, InjectedFault, PhysicalVehicle
from vehicle.sim.profile import paper_profile
from vehicle.status import Fault


@dataclass
class Trace:
    readings: list
    states: list
    faults: list
    periods: list
    volts: list


def run(commands, faults=(), seconds=60.0, seed=5):
    vehicle = PhysicalVehicle(
        paper_profile(), np.random.default_rng(seed), slack_engagement=(1, 1), faults=faults
    )
    ctl = Controller()
    periods = vehicle.periods()
    trace = Trace([], [], [], [], [])
    dt = 0.05
    pending = list(commands)
    t = 0.0
    while t < seconds:
        r = vehicle.read()
        step = ctl.step(r, dt)
        vehicle.write(step.outputs)
        trace.readings.append(r)
        trace.states.append(step.status.state)
        trace.faults.append(step.status.faults)
        trace.periods.append(dt)
        trace.volts.append((step.outputs.left_volts, step.outputs.right_volts))
        if pending and step.status.state is State.IDLE:
            ctl.submit(pending.pop(0))
        dt = next(periods)
        vehicle.advance(dt)
        t += dt
    return trace


def first(seq, predicate):
    return next((i for i, x in enumerate(seq) if predicate(x)), None)


def check(commands, fault, expected, *, within, seconds=60.0, signal="readings"):
    """The fault changes the signal no earlier than it starts; it is flagged and the valves
    are at 0 V within ``within`` periods of the first changed sample."""
    clean = run(commands, seconds=seconds)
    faulty = run(commands, [fault], seconds=seconds)
    base, got = getattr(clean, signal), getattr(faulty, signal)
    changed = first(range(len(got)), lambda i: got[i] != base[i])
    assert changed is not None, "the injected fault did not change the signal"
    assert clean.states[changed] is not State.FAULT
    flagged = first(faulty.faults, lambda fs: expected in fs)
    assert flagged is not None, f"{expected} never flagged; got {set(faulty.faults[-1])}"
    assert changed <= flagged <= changed + within, (changed, flagged)
    stopped = faulty.volts[flagged:]
    assert all(v == (0.0, 0.0) for v in stopped)
    assert faulty.states[-1] in (State.FAULT, State.ESTOPPED)
    # Before the fault, the run was healthy.
    assert Fault not in {type(f) for fs in faulty.faults[:changed] for f in fs}
    return changed, flagged


LINE = [Line(1.5)]
TURN = [Turn(math.pi / 2)]


@pytest.mark.parametrize(
    "side,fault", [("left", Fault.ENCODER_LEFT_STUCK), ("right", Fault.ENCODER_RIGHT_STUCK)]
)
def test_encoder_stuck(side, fault):
    check(LINE, InjectedFault(kind=FaultKind.ENCODER_STUCK, at_s=8.0, side=side), fault, within=15)


def test_encoder_noisy():
    check(
        LINE,
        InjectedFault(kind=FaultKind.ENCODER_NOISY, at_s=8.0, magnitude=40),
        Fault.ENCODER_LEFT_NOISY,
        within=5,
    )


def test_encoder_dropping_samples():
    check(
        LINE,
        InjectedFault(kind=FaultKind.ENCODER_DROPOUT, at_s=8.0, side="right"),
        Fault.ENCODER_RIGHT_MISSING,
        within=5,
    )


def test_encoder_jump():
    check(
        LINE,
        InjectedFault(kind=FaultKind.ENCODER_JUMP, at_distance_m=0.5, magnitude=700),
        Fault.ENCODER_LEFT_JUMP,
        within=1,
    )


def test_gyro_saturated():
    check(
        TURN,
        InjectedFault(kind=FaultKind.GYRO_SATURATED, at_s=10.0),
        Fault.GYRO_SATURATED,
        within=1,
    )


def test_gyro_noisy():
    check(
        TURN,
        InjectedFault(kind=FaultKind.GYRO_NOISY, at_s=10.0, magnitude=math.radians(8)),
        Fault.GYRO_NOISY,
        within=12,
    )


def test_gyro_stuck_at_rest_is_caught_when_the_turn_starts():
    # Frozen before the turn: it reads the bias while the vehicle turns. Caught once the
    # turn has started (0.5 s) and disagreed for 0.5 s.
    _changed, _flagged = check(
        TURN, InjectedFault(kind=FaultKind.GYRO_STUCK, at_s=0.5), Fault.GYRO_DISAGREES, within=60
    )


def test_gyro_stuck_mid_turn_is_caught_before_the_turn_ends():
    # Frozen at a plausible rate mid-turn it looks healthy until the motion changes:
    # the closing phase slows the tracks while the gyro still says cruise.
    clean = run(TURN)
    done = first(clean.states[30:], lambda s: s is State.IDLE) + 30
    faulty = run(TURN, [InjectedFault(kind=FaultKind.GYRO_STUCK, at_s=20.0)])
    flagged = first(faulty.faults, lambda fs: Fault.GYRO_DISAGREES in fs)
    assert flagged is not None and flagged < done + 10


def test_estop_circuit_opens():
    clean = run(LINE)
    faulty = run(LINE, [InjectedFault(kind=FaultKind.ESTOP_OPEN, at_s=5.0)])
    changed = first(
        range(len(faulty.readings)),
        lambda i: faulty.readings[i].estop_closed != clean.readings[i].estop_closed,
    )
    assert changed is not None
    assert faulty.states[changed] is State.ESTOPPED
    assert faulty.volts[changed] == (0.0, 0.0)
    assert all(s is State.ESTOPPED for s in faulty.states[changed:])


def test_leg_switch_never_reached():
    clean = run([LegsDown()], seconds=25)
    faulty = run(
        [LegsDown()],
        [InjectedFault(kind=FaultKind.LEG_SWITCH_DEAD, at_s=0.0, side="down")],
        seconds=25,
    )
    changed = first(
        range(len(faulty.readings)),
        lambda i: faulty.readings[i].legs_down != clean.readings[i].legs_down,
    )
    assert changed is not None  # the clean legs made their switch, the faulty ones not
    flagged = first(faulty.faults, lambda fs: Fault.LEGS_TIMEOUT in fs)
    assert flagged is not None and faulty.states[-1] is State.FAULT
    # The timeout is the 15 s leg budget from the command.
    assert 14.5 < sum(faulty.periods[:flagged]) < 16.0


def test_overrun():
    changed, _flagged = check(
        LINE,
        InjectedFault(kind=FaultKind.OVERRUN, at_s=6.0, magnitude=0.3),
        Fault.BAD_PERIOD,
        within=1,
        signal="periods",
    )
    assert (
        run(LINE, [InjectedFault(kind=FaultKind.OVERRUN, at_s=6.0, magnitude=0.3)]).periods[changed]
        == 0.3
    )


def test_a_short_overrun_is_integrated_not_a_fault():
    # 120 ms is late but below the 200 ms stall limit: the estimate uses the measured ΔT.
    trace = run(LINE, [InjectedFault(kind=FaultKind.OVERRUN, at_s=6.0, magnitude=0.12)])
    assert 0.12 in trace.periods
    assert all(not fs for fs in trace.faults)
