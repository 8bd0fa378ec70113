"""trackpilot predict --controller improved: the missions themselves, unit by unit."""

import json
import math
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from mission.analysis.predict_missions import (
    StationOutcome,
    UnitOutcome,
    predict_missions,
    summarise,
)
from mission.cli import app
from mission.plan import check_plan, compile_plan, load_plan
from mission.plan.compile import LineStep
from tests.mission.plan.test_landmarks import room

ROOT = Path(__file__).parents[3]
SMALL = ROOT / "tests" / "plans" / "small-room.yaml"
CHECKED = ROOT / "plans" / "checked" / "tight-room-door.yaml"
runner = CliRunner()


@pytest.fixture(scope="module")
def small():
    plan = load_plan(SMALL).plan
    return plan, check_plan(plan)


def test_each_unit_is_the_run_of_its_seed(small, tmp_path):
    plan, checked = small
    prediction = predict_missions(plan, checked, runs=2, seed=4)
    for k, seed in enumerate((4, 5)):
        out = tmp_path / f"r{seed}"
        result = runner.invoke(
            app,
            ["run", str(SMALL), "--seed", str(seed), "--no-record", "--json", "--out", str(out)],
        )
        assert result.exit_code == 0, result.output
        report = json.loads(result.stdout)
        for station, predicted in zip(report["stations"], prediction.stations, strict=True):
            # The report rounds to 0.1 mm; the prediction keeps the unit's own errors.
            ex, ey = predicted.errors_m[k]
            assert math.hypot(ex, ey) == pytest.approx(station["error_m"], abs=1e-4)
            assert station["measured"]["x_m"] - station["estimated"]["x_m"] == pytest.approx(
                ex, abs=2e-4
            )
    assert prediction.controller == "improved" and prediction.outcomes == {"completed": 2}
    assert prediction.real_time_factor > 0


def test_worker_processes_give_the_same_prediction(small):
    plan, checked = small
    alone = predict_missions(plan, checked, runs=3, seed=1, jobs=1)
    shared = predict_missions(plan, checked, runs=3, seed=1, jobs=2)
    for a, b in zip(alone.stations, shared.stations, strict=True):
        assert (a.errors_m == b.errors_m).all() and a.placement_p95_m == b.placement_p95_m


def test_stopped_units_leave_their_stations_unreached_and_name_the_leg(small):
    plan, checked = small
    steps = compile_plan(plan, checked.items)
    line = next(i for i, s in enumerate(steps) if isinstance(s, LineStep) and i > 3)

    def station(sid: str, placement: float) -> StationOutcome:
        return StationOutcome(sid, (0.001, 0.0), placement, "within", placement <= 0.2)

    done = tuple(station(s, 0.01) for s in ("A", "B", "C"))
    outcomes = [
        UnitOutcome(1, done, None, len(steps), None, 100.0),
        UnitOutcome(2, done[:1], "collision", line, "obstacle 'pallet'", 40.0),
        UnitOutcome(3, done[:1], "integrity", line + 1, None, 45.0),
        UnitOutcome(4, (station("A", 0.3), *done[1:]), None, len(steps), None, 100.0),
    ]
    prediction = summarise(plan, checked, outcomes, "improved", False, seconds=1.0)
    a, b, _ = prediction.stations
    assert a.p_reached == 1.0 and a.p_within_tolerance == 0.75
    assert b.p_reached == 0.5 and b.p_within_tolerance == 0.5
    assert prediction.outcomes == {"completed": 2, "collision": 1, "integrity": 1}
    (leg,) = prediction.legs
    # All four units began that leg; one touched the pallet in it.
    assert leg.p_contact == 0.25 and leg.touched == "obstacle 'pallet'"
    assert leg.what == steps[line].describe() and prediction.p_contact == 0.25
    assert prediction.real_time_factor == pytest.approx(285.0)
    nobody = summarise(plan, checked, outcomes[1:3], "improved", False, seconds=1.0)
    assert math.isnan(nobody.stations[1].p95_error_m) and nobody.stations[1].p_reached == 0.0
    assert json.loads(json.dumps(nobody.to_json(), allow_nan=False)) is not None


