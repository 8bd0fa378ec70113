"""The commissioning check: configure, activate, read every signal a few ticks, deactivate.

``vehicle probe`` prints what this finds. Nothing moves: only safe outputs are
written, and the driver is left unconfigured with the bus closed.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from vehicle.drivers.canopen.driver import (
    CanopenVehicleIO,
    ConfigureRefused,
    DriverState,
    NodeReport,
)
from vehicle.io import Outputs, Readings

__all__ = ["ProbeResult", "probe"]

PERIOD_S = 0.05


@dataclass
class ProbeResult:
    """What the probe found; ``problems`` empty means ready."""

    reports: list[NodeReport] = field(default_factory=list)
    readings: Readings | None = None
    outputs: Outputs | None = None  # what was written (safe)
    ticks: int = 0
    late_frames: int = 0
    problems: list[str] = field(default_factory=list)

    @property
    def ready(self) -> bool:
        return not self.problems


def probe(
    driver: CanopenVehicleIO, pace: Callable[[float], None], *, ticks: int = 10
) -> ProbeResult:
    """Run the check on an unconfigured driver; ``pace(dt_s)`` lets a period pass
    (sleep on a real bus, the devices' clock in simulation)."""
    result = ProbeResult()
    try:
        result.reports = driver.configure()
    except ConfigureRefused as exc:
        result.reports = driver.reports
        result.problems = exc.problems
        return result
    try:
        driver.activate()
        readings: Readings | None = None
        for _ in range(ticks):
            readings = driver.read()
            driver.write(Outputs.safe())
            pace(PERIOD_S)
            result.ticks += 1
            if driver.state is DriverState.ERROR:
                break
        result.readings = readings
        result.outputs = Outputs.safe()
        result.late_frames = driver.late_frames
        if driver.state is DriverState.ERROR:
            result.problems.append(f"the driver went into error: {driver.error}")
        elif readings is not None:
            if readings.left_counts is None or readings.right_counts is None:
                missing = [
                    side
                    for side, c in (
                        ("left", readings.left_counts),
                        ("right", readings.right_counts),
                    )
                    if c is None
                ]
                result.problems.append(
                    f"no position from the {' and '.join(missing)} encoder within the read "
                    "deadline: check its TPDO and the deadline"
                )
            if not readings.estop_closed:
                result.problems.append(
                    "the emergency circuit reads open (or the I/O module's TPDO did not come): "
                    "close it, or check the input bit"
                )
            if readings.legs_up and readings.legs_down:
                result.problems.append("both leg end switches read made: check their bits")
    finally:
        driver.close()
    return result
