"""The vehicle's I/O for ``vehicle serve`` and ``vehicle probe``: simulated, CANopen, or
the CANopen driver against simulated devices; and the probe's report as lines."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import can
import numpy as np

from vehicle.drivers.canopen import CanopenConfig, CanopenVehicleIO
from vehicle.drivers.canopen.probe import ProbeResult, probe
from vehicle.io import VehicleIO
from vehicle.pose import Pose
from vehicle.sim.canopen_devices import SimulatedCanopenDevices
from vehicle.sim.canopen_vehicle import CanopenSimVehicle
from vehicle.sim.experiments import child_seed
from vehicle.sim.model import PhysicalVehicle
from vehicle.sim.profile import paper_profile

__all__ = ["ServedIO", "open_served_io", "probe_lines", "probe_vehicle"]


@dataclass
class ServedIO:
    """What the runtime drives, and the simulated world's hooks (None on a real vehicle)."""

    io: VehicleIO
    label: str
    advance: Callable[[float], None] | None = None
    periods: Iterator[float] | None = None
    truth: Callable[[], Pose] | None = None
    place: Callable[[float, float, float], None] | None = None
    closers: tuple[Callable[[], None], ...] = ()

    def close(self) -> None:
        for close in self.closers:
            close()


def _physical(seed: int) -> PhysicalVehicle:
    root = np.random.SeedSequence(seed)
    unit = paper_profile().sample_unit(np.random.default_rng(child_seed(root, 0)))
    return PhysicalVehicle(unit, np.random.default_rng(child_seed(root, 1)))


def _log_closer(log: can.Listener | None) -> tuple[Callable[[], None], ...]:
    return () if log is None else (log.stop,)


def open_served_io(
    kind: str, config: CanopenConfig | None, seed: int, log: can.Listener | None
) -> ServedIO:
    """``kind`` 'sim', 'canopen-sim' or 'canopen', configured and active.

    ``ConfigureRefused`` when the CANopen devices refuse their set-up.
    """
    if kind == "sim":
        vehicle = _physical(seed)

        def place(x_m: float, y_m: float, heading_rad: float) -> None:
            vehicle.place(Pose(x_m, y_m, heading_rad), legs_down=False)

        return ServedIO(
            vehicle,
            "the simulated vehicle",
            vehicle.advance,
            vehicle.periods(),
            lambda: vehicle.truth,
            place,
        )
    assert config is not None
    if kind == "canopen-sim":
        try:
            sim = CanopenSimVehicle(config, _physical(seed), can_log=log)
        except BaseException:
            _close_log(log)
            raise

        def place_sim(x_m: float, y_m: float, heading_rad: float) -> None:
            sim.place(Pose(x_m, y_m, heading_rad), legs_down=False)

        return ServedIO(
            sim,
            "the simulated vehicle over CANopen",
            sim.advance,
            sim.periods(),
            lambda: sim.truth,
            place_sim,
            (sim.close, *_log_closer(log)),
        )
    driver = CanopenVehicleIO(config, can_log=log)
    try:
        driver.configure()
    except BaseException:
        _close_log(log)
        raise
    driver.activate()
    return ServedIO(driver, "the vehicle over CANopen", closers=(driver.close, *_log_closer(log)))


def _close_log(log: can.Listener | None) -> None:
    if log is not None:
        log.stop()


def probe_vehicle(
    kind: str, config: CanopenConfig, seed: int, log: can.Listener | None
) -> ProbeResult:
    """The commissioning check on the real bus, or on simulated devices."""
    try:
        if kind == "canopen-sim":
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
