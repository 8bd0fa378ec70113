"""Simulated CANopen devices around the physical vehicle: what the real driver talks to in tests.

Two CiA 406 encoders and one CiA 401 I/O module, each a canopen ``LocalNode`` on a
bus instance of its own side (a python-can virtual channel shared with the
driver's). They answer SDO from their object dictionaries, take the PDO mapping the
host writes, send their TPDOs on each SYNC and act on the module's RPDO when it
arrives; they send heartbeats, and the module watches the host's (1016h) and on
its loss puts its outputs into their error values (6443h/6444h, 6206h/6207h) and its
NMT state where 1029h says, by itself.

Time: the devices run on the simulated vehicle's clock, which :meth:`advance` moves
(the caller's period); the physics between two SYNCs is integrated when the second
arrives, with the outputs the module holds by then, which is what it would have
done between them. So a run through the CAN path sees exactly the samples a direct
run of the same seed sees, and ``truth`` lags at most one period while moving.

Faults to order (:class:`CanFault`): drop or delay a TPDO, stop a heartbeat, send an
emergency, answer a wrong device type or resolution, refuse the safe state.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from enum import Enum

import can
import canopen
from canopen.nmt import NMT_STATES
from canopen.pdo.base import PdoMap
from canopen.sdo.exceptions import SdoAbortedError

import vehicle.drivers.canopen.objects as obj
from vehicle.drivers.canopen.config import CanopenConfig, CommsLossState, Device
from vehicle.io import Outputs, Readings
from vehicle.pose import Pose
from vehicle.sim.model import PhysicalVehicle

__all__ = ["CanFault", "CanFaultKind", "SimulatedCanopenDevices"]

NMT_OPERATIONAL = 5
NMT_STOPPED = 4
NMT_PRE_OPERATIONAL = 127
EMCY_HEARTBEAT_LOST = 0x8130  # CiA 301: life guard or heartbeat error
ABORT_CANNOT_STORE = 0x08000020
VALUE_COUNTS = 32768
_NMT_NUMBERS = {name: number for number, name in NMT_STATES.items()}
SETTLE_COB_ID = 0x7E3  # outside CANopen's predefined set: the simulation's own marker
SIM_VENDOR_ID = 0x5450_4C54  # "TPLT": the simulated devices' vendor id in 1018h


class CanFaultKind(Enum):
    DROP_PDO = "drop-pdo"  # the node's TPDO is not sent for ``count`` SYNCs (0: for good)
    DELAY_PDO = "delay-pdo"  # its TPDO goes out ``delay_s`` of device time late
    STOP_HEARTBEAT = "stop-heartbeat"  # the node sends no more heartbeats
    EMERGENCY = "emergency"  # the node sends one EMCY with ``code``
    WRONG_DEVICE_TYPE = "wrong-device-type"  # 1000h answers another profile
    WRONG_RESOLUTION = "wrong-resolution"  # an encoder's 6001h says 1024
    REFUSE_SAFE_STATE = "refuse-safe-state"  # the module aborts writes of 6443h


@dataclass(frozen=True, kw_only=True)
class CanFault:
    """A fault of one device, from ``at_s`` of device time on."""

    kind: CanFaultKind
    device: Device
    at_s: float = 0.0
    count: int = 0
    delay_s: float = 0.0
    code: int = 0x1000  # generic error


class _Device(canopen.LocalNode):
    """A LocalNode whose heartbeat runs on the devices' clock, not a wall-clock thread."""

    def __init__(self, node_id: int, dictionary: canopen.ObjectDictionary) -> None:
        super().__init__(node_id, dictionary)
        self.node_id = node_id
        # canopen's slave would start a wall-clock heartbeat thread when 1017h is
        # written; here the devices' advance() sends heartbeats.
        self._write_callbacks = []
        self.heartbeat_ms = 0
        self.last_heartbeat_s = 0.0

    @property
    def nmt_state(self) -> int:
        """The NMT state as its number (canopen gives its name)."""
        return _NMT_NUMBERS[self.nmt.state]


