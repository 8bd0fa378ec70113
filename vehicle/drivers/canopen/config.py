"""The CANopen wiring of one vehicle, as plain dataclasses (read from YAML on the mission side).

Which node is which device, which PDO carries which signal, how a count scales to a
volt, and the timing the driver and the devices keep. The defaults are those of
``config/canopen-sim.yaml``; a real vehicle's file says its own.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum

__all__ = [
    "BusConfig",
    "CanopenConfig",
    "CommsLossState",
    "CountingDirection",
    "Device",
    "DigitalInputs",
    "DigitalOutputs",
    "EncoderConfig",
    "IoModuleConfig",
    "NodeIdentity",
    "TimingConfig",
]


class Device(Enum):
    """The vehicle's CANopen devices, as reports name them."""

    IO_MODULE = "I/O module"
    LEFT_ENCODER = "left encoder"
    RIGHT_ENCODER = "right encoder"


class CountingDirection(Enum):
    """CiA 406's code sequence (6000h bit 0): which way of turning counts up,
    looking at the shaft."""

    CW = "cw"
    CCW = "ccw"


class CommsLossState(Enum):
    """What the I/O module's NMT state does on a communication error (1029h sub 1)."""

    PRE_OPERATIONAL = 0
    NO_CHANGE = 1
    STOPPED = 2


@dataclass(frozen=True, kw_only=True)
class BusConfig:
    """The python-can interface: ``interface`` is python-can's name for it (virtual,
    socketcan, pcan, kvaser, ...), ``channel`` its channel (can0, PCAN_USBBUS1, ...)."""

    interface: str = "virtual"
    channel: str = "trackpilot"
    bitrate: int = 500_000  # bit/s; CANopen's usual rates are 125k to 1M


@dataclass(frozen=True, kw_only=True)
class NodeIdentity:
    """What 1018h must say (None: anything). The device type (1000h) is checked always."""

    vendor_id: int | None = None
    product_code: int | None = None


@dataclass(frozen=True, kw_only=True)
class EncoderConfig:
    """One CiA 406 absolute encoder: its node, the TPDO its position comes in (on
    every SYNC) and which way it counts up."""

    node_id: int
    tpdo: int = 1  # 1..4
    direction: CountingDirection = CountingDirection.CW
    identity: NodeIdentity = field(default_factory=NodeIdentity)


@dataclass(frozen=True, kw_only=True)
class DigitalInputs:
    """Bits of the module's first 8-bit digital input block (6000h sub 1)."""

    estop_closed_bit: int = 0  # high while the emergency circuit is closed
    legs_up_bit: int = 1  # end switch: legs fully up
    legs_down_bit: int = 2  # end switch: legs fully down


@dataclass(frozen=True, kw_only=True)
class DigitalOutputs:
    """Bits of the module's first 8-bit digital output block (6200h sub 1)."""

    legs_lower_bit: int = 0
    legs_raise_bit: int = 1


@dataclass(frozen=True, kw_only=True)
class IoModuleConfig:
    """One CiA 401 I/O module: the gyro on an analog input, the e-stop circuit and
    the leg switches on digital inputs, the two valves on analog outputs, the legs
    on digital outputs.

    ``*_volts_per_count`` scales the module's 16-bit values (6401h, 6411h); 10 V
    over 32768 counts is the common ±10 V range.
    """

    node_id: int
    tpdo: int = 1  # carries 6000h sub 1 (digital inputs) and 6401h (the gyro)
    rpdo: int = 1  # carries 6411h (both valves) and 6200h sub 1 (the legs)
    gyro_channel: int = 1  # 6401h sub-index
    left_valve_channel: int = 1  # 6411h sub-index
    right_valve_channel: int = 2
    input_volts_per_count: float = 10.0 / 32768
    output_volts_per_count: float = 10.0 / 32768
    inputs: DigitalInputs = field(default_factory=DigitalInputs)
    outputs: DigitalOutputs = field(default_factory=DigitalOutputs)
    comms_loss: CommsLossState = CommsLossState.PRE_OPERATIONAL
    identity: NodeIdentity = field(default_factory=NodeIdentity)


@dataclass(frozen=True, kw_only=True)
class TimingConfig:
    """The driver's deadlines and the heartbeats, in seconds.

    ``read_deadline_s``: how long a read waits for the frames of its SYNC (well inside
    the 50 ms period). A node is lost when no heartbeat came for
    ``node_heartbeat_timeout_s``; the module stops its outputs by itself when the
    host's heartbeat (every ``host_heartbeat_s``) is older than
    ``module_heartbeat_timeout_s`` (its 1016h).
    """

    read_deadline_s: float = 0.010
    sdo_timeout_s: float = 0.5
    node_heartbeat_s: float = 0.100  # each node's producer (1017h), written at configure
    node_heartbeat_timeout_s: float = 0.300
    host_heartbeat_s: float = 0.100
    module_heartbeat_timeout_s: float = 0.300


@dataclass(frozen=True, kw_only=True)
class CanopenConfig:
    """The whole wiring: bus, host, two encoders, one I/O module, timing."""

    bus: BusConfig = field(default_factory=BusConfig)
    host_node_id: int = 127  # the host's heartbeat goes out as 0x700 + this
    counts_per_turn: int = 4096  # the encoders' measuring units per revolution (6001h)
    left_encoder: EncoderConfig = field(default_factory=lambda: EncoderConfig(node_id=2))
    right_encoder: EncoderConfig = field(default_factory=lambda: EncoderConfig(node_id=3))
    io_module: IoModuleConfig = field(default_factory=lambda: IoModuleConfig(node_id=1))
    timing: TimingConfig = field(default_factory=TimingConfig)

    def node_ids(self) -> dict[Device, int]:
        """Each device's node id."""
        return {
            Device.IO_MODULE: self.io_module.node_id,
            Device.LEFT_ENCODER: self.left_encoder.node_id,
            Device.RIGHT_ENCODER: self.right_encoder.node_id,
        }

    def encoder(self, device: Device) -> EncoderConfig:
        return self.left_encoder if device is Device.LEFT_ENCODER else self.right_encoder
