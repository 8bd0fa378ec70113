"""The vehicle's I/O for ``vehicle serve`` and ``vehicle probe``: simulated, CANopen, or
the CANopen driver against simulated devices; and the probe's report as lines."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import can

from mission.hosting.io_kind import IoKind
from vehicle.drivers.canopen import CanopenConfig, CanopenVehicleIO
from vehicle.drivers.canopen.probe import ProbeResult, probe
from vehicle.io import VehicleIO
from vehicle.server import SimulatedWorld
from vehicle.sim.canopen_devices import SimulatedCanopenDevices
from vehicle.sim.canopen_vehicle import CanopenSimVehicle
from vehicle.sim.experiments import seeded_unit
from vehicle.sim.model import PhysicalVehicle

__all__ = ["IoKind", "ServedIO", "open_served_io", "probe_lines", "probe_vehicle"]


@dataclass
class ServedIO:
    """What the runtime drives, and the simulated world's hooks (None on a real vehicle)."""

    io: VehicleIO
    label: str
    advance: Callable[[float], None] | None = None
    periods: Iterator[float] | None = None
    simulated: SimulatedWorld | None = None
    closers: tuple[Callable[[], None], ...] = ()

    def close(self) -> None:
        for close in self.closers:
            close()


def _physical(seed: int) -> PhysicalVehicle:
    """The simulated vehicle of ``seed``, as ``trackpilot run --seed`` simulates it."""
    return PhysicalVehicle(*seeded_unit(seed))


def _log_closer(log: can.Listener | None) -> tuple[Callable[[], None], ...]:
    return () if log is None else (log.stop,)


def open_served_io(
    kind: IoKind, config: CanopenConfig | None, seed: int, log: can.Listener | None
) -> ServedIO:
    """The I/O of ``kind``, configured and active (``config`` for the CANopen kinds).

    ``ConfigureRefused`` when the CANopen devices refuse their set-up; the CAN log is
    closed then.
    """
    try:
        if kind is IoKind.SIM:
            v = _physical(seed)
            label = "the simulated vehicle"
            return ServedIO(v, label, v.advance, v.periods(), v)
        assert config is not None
        if kind is IoKind.CANOPEN_SIM:
            sim = CanopenSimVehicle(config, _physical(seed), can_log=log)
            return ServedIO(
                sim, "the simulated vehicle over CANopen", sim.advance, sim.periods(),
                sim, (sim.close, *_log_closer(log)),
            )  # fmt: skip
        driver = CanopenVehicleIO(config, can_log=log)
        driver.configure()
        driver.activate()
        return ServedIO(
            driver, "the vehicle over CANopen", closers=(driver.close, *_log_closer(log))
        )
    except BaseException:
        _close_log(log)
        raise


def _close_log(log: can.Listener | None) -> None:
    if log is not None:
        log.stop()


def probe_vehicle(
    kind: IoKind, config: CanopenConfig, seed: int, log: can.Listener | None
) -> ProbeResult:
    """The commissioning check on the real bus, or on simulated devices."""
    try:
        if kind is IoKind.CANOPEN_SIM:
            devices = SimulatedCanopenDevices(config, _physical(seed))
            try:
                driver = CanopenVehicleIO(config, clock=devices.now, can_log=log)
                return probe(driver, devices.advance)
            finally:
                devices.close()
        return probe(CanopenVehicleIO(config, can_log=log), time.sleep)
    finally:
        _close_log(log)


def probe_lines(config: CanopenConfig, result: ProbeResult) -> list[str]:
    """The probe's report, as ``vehicle probe`` prints it."""
    bus = config.bus
    lines = [f"CANopen bus: {bus.interface} channel {bus.channel!r} at {bus.bitrate} bit/s"]
    found = {r.device for r in result.reports}
    for report in result.reports:
        head = f"{report.device.value} (node {report.node_id})"
        if report.device_type is None:
            lines.append(f"  {head}: not found")
        else:
            ident = ", ".join(
                f"{label} 0x{v:08X}" if label in ("vendor", "product") else f"{label} {v}"
                for label, v in zip(
                    ("vendor", "product", "revision", "serial"), report.identity, strict=False
                )
            )
            lines.append(f"  {head}: device type 0x{report.device_type:08X}, {ident}")
        for label, value in report.settings.items():
            lines.append(f"      {label}: {value}")
        for problem in report.problems:
            lines.append(f"      PROBLEM: {problem}")
    for device, node_id in config.node_ids().items():
        if device not in found:
            lines.append(f"  {device.value} (node {node_id}): not reached")
    r = result.readings
    if r is not None:
        m = config.io_module
        lines.append(f"one reading (after {result.ticks} SYNCs, {result.late_frames} late frames):")
        lines.append(f"  left encoder:   {_counts(r.left_counts)}")
        lines.append(f"  right encoder:  {_counts(r.right_counts)}")
        gyro_counts = round(r.gyro_volts / m.input_volts_per_count)
        lines.append(f"  gyro:           {gyro_counts} counts = {r.gyro_volts:+.4f} V")
        lines.append(f"  e-stop circuit: {'closed' if r.estop_closed else 'OPEN'}")
        legs = "up" if r.legs_up else "down" if r.legs_down else "between"
        lines.append(
            f"  leg switches:   {legs} (up {'made' if r.legs_up else 'open'}, "
            f"down {'made' if r.legs_down else 'open'})"
        )
        lines.append(
            "  outputs:        valves 0 V, legs off (the probe writes only the safe state)"
        )
    if result.ready:
        lines.append("verdict: ready: every node found, set up as configured and read")
    else:
        lines.append("verdict: NOT ready:")
        lines.extend(f"  - {p}" for p in result.problems)
    return lines


def _counts(counts: int | None) -> str:
    return "NO READING" if counts is None else f"{counts} counts"
