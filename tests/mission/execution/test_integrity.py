"""Position integrity: the run stops (or checks) before the uncertainty outgrows the room."""

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from mission.cli import app
from mission.execution.integrity import IntegrityParams, IntegrityWatch
from mission.execution.vehicles import site_solids
from mission.files.rundir import read_log
from mission.plan import load_plan
from vehicle.legs import LegPosition
from vehicle.pose import Pose, PoseCovariance
from vehicle.protocol import VehicleStatus
from vehicle.status import State

# A corridor 2.1 m wide: 0.4 m on either side of the vehicle for a 27 m line, with
# target plates on the north wall every 6 m and both wall faces to check against.
NARROW = """\
plan: 1
name: Narrow corridor
site:
  boundary: [[0, 0], [32, 0], [32, 2.1], [0, 2.1]]
  landmarks:
    - {id: wall-S, face: [[0, 0], [32, 0]]}
    - {id: wall-N, face: [[0, 2.1], [32, 2.1]]}
    - {id: M8, mark: [8, 2.1]}
    - {id: M14, mark: [14, 2.1]}
    - {id: M20, mark: [20, 2.1]}
    - {id: M26, mark: [26, 2.1]}
tolerance: 0.10
start: {x: 2, y: 1.05, heading: 0}
route:
  - line: 27.0
  - station: {id: A, work: drill, duration: 5}
"""


def status(x, y, radius95_m, fixes_used=0):
    # A round covariance whose 95 % radius is the given one (χ²₂ = 5.991).
    var = radius95_m**2 / 5.991
    cov = PoseCovariance(var, 0.0, var, 1e-6)
    return VehicleStatus(
        State.MOVING, x, y, 0.0, LegPosition.UP, covariance=cov, fixes_used=fixes_used
    )


def corridor_room(start, end):
    # A corridor whose walls stand 0.4 m beside the footprint on the line y = 1.
    return 0.4 - abs(start.y_m - 1.0)


def test_the_watch_carries_the_radius_ahead():
    # Without the curvature term and with a long horizon: the radius's rate of growth
    # carried to the move's end. The baseline is taken 0.3 m into the move (a reversal's
    # slack steps the radius up at its start), the rate over the next 0.3 m or more.
    params = IntegrityParams(curvature_sigmas=0.0, horizon_m=100.0)
    watch = IntegrityWatch(0.4, Pose(12.0, 1.0, 0.0), corridor_room, params)
    assert watch.radius_at_end_m(status(2.0, 1.0, 0.010)) == pytest.approx(0.010)
    assert watch.radius_at_end_m(status(2.5, 1.0, 0.015)) == pytest.approx(0.015)  # baseline
    # 10 mm more over 1 m: 10 mm a metre, 8.5 m to go: 25 + 85 = 110 mm.
    assert watch.radius_at_end_m(status(3.5, 1.0, 0.025)) == pytest.approx(0.110)
    # The room is what the footprint swept from the estimate keeps (here: the
    # corridor's 0.4 m less the estimate's offset from its middle).
    assert watch.room_m(status(3.5, 1.05, 0.025)) == pytest.approx(0.35)
    assert watch.room_m(status(3.5, 0.95, 0.025)) == pytest.approx(0.35)
    watch.observe(status(3.5, 1.0, 0.025))
    assert not watch.tripped()
    # 70 mm at 2 m from the baseline: 27.5 mm a metre, 70 + 27.5·8 = 290 mm in the
    # 250 mm of room left with the estimate 150 mm off the line.
    watch.observe(status(4.5, 1.15, 0.070))
    assert watch.tripped() and "250 mm of room" in watch.reason
    watch.restart()
    assert not watch.tripped()


def test_a_units_curvature_grows_with_the_square_of_the_distance():
    # 3σ of 2.5 mrad a metre, over the distance since the move began plus the 3 m
    # ahead: 10 m in all -> 3 · 0.0025 · 10² / 2 = 375 mm, on top of the covariance's.
    watch = IntegrityWatch(5.0, Pose(40.0, 1.0, 0.0), corridor_room, IntegrityParams())
    watch.radius_at_end_m(status(2.0, 1.0, 0.010))
    watch.radius_at_end_m(status(3.0, 1.0, 0.010))  # the baseline
    assert watch.radius_at_end_m(status(9.0, 1.0, 0.010)) == pytest.approx(0.010 + 0.375)


