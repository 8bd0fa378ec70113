"""What ``vehicle serve`` can drive, light to import (the command line lists them)."""

from __future__ import annotations

from enum import Enum

__all__ = ["IoKind"]


class IoKind(Enum):
    """What ``vehicle serve`` drives."""

    SIM = "sim"  # the simulated vehicle in this process
    CANOPEN = "canopen"  # the real vehicle's CANopen bus
    CANOPEN_SIM = "canopen-sim"  # the CANopen driver against simulated devices
