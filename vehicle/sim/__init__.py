"""Simulated vehicles behind ``VehicleIO``, and the closed loop that drives them."""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from vehicle.pose import Pose
    from vehicle.sim.ideal import IdealVehicle, ideal_params
    from vehicle.sim.loop import LoopResult, SimulatedVehicle, run_commands

__all__ = [
    "IdealVehicle",
    "LoopResult",
    "Pose",
    "SimulatedVehicle",
    "ideal_params",
    "run_commands",
]

# Loaded when first asked for: a module of the package (the profile, say) must not pull
# in the whole simulator.
_WHERE = {
    "Pose": "vehicle.pose",
    "IdealVehicle": "vehicle.sim.ideal",
    "ideal_params": "vehicle.sim.ideal",
    **dict.fromkeys(("LoopResult", "SimulatedVehicle", "run_commands"), "vehicle.sim.loop"),
}


def __getattr__(name: str) -> Any:
    if name not in _WHERE:
        raise AttributeError(f"module 'vehicle.sim' has no attribute {name!r}")
    value = getattr(importlib.import_module(_WHERE[name]), name)
    globals()[name] = value
    return value
