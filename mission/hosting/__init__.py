"""Hosting the controller core on a vehicle: the vehicle file (``vehicle_config``) and
the assembly of its CANopen I/O, real or simulated (``hardware``)."""
