"""The hardware boundary: what the controller core reads and writes each period.

``VehicleIO`` has the signals of the paper's I/O boards: the raw counts of the two
12-bit absolute encoders, the gyro's voltage, the emergency circuit and the leg end
switches in; the two valve voltages and the two leg outputs out. The simulated
vehicle implements it, and so will a driver for the real boards.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

from vehicle.fusion import Measurement

__all__ = ["VALVE_LIMIT_VOLTS", "Outputs", "Readings", "ResettableIO", "VehicleIO"]

VALVE_LIMIT_VOLTS = 5.0  # the valve input is limited to ±5 V (paper, Fig. 1)


@dataclass(frozen=True, slots=True)
class Readings:
    """One period's inputs, as raw as the boards give them."""

    left_counts: int | None  # 0..4095, or None when the read failed
    right_counts: int | None
    gyro_volts: float  # ±2.5 V for ±50 °/s
    estop_closed: bool  # True while the emergency circuit is closed (safe to move)
    legs_up: bool  # end switch: legs fully up
    legs_down: bool  # end switch: legs fully down (on the floor)
    # External position measurements that arrived this period (a total station's
    # fixes, each with its age); the paper reserved the interface for them.
    fixes: tuple[Measurement, ...] = ()


@dataclass(frozen=True, slots=True)
class Outputs:
    """One period's outputs."""

    left_volts: float  # valve input, ±5 V
    right_volts: float
    legs_lower: bool
    legs_raise: bool

    def limited(self, max_volts: float = VALVE_LIMIT_VOLTS) -> Outputs:
        """What the valve drivers put out: each voltage within ±``max_volts``, a value
        that is not a number as 0 V (the safe output), never both leg outputs at once."""
        in_range = -max_volts <= self.left_volts <= max_volts and (
            -max_volts <= self.right_volts <= max_volts
        )
        if in_range and not (self.legs_lower and self.legs_raise):
            return self  # what the controller writes every period: no new object

        def clip(v: float) -> float:
            return max(-max_volts, min(max_volts, v)) if math.isfinite(v) else 0.0

        both = self.legs_lower and self.legs_raise
        return Outputs(
            left_volts=clip(self.left_volts),
            right_volts=clip(self.right_volts),
            legs_lower=self.legs_lower and not both,
            legs_raise=self.legs_raise and not both,
        )

    @staticmethod
    def safe() -> Outputs:
        """Everything off: valves at 0 V, no leg output."""
        return Outputs(left_volts=0.0, right_volts=0.0, legs_lower=False, legs_raise=False)


@runtime_checkable
class VehicleIO(Protocol):
    """The vehicle's I/O, read and written once per control period."""

    def read(self) -> Readings:
        """Sample every input."""
        ...

    def write(self, outputs: Outputs) -> None:
        """Set every output; it holds until the next write."""
        ...

    def read_estop(self) -> bool:
        """The emergency circuit alone (True: closed, safe), for the emergency task.

        The paper wished this were an interrupt; a separate, cheap read lets the
        emergency task poll it without touching the navigator's sensor reads.
        """
        ...


@runtime_checkable
class ResettableIO(Protocol):
    """A driver with an error state of its own, which only an explicit reset leaves
    (the operator's reset of the vehicle resets the driver first)."""

    @property
    def in_error(self) -> bool: ...

    def reset(self) -> str | None:
        """Leave the error state; the reason when it cannot (yet)."""
        ...
