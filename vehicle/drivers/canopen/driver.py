"""``CanopenVehicleIO``: the vehicle's I/O over CANopen, behind ``VehicleIO``.

Two CiA 406 absolute encoders give the tracks' counts, one CiA 401 module the gyro,
the emergency circuit, the leg switches, the valves and the legs. The lifecycle is
that of ros2_control's hardware components:

- ``configure``: open the bus; per node, device type and identity over SDO, the
  encoders' resolution and counting direction, the PDO mapping, the heartbeats, and
  the module's comms-loss safe state, each written and read back. Anything the
  devices do not take is a refusal (:class:`ConfigureRefused`), listed in full.
- ``activate``: NMT operational, outputs zero; from then on the driver is the SYNC
  producer: each ``read`` sends one SYNC and takes the frames it brings.
- ``read``/``write`` once per tick, the read waiting at most ``read_deadline_s``.
- ``deactivate``: safe outputs, then NMT pre-operational.
- ``error``: a lost heartbeat, an emergency message or a bus error. The circuit then
  reads open and only safe outputs go out, until an explicit :meth:`reset`.

Frames are received in the caller's thread, not by a notifier thread, so that what
belongs to a SYNC is unambiguous: whatever is queued before the SYNC goes out is old
(heartbeats and emergencies count, PDOs do not).

The driver owns the safe output: whenever its last reading had the circuit open, or
it is in error, it writes zero volts and no leg output whatever it is asked, and the
module is set up to do the same by itself when the host falls silent.
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import Enum
from functools import partial

import can
import canopen
from canopen.emcy import EmcyError
from canopen.pdo.base import PdoMap, PdoVariable
from canopen.sdo.exceptions import SdoAbortedError, SdoCommunicationError

import vehicle.drivers.canopen.objects as obj
from vehicle.drivers.canopen.config import (
    CanopenConfig,
    CountingDirection,
    Device,
    NodeIdentity,
)
from vehicle.errors import ExitCode, TrackpilotError
from vehicle.io import VALVE_LIMIT_VOLTS, Outputs, Readings

__all__ = [
    "CanopenVehicleIO",
    "ConfigureRefused",
    "DriverState",
    "DriverStateError",
    "NodeReport",
    "open_bus",
]

NMT_BOOT_UP = 0
NMT_STOPPED = 4
NMT_OPERATIONAL = 5
SYNC_TRANSMISSION = 1  # a TPDO sent on every SYNC
EVENT_TRANSMISSION = 255  # an RPDO acted on when it arrives
INT16_MAX = 32767


class DriverState(Enum):
    UNCONFIGURED = "unconfigured"
    INACTIVE = "inactive"  # configured, outputs safe, not reading
    ACTIVE = "active"
    ERROR = "error"


class ConfigureRefused(TrackpilotError):
    """The devices are not what the configuration says, or do not take their set-up."""

    exit_code = ExitCode.FAILED

    def __init__(self, problems: list[str]) -> None:
        super().__init__("; ".join(problems))
        self.problems = problems


class DriverStateError(TrackpilotError):
    """A lifecycle call in a state that does not allow it (a programming error)."""

    exit_code = ExitCode.FAILED


@dataclass
class NodeReport:
    """What configure found on one node (``vehicle probe`` prints it)."""

    device: Device
    node_id: int
    device_type: int | None = None
    identity: tuple[int, ...] = ()  # vendor, product, revision, serial as read
    settings: dict[str, str] = field(default_factory=dict)  # what was read back
    problems: list[str] = field(default_factory=list)


def open_bus(config: CanopenConfig) -> can.BusABC:
    """The python-can bus the configuration names (``can.CanError`` or OSError if not)."""
    b = config.bus
    if b.interface == "virtual":
        # The virtual bus has no bitrate; each instance on a channel sees the others'.
        return can.Bus(interface="virtual", channel=b.channel, receive_own_messages=False)
    return can.Bus(interface=b.interface, channel=b.channel, bitrate=b.bitrate)


class _Network(canopen.Network):
    """canopen's network, every frame it sends also given to the CAN log."""

    def __init__(self, bus: can.BusABC, log: can.Listener | None) -> None:
        super().__init__(bus)
        self._log = log

    def send_message(self, can_id: int, data: bytes, remote: bool = False) -> None:
        super().send_message(can_id, data, remote)
        if self._log is not None:
            self._log.on_message_received(
                can.Message(
                    arbitration_id=can_id,
                    data=bytes(data),
                    is_extended_id=can_id > 0x7FF,
                    is_remote_frame=remote,
                    timestamp=time.time(),
                )
            )


