"""trackpilot calibrate: odometry logs, their replay, the fit, and calibrated runs."""

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from mission.analysis.calibrate import NAMES, replay
from mission.cli import app
from mission.files.odometry_log import load_runs
from vehicle.calibration import CalibrationError, VehicleCalibration, apply_calibration
from vehicle.params import ControllerParams, improved_params
from vehicle.sim.experiments import seeded_unit

ROOT = Path(__file__).parents[3]
runner = CliRunner()


@pytest.fixture(scope="module")
def laps(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("umb") / "unit7"
    result = runner.invoke(
        app,
        [
            "sim",
            "umbmark",
            "--unit",
            "7",
            "--seed",
            "1",
            "--side",
            "10",
            "--laps",
            "3",
            # A surveyor with two prisms on the vehicle: positions to 2 mm and a heading
            # to 0.1° at every stop (positions alone need more laps: docs/accuracy.md).
            "--survey-heading-deg",
            "0.1",
            "--out",
            str(out),
            "--json",
        ],
    )
    assert result.exit_code == 0, result.output
    return out


def test_a_surveys_measurements_are_noisy_and_have_no_heading_unless_given():
    from mission.files.odometry_log import OdometryLog, SurveyParams

    truth = (3.0, 4.0, 0.5)
    plain = OdometryLog(ControllerParams(), SurveyParams(), np.random.default_rng(1))
    heading = OdometryLog(
        ControllerParams(), SurveyParams(heading_sigma_rad=0.002), np.random.default_rng(1)
    )
    for log in (plain, heading):
        for k in range(400):
            log.measured(float(k), truth)
    a = np.array(plain._measured)
    b = np.array(heading._measured)
    assert np.isnan(a[:, 3]).all()
    assert np.std(a[:, 1]) == pytest.approx(0.002, rel=0.15)
    assert np.mean(a[:, 1]) == pytest.approx(3.0, abs=0.0005)
    assert np.std(b[:, 3]) == pytest.approx(0.002, rel=0.15)


def test_a_run_writes_an_odometry_log_that_replays_to_its_estimates(tmp_path):
    out = tmp_path / "run"
    result = runner.invoke(
        app,
        [
            "run",
            str(ROOT / "tests" / "plans" / "small-room.yaml"),
            "--no-record",
            "--out",
            str(out),
        ],
    )
    assert result.exit_code == 0, result.output
    (run,) = load_runs([out])
    assert len(run.measured) == 3  # the simulator's truth at each station
    theta = np.array([run.meta[n] for n in NAMES])
    poses = replay(run, theta)
    after = run.steps[1:, 9:12]  # the estimate before each next step is this one's result
    same = run.steps[1:, 8] < 0.5
    assert np.abs(poses[:-1][same] - after[same]).max() < 1e-9


@pytest.fixture(scope="module")
def calibrated(laps, tmp_path_factory) -> tuple[Path, dict]:
    """Unit 7's calibration from the laps, and the fit's report."""
    out = tmp_path_factory.mktemp("cal") / "unit7.json"
    result = runner.invoke(
        app, ["calibrate", *map(str, sorted(laps.iterdir())), "-o", str(out), "--json"]
    )
    assert result.exit_code == 0, result.output
    return out, json.loads(result.output)


def test_calibration_recovers_the_units_diameters_and_gyro(calibrated):
    out, report = calibrated
    assert report["position_rms_after_m"] < 0.5 * report["position_rms_before_m"]
    cal = VehicleCalibration.load(out)
    unit, _ = seeded_unit(7)
    true_diff = unit.right_effective_diameter_m - unit.left_effective_diameter_m
    assert cal.right_wheel_diameter_m - cal.left_wheel_diameter_m == pytest.approx(
        true_diff, abs=1e-4
    )
    assert cal.left_wheel_diameter_m == pytest.approx(unit.left_effective_diameter_m, abs=2e-4)
    assert cal.gyro_scale == pytest.approx(1.0 + unit.gyro_scale_error, abs=0.003)
    # Squares say nothing about the track distance (turns use the gyro): kept exactly as
    # drawn, since eq. (5) steers the turns with it.
    track = report["parameters"]["track_distance_m"]
    assert not track["determined_by_runs"]
    assert track["after"] == track["before"]


def test_calibration_measures_the_skids_growth_from_the_turns(calibrated):
    # χ = 1 + k·|Δv|: the unit's k is its expansion factor's growth; the squares' turns
    # (the gyro against the tracks) measure it, and the improved controller uses it.
    out, report = calibrated
    unit, _ = seeded_unit(7)
    true_k = (unit.expansion_ref - 1.0) / unit.expansion_ref_dv_mps
    skid = report["expansion_per_mps"]
    assert skid["turns"] >= 8
    assert skid["after"] == pytest.approx(true_k, rel=0.05)
    assert 0 < skid["sigma"] < 0.05 * true_k
    cal = VehicleCalibration.load(out)
    assert cal.expansion_per_mps == skid["after"]
    improved = apply_calibration(ControllerParams(improved=improved_params()), cal)
    assert improved.improved.expansion_per_mps == cal.expansion_per_mps
    # The paper's controller has no such term, and a calibration does not give it one.
    assert apply_calibration(ControllerParams(), cal).improved.expansion_per_mps == 0.0


def test_a_calibrated_unit_returns_closer_in_umbmark(calibrated):
    cal, _ = calibrated

    def e_max(*extra: str) -> float:
        r = runner.invoke(
            app, ["sim", "umbmark", "--unit", "7", "--seed", "2", "--laps", "5", "--json", *extra]
        )
        assert r.exit_code == 0, r.output
        return json.loads(r.output)["e_max_syst_m"]

    assert e_max("--calibration", str(cal)) < 0.5 * e_max()


def test_a_prediction_for_the_calibrated_unit(calibrated, tmp_path):
    cal, _ = calibrated
    small = str(ROOT / "tests" / "plans" / "small-room.yaml")

    def last_p95(*extra: str) -> float:
        r = runner.invoke(
            app, ["predict", small, "--controller", "paper", "--runs", "100", "--json", *extra]
        )
        assert r.exit_code == 0, r.output
        return json.loads(r.output)["stations"][-1]["p95_error_m"]

    # One known unit, not any unit of the design: its diameters are known to within
    # the fit's 1σ, so its stations are predicted closer than the design's spread...
    calibrated_p95 = last_p95("--calibration", str(cal))
    assert calibrated_p95 < 0.8 * last_p95()
    # ...and a looser calibration (the diameters to ±0.5 mm) predicts them wider.
    data = json.loads(cal.read_text(encoding="utf-8"))
    for name in ("left_wheel_diameter_m", "right_wheel_diameter_m"):
        data["fit"]["parameters"][name]["sigma"] = 0.0005
    loose = tmp_path / "loose.json"
    loose.write_text(json.dumps(data), encoding="utf-8")
    assert last_p95("--calibration", str(loose)) > 1.2 * calibrated_p95
    table = runner.invoke(
        app, ["predict", small, "--controller", "paper", "--runs", "20", "--calibration", str(cal)]
    )
    assert table.exit_code == 0 and "of the unit of unit7.json" in table.output
    data["fit"]["parameters"]["gyro_scale"]["sigma"] = "small"
    loose.write_text(json.dumps(data), encoding="utf-8")
    bad = runner.invoke(app, ["predict", small, "--calibration", str(loose)])
    assert bad.exit_code == 2 and "sigma of 'gyro_scale'" in bad.output


def test_calibrate_says_what_is_missing(tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    result = runner.invoke(app, ["calibrate", str(empty), "-o", str(tmp_path / "c.json")])
    assert result.exit_code == 1 and "no odometry log" in result.output


def test_a_calibration_file_is_checked(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text("{}", encoding="utf-8")
    with pytest.raises(CalibrationError, match="not a trackpilot calibration"):
        VehicleCalibration.load(bad)
    good = VehicleCalibration.of(ControllerParams()).to_json()
    bad.write_text(json.dumps({**good, "gyro_scale": 3.0}), encoding="utf-8")
    with pytest.raises(CalibrationError, match="gyro_scale"):
        VehicleCalibration.load(bad)
    result = runner.invoke(
        app,
        [
            "run",
            str(ROOT / "tests" / "plans" / "small-room.yaml"),
            "--calibration",
            str(bad),
            "--out",
            str(tmp_path / "r"),
        ],
    )
    assert result.exit_code == 2 and "gyro_scale" in result.output


def test_a_run_takes_a_calibration_and_remembers_it(tmp_path):
    cal = tmp_path / "c.json"
    VehicleCalibration.of(ControllerParams()).save(cal)
    out = tmp_path / "r"
    result = runner.invoke(
        app,
        [
            "run",
            str(ROOT / "tests" / "plans" / "small-room.yaml"),
            "--calibration",
            str(cal),
            "--no-record",
            "--out",
            str(out),
        ],
    )
    assert result.exit_code == 0, result.output
    meta = json.loads((out / "run.json").read_text(encoding="utf-8"))
    assert meta["calibration"]["gyro_scale"] == 1.0
