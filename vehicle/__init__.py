"""trackpilot's vehicle side: the controller core of the VTT track vehicle, its I/O, the simulator.

This package never imports ``mission``, typer, yaml or rerun: it is the software that
would run on the vehicle's own computer.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from vehicle.commands import (
        Command,
        EStop,
        LegsDown,
        LegsUp,
        Line,
        Reset,
        SetPose,
        Stop,
        Turn,
    )
    from vehicle.controller import Controller
    from vehicle.io import Outputs, Readings, VehicleIO
    from vehicle.legs import LegPosition
    from vehicle.params import ControllerParams
    from vehicle.pose import Pose
    from vehicle.status import CommandRefused, Event, EventKind, Fault, State, Status, StepResult

# Each public name and the module it lives in: loaded when first asked for, so that
# importing one small module of the package (vehicle.errors, say) costs nothing else.
_WHERE = {
    **dict.fromkeys(
        ("Command", "EStop", "LegsDown", "LegsUp", "Line", "Reset", "SetPose", "Stop", "Turn"),
        "vehicle.commands",
    ),
    "Controller": "vehicle.controller",
    **dict.fromkeys(("Outputs", "Readings", "VehicleIO"), "vehicle.io"),
    "LegPosition": "vehicle.legs",
    "ControllerParams": "vehicle.params",
    "Pose": "vehicle.pose",
    **dict.fromkeys(
        ("CommandRefused", "Event", "EventKind", "Fault", "State", "Status", "StepResult"),
        "vehicle.status",
    ),
}


def __getattr__(name: str) -> Any:
    if name not in _WHERE:
        raise AttributeError(f"module 'vehicle' has no attribute {name!r}")
    value = getattr(importlib.import_module(_WHERE[name]), name)
    globals()[name] = value
    return value


__all__ = [
    "Command",
    "CommandRefused",
    "Controller",
    "ControllerParams",
    "EStop",
    "Event",
    "EventKind",
    "Fault",
    "LegPosition",
    "LegsDown",
    "LegsUp",
    "Line",
    "Outputs",
    "Pose",
    "Readings",
    "Reset",
    "SetPose",
    "State",
    "Status",
    "StepResult",
    "Stop",
    "Turn",
    "VehicleIO",
]
