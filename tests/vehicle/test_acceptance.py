"""Command acceptance as a pure function: each refusal of the state machine, directly."""

import math
from dataclasses import replace

import pytest
from hypothesis import given
from hypothesis import strategies as st

from vehicle.acceptance import ControllerView, refusal
from vehicle.commands import EStop, Fix, LegsDown, LegsUp, Line, Reset, SetPose, Stop, Turn
from vehicle.fusion import PositionFix
from vehicle.legs import LegPosition
from vehicle.pose import Pose
from vehicle.status import State

READY = ControllerView(
    state=State.IDLE,
    steps=1,
    estop_closed=True,
    legs=LegPosition.UP,
    busy_with="nothing",
    fuses=False,
    track_distance_m=1.0,  # half of it, 0.5 m, is the smallest radius
)
ALL_COMMANDS = [
    Line(1.0),
    Turn(math.pi / 2, 1.5),
    LegsDown(),
    LegsUp(),
    SetPose(Pose(1.0, 2.0, 0.0)),
    Fix((PositionFix(1.0, 2.0, 0.002),)),
    Stop(),
    EStop(),
    Reset(),
]


def test_a_ready_controller_takes_motion_legs_and_poses():
    for command in (Line(1.0), Line(-0.5), Turn(-math.pi / 2), LegsDown(), SetPose(Pose(0, 0, 1))):
        assert refusal(command, READY) is None


@given(st.sampled_from(list(State)), st.booleans(), st.sampled_from(list(LegPosition)))
def test_estop_is_taken_in_every_state(state, closed, legs):
    view = replace(READY, state=state, estop_closed=closed, legs=legs)
    assert refusal(EStop(), view) is None


@pytest.mark.parametrize("state", [State.ESTOPPED, State.FAULT])
def test_a_latched_stop_refuses_everything_but_estop_and_reset(state):
    view = replace(READY, state=state)
    for command in ALL_COMMANDS:
        why = refusal(command, view)
        if isinstance(command, EStop | Reset):
            assert why is None
        elif isinstance(command, Stop):
            assert why == f"nothing to stop: the controller is {state.value}"
        elif isinstance(command, Fix):
            assert "does not fuse" in str(why)  # this view has no filter
        else:
            assert why is not None and "reset first" in why


def test_reset_needs_a_latched_stop_and_a_closed_circuit():
    assert refusal(Reset(), READY) == "nothing to reset: the controller is idle"
    open_circuit = replace(READY, state=State.ESTOPPED, estop_closed=False)
    assert "still open" in str(refusal(Reset(), open_circuit))


def test_stop_only_while_moving():
    assert refusal(Stop(), replace(READY, state=State.MOVING)) is None
    assert refusal(Stop(), replace(READY, state=State.LEGS_MOVING)) is not None


def test_busy_and_unread_controllers_refuse_new_work():
    busy = replace(READY, state=State.MOVING, busy_with="line +1.000 m")
    assert refusal(Line(1.0), busy) == ("busy with line +1.000 m: wait for it to finish or stop it")
    assert "no readings" in str(refusal(LegsUp(), replace(READY, steps=0)))


@pytest.mark.parametrize("legs", [LegPosition.DOWN, LegPosition.BETWEEN])
def test_motion_needs_the_legs_up(legs):
    view = replace(READY, legs=legs)
    assert refusal(Line(1.0), view) == f"support legs are {legs.value}, not up: raise them first"
    assert refusal(Turn(1.0), view) is not None
    assert refusal(LegsUp(), view) is None  # raising them is how to get there


def test_bad_numbers_are_refused_with_what_to_change():
    assert "non-zero distance" in str(refusal(Line(0.0), READY))
    assert "non-zero distance" in str(refusal(Line(math.inf), READY))
    assert "non-zero angle" in str(refusal(Turn(math.nan), READY))
    assert "positive number" in str(refusal(Turn(1.0, -1.0), READY))
    # 0.4 m < half the 1.0 m track distance: the inner track would run backwards.
    assert "backwards" in str(refusal(Turn(1.0, 0.4), READY))
    assert refusal(Turn(1.0, 0.5), READY) is None
    assert "finite coordinates" in str(refusal(SetPose(Pose(math.nan, 0, 0)), READY))


def test_fixes_need_a_filter_and_sane_measurements():
    fusing = replace(READY, fuses=True)
    assert refusal(Fix((PositionFix(1.0, 2.0, 0.002),)), fusing) is None
    assert "at least one" in str(refusal(Fix(()), fusing))
    assert refusal(Fix((PositionFix(1.0, 2.0, -1.0),)), fusing) is not None
