"""The CANopen objects the driver uses, as object dictionaries of the two profiles.

Only the objects the vehicle needs: CiA 301's communication objects (device type,
identity, heartbeats, error behaviour, one TPDO and one RPDO), CiA 406's position
and resolution for an absolute rotary encoder, CiA 401's 8-bit digital and 16-bit
analog blocks and their output error modes. The driver reads the devices through
these; the simulated devices are built on the same dictionaries.
"""

from __future__ import annotations

from canopen import objectdictionary as od
from canopen.objectdictionary import ObjectDictionary, ODRecord, ODVariable

__all__ = [
    "ANALOG_INPUTS",
    "ANALOG_OUTPUTS",
    "ANALOG_OUTPUT_ERROR_MODE",
    "ANALOG_OUTPUT_ERROR_VALUE",
    "CONSUMER_HEARTBEAT",
    "DEVICE_TYPE",
    "DIGITAL_INPUTS",
    "DIGITAL_OUTPUTS",
    "DIGITAL_OUTPUT_ERROR_MODE",
    "DIGITAL_OUTPUT_ERROR_VALUE",
    "ENCODER_DEVICE_TYPE",
    "ENCODER_OPERATING",
    "ENCODER_POSITION",
    "ENCODER_RANGE",
    "ENCODER_RESOLUTION",
    "ERROR_BEHAVIOUR",
    "IDENTITY",
    "IO_DEVICE_TYPE",
    "IO_FUNCTIONS",
    "PRODUCER_HEARTBEAT",
    "encoder_dictionary",
    "io_module_dictionary",
    "profile_of",
]

# CiA 301 communication objects
DEVICE_TYPE = 0x1000
ERROR_REGISTER = 0x1001
CONSUMER_HEARTBEAT = 0x1016  # sub n: node id << 16 | time in ms
PRODUCER_HEARTBEAT = 0x1017  # ms
IDENTITY = 0x1018  # sub 1 vendor, 2 product, 3 revision, 4 serial
ERROR_BEHAVIOUR = 0x1029  # sub 1: on a communication error
# CiA 406 (encoders)
ENCODER_OPERATING = 0x6000  # bit 0: code sequence, 1 = counts up turning counter-clockwise
ENCODER_RESOLUTION = 0x6001  # measuring units per revolution
ENCODER_RANGE = 0x6002  # total measuring range in measuring units
ENCODER_POSITION = 0x6004
# CiA 401 (I/O modules)
DIGITAL_INPUTS = 0x6000  # 8-bit blocks
DIGITAL_OUTPUTS = 0x6200
DIGITAL_OUTPUT_ERROR_MODE = 0x6206  # per bit: 1 = take the error value on an error
DIGITAL_OUTPUT_ERROR_VALUE = 0x6207
ANALOG_INPUTS = 0x6401  # 16-bit
ANALOG_OUTPUTS = 0x6411
ANALOG_OUTPUT_ERROR_MODE = 0x6443  # per channel: 1 = take the error value on an error
ANALOG_OUTPUT_ERROR_VALUE = 0x6444  # 32-bit, in the channel's counts

ENCODER_PROFILE = 406
IO_PROFILE = 401
# 1000h's upper 16 bits: for CiA 406 the encoder type (1 single-turn absolute rotary,
# 2 multi-turn, 3 single-turn with electronic turn count); for CiA 401 the functions.
ENCODER_DEVICE_TYPE = 0x0001_0000 | ENCODER_PROFILE
ABSOLUTE_ROTARY_TYPES = (1, 2, 3)
IO_FUNCTIONS = 0x0F  # bits: digital in, digital out, analog in, analog out
IO_DEVICE_TYPE = IO_FUNCTIONS << 16 | IO_PROFILE

ANALOG_CHANNELS = 2
PDO_ENTRIES = 4


def profile_of(device_type: int) -> tuple[int, int]:
    """(profile number, the profile's additional information) of a 1000h value."""
    return device_type & 0xFFFF, device_type >> 16


def _var(
    name: str,
    index: int,
    subindex: int,
    data_type: int,
    *,
    access: str = "rw",
    default: int = 0,
) -> ODVariable:
    var = ODVariable(name, index, subindex)
    var.data_type = data_type
    var.access_type = access
    var.default = default
    return var


def _record(name: str, index: int, members: list[ODVariable]) -> ODRecord:
    record = ODRecord(name, index)
    count = _var(f"{name} entries", index, 0, od.UNSIGNED8, access="ro", default=len(members))
    record.add_member(count)
    for member in members:
        record.add_member(member)
    return record