class _Logged(can.Listener):
    """The CAN log, fed from two threads while configure runs (the notifier's frames
    received, the caller's frames sent): python-can's writers are not thread-safe."""

    def __init__(self, log: can.Listener) -> None:
        self._log = log
        self._lock = threading.Lock()

    def on_message_received(self, msg: can.Message) -> None:
        with self._lock:
            self._log.on_message_received(msg)


class _NodeSetup:
    """Configure's work on one node at a time (a part of :class:`CanopenVehicleIO`)."""

    config: CanopenConfig
    _network: _Network | None
    _nodes: dict[Device, canopen.RemoteNode]
    _positions: dict[Device, PdoVariable]  # each encoder's 6004h in its TPDO
    _inputs_map: PdoMap | None  # the module's TPDO: digital inputs, then the gyro
    _outputs_map: PdoMap | None  # its RPDO: the two valves, then the legs

    def _configure_node(self, device: Device, node_id: int) -> NodeReport:
        assert self._network is not None
        dictionary = (
            obj.io_module_dictionary() if device is Device.IO_MODULE else obj.encoder_dictionary()
        )
        node = canopen.RemoteNode(node_id, dictionary)
        node.sdo.RESPONSE_TIMEOUT = self.config.timing.sdo_timeout_s
        self._network.add_node(node)
        self._nodes[device] = node
        report = NodeReport(device, node_id)
        try:
            if self._check_identity(node, device, report):
                if device is Device.IO_MODULE:
                    self._configure_module(node, report)
                else:
                    self._configure_encoder(node, device, report)
                self._write_checked(
                    report,
                    node,
                    obj.PRODUCER_HEARTBEAT,
                    None,
                    round(self.config.timing.node_heartbeat_s * 1000),
                    "heartbeat producer (1017h)",
                )
        except SdoCommunicationError as exc:
            report.problems.append(
                f"does not answer over SDO ({exc}): check its node id, the bitrate and the "
                "bus termination"
            )
        except SdoAbortedError as exc:
            report.problems.append(f"refused an SDO request: {exc}")
        except (can.CanError, OSError) as exc:
            report.problems.append(f"the bus failed while setting it up: {exc}")
        return report

    def _check_identity(self, node: canopen.RemoteNode, device: Device, report: NodeReport) -> bool:
        device_type = int(node.sdo[obj.DEVICE_TYPE].raw)
        report.device_type = device_type
        profile, info = obj.profile_of(device_type)
        if device is Device.IO_MODULE:
            wanted = profile == 401 and info & obj.IO_FUNCTIONS == obj.IO_FUNCTIONS
            what = "a CiA 401 I/O module with digital and analog inputs and outputs"
        else:
            wanted = profile == 406 and info in obj.ABSOLUTE_ROTARY_TYPES
            what = "a CiA 406 absolute rotary encoder"
        if not wanted:
            report.problems.append(
                f"device type is 0x{device_type:08X} (profile CiA {profile}), not {what}: "
                "check the node id"
            )
            return False
        identity = node.sdo[obj.IDENTITY]
        values: list[int] = []
        for sub in (1, 2, 3, 4):
            try:
                values.append(int(identity[sub].raw))
            except SdoAbortedError:
                break  # only the vendor id is mandatory
        report.identity = tuple(values)
        expect: NodeIdentity = (
            self.config.io_module.identity
            if device is Device.IO_MODULE
            else self.config.encoder(device).identity
        )
        for i, (label, wanted_value) in enumerate(
            (("vendor id", expect.vendor_id), ("product code", expect.product_code))
        ):
            found = values[i] if i < len(values) else None
            if wanted_value is not None and found != wanted_value:
                shown = "nothing" if found is None else f"0x{found:08X}"
                report.problems.append(
                    f"{label} is {shown}, the configuration expects 0x{wanted_value:08X}"
                )
        return not report.problems

    def _configure_encoder(
        self, node: canopen.RemoteNode, device: Device, report: NodeReport
    ) -> None:
        cfg = self.config.encoder(device)
        resolution = int(node.sdo[obj.ENCODER_RESOLUTION].raw)
        report.settings["measuring units per revolution (6001h)"] = str(resolution)
        if resolution != self.config.counts_per_turn:
            report.problems.append(
                f"measures {resolution} units per revolution, the configuration expects "
                f"{self.config.counts_per_turn}: set the encoder's resolution or the "
                "configuration's counts_per_turn"
            )
            return
        operating = int(node.sdo[obj.ENCODER_OPERATING].raw)
        ccw = 1 if cfg.direction is CountingDirection.CCW else 0
        self._write_checked(
            report,
            node,
            obj.ENCODER_OPERATING,
            None,
            (operating & ~1) | ccw,
            f"operating parameters (6000h, counting {cfg.direction.value})",
        )
        self._map(report, node.tpdo[cfg.tpdo], [(obj.ENCODER_POSITION, 0)], SYNC_TRANSMISSION)
        if not report.problems:
            self._positions[device] = node.tpdo[cfg.tpdo][0]

    def _configure_module(self, node: canopen.RemoteNode, report: NodeReport) -> None:
        m = self.config.io_module
        t = self.config.timing
        inputs = [(obj.DIGITAL_INPUTS, 1), (obj.ANALOG_INPUTS, m.gyro_channel)]
        self._map(report, node.tpdo[m.tpdo], inputs, SYNC_TRANSMISSION)
        valves = (m.left_valve_channel, m.right_valve_channel)
        outputs = [(obj.ANALOG_OUTPUTS, c) for c in valves] + [(obj.DIGITAL_OUTPUTS, 1)]
        self._map(report, node.rpdo[m.rpdo], outputs, EVENT_TRANSMISSION)
        # The comms-loss safe state: each valve channel and each leg bit takes its
        # error value, 0 V and off, when the module loses the host.
        leg_bits = 1 << m.outputs.legs_lower_bit | 1 << m.outputs.legs_raise_bit
        safe_state: list[tuple[int, int, int, str]] = []
        for c in valves:
            safe_state.append(
                (obj.ANALOG_OUTPUT_ERROR_MODE, c, 1, f"analog output {c} error mode (6443h)")
            )
            safe_state.append(
                (obj.ANALOG_OUTPUT_ERROR_VALUE, c, 0, f"analog output {c} error value (6444h)")
            )
        safe_state += [
            (obj.DIGITAL_OUTPUT_ERROR_MODE, 1, leg_bits, "digital output error mode (6206h)"),
            (obj.DIGITAL_OUTPUT_ERROR_VALUE, 1, 0, "digital output error value (6207h)"),
            (obj.ERROR_BEHAVIOUR, 1, m.comms_loss.value, "communication error behaviour (1029h)"),
            (
                obj.CONSUMER_HEARTBEAT,
                1,
                self.config.host_node_id << 16 | round(t.module_heartbeat_timeout_s * 1000),
                "consumer heartbeat of the host (1016h)",
            ),
        ]
        for index, sub, value, label in safe_state:
            self._write_checked(report, node, index, sub, value, label)
        if not report.problems:
            self._inputs_map = node.tpdo[m.tpdo]
            self._outputs_map = node.rpdo[m.rpdo]

    def _write_checked(
        self,
        report: NodeReport,
        node: canopen.RemoteNode,
        index: int,
        sub: int | None,
        value: int,
        label: str,
    ) -> None:
        """Write one object and read it back; a device that does not take it is a problem."""
        var = node.sdo[index] if sub is None else node.sdo[index][sub]
        try:
            var.raw = value
        except SdoAbortedError as exc:
            report.problems.append(f"does not take its {label}: {exc}")
            return
        back = int(var.raw)
        report.settings[label] = f"{back} (0x{back:X})" if back > 255 else str(back)
        if back != value:
            report.problems.append(f"{label} reads back {back} after writing {value}")

    def _map(
        self, report: NodeReport, pdo: PdoMap, entries: list[tuple[int, int]], transmission: int
    ) -> None:
        """Map ``entries`` into ``pdo`` over SDO and read the mapping back."""
        pdo.clear()
        for index, sub in entries:
            pdo.add_variable(index, sub)
        pdo.trans_type = transmission
        pdo.enabled = True
        pdo.cob_id = pdo.predefined_cob_id
        try:
            pdo.save()
        except SdoAbortedError as exc:
            report.problems.append(f"does not take the mapping of {pdo.name}: {exc}")
            return
        pdo.read()  # back from the device
        got = [(v.index, v.subindex) for v in pdo.map]
        label = f"{pdo.name} mapping"
        report.settings[label] = ", ".join(f"{i:04X}h sub {s}" for i, s in got)
        if got != entries or pdo.trans_type != transmission or not pdo.enabled:
            report.problems.append(
                f"{pdo.name} reads back as {got} (transmission {pdo.trans_type}, "
                f"{'enabled' if pdo.enabled else 'disabled'}) after mapping {entries}"
            )