class SimulatedCanopenDevices:
    """The encoders and the I/O module of ``config`` around ``vehicle`` (module docstring)."""

    def __init__(
        self,
        config: CanopenConfig,
        vehicle: PhysicalVehicle,
        *,
        faults: Sequence[CanFault] = (),
        forward_turns_cw: tuple[bool, bool] = (True, False),
    ) -> None:
        """``forward_turns_cw``: how each encoder is mounted (left, right): whether its
        shaft turns clockwise when its track goes forward (they face opposite ways)."""
        self.config = config
        self.vehicle = vehicle
        self.faults = list(faults)
        self._forward_cw = {
            Device.LEFT_ENCODER: forward_turns_cw[0],
            Device.RIGHT_ENCODER: forward_turns_cw[1],
        }
        self._time_s = 0.0
        self._pending_s = 0.0
        self._lock = threading.RLock()
        self._applied = Outputs.safe()  # what the module's outputs are now
        self._analog_counts = [0, 0]
        self._digital_out = 0
        self._comms_lost = False
        self._host_heard_s: float | None = None  # None: not watching yet
        self._consumer_ms = 0
        self._watched: int | None = None  # COB-ID of the heartbeat 1016h watches
        self._comms_behaviour = CommsLossState.PRE_OPERATIONAL
        self._drops: dict[Device, int] = {}
        self._delayed: list[tuple[float, PdoMap, bytes]] = []
        self._started: set[int] = set()
        self.syncs = 0
        self._bus = can.Bus(
            interface="virtual", channel=config.bus.channel, receive_own_messages=False
        )
        self.network = canopen.Network(self._bus)
        self.nodes: dict[Device, _Device] = {}
        for device, node_id in config.node_ids().items():
            dictionary = (
                obj.io_module_dictionary()
                if device is Device.IO_MODULE
                else obj.encoder_dictionary()
            )
            node = _Device(node_id, dictionary)
            self.network.add_node(node)
            node.add_read_callback(self._reader(device))  # type: ignore[no-untyped-call]
            node.add_write_callback(self._writer(device))  # type: ignore[no-untyped-call]
            self.nodes[device] = node
        self.network.subscribe(0x80, self._on_sync)
        self.network.subscribe(SETTLE_COB_ID, self._on_settle)
        self._settled = threading.Event()
        self.network.subscribe(0, self._on_nmt)
        self._notifier = can.Notifier(self._bus, self.network.listeners, timeout=0.05)
        for node in self.nodes.values():
            self.network.send_message(0x700 + node.node_id, bytes([0]))  # boot-up
            node.nmt.state = "PRE-OPERATIONAL"

    # --- time ----------------------------------------------------------------

    def now(self) -> float:
        """The devices' clock: simulated seconds since power-up."""
        return self._time_s

    @property
    def truth(self) -> Pose:
        return self.vehicle.truth

    def advance(self, dt_s: float) -> None:
        """Let ``dt_s`` of device time pass: heartbeats, the host's watch, due faults."""
        with self._lock:
            if self._pending_s:
                # No SYNC since the last period (the host is silent): the vehicle
                # moves on with what the module holds.
                self.vehicle.advance(self._pending_s)
            self._pending_s = dt_s
            self._time_s += dt_s
            now = self._time_s
            self._start_faults(now)
            self._watch_host(now)
            due = [d for d in self._delayed if d[0] <= now]
            self._delayed = [d for d in self._delayed if d[0] > now]
        for _, pdo, data in due:
            self.network.send_message(pdo.cob_id or 0, data)
        self._heartbeats(now)

    def _heartbeats(self, now: float) -> None:
        for device, node in self.nodes.items():
            if not node.heartbeat_ms or self._active(CanFaultKind.STOP_HEARTBEAT, device):
                continue
            if now - node.last_heartbeat_s >= node.heartbeat_ms / 1000 - 1e-9:
                node.last_heartbeat_s = now
                self.network.send_message(0x700 + node.node_id, bytes([node.nmt_state]))

    def _watch_host(self, now: float) -> None:
        heard = self._host_heard_s
        if heard is None or self._comms_lost or not self._consumer_ms:
            return
        if now - heard > self._consumer_ms / 1000:
            self._comms_lost = True
            self._apply_error_values()
            module = self.nodes[Device.IO_MODULE]
            if (
                self._comms_behaviour is CommsLossState.PRE_OPERATIONAL
                and module.nmt_state == NMT_OPERATIONAL
            ):
                module.nmt.state = "PRE-OPERATIONAL"
            elif self._comms_behaviour is CommsLossState.STOPPED:
                module.nmt.state = "STOPPED"
            module.emcy.send(EMCY_HEARTBEAT_LOST, 0x11)

    def _apply_error_values(self) -> None:
        module = self.nodes[Device.IO_MODULE]
        store = module.data_store
        for i in range(2):
            if _stored(store, obj.ANALOG_OUTPUT_ERROR_MODE, i + 1, 1):
                self._analog_counts[i] = _stored(
                    store, obj.ANALOG_OUTPUT_ERROR_VALUE, i + 1, 4, signed=True
                )
        mask = _stored(store, obj.DIGITAL_OUTPUT_ERROR_MODE, 1, 1)
        value = _stored(store, obj.DIGITAL_OUTPUT_ERROR_VALUE, 1, 1)
        self._digital_out = (self._digital_out & ~mask) | (value & mask)
        self._apply()

    # --- what the host sends ---------------------------------------------------

    def _on_host_heartbeat(self, can_id: int, data: bytearray, timestamp: float) -> None:
        with self._lock:
            self._host_heard_s = self._time_s
            if self._comms_lost:
                self._comms_lost = False
                self.nodes[Device.IO_MODULE].emcy.reset()

    def _on_nmt(self, can_id: int, data: bytearray, timestamp: float) -> None:
        # canopen's NmtSlave has changed the state already (it subscribed first).
        for device, node in self.nodes.items():
            if node.nmt_state == NMT_OPERATIONAL and node.node_id not in self._started:
                self._started.add(node.node_id)
                node.tpdo.read()  # the mapping the host wrote
                if device is Device.IO_MODULE:
                    node.rpdo.read()
                    rpdo = node.rpdo[self.config.io_module.rpdo]
                    if self._on_outputs not in rpdo.callbacks:
                        rpdo.add_callback(self._on_outputs)
            elif node.nmt_state != NMT_OPERATIONAL:
                self._started.discard(node.node_id)

    def _on_outputs(self, pdo: PdoMap) -> None:
        module = self.nodes[Device.IO_MODULE]
        if module.nmt_state != NMT_OPERATIONAL:
            return  # PDOs count only when operational
        with self._lock:
            if self._comms_lost:
                return
            for var in pdo.map:
                value = int(var.raw)
                if var.index == obj.ANALOG_OUTPUTS and var.subindex in (1, 2):
                    self._analog_counts[var.subindex - 1] = value
                elif var.index == obj.DIGITAL_OUTPUTS:
                    self._digital_out = value & 0xFF
            self._apply()

    def _apply(self) -> None:
        """The module's outputs to the valves and the legs' hydraulics."""
        m = self.config.io_module
        vpc = m.output_volts_per_count
        volts = [c * vpc for c in self._analog_counts]
        out = m.outputs
        self._applied = Outputs(
            left_volts=volts[m.left_valve_channel - 1],
            right_volts=volts[m.right_valve_channel - 1],
            legs_lower=bool(self._digital_out >> out.legs_lower_bit & 1),
            legs_raise=bool(self._digital_out >> out.legs_raise_bit & 1),
        )
        self.vehicle.write(self._applied)

    @property
    def applied(self) -> Outputs:
        """What the module's outputs put out now (volts as its counts give them), once
        every frame sent to the devices so far has been taken (:meth:`settle`)."""
        self.settle()
        return self._applied

    def settle(self, timeout_s: float = 10.0) -> None:
        """Wait until the devices have taken every frame sent to them so far: a marker
        frame, sent from a bus instance of its own, comes after them (the virtual bus
        keeps each sender's order)."""
        self._settled.clear()
        marker = can.Message(arbitration_id=SETTLE_COB_ID, data=b"", is_extended_id=False)
        # A bus instance only for the marker, closed at once: one left open would queue
        # every frame on the channel for nobody.
        with can.Bus(interface="virtual", channel=self.config.bus.channel) as bus:
            bus.send(marker)
        if not self._settled.wait(timeout_s):
            raise TimeoutError("the simulated CANopen devices stopped taking frames")

    def _on_settle(self, can_id: int, data: bytearray, timestamp: float) -> None:
        self._settled.set()

    def _on_sync(self, can_id: int, data: bytearray, timestamp: float) -> None:
        with self._lock:
            self.syncs += 1
            if self._pending_s:
                self.vehicle.advance(self._pending_s)
                self._pending_s = 0.0
            readings = self.vehicle.read()
            frames = self._tpdo_frames(readings)
        for pdo in frames:
            pdo.transmit()

    def _tpdo_frames(self, r: Readings) -> list[PdoMap]:
        out: list[PdoMap] = []
        for device, node in self.nodes.items():
            if node.nmt_state != NMT_OPERATIONAL:
                continue
            if device is Device.IO_MODULE:
                values = self._module_inputs(r)
            else:
                counts = r.left_counts if device is Device.LEFT_ENCODER else r.right_counts
                if counts is None:
                    continue  # the encoder itself failed: it sends nothing
                values = {(obj.ENCODER_POSITION, 0): self._position(device, node, counts)}
            maps = node.tpdo.map
            for pdo in maps.values() if maps is not None else ():
                if not pdo.enabled or not pdo.trans_type or pdo.trans_type > 240:
                    continue
                if self.syncs % pdo.trans_type:
                    continue
                for var in pdo.map:
                    var.raw = values.get((var.index, var.subindex), 0)
                if self._dropped(device):
                    continue
                delay = self._delay(device)
                if delay:
                    self._delayed.append((self._time_s + delay, pdo, bytes(pdo.data)))
                    continue
                out.append(pdo)
        return out

    def _module_inputs(self, r: Readings) -> dict[tuple[int, int], int]:
        m = self.config.io_module
        bits = m.inputs
        digital = (
            int(r.estop_closed) << bits.estop_closed_bit
            | int(r.legs_up) << bits.legs_up_bit
            | int(r.legs_down) << bits.legs_down_bit
        )
        gyro = round(r.gyro_volts / m.input_volts_per_count)
        gyro = max(-VALUE_COUNTS + 1, min(VALUE_COUNTS - 1, gyro))
        return {(obj.DIGITAL_INPUTS, 1): digital, (obj.ANALOG_INPUTS, m.gyro_channel): gyro}

    def _position(self, device: Device, node: _Device, counts: int) -> int:
        n = self.config.counts_per_turn
        ccw_counts_up = bool(_stored(node.data_store, obj.ENCODER_OPERATING, 0, 2) & 1)
        # The track's counts are those of an encoder counting up going forward.
        forward_counts_up = self._forward_cw[device] != ccw_counts_up
        return counts if forward_counts_up else (n - counts) % n

    # --- SDO ---------------------------------------------------------------------

    def _reader(self, device: Device) -> Callable[..., int | None]:
        def read(*, index: int, subindex: int, od: object) -> int | None:
            if index == obj.DEVICE_TYPE:
                if self._active(CanFaultKind.WRONG_DEVICE_TYPE, device):
                    return (
                        obj.IO_DEVICE_TYPE
                        if device is not Device.IO_MODULE
                        else obj.ENCODER_DEVICE_TYPE
                    )
                return None
            if device is not Device.IO_MODULE and index == obj.ENCODER_RESOLUTION:
                if self._active(CanFaultKind.WRONG_RESOLUTION, device):
                    return 1024
                return self.config.counts_per_turn
            if device is not Device.IO_MODULE and index == obj.ENCODER_RANGE:
                return self.config.counts_per_turn
            if index == obj.IDENTITY:
                product = 0x401 if device is Device.IO_MODULE else 0x406
                return {1: SIM_VENDOR_ID, 2: product, 3: 1, 4: self.nodes[device].id}.get(subindex)
            return None

        return read

    def _writer(self, device: Device) -> Callable[..., None]:
        def write(*, index: int, subindex: int, od: object, data: bytes) -> None:
            if (
                device is Device.IO_MODULE
                and index == obj.ANALOG_OUTPUT_ERROR_MODE
                and self._active(CanFaultKind.REFUSE_SAFE_STATE, device)
            ):
                raise SdoAbortedError(ABORT_CANNOT_STORE)
            value = int.from_bytes(data, "little")
            node = self.nodes[device]
            if index == obj.PRODUCER_HEARTBEAT:
                node.heartbeat_ms = value
            elif index == obj.CONSUMER_HEARTBEAT and subindex == 1:
                # Watch the node 1016h names, as the module would.
                if self._watched is not None:
                    self.network.unsubscribe(self._watched, self._on_host_heartbeat)
                self._watched = 0x700 + (value >> 16 & 0x7F)
                self.network.subscribe(self._watched, self._on_host_heartbeat)
                self._consumer_ms = value & 0xFFFF
            elif index == obj.ERROR_BEHAVIOUR and subindex == 1:
                self._comms_behaviour = (
                    CommsLossState(value) if value in (0, 1, 2) else CommsLossState.NO_CHANGE
                )

        return write

    # --- faults ------------------------------------------------------------------

    def _active(self, kind: CanFaultKind, device: Device) -> bool:
        return any(
            f.kind is kind and f.device is device and f.at_s <= self._time_s for f in self.faults
        )

    def _start_faults(self, now: float) -> None:
        for f in list(self.faults):
            if f.at_s > now:
                continue
            if f.kind is CanFaultKind.EMERGENCY:
                self.faults.remove(f)
                self.nodes[f.device].emcy.send(f.code, 0x01)
            elif f.kind is CanFaultKind.DROP_PDO and f.count:
                self.faults.remove(f)
                self._drops[f.device] = f.count

    def _dropped(self, device: Device) -> bool:
        left = self._drops.get(device, 0)
        if left:
            self._drops[device] = left - 1
            return True
        return self._active(CanFaultKind.DROP_PDO, device)

    def _delay(self, device: Device) -> float:
        return max(
            (
                f.delay_s
                for f in self.faults
                if f.kind is CanFaultKind.DELAY_PDO
                and f.device is device
                and f.at_s <= self._time_s
            ),
            default=0.0,
        )

    # --- the rest ------------------------------------------------------------------

    def place(self, pose: Pose, legs_down: bool) -> None:
        with self._lock:
            self.vehicle.place(pose, legs_down)

    def close(self) -> None:
        self._notifier.stop(timeout=1.0)
        self._bus.shutdown()


def _stored(
    store: dict[int, dict[int, bytes]], index: int, sub: int, size: int, *, signed: bool = False
) -> int:
    raw = store.get(index, {}).get(sub)
    if raw is None:
        return 0
    return int.from_bytes(raw[:size], "little", signed=signed)
