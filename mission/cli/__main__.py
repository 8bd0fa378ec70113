"""``python -m mission.cli``: the ``trackpilot`` command."""

from mission.cli import main

# Guarded: `predict` starts worker processes, which import this module again.
if __name__ == "__main__":
    main()
