"""Speed of the route planner (not a test): 50 stations on a 40 m x 30 m floor, 200 obstacles.

Builds a seeded synthetic site (24 columns on a 6 m grid and 176 boxes of material
stacked in the bays between them; 50 stations where the footprint fits either way
round with room to spare, half of them with a fixed heading), then times
``route_plan`` end to end: building the fields, the wavefront search and the
relaxation of every leg, writing the plan and checking it exactly. Prints JSON.
Target: under 2 s for the given order.

    python benchmarks/plan_route.py [--stations 50] [--obstacles 200] [--repeat 3] [--seed 1]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np
import shapely

from mission.plan import parse_plan
from mission.planner.planner import route_plan


def synthetic_site(stations: int, obstacles: int, seed: int) -> str:
    """A floor as sites are: columns on a 6 m grid, the rest material stacked in bays."""
    rng = np.random.default_rng(seed)
    w, h = 40.0, 30.0
    boxes: list[shapely.Polygon] = []
    for cx in range(6, 40, 6):
        for cy in range(6, 30, 6):
            boxes.append(shapely.box(cx - 0.2, cy - 0.2, cx + 0.2, cy + 0.2))
    columns = len(boxes)
    # Material stacked in 2 m x 1.2 m areas in the middle of most 6 m bays: lanes stay
    # free between the areas, past the columns.
    bays = [(bx, by) for bx in range(0, 36, 6) for by in range(0, 24, 6) if (bx, by) != (0, 0)]
    order = rng.permutation(len(bays))
    per_area = 11
    areas = -(-(obstacles - columns) // per_area)
    for k in range(areas):
        bx, by = bays[int(order[k % len(bays)])]
        x0, y0 = bx + 2.0, by + 2.4
        for _ in range(per_area):
            if len(boxes) == obstacles:
                break
            bw, bh = rng.uniform(0.25, 0.5, size=2)
            x, y = x0 + rng.uniform(0, 2.0 - bw), y0 + rng.uniform(0, 1.2 - bh)
            boxes.append(shapely.box(x, y, x + bw, y + bh))
    tree = shapely.STRtree(boxes)
    points: list[tuple[float, float, int | None]] = []
    while len(points) < stations:
        x, y = rng.uniform(2.5, w - 2.5), rng.uniform(2.5, h - 2.5)
        # Room for the footprint (2.2 m x 1.3 m) either way round, with clearance to spare.
        area = shapely.Point(x, y).buffer(1.1 + 0.2 + 0.3)
        if tree.query(area, predicate="intersects").size:
            continue
        if any(abs(x - px) < 2.0 and abs(y - py) < 2.0 for px, py, _ in points):
            continue
        heading = int(rng.choice([0, 90, 180, 270])) if rng.uniform() < 0.5 else None
        points.append((x, y, heading))
    lines = [
        "plan: 1",
        "name: benchmark floor",
        "site:",
        f"  boundary: [[0, 0], [{w:g}, 0], [{w:g}, {h:g}], [0, {h:g}]]",
        "  obstacles:",
    ]
    for k, box in enumerate(boxes):
        x0, y0, x1, y1 = box.bounds
        lines.append(
            f"    - {{name: b{k}, polygon: [[{x0:.3f}, {y0:.3f}], [{x1:.3f}, {y0:.3f}], "
            f"[{x1:.3f}, {y1:.3f}], [{x0:.3f}, {y1:.3f}]]}}"
        )
    lines += ["start: {x: 3, y: 2.5, heading: 0}", "stations:"]
    for k, (x, y, heading) in enumerate(points):
        face = f", heading: {heading}" if heading is not None else ""
        lines.append(f"  - {{id: S{k + 1}, at: [{x:.3f}, {y:.3f}]{face}}}")
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stations", type=int, default=50)
    parser.add_argument("--obstacles", type=int, default=200)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    text = synthetic_site(args.stations, args.obstacles, args.seed)
    plan = parse_plan(text).plan
    assert plan is not None
    figures: dict[str, object] = {
        "stations": args.stations,
        "obstacles": args.obstacles,
        "floor_m": [40, 30],
        "seed": args.seed,
    }
    for order in ("given", "best"):
        times = []
        outcome = None
        for _ in range(args.repeat):
            began = time.perf_counter()
            outcome = route_plan(plan, text, order=order)
            times.append(time.perf_counter() - began)
        assert outcome is not None
        figures[order] = {
            "median_s": round(statistics.median(times), 3),
            "max_s": round(max(times), 3),
            "valid": outcome.after["valid"],
            "turns": outcome.after["turns"],
            "reversals": outcome.after["reversals"],
            "length_m": outcome.after["length_m"],
            "min_clearance_m": outcome.after["min_clearance_m"],
        }
    figures["target_s"] = 2.0
    print(json.dumps(figures, indent=2))


if __name__ == "__main__":
    main()
