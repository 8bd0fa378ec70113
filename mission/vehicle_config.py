"""The vehicle configuration file (YAML): the CANopen wiring, read into ``CanopenConfig``.

Read like plans: every problem at its file:line:column, all of them in one pass,
nothing guessed. The format is documented in docs/hardware.md; config/ holds the
simulated devices' file and a commented template for a real vehicle.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import TypeVar

import can

from mission.plan.findings import Finding, Mark
from mission.plan.loader import Invalid, Reader, Tries, sorted_findings
from mission.plan.source import Node, NodeScalar, parse_yaml, read_text
from vehicle.drivers.canopen.config import (
    BusConfig,
    CanopenConfig,
    CommsLossState,
    CountingDirection,
    DigitalInputs,
    DigitalOutputs,
    EncoderConfig,
    IoModuleConfig,
    NodeIdentity,
    TimingConfig,
)

__all__ = ["ConfigResult", "load_vehicle_config", "parse_vehicle_config"]

FORMAT_VERSION = 1
PERIOD_S = 0.05
T = TypeVar("T")
Found = dict[str, tuple[Mark, Node]]


@dataclass
class ConfigResult:
    """The configuration (``None`` when it has errors) and every finding about it."""

    config: CanopenConfig | None
    findings: list[Finding] = field(default_factory=list)


class _Config(Reader):
    def get(self, found: Found, key: str, read: Callable[[Node, str], T], default: T) -> T:
        """An optional key: its value read, or the default."""
        if key not in found:
            return default
        return read(found[key][1], key)

    def node_id(self, node: Node, what: str) -> int:
        value = self.integer(node, what)
        if not 1 <= value <= 127:
            raise self.error(node.mark, f"{what} must be a CANopen node id, 1 to 127, got {value}")
        return value

    def small(self, low: int, high: int) -> Callable[[Node, str], int]:
        def read(node: Node, what: str) -> int:
            value = self.integer(node, what)
            if not low <= value <= high:
                raise self.error(node.mark, f"{what} must be {low} to {high}, got {value}")
            return value

        return read

    def seconds(self, low: float, high: float) -> Callable[[Node, str], float]:
        def read(node: Node, what: str) -> float:
            return self.number(node, what, low=low, high=high, low_open=True, unit="s")

        return read

    def hex32(self, node: Node, what: str) -> int:
        value = node.value if isinstance(node, NodeScalar) else None
        if isinstance(value, str):
            try:
                number = int(value, 0)
            except ValueError:
                number = -1
        elif isinstance(value, int) and not isinstance(value, bool):
            number = value
        else:
            number = -1
        if not 0 <= number <= 0xFFFF_FFFF:
            raise self.error(
                node.mark, f"{what} must be a 32-bit number such as 0x000001A2, not {value!r}"
            )
        return number

    def choice(self, options: dict[str, T]) -> Callable[[Node, str], T]:
        def read(node: Node, what: str) -> T:
            text = self.text(node, what)
            if text not in options:
                raise self.error(
                    node.mark, f"{what} must be one of {', '.join(options)}, not {text!r}"
                )
            return options[text]

        return read


def _identity(r: _Config, node: Node, what: str) -> NodeIdentity:
    found = r.mapping(node, what, (), ("vendor-id", "product-code"))
    return NodeIdentity(
        vendor_id=r.get(found, "vendor-id", r.hex32, None),
        product_code=r.get(found, "product-code", r.hex32, None),
    )


def _bus(r: _Config, node: Node, what: str) -> BusConfig:
    found = r.mapping(node, what, ("interface", "channel"), ("bitrate",))
    tries = Tries()
    interface = tries(lambda: r.text(found["interface"][1], "bus interface"), "")
    known = sorted(can.interfaces.VALID_INTERFACES)
    if interface and interface not in known:
        tries.failed = True
        r.error(
            found["interface"][1].mark,
            f"bus interface {interface!r} is not one python-can knows; use one of "
            + ", ".join(known),
        )
    channel = tries(lambda: r.text(found["channel"][1], "bus channel", allow_numbers=True), "")
    bitrate = tries(lambda: r.get(found, "bitrate", lambda n, w: _bitrate(r, n), 500_000), 500_000)
    tries.check()
    return BusConfig(interface=interface, channel=channel, bitrate=bitrate)


def _bitrate(r: _Config, node: Node) -> int:
    rates = (10_000, 20_000, 50_000, 125_000, 250_000, 500_000, 800_000, 1_000_000)
    value = r.integer(node, "bus bitrate")
    if value not in rates:
        raise r.error(
            node.mark,
            f"bus bitrate must be a CANopen bitrate ({', '.join(str(b) for b in rates)} bit/s), "
            f"got {value}",
        )
    return value


def _encoder(r: _Config, node: Node, what: str) -> EncoderConfig:
    found = r.mapping(node, what, ("node-id",), ("tpdo", "direction", "identity"))
    tries = Tries()
    directions = {d.value: d for d in CountingDirection}
    enc = EncoderConfig(
        node_id=tries(lambda: r.node_id(found["node-id"][1], f"{what} node-id"), 1),
        tpdo=tries(lambda: r.get(found, "tpdo", r.small(1, 4), 1), 1),
        direction=tries(
            lambda: r.get(found, "direction", r.choice(directions), CountingDirection.CW),
            CountingDirection.CW,
        ),
        identity=tries(
            lambda: r.get(
                found, "identity", lambda n, w: _identity(r, n, f"{what} {w}"), NodeIdentity()
            ),
            NodeIdentity(),
        ),
    )
    tries.check()
    return enc


def _encoders(r: _Config, node: Node, what: str) -> tuple[int, EncoderConfig, EncoderConfig]:
    found = r.mapping(node, what, ("left", "right"), ("counts-per-turn",))
    tries = Tries()
    counts = tries(lambda: r.get(found, "counts-per-turn", r.small(16, 1 << 24), 4096), 4096)
    left = tries(lambda: _encoder(r, found["left"][1], "left encoder"), EncoderConfig(node_id=2))
    right = tries(lambda: _encoder(r, found["right"][1], "right encoder"), EncoderConfig(node_id=3))
    tries.check()
    return counts, left, right


def _bit(read: Callable[[Node, str], int], found: Found, name: str, what: str) -> int:
    return read(found[name][1], f"{what} {name} bit")


def _bits(r: _Config, node: Node, what: str, names: tuple[str, ...]) -> dict[str, int]:
    found = r.mapping(node, what, names, ())
    tries = Tries()
    read_bit = r.small(0, 7)
    bits = {n: tries(partial(_bit, read_bit, found, n, what), i) for i, n in enumerate(names)}
    tries.check()
    seen: dict[int, str] = {}
    for n, b in bits.items():
        if b in seen:
            raise r.error(
                found[n][1].mark, f"{what} {n} uses bit {b}, as {seen[b]} does: give each its own"
            )
        seen[b] = n
    return bits


def _module(r: _Config, node: Node, what: str) -> tuple[IoModuleConfig, float]:
    optional = (
        "tpdo",
        "rpdo",
        "gyro-channel",
        "valve-channels",
        "input-volts-per-count",
        "output-volts-per-count",
        "inputs",
        "outputs",
        "comms-loss",
        "identity",
    )
    found = r.mapping(node, what, ("node-id", "heartbeat-timeout"), optional)
    tries = Tries()
    d = IoModuleConfig(node_id=1)
    volts = lambda n, w: r.number(n, f"{what} {w}", low=0.0, high=1.0, low_open=True, unit="V")  # noqa: E731
    channels = tries(
        lambda: r.get(found, "valve-channels", lambda n, w: _valve_channels(r, n), (1, 2)), (1, 2)
    )
    inputs = tries(
        lambda: r.get(
            found,
            "inputs",
            lambda n, w: _bits(r, n, "inputs", ("estop-closed", "legs-up", "legs-down")),
            None,
        ),
        None,
    )
    outputs = tries(
        lambda: r.get(
            found,
            "outputs",
            lambda n, w: _bits(r, n, "outputs", ("legs-lower", "legs-raise")),
            None,
        ),
        None,
    )
    losses = {"pre-operational": CommsLossState.PRE_OPERATIONAL, "stopped": CommsLossState.STOPPED}
    module = IoModuleConfig(
        node_id=tries(lambda: r.node_id(found["node-id"][1], f"{what} node-id"), 1),
        tpdo=tries(lambda: r.get(found, "tpdo", r.small(1, 4), 1), 1),
        rpdo=tries(lambda: r.get(found, "rpdo", r.small(1, 4), 1), 1),
        gyro_channel=tries(lambda: r.get(found, "gyro-channel", r.small(1, 2), 1), 1),
        left_valve_channel=channels[0],
        right_valve_channel=channels[1],
        input_volts_per_count=tries(
            lambda: r.get(found, "input-volts-per-count", volts, d.input_volts_per_count), 1.0
        ),
        output_volts_per_count=tries(
            lambda: r.get(found, "output-volts-per-count", volts, d.output_volts_per_count), 1.0
        ),
        inputs=DigitalInputs(
            estop_closed_bit=inputs["estop-closed"],
            legs_up_bit=inputs["legs-up"],
            legs_down_bit=inputs["legs-down"],
        )
        if inputs
        else DigitalInputs(),
        outputs=DigitalOutputs(
            legs_lower_bit=outputs["legs-lower"], legs_raise_bit=outputs["legs-raise"]
        )
        if outputs
        else DigitalOutputs(),
        comms_loss=tries(
            lambda: r.get(found, "comms-loss", r.choice(losses), CommsLossState.PRE_OPERATIONAL),
            CommsLossState.PRE_OPERATIONAL,
        ),
        identity=tries(
            lambda: r.get(
                found, "identity", lambda n, w: _identity(r, n, f"{what} {w}"), NodeIdentity()
            ),
            NodeIdentity(),
        ),
    )
    timeout = tries(
        lambda: r.seconds(0.0, 10.0)(found["heartbeat-timeout"][1], f"{what} heartbeat-timeout"),
        0.3,
    )
    tries.check()
    return module, timeout


def _valve_channels(r: _Config, node: Node) -> tuple[int, int]:
    found = r.mapping(node, "valve-channels", ("left", "right"), ())
    tries = Tries()
    left = tries(lambda: r.small(1, 2)(found["left"][1], "left valve channel"), 1)
    right = tries(lambda: r.small(1, 2)(found["right"][1], "right valve channel"), 2)
    tries.check()
    if left == right:
        raise r.error(found["right"][1].mark, "the two valves need two analog output channels")
    return left, right


def _read(r: _Config, root: Node) -> CanopenConfig:
    found = r.mapping(
        root,
        "the vehicle configuration",
        ("vehicle-config", "bus", "host", "encoders", "io-module"),
        ("timing",),
    )
    tries = Tries()
    version = tries(lambda: r.integer(found["vehicle-config"][1], "vehicle-config"), FORMAT_VERSION)
    if version != FORMAT_VERSION and "vehicle-config" in found:
        tries.failed = True
        r.error(
            found["vehicle-config"][1].mark,
            f"vehicle-config {version} is not a format this trackpilot reads; it reads "
            f"vehicle-config {FORMAT_VERSION}",
        )
    bus = tries(lambda: _bus(r, found["bus"][1], "bus"), BusConfig())
    host = tries(lambda: _host(r, found["host"][1]), (127, 0.1))
    encoders = tries(
        lambda: _encoders(r, found["encoders"][1], "encoders"),
        (4096, EncoderConfig(node_id=2), EncoderConfig(node_id=3)),
    )
    module, module_timeout = tries(
        lambda: _module(r, found["io-module"][1], "io-module"), (IoModuleConfig(node_id=1), 0.3)
    )
    timing = tries(
        lambda: r.get(found, "timing", lambda n, w: _timing(r, n), TimingConfig()), TimingConfig()
    )
    tries.check()
    timing = TimingConfig(
        read_deadline_s=timing.read_deadline_s,
        sdo_timeout_s=timing.sdo_timeout_s,
        node_heartbeat_s=timing.node_heartbeat_s,
        node_heartbeat_timeout_s=timing.node_heartbeat_timeout_s,
        host_heartbeat_s=host[1],
        module_heartbeat_timeout_s=module_timeout,
    )
    config = CanopenConfig(
        bus=bus,
        host_node_id=host[0],
        counts_per_turn=encoders[0],
        left_encoder=encoders[1],
        right_encoder=encoders[2],
        io_module=module,
        timing=timing,
    )
    _cross_checks(r, found, config)
    return config


def _host(r: _Config, node: Node) -> tuple[int, float]:
    found = r.mapping(node, "host", ("node-id", "heartbeat"), ())
    tries = Tries()
    node_id = tries(lambda: r.node_id(found["node-id"][1], "host node-id"), 127)
    heartbeat = tries(lambda: r.seconds(0.0, 5.0)(found["heartbeat"][1], "host heartbeat"), 0.1)
    tries.check()
    return node_id, heartbeat


def _timing(r: _Config, node: Node) -> TimingConfig:
    keys = ("read-deadline", "sdo-timeout", "node-heartbeat", "node-heartbeat-timeout")
    found = r.mapping(node, "timing", (), keys)
    d = TimingConfig()
    tries = Tries()
    # The read waits inside the 50 ms period, leaving the controller its share.
    deadline = tries(
        lambda: r.get(found, "read-deadline", r.seconds(0.0, 0.8 * PERIOD_S), d.read_deadline_s),
        d.read_deadline_s,
    )
    sdo = tries(
        lambda: r.get(found, "sdo-timeout", r.seconds(0.0, 10.0), d.sdo_timeout_s), d.sdo_timeout_s
    )
    beat = tries(
        lambda: r.get(found, "node-heartbeat", r.seconds(0.0, 5.0), d.node_heartbeat_s),
        d.node_heartbeat_s,
    )
    lost = tries(
        lambda: r.get(
            found, "node-heartbeat-timeout", r.seconds(0.0, 10.0), d.node_heartbeat_timeout_s
        ),
        d.node_heartbeat_timeout_s,
    )
    tries.check()
    return TimingConfig(
        read_deadline_s=deadline,
        sdo_timeout_s=sdo,
        node_heartbeat_s=beat,
        node_heartbeat_timeout_s=lost,
    )


def _cross_checks(r: _Config, found: Found, c: CanopenConfig) -> None:
    ids = {
        "the host": c.host_node_id,
        "the I/O module": c.io_module.node_id,
        "the left encoder": c.left_encoder.node_id,
        "the right encoder": c.right_encoder.node_id,
    }
    seen: dict[int, str] = {}
    for who, node_id in ids.items():
        if node_id in seen:
            raise r.error(
                found["encoders"][1].mark if "encoder" in who else found["io-module"][1].mark,
                f"{who} has node id {node_id}, as {seen[node_id]} does: every node needs its own",
            )
        seen[node_id] = who
    t = c.timing
    if t.node_heartbeat_timeout_s < 2 * t.node_heartbeat_s:
        raise r.error(
            found["timing"][1].mark if "timing" in found else found["vehicle-config"][1].mark,
            f"node-heartbeat-timeout ({t.node_heartbeat_timeout_s:g} s) must be at least twice "
            f"the node-heartbeat ({t.node_heartbeat_s:g} s), or one late heartbeat stops "
            "the vehicle",
        )
    if t.module_heartbeat_timeout_s < 2 * t.host_heartbeat_s:
        raise r.error(
            found["io-module"][1].mark,
            f"io-module heartbeat-timeout ({t.module_heartbeat_timeout_s:g} s) must be at least "
            f"twice the host heartbeat ({t.host_heartbeat_s:g} s)",
        )


def parse_vehicle_config(text: str) -> ConfigResult:
    """A vehicle configuration from YAML text."""
    root, findings = parse_yaml(text)
    if root is None:
        return ConfigResult(None, findings)
    reader = _Config()
    reader.findings = findings
    try:
        config = _read(reader, root)
    except Invalid:
        return ConfigResult(None, sorted_findings(reader.findings))
    findings = sorted_findings(reader.findings)
    # An unknown key is an error too: nothing is run on a file that has one.
    errors = any(f.severity == "error" for f in findings)
    return ConfigResult(None if errors else config, findings)


def load_vehicle_config(path: Path) -> ConfigResult:
    """A vehicle configuration file; ``PlanFileError`` when it cannot be read at all."""
    text = read_text(
        path,
        what="vehicle configuration",
        empty_hint="a vehicle configuration needs 'vehicle-config', 'bus', 'host', 'encoders' "
        "and 'io-module' (see config/canopen-vehicle.template.yaml)",
    )
    return parse_vehicle_config(text)
