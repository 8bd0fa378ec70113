"""Does the prediction agree with simulated runs? (not a test; minutes per plan)

For each plan: ``trackpilot predict`` over seeds 1..N (the units of those runs), and
``trackpilot run --seed k`` for k = 1..N in subprocesses (the full mission: executor,
runtime, scalar controller core and physical vehicle). For every station the p95
of its error (the true position against the estimated one, the run report's
``error_m``), predicted and measured, and their ratio. Prints JSON. Goal (issue 8):
every ratio within 0.8-1.2.

    python benchmarks/predict_agreement.py [--seeds 100] [--jobs 2] [PLAN ...]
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

from mission.plan import check_plan, compile_plan, load_plan
from mission.plan.compile import WorkStep
from mission.predict import predict_plan

ROOT = Path(__file__).parents[1]


def _run(plan: Path, seed: int, out: Path) -> dict:
    command = [sys.executable, "-m", "mission.cli", "run", str(plan), "--seed", str(seed)]
    command += ["--no-record", "--json", "--out", str(out / f"s{seed}")]
    done = subprocess.run(command, capture_output=True, text=True, cwd=ROOT, check=False)
    return json.loads(done.stdout)


def agreement(path: Path, seeds: int, jobs: int) -> dict:
    plan = load_plan(path).plan
    assert plan is not None
    checked = check_plan(plan)
    prediction = predict_plan(plan, checked, runs=seeds, seed=1)
    nominal = {
        s.station.id: s.pose_after
        for s in compile_plan(plan, checked.items)
        if isinstance(s, WorkStep)
    }
    with tempfile.TemporaryDirectory() as tmp, cf.ThreadPoolExecutor(jobs) as pool:
        reports = list(pool.map(lambda k: _run(path, k, Path(tmp)), range(1, seeds + 1)))
    measured: dict[str, list[float]] = {sid: [] for sid in nominal}
    for report in reports:
        for st in report["stations"]:
            measured[st["id"]].append(st["error_m"])
    rows = []
    for s in prediction.stations:
        m95 = float(np.quantile(measured[s.id], 0.95))
        rows.append(
            {
                "id": s.id,
                "predicted_p95_mm": round(s.p95_error_m * 1000, 1),
                "measured_p95_mm": round(m95 * 1000, 1),
                "ratio": round(s.p95_error_m / m95, 3),
            }
        )
    ratios = [r["ratio"] for r in rows]
    return {
        "plan": str(path.relative_to(ROOT)),
        "seeds": seeds,
        "completed_runs": sum(1 for r in reports if r.get("completed")),
        "stations": rows,
        "ratio_min": min(ratios),
        "ratio_max": max(ratios),
        "within_20_percent": all(0.8 <= r <= 1.2 for r in ratios),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("plans", nargs="*", type=Path)
    parser.add_argument("--seeds", type=int, default=100)
    parser.add_argument("--jobs", type=int, default=2)
    args = parser.parse_args()
    plans = [p.resolve() for p in args.plans] or sorted((ROOT / "plans").glob("*.yaml"))
    print(json.dumps([agreement(p, args.seeds, args.jobs) for p in plans], indent=1))


if __name__ == "__main__":
    main()
