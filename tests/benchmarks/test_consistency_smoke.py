"""A short run of benchmarks/consistency.py: it measures something, and what it measures
is what it says (a check that cannot fail would be a defect)."""

import importlib.util
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest

from vehicle.pose import Pose, PoseCovariance

ROOT = Path(__file__).parents[2]


def _benchmark():
    spec = importlib.util.spec_from_file_location(
        "consistency", ROOT / "benchmarks" / "consistency.py"
    )
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses look themselves up there
    spec.loader.exec_module(module)
    return module


def test_the_consistency_benchmark_measures_a_mission():
    bench = _benchmark()
    small = ROOT / "tests" / "plans" / "small-room.yaml"
    samples = bench.mission(small, 1, "total-station", "nominal")
    assert samples.cause is None
    assert len(samples.moving) > 100 and len(samples.stations) == 3
    assert samples.offered > 1000 and 0 <= samples.refused < samples.offered
    row = bench.summary([samples])
    moving = row["moving"]
    assert moving["samples"] == len(samples.moving)
    assert 0.0 < moving["nees"] < 100.0 and 0.0 <= moving["inside95_along"] <= 1.0


def test_a_sample_is_the_error_along_and_across_the_track_and_its_nees():
    bench = _benchmark()
    # Heading 90°: along the track is +y, across is -x. The error (0.02, 0.03) m against
    # a covariance of 1 cm² along x and 4 cm² along y: NEES 0.02²/1e-4 + 0.03²/4e-4.
    status = SimpleNamespace(
        pose=Pose(1.0, 2.0, 1.5707963267948966),
        pose_known=True,
        covariance=PoseCovariance(1e-4, 0.0, 4e-4, 1e-6),
    )
    along, across, var_along, var_across, nees = bench._sample(status, Pose(1.02, 2.03, 0.0))
    assert along == pytest.approx(0.03) and across == pytest.approx(-0.02)
    assert var_along == pytest.approx(4e-4) and var_across == pytest.approx(1e-4)
    assert nees == pytest.approx(4.0 + 2.25)