class CanopenVehicleIO(_NodeSetup):
    """The vehicle's I/O over CANopen (see the module docstring).

    ``clock`` gives the seconds that heartbeats are timed in: the monotonic clock on a
    real vehicle, the simulated devices' own time in simulation. ``bus_factory`` opens
    the bus at configure (:func:`open_bus` by default). ``can_log`` receives every
    frame sent and received (a python-can ``Logger``).
    """

    def __init__(
        self,
        config: CanopenConfig,
        *,
        clock: Callable[[], float] = time.monotonic,
        bus_factory: Callable[[CanopenConfig], can.BusABC] = open_bus,
        can_log: can.Listener | None = None,
    ) -> None:
        self.config = config
        self._clock = clock
        self._bus_factory = bus_factory
        self._log = None if can_log is None else _Logged(can_log)
        self.state = DriverState.UNCONFIGURED
        self.error: str | None = None  # why it is in error
        self.reports: list[NodeReport] = []
        self.late_frames = 0  # PDOs that came after their SYNC's deadline
        self.failed_reads = 0
        self._bus: can.BusABC | None = None
        self._network: _Network | None = None
        self._nodes: dict[Device, canopen.RemoteNode] = {}
        self._expected: dict[int, Device] = {}  # TPDO COB-ID -> the device sending it
        self._arrived: set[int] = set()
        self._heard: dict[Device, int] = {}  # heartbeats since the last read: NMT state
        self._last_heard_s: dict[Device, float] = {}
        self._emergencies: list[str] = []
        self._positions: dict[Device, PdoVariable] = {}
        self._inputs_map: PdoMap | None = None
        self._outputs_map: PdoMap | None = None
        self._estop_closed = False
        self._last = Readings(None, None, 0.0, False, False, False)
        self._host_heartbeat_s = -float("inf")
        self._lock = threading.Lock()  # read_estop from another thread

    # --- lifecycle ---------------------------------------------------------

    def configure(self) -> list[NodeReport]:
        """Connect and set every node up; :class:`ConfigureRefused` lists what is wrong.

        A refusal leaves the driver unconfigured with the bus closed.
        """
        if self.state is not DriverState.UNCONFIGURED:
            raise DriverStateError(f"configure from {self.state.value}")
        try:
            self._bus = self._bus_factory(self.config)
        except (can.CanError, OSError, ValueError, ImportError) as exc:
            raise ConfigureRefused(
                [
                    f"cannot open the CAN interface {self.config.bus.interface!r} channel "
                    f"{self.config.bus.channel!r}: {exc}"
                ]
            ) from None
        network = self._network = _Network(self._bus, self._log)
        listeners: list[can.Listener] = list(network.listeners)
        if self._log is not None:
            listeners.append(self._log)
        # SDO answers need a receiver while configure waits for them.
        notifier = can.Notifier(self._bus, listeners, timeout=0.05)
        try:
            self.reports = [self._configure_node(d, n) for d, n in self.config.node_ids().items()]
        finally:
            notifier.stop(timeout=1.0)
        problems = [
            f"{r.device.value} (node {r.node_id}): {p}" for r in self.reports for p in r.problems
        ]
        if problems:
            self._close_bus()
            raise ConfigureRefused(problems)
        self._subscribe()
        self.state = DriverState.INACTIVE
        return self.reports

    def activate(self) -> None:
        """NMT operational, outputs zero; the driver then produces SYNC with each read."""
        if self.state is not DriverState.INACTIVE:
            raise DriverStateError(f"activate from {self.state.value}")
        try:
            self._send_outputs(Outputs.safe())
            for node in self._nodes.values():
                node.nmt.state = "OPERATIONAL"
            self._send_host_heartbeat(force=True)
        except (can.CanError, OSError) as exc:
            self._enter_error(f"bus error while activating: {exc}")
            return
        now = self._clock()
        self._last_heard_s = dict.fromkeys(self._nodes, now)  # a heartbeat's time to come
        self._estop_closed = False  # open until the module's first frame says closed
        self.state = DriverState.ACTIVE

    def deactivate(self) -> None:
        """Safe outputs, written by the driver itself, then NMT pre-operational."""
        if self.state not in (DriverState.ACTIVE, DriverState.ERROR):
            return
        try:
            self._send_outputs(Outputs.safe())
            for node in self._nodes.values():
                node.nmt.state = "PRE-OPERATIONAL"
        except (can.CanError, OSError):
            pass  # the bus is gone: the module's heartbeat consumer stops the outputs
        with self._lock:
            self._estop_closed = False
        self.state = DriverState.INACTIVE

    def close(self) -> None:
        """Deactivate and close the bus; the driver is unconfigured again."""
        self.deactivate()
        self._close_bus()
        self.state = DriverState.UNCONFIGURED

    @property
    def in_error(self) -> bool:
        return self.state is DriverState.ERROR

    def reset(self) -> str | None:
        """Leave the error state if every node is heard again; the reason if not.

        Nothing moves: the outputs stay zero until the controller writes again.
        """
        if self.state is not DriverState.ERROR:
            return None
        try:
            self._drain()
        except (can.CanError, OSError) as exc:
            return f"the CAN bus is not usable: {exc}"
        now = self._clock()
        self._stamp_heartbeats(now)
        silent = [
            f"{d.value} (node {self.config.node_ids()[d]})"
            for d in self._nodes
            if now - self._last_heard_s.get(d, -float("inf"))
            > self.config.timing.node_heartbeat_timeout_s
        ]
        if silent:
            return f"still no heartbeat from the {', '.join(silent)}: check its power and wiring"
        try:
            self._send_outputs(Outputs.safe())
            for node in self._nodes.values():
                node.nmt.state = "OPERATIONAL"  # a module that lost the host went pre-op
            self._send_host_heartbeat(force=True)
        except (can.CanError, OSError) as exc:
            return f"the CAN bus is not usable: {exc}"
        self._emergencies.clear()
        self._heard.clear()
        self.error = None
        self.state = DriverState.ACTIVE
        return None

    # --- VehicleIO ---------------------------------------------------------

    def read(self) -> Readings:
        """One SYNC and the frames it brings, within the read deadline."""
        if self.state is DriverState.ERROR:
            return self._failed()
        if self.state is not DriverState.ACTIVE:
            raise DriverStateError(f"read while {self.state.value}")
        try:
            self._drain()
            network = self._network
            assert network is not None
            network.sync.transmit()
            self._collect(time.monotonic() + self.config.timing.read_deadline_s)
        except (can.CanError, OSError) as exc:
            self._enter_error(f"bus error: {exc}")
            return self._failed()
        now = self._clock()
        self._stamp_heartbeats(now)
        if not self._nodes_ok(now):
            return self._failed()
        return self._readings()

    def write(self, outputs: Outputs) -> None:
        """The valves and legs, as one RPDO; safe outputs whatever is asked while the
        circuit reads open or the driver is in error."""
        if self.state not in (DriverState.ACTIVE, DriverState.ERROR):
            raise DriverStateError(f"write while {self.state.value}")
        safe = self.state is DriverState.ERROR or not self._estop_closed
        try:
            self._send_outputs(Outputs.safe() if safe else outputs)
            self._send_host_heartbeat()
        except (can.CanError, OSError) as exc:
            # The module's consumer heartbeat takes the outputs to zero if the bus is gone.
            self._enter_error(f"bus error while writing the outputs: {exc}")

    def read_estop(self) -> bool:
        """The circuit as the last read saw it (open in error): no bus traffic, so the
        emergency task may call it from its own thread."""
        with self._lock:
            return self._estop_closed and self.state is DriverState.ACTIVE

    def _subscribe(self) -> None:
        """After configure: who sends which TPDO, heartbeats and emergencies, by device."""
        self._expected = {}
        for device, node in self._nodes.items():
            n = (
                self.config.io_module.tpdo
                if device is Device.IO_MODULE
                else self.config.encoder(device).tpdo
            )
            tpdo = node.tpdo[n]
            assert tpdo.cob_id is not None
            self._expected[tpdo.cob_id] = device
            tpdo.add_callback(self._on_pdo)
            node.nmt.add_heartbeat_callback(partial(self._on_heartbeat, device))
            node.emcy.add_callback(partial(self._emergency, device))

    # --- per tick ------------------------------------------------------------

    def _on_pdo(self, pdo: PdoMap) -> None:
        self._arrived.add(pdo.cob_id or 0)

    def _on_heartbeat(self, device: Device, state: int) -> None:
        self._heard[device] = state

    def _emergency(self, device: Device, error: EmcyError) -> None:
        if error.code == 0:
            return  # "error reset or no error"
        self._emergencies.append(
            f"emergency from the {device.value}: 0x{error.code:04X} {error.get_desc()}".rstrip()
        )

    def _dispatch(self, msg: can.Message) -> None:
        if self._log is not None:
            self._log.on_message_received(msg)
        if msg.is_error_frame or msg.is_remote_frame:
            return
        assert self._network is not None
        self._network.notify(msg.arbitration_id, msg.data, msg.timestamp)

    def _drain(self) -> None:
        """Take what is queued: heartbeats and emergencies count, PDOs are late."""
        assert self._bus is not None
        self._arrived.clear()
        while (msg := self._bus.recv(timeout=0.0)) is not None:
            self._dispatch(msg)
        self.late_frames += len(self._arrived)
        self._arrived.clear()

    def _collect(self, deadline: float) -> None:
        """This SYNC's frames, until each expected TPDO came or the deadline passed."""
        assert self._bus is not None
        while not self._arrived.issuperset(self._expected):
            remaining = deadline - time.monotonic()
            if remaining <= 0.0:
                return
            msg = self._bus.recv(timeout=remaining)
            if msg is None:
                return
            self._dispatch(msg)

    def _stamp_heartbeats(self, now: float) -> None:
        for device, state in self._heard.items():
            self._last_heard_s[device] = now
            if state in (NMT_BOOT_UP, NMT_STOPPED) and self.state is DriverState.ACTIVE:
                what = "restarted (boot-up)" if state == NMT_BOOT_UP else "stopped"
                self._enter_error(f"the {device.value} {what}")
        self._heard.clear()

    def _nodes_ok(self, now: float) -> bool:
        """False (and in error) after an emergency, a lost heartbeat, or a node that
        restarted or stopped."""
        if self.state is DriverState.ERROR:
            return False
        if self._emergencies:
            self._enter_error("; ".join(self._emergencies))
            return False
        timeout = self.config.timing.node_heartbeat_timeout_s
        for device, heard_s in self._last_heard_s.items():
            if now - heard_s > timeout:
                self._enter_error(
                    f"no heartbeat from the {device.value} (node "
                    f"{self.config.node_ids()[device]}) for {(now - heard_s) * 1000:.0f} ms"
                )
                return False
        return True

    def _readings(self) -> Readings:
        cfg = self.config
        counts: list[int | None] = []
        for device in (Device.LEFT_ENCODER, Device.RIGHT_ENCODER):
            var = self._positions[device]
            fresh = var.pdo_parent is not None and var.pdo_parent.cob_id in self._arrived
            raw = int(var.raw) if fresh else -1
            counts.append(raw if 0 <= raw < cfg.counts_per_turn else None)
        last = self._last
        io_map = self._inputs_map
        if io_map is not None and io_map.cob_id in self._arrived:
            digital, gyro = io_map.map[0], io_map.map[1]
            bits = int(digital.raw)
            inputs = cfg.io_module.inputs
            gyro_volts = int(gyro.raw) * cfg.io_module.input_volts_per_count
            estop = bool(bits >> inputs.estop_closed_bit & 1)
            up = bool(bits >> inputs.legs_up_bit & 1)
            down = bool(bits >> inputs.legs_down_bit & 1)
        else:
            # No word from the module: the circuit cannot be known closed.
            gyro_volts, estop, up, down = last.gyro_volts, False, last.legs_up, last.legs_down
        if None in counts or not estop:
            self.failed_reads += 1
        with self._lock:
            self._estop_closed = estop
        self._last = Readings(counts[0], counts[1], gyro_volts, estop, up, down)
        return self._last

    def _failed(self) -> Readings:
        with self._lock:
            self._estop_closed = False
        last = self._last
        return Readings(None, None, last.gyro_volts, False, last.legs_up, last.legs_down)

    def _send_outputs(self, outputs: Outputs) -> None:
        pdo = self._outputs_map
        assert pdo is not None
        o = outputs.limited(VALVE_LIMIT_VOLTS)
        m = self.config.io_module
        scale = m.output_volts_per_count
        for var, volts in zip(pdo.map[:2], (o.left_volts, o.right_volts), strict=True):
            var.raw = max(-INT16_MAX, min(INT16_MAX, round(volts / scale)))
        bits = (int(o.legs_lower) << m.outputs.legs_lower_bit) | (
            int(o.legs_raise) << m.outputs.legs_raise_bit
        )
        pdo.map[2].raw = bits
        pdo.transmit()

    def _send_host_heartbeat(self, *, force: bool = False) -> None:
        now = self._clock()
        if force or now - self._host_heartbeat_s >= self.config.timing.host_heartbeat_s:
            assert self._network is not None
            self._network.send_message(0x700 + self.config.host_node_id, bytes([NMT_OPERATIONAL]))
            self._host_heartbeat_s = now

    def _enter_error(self, reason: str) -> None:
        """Latch the error and put the safe outputs out at once."""
        with self._lock:
            self._estop_closed = False
        if self.state is not DriverState.ERROR:
            self.error = reason
        self.state = DriverState.ERROR
        try:
            if self._outputs_map is not None:
                self._send_outputs(Outputs.safe())
        except (can.CanError, OSError):
            pass  # the module's own comms-loss state covers a dead bus

    def _close_bus(self) -> None:
        if self._bus is not None:
            with contextlib.suppress(can.CanError, OSError):
                self._bus.shutdown()
        self._bus = None
        self._network = None
        self._nodes = {}
