"""Carrying a mission out: the executor's state machine (``executor``), the results it
reports (``results``), a station's work and the stow interlock (``work``), the approach,
the integrity watch, landmark checks, moves, opening a vehicle for a run (``vehicles``)
and a run wired with its observers (``session``)."""