def _communication(d: ObjectDictionary, device_type: int) -> None:
    d.add_object(
        _var("Device type", DEVICE_TYPE, 0, od.UNSIGNED32, access="ro", default=device_type)
    )
    d.add_object(_var("Error register", ERROR_REGISTER, 0, od.UNSIGNED8, access="ro"))
    d.add_object(_var("Producer heartbeat time", PRODUCER_HEARTBEAT, 0, od.UNSIGNED16))
    names = ("Vendor-ID", "Product code", "Revision number", "Serial number")
    d.add_object(
        _record(
            "Identity",
            IDENTITY,
            [_var(n, IDENTITY, i + 1, od.UNSIGNED32, access="ro") for i, n in enumerate(names)],
        )
    )


def _pdo(d: ObjectDictionary, comm_index: int, map_index: int, label: str) -> None:
    """One PDO's communication record and mapping array (mapping writable)."""
    d.add_object(
        _record(
            f"{label} communication parameter",
            comm_index,
            [
                _var("COB-ID", comm_index, 1, od.UNSIGNED32),
                _var("Transmission type", comm_index, 2, od.UNSIGNED8),
                _var("Inhibit time", comm_index, 3, od.UNSIGNED16),
                _var("Event timer", comm_index, 5, od.UNSIGNED16),
            ],
        )
    )
    mapping = _record(
        f"{label} mapping parameter",
        map_index,
        [_var(f"Mapped object {i}", map_index, i, od.UNSIGNED32) for i in range(1, 5)],
    )
    mapping[0].access_type = "rw"  # the number of entries is written when mapping
    d.add_object(mapping)


def _pdos(d: ObjectDictionary, *, tpdo: bool) -> None:
    for n in range(PDO_ENTRIES):
        if tpdo:
            _pdo(d, 0x1800 + n, 0x1A00 + n, f"TPDO {n + 1}")
        else:
            _pdo(d, 0x1400 + n, 0x1600 + n, f"RPDO {n + 1}")


def encoder_dictionary() -> ObjectDictionary:
    """A CiA 406 single-turn absolute rotary encoder: position on TPDO 1."""
    d = ObjectDictionary()
    _communication(d, ENCODER_DEVICE_TYPE)
    _pdos(d, tpdo=True)
    d.add_object(_var("Operating parameters", ENCODER_OPERATING, 0, od.UNSIGNED16))
    d.add_object(_var("Measuring units per revolution", ENCODER_RESOLUTION, 0, od.UNSIGNED32))
    d.add_object(_var("Total measuring range", ENCODER_RANGE, 0, od.UNSIGNED32))
    d.add_object(_var("Position value", ENCODER_POSITION, 0, od.UNSIGNED32, access="ro"))
    return d


def io_module_dictionary() -> ObjectDictionary:
    """A CiA 401 module: 8 digital inputs, 8 digital outputs, two 16-bit analog inputs
    and outputs, with the outputs' error modes and the host's consumer heartbeat."""
    d = ObjectDictionary()
    _communication(d, IO_DEVICE_TYPE)
    d.add_object(
        _record(
            "Consumer heartbeat time",
            CONSUMER_HEARTBEAT,
            [_var("Consumer heartbeat time 1", CONSUMER_HEARTBEAT, 1, od.UNSIGNED32)],
        )
    )
    d.add_object(
        _record(
            "Error behaviour",
            ERROR_BEHAVIOUR,
            [_var("Communication error", ERROR_BEHAVIOUR, 1, od.UNSIGNED8)],
        )
    )
    _pdos(d, tpdo=True)
    _pdos(d, tpdo=False)
    eight_bit = (
        (DIGITAL_INPUTS, "Read input 8-bit", "ro"),
        (DIGITAL_OUTPUTS, "Write output 8-bit", "rw"),
        (DIGITAL_OUTPUT_ERROR_MODE, "Error mode output 8-bit", "rw"),
        (DIGITAL_OUTPUT_ERROR_VALUE, "Error value output 8-bit", "rw"),
    )
    for index, name, access in eight_bit:
        d.add_object(
            _record(name, index, [_var(f"{name} 1", index, 1, od.UNSIGNED8, access=access)])
        )
    analog = (
        (ANALOG_INPUTS, "Read analog input 16-bit", od.INTEGER16, "ro"),
        (ANALOG_OUTPUTS, "Write analog output 16-bit", od.INTEGER16, "rw"),
        (ANALOG_OUTPUT_ERROR_MODE, "Analog output error mode", od.UNSIGNED8, "rw"),
        (ANALOG_OUTPUT_ERROR_VALUE, "Analog output error value", od.INTEGER32, "rw"),
    )
    for index, name, data_type, access in analog:
        members = [
            _var(f"{name} {i}", index, i, data_type, access=access)
            for i in range(1, ANALOG_CHANNELS + 1)
        ]
        d.add_object(_record(name, index, members))
    return d