def test_every_accepted_fix_counts_the_curvature_afresh():
    # A total station tracking the vehicle: a fix at each look, and nothing grows. Once
    # the fixes stop (at 9 m) the curvature counts from the last one: 1 m behind at 10 m,
    # plus the 3 m ahead: 3 · 0.0025 · 4² / 2 = 60 mm, not the 375 mm of 7 m + 3 m.
    watch = IntegrityWatch(5.0, Pose(40.0, 1.0, 0.0), corridor_room, IntegrityParams())
    for k, x in enumerate((2.0, 3.0, 5.0, 7.0, 9.0)):
        radius = watch.radius_at_end_m(status(x, 1.0, 0.010, fixes_used=k + 1))
        assert radius == pytest.approx(0.010)
    watch.radius_at_end_m(status(9.5, 1.0, 0.010, fixes_used=5))  # the baseline
    assert watch.radius_at_end_m(status(10.0, 1.0, 0.010, fixes_used=5)) == pytest.approx(
        0.010 + 3 * 0.0025 * 4.0**2 / 2
    )
    # And without fixes the same path is watched from where it began.
    bare = IntegrityWatch(5.0, Pose(40.0, 1.0, 0.0), corridor_room, IntegrityParams())
    for x in (2.0, 3.0, 5.0, 7.0, 9.0):
        bare_radius = bare.radius_at_end_m(status(x, 1.0, 0.010))
    assert bare_radius == pytest.approx(0.010 + 0.375)


LONG = """\
plan: 1
name: Long corridor
site:
  boundary: [[0, 0], [34, 0], [34, 2.1], [0, 2.1]]
tolerance: 0.05
start: {x: 2, y: 1.05, heading: 0}
route:
  - line: 0.05
  - line: 29.95
  - station: {id: A, work: drill, duration: 5}
"""


def test_a_long_corridor_tracked_by_a_total_station_does_not_stop_for_integrity(tmp_path):
    # 30 m in a corridor 2.1 m wide (0.4 m each side) with no landmark: dead reckoning
    # alone cannot keep integrity there, the total station does (issue 31).
    from mission.usecases.run import RunHooks, RunRequest, run_mission

    plan = tmp_path / "long.yaml"
    plan.write_text(LONG, encoding="utf-8")
    request = RunRequest(plan=plan, total_station="sim", record=False, out_dir=tmp_path / "r")
    report = run_mission(request, RunHooks())
    assert report.completed, report.reason
    (station,) = report.stations
    assert station.error_m is not None and station.error_m < 0.005
    without = run_mission(RunRequest(plan=plan, record=False, out_dir=tmp_path / "dr"), RunHooks())
    assert without.cause is not None and without.cause.value == "integrity"


def test_an_unknown_pose_has_no_integrity():
    watch = IntegrityWatch(0.4, Pose(12.0, 1.0, 0.0), None, IntegrityParams())
    unknown = VehicleStatus(State.IDLE, 2.0, 1.0, 0.0, LegPosition.UP, pose_known=False)
    watch.observe(unknown)
    assert watch.tripped() and "unknown distance" in watch.reason


def test_a_lines_room_is_swept_from_where_the_estimate_stands(tmp_path):
    # In the narrow corridor (2.1 m wide, the footprint 1.3 m): 0.4 m on the centre
    # line, less as the estimate stands off it, and nothing once it touches.
    from mission.plan.check import site_geometry, straight_clearance_m

    plan_path = tmp_path / "narrow.yaml"
    plan_path.write_text(NARROW, encoding="utf-8")
    boundary, things, _ = site_geometry(load_plan(plan_path).plan)
    end = Pose(29.0, 1.05, 0.0)

    def room(y):
        return straight_clearance_m(boundary, things, Pose(5.0, y, 0.0), end, 2.2, 1.3)

    assert room(1.05) == pytest.approx(0.4)
    assert room(1.25) == pytest.approx(0.2)  # the hull reaches from 1.25 back to 1.05
    assert room(1.5) == 0.0


def run(tmp_path, controller):
    plan = tmp_path / "narrow.yaml"
    plan.write_text(NARROW, encoding="utf-8")
    out = tmp_path / controller
    result = CliRunner().invoke(
        app,
        [
            *("run", str(plan), "--seed", "1", "--controller", controller),
            *("--no-record", "--out", str(out), "--json"),
        ],
    )
    return result, json.loads(result.stdout), read_log(out / "run.jsonl"), load_plan(plan).plan


def test_the_papers_controller_stops_before_the_room_is_used_up(tmp_path):
    # It cannot fuse a check: the run ends for the operator to re-localise, with the
    # vehicle standing clear, its uncertainty still inside the room.
    result, report, log, plan = run(tmp_path, "paper")
    assert result.exit_code == 8, result.output
    assert report["cause"] == "integrity"
    assert "cannot fuse a check" in report["reason"] and "re-localise" in report["reason"]
    lost = [r for r in log if r["event"] == "integrity_lost"]
    assert len(lost) == 1
    checkpoint = json.loads((Path(report["run_dir"]) / "checkpoint.json").read_text())
    x_m, y_m, heading_rad = checkpoint["truth"]
    assert site_solids(plan).touching(x_m, y_m, heading_rad) is None
    assert x_m < 29.0  # it stopped short of the line's end


def test_the_improved_controller_checks_on_the_way_and_completes(tmp_path):
    result, report, log, _ = run(tmp_path, "improved")
    # Completed; the station has no check of its own, so its verdict may be unverified.
    assert result.exit_code in (0, 5), result.output
    assert report["completed"]
    checks = [r for r in log if r["event"] == "integrity_check"]
    assert checks and all(r["detail"].startswith("fix:") for r in checks)
    assert all(len(r["landmarks"]) >= 2 for r in checks)
    assert report["stations"][0]["truth_within"]
