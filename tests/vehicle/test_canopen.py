"""The CANopen driver against simulated devices: same samples as the direct path, closed
loops and a whole mission through the bus, every injected fault, host death."""

from __future__ import annotations

import math
import re
from dataclasses import replace
from pathlib import Path

import can
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mission.execution.executor import Executor
from mission.execution.vehicles import controller_params
from mission.files.rundir import RunDir, plan_hash
from mission.links.vehicle_link import InProcessLink
from mission.plan import check_plan, compile_plan, load_plan
from mission.robot.link import SimulatedRobot
from vehicle import Controller
from vehicle.commands import Line, Reset, SetPose, Turn
from vehicle.drivers.canopen import CanopenVehicleIO, ConfigureRefused, Device, DriverState
from vehicle.io import VALVE_LIMIT_VOLTS, Outputs
from vehicle.pose import Pose
from vehicle.runtime import Runtime
from vehicle.sim.canopen_devices import CanFault, CanFaultKind
from vehicle.sim.experiments import seeded_unit
from vehicle.sim.loop import run_commands
from vehicle.sim.model import PhysicalVehicle
from vehicle.status import State

from .canopen_helpers import can_vehicle, config, physical

ROOT = Path(__file__).parents[2]
PERIOD_S = 0.05


def _ticks(v, outputs: Outputs, n: int):
    out = []
    for _ in range(n):
        out.append(v.read())
        v.write(outputs)
        v.advance(PERIOD_S)
    return out


def test_the_bus_carries_exactly_the_direct_samples():
    # Volts on whole counts of the module's outputs (10 V / 32768), so that the
    # module puts out exactly what the direct vehicle is given.
    vpc = 10.0 / 32768
    direct = physical(11)
    can = can_vehicle(physical(11))
    try:
        pattern = [
            Outputs(9830 * vpc, 8192 * vpc, False, False),
            Outputs(-6554 * vpc, 13107 * vpc, False, False),
        ]
        for outputs in pattern:
            assert _ticks(can, outputs, 60)[1:] == _ticks(direct, outputs, 60)[1:]
        can.read()  # the last period is integrated at the next SYNC
        assert can.truth == direct.truth
    finally:
        can.close()


def _loop(vehicle, commands, seed=3):
    controller = Controller(controller_params("improved"))
    return run_commands(controller, vehicle, commands, periods=vehicle.periods())


@pytest.mark.parametrize(
    "commands",
    [
        [SetPose(Pose(0, 0, 0)), Line(5.0)],  # the paper's line experiment
        [SetPose(Pose(0, 0, 0)), Line(1.0), Turn(math.pi / 2), Line(1.0)],  # and its curve
    ],
    ids=["line", "curve"],
)
def test_closed_loop_through_the_bus_ends_where_the_direct_one_does(commands):
    unit, rng = seeded_unit(5)
    direct = PhysicalVehicle(unit, rng)
    unit, rng = seeded_unit(5)
    can = can_vehicle(PhysicalVehicle(unit, rng))
    try:
        a = _loop(direct, commands)
        b = _loop(can, commands)
        assert a.completed and b.completed, (a.reason, b.reason)
        # The module's outputs resolve 0.3 mV: the runs differ by far less than the noise.
        assert abs(a.steps - b.steps) <= 10
        can.read()
        apart_m = math.dist((direct.truth.x_m, direct.truth.y_m), (can.truth.x_m, can.truth.y_m))
        assert apart_m < 2e-3
    finally:
        can.close()


def test_a_bundled_mission_through_the_bus_matches_the_direct_run(tmp_path):
    # The bundled plan's route, stations and checks as they are; the robot's work at
    # each station (7 of its 26 minutes) cut to 20 s: the vehicle only stands then.
    bundled = ROOT / "plans" / "checked" / "tight-room-door.yaml"
    text = re.sub(r"duration: \d+", "duration: 20", bundled.read_text(encoding="utf-8"))
    assert text.count("duration: 20") == 3
    path = tmp_path / bundled.name
    path.write_text(text, encoding="utf-8")
    plan = load_plan(path).plan
    steps = compile_plan(plan, check_plan(plan).items)

    def run(wrap, where):
        unit, rng = seeded_unit(2)
        vehicle = wrap(PhysicalVehicle(unit, rng, pose=plan.start.pose))
        link = InProcessLink(Controller(controller_params("improved")), vehicle)
        (tmp_path / where).mkdir()
        run_dir = RunDir(tmp_path / where)
        robot = SimulatedRobot(run_dir.robot_journal, frozenset())
        report = Executor(plan, plan_hash(path), steps, link, robot, run_dir).run_mission()
        return report, vehicle

    direct, _ = run(lambda v: v, "direct")
    over_can, can = run(lambda v: can_vehicle(v), "can")
    try:
        assert direct.completed and over_can.completed, over_can.reason
        for a, b in zip(direct.stations, over_can.stations, strict=True):
            assert a.work == b.work == "done"
            # The module's outputs resolve 0.3 mV, so the two runs part by millimetres
            # (seen: up to 11 mm): far inside the spread between the seeds' runs (tens
            # of mm, docs/accuracy.md) and the plan's ±100 mm.
            assert math.dist(a.measured[:2], b.measured[:2]) < 25e-3, a.id
            assert math.dist(a.estimated[:2], b.estimated[:2]) < 25e-3, a.id
            assert a.verdict is b.verdict, a.id
        assert can.driver.late_frames == 0 and can.driver.state is DriverState.ACTIVE
    finally:
        can.close()


