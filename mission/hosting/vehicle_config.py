"""The vehicle configuration file (YAML): the CANopen wiring, read into ``CanopenConfig``.

Read like plans: every problem at its file:line:column, all of them in one pass,
nothing guessed. The format is documented in docs/hardware.md; config/ holds the
simulated devices' file and a commented template for a real vehicle.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import TypeVar

import can

from mission.common.findings import Finding
from mission.common.reader import Keys, Reader, format_version, parse_located
from mission.common.yaml_source import Node, read_text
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
BITRATES = (10_000, 20_000, 50_000, 125_000, 250_000, 500_000, 800_000, 1_000_000)
DIRECTIONS = {d.value: d for d in CountingDirection}
COMMS_LOSS = {"pre-operational": CommsLossState.PRE_OPERATIONAL, "stopped": CommsLossState.STOPPED}
T = TypeVar("T")


@dataclass
class ConfigResult:
    """The configuration (``None`` when it has errors) and every finding about it."""

    config: CanopenConfig | None
    findings: list[Finding] = field(default_factory=list)

    @property
    def usable(self) -> bool:
        return self.config is not None


class _Config(Reader):
    """The located reader, with the CANopen configuration's kinds of value."""

    def node_id(self, node: Node, what: str) -> int:
        value = self.integer(node, what)
        if not 1 <= value <= 127:
            raise self.error(node.mark, f"{what} must be a CANopen node id, 1 to 127, got {value}")
        return value

    def interface(self, node: Node, what: str) -> str:
        name = self.text(node, what)
        known = sorted(can.interfaces.VALID_INTERFACES)
        if name not in known:
            raise self.error(
                node.mark,
                f"{what} {name!r} is not one python-can knows; use one of {', '.join(known)}",
            )
        return name

    def bitrate(self, node: Node, what: str) -> int:
        value = self.integer(node, what)
        if value not in BITRATES:
            shown = ", ".join(str(b) for b in BITRATES)
            raise self.error(
                node.mark, f"{what} must be a CANopen bitrate ({shown} bit/s), got {value}"
            )
        return value


def _identity(r: _Config, node: Node, what: str) -> NodeIdentity:
    k = Keys(r, node, what, (), ("vendor-id", "product-code"))
    identity = NodeIdentity(
        vendor_id=k("vendor-id", r.hex32, None), product_code=k("product-code", r.hex32, None)
    )
    k.done()
    return identity


def _bus(r: _Config, node: Node, what: str) -> BusConfig:
    k = Keys(r, node, what, ("interface", "channel"), ("bitrate",))
    bus = BusConfig(
        interface=k("interface", r.interface, ""),
        channel=k("channel", partial(r.text, allow_numbers=True), ""),
        bitrate=k("bitrate", r.bitrate, 500_000),
    )
    k.done()
    return bus


def _host(r: _Config, node: Node, what: str) -> tuple[int, float]:
    k = Keys(r, node, what, ("node-id", "heartbeat"))
    host = k("node-id", r.node_id, 127), k("heartbeat", r.seconds(5.0), 0.1)
    k.done()
    return host


def _encoder(r: _Config, node: Node, what: str) -> EncoderConfig:
    k = Keys(r, node, what, ("node-id",), ("tpdo", "direction", "identity"))
    encoder = EncoderConfig(
        node_id=k("node-id", r.node_id, 1),
        tpdo=k("tpdo", r.whole(1, 4), 1),
        direction=k("direction", r.choice(DIRECTIONS), CountingDirection.CW),
        identity=k("identity", partial(_identity, r), NodeIdentity()),
    )
    k.done()
    return encoder


def _encoders(r: _Config, node: Node, what: str) -> tuple[int, EncoderConfig, EncoderConfig]:
    k = Keys(r, node, "encoders", ("left", "right"), ("counts-per-turn",))
    counts = k("counts-per-turn", r.whole(16, 1 << 24), 4096)
    # The messages say "left encoder node-id", as an operator would.
    left = k("left", lambda n, _: _encoder(r, n, "left encoder"), EncoderConfig(node_id=2))
    right = k("right", lambda n, _: _encoder(r, n, "right encoder"), EncoderConfig(node_id=3))
    k.done()
    return counts, left, right


def _bits(r: _Config, node: Node, what: str, names: tuple[str, ...]) -> dict[str, int]:
    k = Keys(r, node, what, names)
    bits = {name: k(name, r.whole(0, 7), i) for i, name in enumerate(names)}
    k.done()
    seen: dict[int, str] = {}
    for name, bit in bits.items():
        if bit in seen:
            raise r.error(
                k.mark(name),
                f"{what} {name} uses bit {bit}, as {seen[bit]} does: give each its own",
            )
        seen[bit] = name
    return bits


def _inputs(r: _Config, node: Node, what: str) -> DigitalInputs:
    b = _bits(r, node, what, ("estop-closed", "legs-up", "legs-down"))
    return DigitalInputs(
        estop_closed_bit=b["estop-closed"], legs_up_bit=b["legs-up"], legs_down_bit=b["legs-down"]
    )


def _outputs(r: _Config, node: Node, what: str) -> DigitalOutputs:
    b = _bits(r, node, what, ("legs-lower", "legs-raise"))
    return DigitalOutputs(legs_lower_bit=b["legs-lower"], legs_raise_bit=b["legs-raise"])


def _valve_channels(r: _Config, node: Node, what: str) -> tuple[int, int]:
    k = Keys(r, node, what, ("left", "right"))
    channels = k("left", r.whole(1, 2), 1), k("right", r.whole(1, 2), 2)
    k.done()
    if channels[0] == channels[1]:
        raise r.error(k.mark("right"), "the two valves need two analog output channels")
    return channels


