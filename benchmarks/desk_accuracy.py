"""Is validate's desk estimate honest? (not a test; about a minute)

For every bundled plan (``plans/``, ``plans/checked/``, ``tests/plans/small-room.yaml``)
and the plans the README and docs/planning.md make from ``plans/drafts/``: the
desk estimate's 95 % radius at each station (what ``trackpilot validate`` warns
from, no simulation), against ``trackpilot predict --runs N``'s p95 and share
within the tolerance. A station the prediction says misses (under 95 % within)
that the desk estimate calls fine is a failure; the script prints each plan's
ratios desk / predicted p95, the time of the desk estimate, and exits 1 on a
failure.

    python benchmarks/desk_accuracy.py [--runs 1000]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from mission.analysis.predict import predict_plan
from mission.plan import check_plan, load_plan
from mission.plan.accuracy import desk_accuracy

ROOT = Path(__file__).parents[1]
DRAFTS = [
    ("plan", "optimise", "colliding-warehouse.yaml"),
    ("plan", "optimise", "colliding-office.yaml"),
    ("plan", "optimise", "zigzag-hall.yaml"),
    ("plan", "optimise", "zigzag-hall.yaml", "--fewer-turns"),
    ("plan", "route", "parking-deck-stations.yaml", "--order", "best"),
]


def _made_from_drafts(out: Path) -> list[Path]:
    made = []
    for k, (group, verb, name, *extra) in enumerate(DRAFTS):
        target = out / f"{k}-{name}"
        command = [sys.executable, "-m", "mission.cli", group, verb]
        command += [str(ROOT / "plans" / "drafts" / name), *extra, "-o", str(target)]
        subprocess.run(command, capture_output=True, cwd=ROOT, check=True)
        made.append(target)
    return made


def compare(path: Path, runs: int) -> dict[str, object]:
    plan = load_plan(path).plan
    assert plan is not None, path
    checked = check_plan(plan)
    began = time.perf_counter()
    desk = desk_accuracy(plan, checked.items)
    desk_s = time.perf_counter() - began
    prediction = predict_plan(plan, checked, runs=runs, seed=1)
    rows, failures = [], []
    for s in prediction.stations:
        radius = desk[s.id].radius95_m
        if s.p_within_tolerance < 0.95 and radius <= plan.tolerance_m:
            failures.append(s.id)
        rows.append(
            {
                "id": s.id,
                "desk_mm": round(radius * 1000),
                "predicted_p95_mm": round(s.p95_error_m * 1000),
                "ratio": round(radius / s.p95_error_m, 2) if s.p95_error_m > 0 else None,
                "p_within": round(s.p_within_tolerance, 3),
            }
        )
    return {
        "plan": str(path.relative_to(ROOT)) if path.is_relative_to(ROOT) else path.name,
        "tolerance_mm": round(plan.tolerance_m * 1000),
        "desk_s": round(desk_s, 4),
        "failures": failures,
        "stations": rows,
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=1000)
    args = parser.parse_args()
    bundled = sorted((ROOT / "plans").glob("*.yaml")) + sorted(
        (ROOT / "plans" / "checked").glob("*.yaml")
    )
    bundled.append(ROOT / "tests" / "plans" / "small-room.yaml")
    failed = False
    with tempfile.TemporaryDirectory() as tmp:
        for path in bundled + _made_from_drafts(Path(tmp)):
            result = compare(path, args.runs)
            failed |= bool(result["failures"])
            print(json.dumps(result), flush=True)
    print("desk estimate honest on every plan" if not failed else "FAILED: see 'failures'")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
