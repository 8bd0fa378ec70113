"""Instruments that measure the vehicle: the robotic total station over GeoCOM
(``total_station``), its set-up file (``setup``), the feed of its fixes into the vehicle
link (``feed``), and a served simulator's truth for the simulated instrument
(``simulated``). A new instrument driver goes here."""