def _module(r: _Config, node: Node, what: str) -> tuple[IoModuleConfig, float]:
    optional = (
        "tpdo", "rpdo", "gyro-channel", "valve-channels", "input-volts-per-count",
        "output-volts-per-count", "inputs", "outputs", "comms-loss", "identity",
    )  # fmt: skip
    k = Keys(r, node, what, ("node-id", "heartbeat-timeout"), optional)
    d = IoModuleConfig(node_id=1)
    channels = k("valve-channels", partial(_valve_channels, r), (1, 2))
    module = IoModuleConfig(
        node_id=k("node-id", r.node_id, 1),
        tpdo=k("tpdo", r.whole(1, 4), 1),
        rpdo=k("rpdo", r.whole(1, 4), 1),
        gyro_channel=k("gyro-channel", r.whole(1, 2), 1),
        left_valve_channel=channels[0],
        right_valve_channel=channels[1],
        input_volts_per_count=k("input-volts-per-count", r.volts, d.input_volts_per_count),
        output_volts_per_count=k("output-volts-per-count", r.volts, d.output_volts_per_count),
        inputs=k("inputs", partial(_inputs, r), DigitalInputs()),
        outputs=k("outputs", partial(_outputs, r), DigitalOutputs()),
        comms_loss=k("comms-loss", r.choice(COMMS_LOSS), CommsLossState.PRE_OPERATIONAL),
        identity=k("identity", partial(_identity, r), NodeIdentity()),
    )
    timeout = k("heartbeat-timeout", r.seconds(10.0), 0.3)
    k.done()
    return module, timeout


def _timing(r: _Config, node: Node, what: str) -> TimingConfig:
    keys = ("read-deadline", "sdo-timeout", "node-heartbeat", "node-heartbeat-timeout")
    k = Keys(r, node, what, (), keys)
    d = TimingConfig()
    timing = TimingConfig(
        # The read waits inside the 50 ms period, leaving the controller its share.
        read_deadline_s=k("read-deadline", r.seconds(0.8 * PERIOD_S), d.read_deadline_s),
        sdo_timeout_s=k("sdo-timeout", r.seconds(10.0), d.sdo_timeout_s),
        node_heartbeat_s=k("node-heartbeat", r.seconds(5.0), d.node_heartbeat_s),
        node_heartbeat_timeout_s=k(
            "node-heartbeat-timeout", r.seconds(10.0), d.node_heartbeat_timeout_s
        ),
    )
    k.done()
    return timing


def _read(r: _Config, root: Node) -> CanopenConfig:
    k = Keys(
        r,
        root,
        "the vehicle configuration",
        ("vehicle-config", "bus", "host", "encoders", "io-module"),
        ("timing",),
        prefix="",
    )
    k("vehicle-config", format_version(r, "vehicle-config", FORMAT_VERSION), FORMAT_VERSION)
    bus = k("bus", partial(_bus, r), BusConfig())
    host_id, host_heartbeat_s = k("host", partial(_host, r), (127, 0.1))
    counts, left, right = k(
        "encoders",
        partial(_encoders, r),
        (4096, EncoderConfig(node_id=2), EncoderConfig(node_id=3)),
    )
    module, module_timeout_s = k("io-module", partial(_module, r), (IoModuleConfig(node_id=1), 0.3))
    timing = k("timing", partial(_timing, r), TimingConfig())
    k.done()
    config = CanopenConfig(
        bus=bus,
        host_node_id=host_id,
        counts_per_turn=counts,
        left_encoder=left,
        right_encoder=right,
        io_module=module,
        timing=TimingConfig(
            read_deadline_s=timing.read_deadline_s,
            sdo_timeout_s=timing.sdo_timeout_s,
            node_heartbeat_s=timing.node_heartbeat_s,
            node_heartbeat_timeout_s=timing.node_heartbeat_timeout_s,
            host_heartbeat_s=host_heartbeat_s,
            module_heartbeat_timeout_s=module_timeout_s,
        ),
    )
    _cross_checks(r, k, config)
    return config


def _cross_checks(r: _Config, k: Keys, c: CanopenConfig) -> None:
    ids = {
        "the host": (c.host_node_id, "host"),
        "the I/O module": (c.io_module.node_id, "io-module"),
        "the left encoder": (c.left_encoder.node_id, "encoders"),
        "the right encoder": (c.right_encoder.node_id, "encoders"),
    }
    seen: dict[int, str] = {}
    for who, (node_id, key) in ids.items():
        if node_id in seen:
            raise r.error(
                k.mark(key),
                f"{who} has node id {node_id}, as {seen[node_id]} does: every node needs its own",
            )
        seen[node_id] = who
    t = c.timing
    if t.node_heartbeat_timeout_s < 2 * t.node_heartbeat_s:
        raise r.error(
            k.mark("timing"),
            f"node-heartbeat-timeout ({t.node_heartbeat_timeout_s:g} s) must be at least twice "
            f"the node-heartbeat ({t.node_heartbeat_s:g} s), or one late heartbeat stops "
            "the vehicle",
        )
    if t.module_heartbeat_timeout_s < 2 * t.host_heartbeat_s:
        raise r.error(
            k.mark("io-module"),
            f"io-module heartbeat-timeout ({t.module_heartbeat_timeout_s:g} s) must be at least "
            f"twice the host heartbeat ({t.host_heartbeat_s:g} s)",
        )


def parse_vehicle_config(text: str) -> ConfigResult:
    """A vehicle configuration from YAML text."""
    config, findings = parse_located(text, _Config(), _read)
    # An unknown key is an error too: nothing runs on a file that has one.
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
