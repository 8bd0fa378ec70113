"""``python -m mission.cli``: the ``trackpilot`` command."""

from mission.cli import main

main()
