"""How long a command takes to start, in CPU seconds (not a test).

Prints JSON: the median CPU time (user + system, of the process and its children) of
``trackpilot --help`` and of ``trackpilot validate`` of a bundled plan, over N runs each,
with and without Python's bytecode cache (``PYTHONDONTWRITEBYTECODE``, which some
machines set, makes every start compile the project's modules again), and which heavy
libraries importing the command line loads (none, by design).

    python benchmarks/startup.py [--repeat 5] [--plan plans/checked/office-floor.yaml]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("ezdxf", "scipy", "geocompy", "rerun", "numpy", "shapely", "can", "canopen", "rich")


def cpu_seconds(args: list[str], env: dict[str, str]) -> float:
    """The CPU time one run of ``args`` took (children's rusage, before and after)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    subprocess.run(args, env=env, cwd=ROOT, stdout=subprocess.DEVNULL, check=False)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--plan", default="plans/checked/office-floor.yaml")
    args = parser.parse_args()
    command = [sys.executable, "-m", "mission.cli"]
    cases = {"help": [*command, "--help"], "validate": [*command, "validate", args.plan]}
    figures: dict[str, object] = {"repeat": args.repeat, "plan": args.plan}
    for cache in (True, False):
        env = dict(os.environ)
        env.pop("PYTHONDONTWRITEBYTECODE", None)
        if not cache:
            env["PYTHONDONTWRITEBYTECODE"] = "1"
        for name, argv in cases.items():
            cpu_seconds(argv, env)  # once to warm the disk (and write the cache)
            times = [cpu_seconds(argv, env) for _ in range(args.repeat)]
            key = f"{name}_cpu_s" + ("" if cache else "_no_bytecode_cache")
            figures[key] = round(statistics.median(times), 3)
    probe = f"import sys, mission.cli; print([m for m in {HEAVY!r} if m in sys.modules])"
    loaded = subprocess.run(
        [sys.executable, "-c", probe], cwd=ROOT, capture_output=True, text=True, check=True
    ).stdout.strip()
    figures["heavy_modules_loaded_by_the_command_line"] = loaded
    figures["goals"] = {"help_cpu_s": 0.3, "validate_cpu_s": 0.8}
    print(json.dumps(figures, indent=1))


if __name__ == "__main__":
    main()
