"""The vehicle's I/O over CANopen: CiA 406 encoders and a CiA 401 I/O module."""

from vehicle.drivers.canopen.config import CanopenConfig, Device
from vehicle.drivers.canopen.driver import (
    CanopenVehicleIO,
    ConfigureRefused,
    DriverState,
    DriverStateError,
    NodeReport,
    open_bus,
)

__all__ = [
    "CanopenConfig",
    "CanopenVehicleIO",
    "ConfigureRefused",
    "Device",
    "DriverState",
    "DriverStateError",
    "NodeReport",
    "open_bus",
]
