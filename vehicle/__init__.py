"""trackpilot's vehicle side: the controller core of the VTT track vehicle, its I/O, the simulator.

This package never imports ``mission``, typer, yaml or rerun: it is the software that
would run on the vehicle's own computer.
"""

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