# --- configure refuses ----------------------------------------------------------


@pytest.mark.parametrize(
    ("fault", "says"),
    [
        (CanFault(kind=CanFaultKind.WRONG_DEVICE_TYPE, device=Device.LEFT_ENCODER), "device type"),
        (
            CanFault(kind=CanFaultKind.WRONG_RESOLUTION, device=Device.RIGHT_ENCODER),
            "1024 units per revolution",
        ),
        (
            CanFault(kind=CanFaultKind.REFUSE_SAFE_STATE, device=Device.IO_MODULE),
            "does not take its analog output 1 error mode",
        ),
    ],
    ids=["wrong-device", "wrong-resolution", "no-safe-state"],
)
def test_configure_refuses_what_is_not_as_configured(fault, says):
    with pytest.raises(ConfigureRefused) as refused:
        can_vehicle(faults=(fault,))
    assert any(says in p and fault.device.value in p for p in refused.value.problems)


def test_configure_refuses_a_node_that_does_not_answer():
    cfg = config(sdo_timeout_s=0.05)
    driver = CanopenVehicleIO(replace(cfg, io_module=replace(cfg.io_module, node_id=9)))
    with pytest.raises(ConfigureRefused, match=r"node 9.*does not answer over SDO"):
        driver.configure()
    assert driver.state is DriverState.UNCONFIGURED


# --- faults while active --------------------------------------------------------


def _at(t_s: float, v) -> None:
    while v.devices.now() < t_s - 1e-9:
        v.read()
        v.write(Outputs(2.0, 2.0, False, False))
        v.advance(PERIOD_S)


def test_a_dropped_encoder_frame_is_a_failed_read_and_nothing_more():
    fault = CanFault(kind=CanFaultKind.DROP_PDO, device=Device.LEFT_ENCODER, at_s=1.0, count=1)
    v = can_vehicle(faults=(fault,))
    try:
        _at(1.0, v)
        r = v.read()
        assert r.left_counts is None and r.right_counts is not None and r.estop_closed
        v.write(Outputs(2.0, 2.0, False, False))
        v.advance(PERIOD_S)
        assert v.read().left_counts is not None
        assert v.driver.state is DriverState.ACTIVE
    finally:
        v.close()


def test_a_delayed_frame_is_late_not_fresh():
    fault = CanFault(
        kind=CanFaultKind.DELAY_PDO, device=Device.RIGHT_ENCODER, at_s=1.0, delay_s=0.1
    )
    v = can_vehicle(faults=(fault,))
    try:
        _at(1.0, v)
        assert v.read().right_counts is None
        for _ in range(3):
            v.write(Outputs.safe())
            v.advance(PERIOD_S)
            assert v.read().right_counts is None  # every one late: none taken as fresh
        assert v.driver.late_frames >= 1
    finally:
        v.close()


def test_a_missing_module_frame_opens_the_circuit_and_zeroes_the_outputs():
    fault = CanFault(kind=CanFaultKind.DROP_PDO, device=Device.IO_MODULE, at_s=1.0, count=1)
    v = can_vehicle(faults=(fault,))
    try:
        _at(1.0, v)
        assert v.outputs.left_volts == pytest.approx(2.0, abs=1e-3)
        r = v.read()
        assert not r.estop_closed and not v.read_estop()
        v.write(Outputs(2.0, 2.0, False, False))  # asked to drive on
        v.advance(PERIOD_S)
        v.read()
        assert v.outputs == Outputs.safe()  # the driver wrote 0 V itself
    finally:
        v.close()


