"""Simulated vehicles behind ``VehicleIO``, and the closed loop that drives them."""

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
