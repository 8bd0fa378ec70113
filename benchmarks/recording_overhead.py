"""What recording costs a simulated run (not a test): the same mission with and without.

Prints JSON: wall seconds of `trackpilot run` on a bundled plan with --no-record and
with the recording, the ratio, and the recording's size. Target: at most 1.30.

The two are run in pairs, one right after the other, and the ratio is the median of
the pairs' ratios: this machine's speed drifts by a quarter within minutes, which a
ratio of the two medians takes for the recording's cost (that one is printed too).

    python benchmarks/recording_overhead.py [--plan plans/office-floor.yaml] [--repeat 3]
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

from typer.testing import CliRunner

from mission.cli import app


def timed(plan: str, out: Path, record: bool) -> float:
    args = ["run", plan, "--seed", "1", "--out", str(out), "--json"]
    if not record:
        args.append("--no-record")
    start = time.perf_counter()
    result = CliRunner().invoke(app, args)
    elapsed = time.perf_counter() - start
    assert result.exit_code == 0, result.output
    return elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--plan", default="plans/office-floor.yaml")
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="rec-bench-"))
    without, with_ = [], []
    for k in range(args.repeat):
        without.append(timed(args.plan, tmp / f"plain-{k}", record=False))
        with_.append(timed(args.plan, tmp / f"rec-{k}", record=True))
    size = (tmp / "rec-0" / "recording.rrd").stat().st_size
    a, b = statistics.median(without), statistics.median(with_)
    pairs = [w / o for w, o in zip(with_, without, strict=True)]
    print(
        json.dumps(
            {
                "plan": args.plan,
                "without_recording_s": round(a, 3),
                "with_recording_s": round(b, 3),
                "ratio": round(statistics.median(pairs), 3),
                "pair_ratios": [round(r, 3) for r in pairs],
                "ratio_of_medians": round(b / a, 3),
                "recording_mb": round(size / 1e6, 2),
                "target_ratio": 1.30,
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
