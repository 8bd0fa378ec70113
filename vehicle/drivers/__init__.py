"""Drivers for the real vehicle's I/O behind ``VehicleIO``, each with a lifecycle:
configure -> activate -> read/write each tick -> deactivate; error -> reset.

CANopen is the first (:mod:`vehicle.drivers.canopen`).
"""