@pytest.mark.parametrize(
    ("fault", "says"),
    [
        (
            CanFault(kind=CanFaultKind.STOP_HEARTBEAT, device=Device.RIGHT_ENCODER, at_s=1.0),
            "no heartbeat from the right encoder",
        ),
        (
            CanFault(kind=CanFaultKind.EMERGENCY, device=Device.IO_MODULE, at_s=1.0, code=0x2310),
            "emergency from the I/O module: 0x2310",
        ),
    ],
    ids=["heartbeat", "emergency"],
)
def test_node_faults_latch_the_error_until_reset(fault, says):
    v = can_vehicle(faults=(fault,))
    try:
        _at(1.0, v)
        ticks = 0
        while v.driver.state is DriverState.ACTIVE:
            v.read()
            v.write(Outputs(2.0, 2.0, False, False))
            v.advance(PERIOD_S)
            ticks += 1
            assert ticks < 20
        # Within the node heartbeat timeout and one heartbeat period (emergency: at once).
        limit_s = 0.3 + 0.1 + PERIOD_S if fault.kind is CanFaultKind.STOP_HEARTBEAT else PERIOD_S
        assert ticks * PERIOD_S <= limit_s + 1e-9
        assert says in (v.driver.error or "")
        v.read()
        assert v.outputs == Outputs.safe() and not v.read_estop()
        r = v.read()
        assert not r.estop_closed and r.left_counts is None
        if fault.kind is CanFaultKind.STOP_HEARTBEAT:
            assert "still no heartbeat from the right encoder" in (v.reset() or "")
            assert v.driver.in_error
        else:
            assert v.reset() is None
            v.advance(PERIOD_S)
            assert v.read().estop_closed and v.driver.state is DriverState.ACTIVE
    finally:
        v.close()


def test_the_operators_reset_resets_the_driver_then_the_controller():
    fault = CanFault(kind=CanFaultKind.EMERGENCY, device=Device.LEFT_ENCODER, at_s=0.5)
    v = can_vehicle(faults=(fault,))
    try:
        runtime = Runtime(Controller(), v, advance=v.advance, periods=v.periods())
        for _ in range(20):
            runtime.tick()
        assert runtime.status.state is State.ESTOPPED and v.driver.in_error
        ticket = runtime.submit(Reset())
        for _ in range(3):
            runtime.tick()
        assert ticket.done.is_set() and ticket.refused is None
        assert not v.driver.in_error and runtime.status.state is not State.ESTOPPED
        assert runtime.outputs == Outputs.safe()  # nothing moves by itself
    finally:
        v.close()


def test_host_death_the_module_zeroes_the_valves_within_its_heartbeat_time():
    v = can_vehicle()
    try:
        _at(1.0, v)
        assert v.outputs.left_volts == pytest.approx(2.0, abs=1e-3)
        # The host dies: no more SYNC, outputs or heartbeats; the devices' time goes on.
        died_s = v.devices.now()
        while v.outputs.left_volts != 0.0:
            v.advance(PERIOD_S)
            assert v.devices.now() - died_s <= 0.3 + 2 * PERIOD_S + 1e-9
        # The module acted, not a timer of the host: not before its 1016h time could run.
        assert v.devices.now() - died_s > 0.3 - 0.1 - 1e-9
        assert v.outputs == Outputs.safe()
    finally:
        v.close()


@pytest.fixture(scope="module")
def shared_vehicle():
    """One CAN path for every example (hypothesis runs them in one test call)."""
    v = can_vehicle()
    v.read()  # outputs go out once a reading has shown the circuit closed
    yield v
    v.close()


volts = st.one_of(st.floats(-20.0, 20.0), st.just(math.nan), st.just(math.inf))


@settings(max_examples=60, deadline=None, derandomize=True)
@given(left=volts, right=volts, lower=st.booleans(), raise_=st.booleans())
def test_every_output_round_trips_within_a_millivolt_and_never_beyond_5_volts(
    shared_vehicle, left, right, lower, raise_
):
    v = shared_vehicle
    asked = Outputs(left, right, lower, raise_)
    v.write(asked)
    v.read()  # the module has acted by the answer to the next SYNC
    got = v.outputs
    want = asked.limited()
    assert abs(got.left_volts - want.left_volts) <= 1e-3
    assert abs(got.right_volts - want.right_volts) <= 1e-3
    assert abs(got.left_volts) <= VALVE_LIMIT_VOLTS and abs(got.right_volts) <= VALVE_LIMIT_VOLTS
    assert (got.legs_lower, got.legs_raise) == (want.legs_lower, want.legs_raise)
    assert np.isfinite([got.left_volts, got.right_volts]).all()


class _DeadBus(can.BusABC):
    """A bus whose controller has gone bus-off: every send fails."""

    def __init__(self) -> None:
        super().__init__(channel="dead")

    def send(self, msg, timeout=None):
        raise can.CanOperationError("bus-off")

    def _recv_internal(self, timeout):
        return None, False


def test_configure_on_a_failing_bus_is_a_refusal_not_a_traceback():
    driver = CanopenVehicleIO(config(), bus_factory=lambda _: _DeadBus())
    with pytest.raises(ConfigureRefused) as refused:
        driver.configure()
    assert len(refused.value.problems) == 3
    assert all("the bus failed while setting it up: bus-off" in p for p in refused.value.problems)
    assert driver.state is DriverState.UNCONFIGURED
