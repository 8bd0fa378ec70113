"""Throughput of the Monte Carlo prediction (not a test): one batch of N units against a loop.

The same mission (a plan's lines, turns and stations, as ``trackpilot predict``
compiles it) is simulated two ways in one process: as one vectorised batch of N
units (``vehicle.sim.batch``), and as a loop of single runs of the scalar
controller core and physical vehicle (``Controller`` + ``PhysicalVehicle`` +
``run_commands``: what ``trackpilot run`` does per unit, without the executor and
the recording). Throughput is missions per second; the loop is timed over
``--loop-runs`` missions (its cost per mission does not depend on N). Prints JSON.
Target: the batch at least 20 times the loop's throughput at N = 1000.

    python benchmarks/predict_batch.py [--plan plans/tight-room-door.yaml] [--units 1000]
        [--loop-runs 20]
"""

from __future__ import annotations

import argparse
import json
import math
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from mission.analysis.predict import mission_ops, predict_plan
from mission.plan import check_plan, load_plan
from mission.plan.model import StationItem
from vehicle.commands import LegsDown, LegsUp, Line, SetPose, Turn
from vehicle.controller import Controller
from vehicle.pose import Pose
from vehicle.sim.batch import BatchLine, BatchTurn
from vehicle.sim.experiments import seeded_unit
from vehicle.sim.loop import run_commands
from vehicle.sim.model import PhysicalVehicle

ROOT = Path(__file__).parents[1]


def loop_runs(plan, checked, runs: int) -> tuple[float, int]:
    """Seconds and control steps of ``runs`` single scalar missions."""
    ops, _ = mission_ops(plan, checked, 3.0)
    start = (plan.start.pose.x_m, plan.start.pose.y_m, plan.start.pose.heading_rad)
    steps = [0]
    began = time.perf_counter()
    for seed in range(1, runs + 1):
        unit, rng = seeded_unit(seed)
        vehicle = PhysicalVehicle(unit, rng, pose=Pose(*start))
        controller = Controller()

        def commands(controller=controller, vehicle=vehicle):
            yield SetPose(Pose(*start))
            for op in ops:
                if isinstance(op, BatchLine):
                    p = controller.pose
                    c, s = math.cos(op.heading_rad), math.sin(op.heading_rad)
                    yield Line((op.end_xy[0] - p.x_m) * c + (op.end_xy[1] - p.y_m) * s)
                elif isinstance(op, BatchTurn):
                    yield Turn(op.angle_rad, op.radius_m)
                else:
                    yield LegsDown()
                    # The robot's work: the vehicle stands, the controller runs.
                    for _ in range(max(0, round((op.duration_s - 6.0) / 0.05))):
                        controller.step(vehicle.read(), 0.05)
                        vehicle.advance(0.05)
                        steps[0] += 1
                    yield LegsUp()

        result = run_commands(controller, vehicle, commands(), periods=vehicle.periods())
        steps[0] += result.steps
    return time.perf_counter() - began, steps[0]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--plan", type=Path, default=ROOT / "plans" / "tight-room-door.yaml")
    parser.add_argument("--units", type=int, default=1000)
    parser.add_argument("--loop-runs", type=int, default=20)
    parser.add_argument(
        "--moves-only",
        action="store_true",
        help="Stations without work time: only the moves (and the legs) are simulated.",
    )
    args = parser.parse_args()
    plan = load_plan(args.plan).plan
    assert plan is not None
    if args.moves_only:
        plan = replace(
            plan,
            route=tuple(
                replace(i, duration_s=0.0) if isinstance(i, StationItem) else i for i in plan.route
            ),
        )
    checked = check_plan(plan)
    began = time.perf_counter()
    prediction = predict_plan(plan, checked, runs=args.units)
    batch_s = time.perf_counter() - began
    loop_s, loop_steps = loop_runs(plan, checked, args.loop_runs)
    batch_rate = args.units / batch_s
    loop_rate = args.loop_runs / loop_s
    print(
        json.dumps(
            {
                "plan": str(args.plan.relative_to(ROOT) if args.plan.is_absolute() else args.plan),
                "units": args.units,
                "moves_only": args.moves_only,
                "batch_s": round(batch_s, 2),
                "batch_missions_per_s": round(batch_rate, 1),
                "loop_runs": args.loop_runs,
                "loop_s": round(loop_s, 2),
                "loop_missions_per_s": round(loop_rate, 2),
                "loop_steps_per_mission": loop_steps // args.loop_runs,
                "speedup": round(batch_rate / loop_rate, 1),
                "target_speedup": 20,
                "stations_p95_mm": {s.id: round(s.p95_error_m * 1000) for s in prediction.stations},
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    np.seterr(all="ignore")
    main()
