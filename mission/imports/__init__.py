"""Site data from outside: a building's drawing (DXF, through ezdxf) and the surveyor's
points, made into a site file for ``plan route`` (``drawing``). A new import format
goes here."""
