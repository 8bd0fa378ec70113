"""Does the prediction agree with simulated runs? (not a test; minutes per plan)

For each plan: ``trackpilot predict`` over seeds 1..N (the units of those runs), and
``trackpilot run --seed k`` for k = 1..N in subprocesses (the full mission: executor,
runtime, scalar controller core and physical vehicle), with the same controller:

- ``--controller paper``: the vectorised batch (``mission.analysis.predict.predict_plan``)
  against runs of the paper's controller, the example plans (no checks);
- ``--controller improved``: the missions themselves (``mission.analysis.predict_missions``,
  one whole mission per unit) against runs of the improved controller, the example
  plans or with ``--checked`` the bundled checked plans.

Runs of the paper's controller can stop before a station (the integrity watch:
that controller cannot check), while the batch drives every unit on; a station is
compared where at least 20 runs reached it, over those runs' units in both. For every station the
p95 of its error (the true position against the estimated
one, the run report's ``error_m``) and of its placement (the true position against
the plan's), predicted and measured, and their ratios. The runs' reports give
both to 0.1 mm; the improved prediction's units are rounded the same way before
their p95 is taken, so that the comparison is of the same numbers. Prints JSON.
Goal (issues 8 and 19): every ratio within 0.8-1.2.

    python benchmarks/predict_agreement.py [--controller paper|improved] [--checked]
        [--seeds 100] [--jobs 2] [PLAN ...]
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

from mission.analysis.predict import Prediction, predict_plan
from mission.analysis.predict_missions import predict_missions
from mission.plan import check_plan, load_plan

ROOT = Path(__file__).parents[1]
# A station is compared where at least this many runs reached it (a p95 of fewer
# is its largest value, or next to it).
MIN_REACHED = 20


def _run(plan: Path, seed: int, out: Path, controller: str) -> dict:
    command = [sys.executable, "-m", "mission.cli", "run", str(plan), "--seed", str(seed)]
    command += ["--controller", controller, "--no-record", "--json", "--out", str(out / f"s{seed}")]
    done = subprocess.run(command, capture_output=True, text=True, cwd=ROOT, check=False)
    return json.loads(done.stdout)


def _p95(values: list[float] | np.ndarray) -> float:
    return float(np.quantile(values, 0.95)) if len(values) else float("nan")


def _ratio(a: float, b: float) -> float:
    return round(a / b, 3) if b > 0 else (1.0 if a == b else float("inf"))


def agreement(path: Path, seeds: int, jobs: int, controller: str) -> dict:
    plan = load_plan(path).plan
    assert plan is not None
    checked = check_plan(plan)
    prediction: Prediction
    if controller == "paper":
        prediction = predict_plan(plan, checked, runs=seeds, seed=1)
    else:
        prediction = predict_missions(plan, checked, runs=seeds, seed=1, jobs=jobs)
    with tempfile.TemporaryDirectory() as tmp, cf.ThreadPoolExecutor(jobs) as pool:
        reports = list(
            pool.map(lambda k: _run(path, k, Path(tmp), controller), range(1, seeds + 1))
        )
    errors: dict[str, list[float]] = {s.id: [] for s in prediction.stations}
    placements: dict[str, list[float]] = {s.id: [] for s in prediction.stations}
    reached_by: dict[str, list[int]] = {s.id: [] for s in prediction.stations}
    for k, report in enumerate(reports):
        for st in report["stations"]:
            if st.get("error_m") is not None:
                errors[st["id"]].append(st["error_m"])
                placements[st["id"]].append(st["placement_error_m"])
                reached_by[st["id"]].append(k)
    rows: list[dict] = []
    for s in prediction.stations:
        reached = len(errors[s.id])
        if reached < MIN_REACHED:
            # The runs stopped before it (the paper's controller cannot check when its
            # uncertainty outgrows the room; the batch drives on): nothing to compare.
            rows.append({"id": s.id, "runs_reached": reached})
            continue
        # The same units: those whose runs got there (a run that stopped before it
        # was the worse units', which the batch drove on).
        units = reached_by[s.id] if controller == "paper" else list(range(len(s.errors_m)))
        radial = np.hypot(*s.errors_m[units].T)
        assert s.placements_m is not None
        placed = s.placements_m[units]
        if controller == "improved":
            # The runs' reports give 0.1 mm: the same numbers, rounded the same way.
            radial, placed = np.round(radial, 4), np.round(placed, 4)
        predicted, predicted_place = _p95(radial), _p95(placed)
        m_error, m_place = _p95(errors[s.id]), _p95(placements[s.id])
        rows.append(
            {
                "id": s.id,
                "runs_reached": reached,
                "predicted_p95_mm": round(predicted * 1000, 2),
                "measured_p95_mm": round(m_error * 1000, 2),
                "ratio": _ratio(predicted, m_error),
                "predicted_placement_p95_mm": round(predicted_place * 1000, 1),
                "measured_placement_p95_mm": round(m_place * 1000, 1),
                "placement_ratio": _ratio(predicted_place, m_place),
            }
        )
    compared = [r for r in rows if "ratio" in r]
    ratios = [r["ratio"] for r in compared] + [r["placement_ratio"] for r in compared]
    return {
        "plan": str(path.relative_to(ROOT)),
        "controller": controller,
        "seeds": seeds,
        "completed_runs": sum(1 for r in reports if r.get("completed")),
        "predicted_outcomes": prediction.outcomes or {"completed": seeds},
        "prediction_s": round(prediction.seconds, 1),
        "stations": rows,
        "stations_compared": len(compared),
        "ratio_min": min(ratios, default=None),
        "ratio_max": max(ratios, default=None),
        "within_20_percent": bool(ratios) and all(0.8 <= r <= 1.2 for r in ratios),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("plans", nargs="*", type=Path)
    parser.add_argument("--controller", choices=("paper", "improved"), default="paper")
    parser.add_argument("--checked", action="store_true", help="plans/checked/*.yaml")
    parser.add_argument("--seeds", type=int, default=100)
    parser.add_argument("--jobs", type=int, default=2)
    args = parser.parse_args()
    if args.checked and args.controller == "paper":
        parser.error("the paper's controller cannot run checked plans")
    folder = ROOT / "plans" / "checked" if args.checked else ROOT / "plans"
    plans = [p.resolve() for p in args.plans] or sorted(folder.glob("*.yaml"))
    for plan in plans:
        print(json.dumps(agreement(plan, args.seeds, args.jobs, args.controller)), flush=True)


if __name__ == "__main__":
    main()
