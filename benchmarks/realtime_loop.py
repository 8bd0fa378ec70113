"""Timing of the real-time control loop (not a test): period error, overruns and drift.

Runs the controller core with the simulated vehicle in real time behind the TCP
server, with a client connected (heartbeats, status) that drives moves back and forth
and writes a run log, for ``--seconds``. The navigator's tick times are recorded from
the runtime's clock; prints JSON: period error p50/p99/max (ms), overruns, and the
drift of the tick schedule (the last tick's time against ticks x 50 ms).

    python benchmarks/realtime_loop.py [--seconds 300]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from mission.files.rundir import RunDir
from vehicle import Controller
from vehicle.runtime import MonotonicClock, Runtime
from vehicle.server import ServerConfig, VehicleServer
from vehicle.sim.model import PhysicalVehicle
from vehicle.sim.profile import paper_profile

CLIENT = """
import sys, threading, time
from pathlib import Path
from mission.files.rundir import RunDir
from mission.links.tcp import TcpLink
from vehicle import Line
port, out, seconds = int(sys.argv[1]), Path(sys.argv[2]), float(sys.argv[3])
link = TcpLink.connect("127.0.0.1", port)
log = RunDir(out)
end = time.monotonic() + seconds
k = 0
while time.monotonic() < end:
    outcome = link.execute(Line(0.5 if k % 2 == 0 else -0.5))
    log.log({"k": k, "outcome": outcome.kind})
    k += 1
    if outcome.kind != "done":
        break
link.close()
"""


def _outcomes(log: RunDir) -> dict[str, int]:
    counts: dict[str, int] = {}
    if log.log_path.exists():
        for line in log.log_path.read_text(encoding="utf-8").splitlines():
            kind = json.loads(line)["outcome"]
            counts[kind] = counts.get(kind, 0) + 1
    return counts


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=300.0)
    args = parser.parse_args()
    # The loop measures its own periods here, as with hardware: no simulated jitter.
    profile = dataclasses.replace(paper_profile(), period_jitter_s=0.0)
    vehicle = PhysicalVehicle(profile, np.random.default_rng(1), slack_engagement=(1, 1))
    clock = MonotonicClock(1.0)
    runtime = Runtime(Controller(), vehicle, clock=clock, advance=vehicle.advance)
    ticks: list[float] = []
    runtime.step_hook = lambda: ticks.append(time.monotonic())
    server = VehicleServer(runtime, ServerConfig(port=0))
    runtime.start()
    server.start()
    time.sleep(0.5)
    # The client runs in its own process, as the executor does on site: it connects,
    # sends heartbeats, drives lines back and forth and writes a run log.
    log_dir = Path(tempfile.mkdtemp(prefix="rt-bench-"))
    client = subprocess.Popen(
        [sys.executable, "-c", CLIENT, str(server.port), str(log_dir), str(args.seconds)]
    )
    client.wait(timeout=args.seconds + 60)
    log = RunDir(log_dir)
    server.close()
    runtime.stop()
    t = np.array(ticks)
    periods_ms = np.diff(t) * 1000.0
    error_ms = np.abs(periods_ms - 50.0)
    expected = (len(t) - 1 + runtime.overruns) * 0.05
    drift_ms = ((t[-1] - t[0]) - expected) * 1000.0
    print(
        json.dumps(
            {
                "seconds": args.seconds,
                "ticks": len(t),
                "overruns": runtime.overruns,
                "period_error_ms_p50": round(float(np.percentile(error_ms, 50)), 3),
                "period_error_ms_p99": round(float(np.percentile(error_ms, 99)), 3),
                "period_error_ms_max": round(float(error_ms.max()), 3),
                "drift_ms": round(float(drift_ms), 3),
                "drift_ms_per_10_min": round(float(drift_ms) * 600.0 / args.seconds, 3),
                "moves": _outcomes(log),
                "targets": {"p99_ms": 1.0, "drift_ms_per_10_min": 1.0},
                "finite": bool(math.isfinite(drift_ms)),
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
