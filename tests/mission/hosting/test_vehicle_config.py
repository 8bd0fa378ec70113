"""The vehicle configuration file, and `vehicle probe` and `vehicle serve --io`."""

from pathlib import Path

import pytest
from typer.testing import CliRunner

from mission.cli import app
from mission.hosting.vehicle_config import load_vehicle_config, parse_vehicle_config
from vehicle.drivers.canopen.config import CountingDirection

ROOT = Path(__file__).parents[3]
SIM = ROOT / "config" / "canopen-sim.yaml"
TEMPLATE = ROOT / "config" / "canopen-vehicle.template.yaml"
runner = CliRunner()
IO_LINE = 23  # io-module:


def test_the_shipped_files_load_clean():
    for path in (SIM, TEMPLATE):
        loaded = load_vehicle_config(path)
        assert loaded.findings == [] and loaded.config is not None
    sim = load_vehicle_config(SIM).config
    assert sim.bus.interface == "virtual"
    assert sim.right_encoder.direction is CountingDirection.CCW


def _with(old: str, new: str) -> str:
    text = SIM.read_text(encoding="utf-8")
    assert old in text
    return text.replace(old, new)


@pytest.mark.parametrize(
    ("old", "new", "line", "says"),
    [
        (
            "interface: virtual",
            "interface: pacn",
            7,
            "bus interface 'pacn' is not one python-can knows",
        ),
        ("node-id: 3", "node-id: 300", 19, "must be a CANopen node id, 1 to 127, got 300"),
        ("direction: ccw", "direction: backwards", 21, "must be one of cw, ccw"),
        ("legs-down: 2", "legs-down: 1", 30, "uses bit 1, as legs-up does"),
        ("read-deadline: 0.02", "read-deadline: 0.2", 35, "must be at most 0.04 s"),
        (
            "\n  heartbeat-timeout: 0.3",
            "\n  heartbeat-timeout: 0.1",
            IO_LINE,
            "at least twice the host heartbeat",
        ),
        ("sdo-timeout: 0.5", "sdo-timeuot: 0.5", 36, "did you mean 'sdo-timeout'"),
    ],
)
def test_a_wrong_value_is_named_at_its_line(old, new, line, says):
    loaded = parse_vehicle_config(_with(old, new))
    assert loaded.config is None
    assert any(f.line == line and says in f.message for f in loaded.findings), loaded.findings


def test_probe_on_the_simulated_devices_reports_ready():
    result = runner.invoke(app, ["vehicle", "probe", "--io", "canopen-sim", "--config", str(SIM)])
    assert result.exit_code == 0, result.output
    for expected in (
        "I/O module (node 1): device type 0x000F0191",
        "consumer heartbeat of the host (1016h): 8323372 (0x7F012C)",
        "left encoder (node 2): device type 0x00010196",
        "e-stop circuit: closed",
        "verdict: ready",
    ):
        assert expected in result.output


def test_probe_and_serve_say_what_is_wrong(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text(_with("node-id: 3", "node-id: 300"), encoding="utf-8")
    result = runner.invoke(app, ["vehicle", "probe", "--io", "canopen-sim", "--config", str(bad)])
    assert result.exit_code == 2 and f"{bad}:19:" in result.output
    result = runner.invoke(app, ["vehicle", "serve", "--io", "canopen-sim"])
    assert result.exit_code == 2 and "needs --config" in result.output
    # The template names a socketcan channel this machine does not have.
    result = runner.invoke(app, ["vehicle", "serve", "--io", "canopen", "--config", str(TEMPLATE)])
    assert result.exit_code == 1 and "cannot open the CAN interface 'socketcan'" in result.output
    result = runner.invoke(app, ["vehicle", "serve"])
    assert result.exit_code == 2 and "--io" in result.output


def test_probe_writes_the_can_log(tmp_path):
    log = tmp_path / "bus.asc"
    result = runner.invoke(
        app,
        ["vehicle", "probe", "--io", "canopen-sim", "--config", str(SIM), "--can-log", str(log)],
    )
    assert result.exit_code == 0, result.output
    text = log.read_text(encoding="utf-8")
    assert " 80 " in text or "80 " in text  # SYNC frames
    assert "701" in text  # the module's heartbeat
