"""The truth beside each step's estimate is the truth the step's readings saw, not the
truth a period later: compared like with like, a consistent estimate looks consistent."""

import math

import numpy as np

from mission.links.vehicle_link import InProcessLink, StepSample
from vehicle import Line, SetPose
from vehicle.pose import Pose


def test_each_steps_truth_is_the_one_its_readings_saw():
    link = InProcessLink.simulated(3)
    link.execute(SetPose(Pose(0.0, 0.0, 0.0)))
    samples: list[StepSample] = []
    after: list[Pose] = []  # the truth once the tick's physics has advanced

    def keep(sample: StepSample) -> None:
        samples.append(sample)
        after.append(link.vehicle.truth)

    link.observe(keep)
    outcome = link.execute(Line(2.0))
    assert outcome.kind == "done"
    moving = [(s, a) for s, a in zip(samples, after, strict=True) if s.left_speed_mps > 0.05]
    assert len(moving) > 200

    def along(x: float, y: float, s: StepSample) -> float:
        return (x - s.x_m) * math.cos(s.heading_rad) + (y - s.y_m) * math.sin(s.heading_rad)

    # Along the track a period later is one period's travel further on: the sample's
    # truth is a period behind the later one by the speed times the period.
    same = np.array([along(s.true_x_m, s.true_y_m, s) for s, _ in moving])
    later = np.array([along(a.x_m, a.y_m, s) for s, a in moving])
    travel = np.array([0.5 * (s.left_speed_mps + s.right_speed_mps) * 0.05 for s, _ in moving])
    assert np.median(np.abs(later - same - travel)) < 1.0e-3
    assert np.median(later - same) > 2.5e-3
    # And the sample's truth is not the later one (the fix is what the test is about).
    assert all(s.true_x_m != a.x_m for s, a in moving)
