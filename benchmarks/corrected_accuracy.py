"""Do landmark checks and total-station fixes hold every station within ±5 mm? (not a test)

For each plan, ``trackpilot run --controller improved --seed k`` for k = 1..N in
subprocesses (the full mission on the simulated vehicle), in one of two modes:

- ``checks``: the bundled plans with landmark checks, ``plans/checked/*.yaml``
  (made by ``trackpilot plan optimise PLAN --accuracy --within 0.005``);
- ``total-station``: the example plans, ``plans/*.yaml``, with ``--total-station sim``.

For every station: the p95 over the seeds of its error (the run report's
``error_m``: where the vehicle is against where it believes it is, which the robot's
work inherits) and of its placement (the true position against the plan's), the
share of runs it truly stood within the plan's tolerance, and how the verdicts held
(of the stations called ``within``, the share truly within). Prints JSON, one object
per plan. Goals: every station's p95 error at most 5 mm (issue 8); placement p95 at
most 50 mm with checks, 10 mm with the total station, every station within its
tolerance in 95 % of the runs, 95 % of the ``within`` verdicts true (issue 19).

    python benchmarks/corrected_accuracy.py [--mode checks|total-station] [--seeds 100]
        [--jobs 2] [PLAN ...]
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).parents[1]


def _run(plan: Path, seed: int, out: Path, total_station: bool) -> dict:
    command = [sys.executable, "-m", "mission.cli", "run", str(plan), "--seed", str(seed)]
    command += ["--controller", "improved", "--no-record", "--json", "--out", str(out / f"s{seed}")]
    if total_station:
        command += ["--total-station", "sim"]
    done = subprocess.run(command, capture_output=True, text=True, cwd=ROOT, check=False)
    return json.loads(done.stdout)


def _stopped(reports: list[dict]) -> dict[str, list[int]]:
    """The seeds of the runs that did not complete, by how they ended."""
    out: dict[str, list[int]] = {}
    for seed, report in enumerate(reports, start=1):
        if not report.get("completed"):
            out.setdefault(str(report.get("cause")), []).append(seed)
    return out


def corrected(plan: Path, seeds: int, jobs: int, total_station: bool) -> dict:
    with tempfile.TemporaryDirectory() as tmp, cf.ThreadPoolExecutor(jobs) as pool:
        reports = list(
            pool.map(lambda k: _run(plan, k, Path(tmp), total_station), range(1, seeds + 1))
        )
    errors: dict[str, list[float]] = {}
    placement: dict[str, list[float]] = {}
    truly: dict[str, list[bool]] = {}
    verdicts: list[tuple[str, bool]] = []
    for report in reports:
        for st in report["stations"]:
            errors.setdefault(st["id"], []).append(st["error_m"])
            placement.setdefault(st["id"], []).append(st["placement_error_m"])
            truly.setdefault(st["id"], []).append(bool(st["truth_within"]))
            verdicts.append((st["verdict"], bool(st["truth_within"])))
    called = [ok for v, ok in verdicts if v == "within"]
    rows = [
        {
            "id": sid,
            "p95_error_mm": round(float(np.quantile(errors[sid], 0.95)) * 1000, 2),
            "max_error_mm": round(max(errors[sid]) * 1000, 2),
            "p95_placement_mm": round(float(np.quantile(placement[sid], 0.95)) * 1000, 1),
            "within_tolerance_share": round(float(np.mean(truly[sid])), 3),
        }
        for sid in errors
    ]
    worst = max(r["p95_error_mm"] for r in rows)
    return {
        "plan": str(plan.relative_to(ROOT)),
        "mode": "total-station" if total_station else "checks",
        "seeds": seeds,
        "completed_runs": sum(1 for r in reports if r.get("completed")),
        # How the others ended (integrity, collision, ...), with their seeds.
        "stopped": {
            str(r.get("cause")): [
                k + 1 for k, q in enumerate(reports) if q.get("cause") == r.get("cause")
            ]
            for r in reports
            if not r.get("completed")
        },
        "stations": rows,
        "p95_error_mm_max": worst,
        "p95_placement_mm_max": max(r["p95_placement_mm"] for r in rows),
        "within_5_mm": worst <= 5.0,
        "min_within_tolerance_share": min(r["within_tolerance_share"] for r in rows),
        # Of the stations the vehicle called within, the share truly within; and the
        # stations it left unverified that were truly within.
        "called_within_truly_share": round(float(np.mean(called)), 4) if called else None,
        "unverified_truly_within": sum(1 for v, ok in verdicts if v == "unverified" and ok),
        "outside_truly_within": sum(1 for v, ok in verdicts if v == "outside" and ok),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("plans", nargs="*", type=Path)
    parser.add_argument("--mode", choices=("checks", "total-station"), default="checks")
    parser.add_argument("--seeds", type=int, default=100)
    parser.add_argument("--jobs", type=int, default=2)
    args = parser.parse_args()
    total_station = args.mode == "total-station"
    folder = ROOT / "plans" if total_station else ROOT / "plans" / "checked"
    plans = [p.resolve() for p in args.plans] or sorted(folder.glob("*.yaml"))
    for plan in plans:
        print(json.dumps(corrected(plan, args.seeds, args.jobs, total_station)), flush=True)


if __name__ == "__main__":
    main()
