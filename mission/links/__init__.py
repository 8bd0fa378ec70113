"""Links to the vehicle: the ``VehicleLink`` protocol, how a command is followed to its
end and the in-process simulated vehicle (``vehicle_link``), TCP to ``trackpilot vehicle
serve`` (``tcp``), and the handshake every client of the project's protocols shares
(``handshake``). A new transport to the vehicle goes here."""