def test_predict_improved_with_checks(tmp_path):
    checked = tmp_path / "checked.yaml"
    text = room("  - check: {landmarks: [M1, south, west]}\n").replace(
        "  - station: {id: S2, at: [7, 2]}\n",
        "  - check: {landmarks: [M1, south]}\n  - station: {id: S2, at: [7, 2]}\n",
    )
    checked.write_text(text, encoding="utf-8")
    result = runner.invoke(app, ["predict", str(checked), "--runs", "10", "--jobs", "1", "--json"])
    assert result.exit_code == 0, result.output
    out = json.loads(result.stdout)
    assert out["controller"] == "improved" and out["runs"] == 10
    for s in out["stations"]:
        # The checks' sightings through the filter: millimetres, not the batch's metres.
        assert s["p95_error_m"] <= 0.005 and s["placement_p95_m"] <= 0.03
        assert s["p_reached"] == 1.0
    table = runner.invoke(app, ["predict", str(SMALL), "--runs", "10", "--jobs", "1"])
    assert table.exit_code == 0 and "with the improved controller," in table.output
    assert "placement p95" in table.output and "× real time" in table.output


def test_predict_with_the_total_station(small):
    plan, checked = small
    tracked = predict_missions(plan, checked, runs=3, total_station=True)
    assert tracked.total_station and tracked.to_json()["total_station"] is True
    for s in tracked.stations:
        # Fixes every period: the estimate to about a millimetre all the way.
        assert s.p95_error_m <= 0.002, s.id


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (["--controller", "paper", "--total-station"], "needs --controller improved"),
        (["--controller", "fast"], "'paper' or 'improved'"),
        (["--jobs", "0"], "--jobs"),
    ],
)
def test_predict_refuses_what_cannot_be_predicted(args, says):
    result = runner.invoke(app, ["predict", str(SMALL), *args])
    assert result.exit_code == 2 and says in result.output


def test_the_paper_controller_cannot_predict_a_checked_plan():
    result = runner.invoke(app, ["predict", str(CHECKED), "--controller", "paper"])
    assert result.exit_code == 2 and "has landmark checks" in result.output


def test_validate_warns_from_the_improved_controllers_missions(tmp_path):
    tight = tmp_path / "tight.yaml"
    tight.write_text(SMALL.read_text().replace("tolerance: 0.20", "tolerance: 0.004"))
    result = runner.invoke(app, ["validate", str(tight), "--predict", "10", "--json"])
    assert result.exit_code == 0, result.output
    warned = {
        f["message"].split()[1]
        for f in json.loads(result.stdout)["findings"]
        if "may miss" in f["message"]
    }
    plan = load_plan(tight).plan
    predicted = predict_missions(plan, check_plan(plan), runs=10, jobs=1)
    # The warnings are the missions' own: the stations under 95 % truly within.
    assert warned == {s.id for s in predicted.stations if s.p_within_tolerance < 0.95}
    assert warned  # 4 mm is tighter than dead reckoning over these legs


def test_validate_predict_refuses_a_controller_that_cannot_run_the_plan(tmp_path):
    result = runner.invoke(
        app, ["validate", str(CHECKED), "--predict", "10", "--controller", "paper"]
    )
    assert result.exit_code == 2 and "has landmark checks" in result.output


def test_a_calibrated_units_missions_run_with_what_the_calibration_measured(small):
    from dataclasses import replace

    from mission.analysis.predict import CalibratedUnit
    from mission.analysis.predict_missions import _calibrated
    from vehicle.calibration import VehicleCalibration
    from vehicle.params import ControllerParams
    from vehicle.sim.profile import paper_profile

    cal = replace(VehicleCalibration.of(ControllerParams()), left_wheel_diameter_m=0.301)
    unit = CalibratedUnit(cal, {"right_wheel_diameter_m": 0.0002})
    units = [paper_profile().sample_unit(np.random.default_rng(k)) for k in range(50)]
    adjusted = [_calibrated(unit, seed)(u) for seed, u in enumerate(units)]
    # What was measured without a spread is the unit's; with one, it varies by it.
    assert {u.left_effective_diameter_m for u in adjusted} == {0.301}
    rights = np.array([u.right_effective_diameter_m for u in adjusted])
    assert abs(rights.mean() - cal.right_wheel_diameter_m) < 1e-4 and 1e-4 < rights.std() < 3e-4
    plan, checked = small
    prediction = predict_missions(plan, checked, runs=2, unit=unit)
    assert prediction.outcomes == {"completed": 2}


def test_predict_says_what_to_do_when_a_mission_cannot_keep_its_files(monkeypatch):
    import errno

    import mission.analysis.predict_missions as missions

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(missions, "predict_for", full)
    result = runner.invoke(app, ["predict", str(SMALL), "--runs", "10"])
    assert result.exit_code == 1 and "No space left on device" in result.output
    assert "TMPDIR" in result.output and "Traceback" not in result.output
