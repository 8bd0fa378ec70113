"""The simulated vehicle's physics, one effect at a time on an otherwise ideal vehicle."""

import dataclasses
import itertools
import math

import numpy as np
import pytest

from vehicle import Outputs
from vehicle.encoder import unwrap_counts
from vehicle.sim.model import PhysicalVehicle
from vehicle.sim.profile import SlipRegion, ideal_profile, paper_profile, profile_by_name

IDEAL = ideal_profile()


def vehicle(profile=IDEAL, seed=0, **kw):
    return PhysicalVehicle(profile, np.random.default_rng(seed), slack_engagement=(1, 1), **kw)


def drive(v, left_volts, right_volts, seconds, dt=0.05):
    v.write(Outputs(left_volts, right_volts, False, False))
    for _ in range(round(seconds / dt)):
        v.advance(dt)


def test_dead_band():
    # Inside the 0.5 V dead band nothing moves; just outside it does.
    v = vehicle()
    drive(v, 0.45, 0.45, 5.0)
    assert v.truth.x_m == 0.0
    drive(v, 0.6, 0.6, 5.0)
    assert v.truth.x_m > 0.0


def test_gain_and_saturation():
    # 5 V gives 0.20 m/s: 10 s after the lag has settled, 2.0 m; 9 V is still 5 V.
    v = vehicle()
    drive(v, 9.0, 9.0, 2.0)
    x0 = v.truth.x_m
    drive(v, 9.0, 9.0, 10.0)
    assert v.truth.x_m - x0 == pytest.approx(2.0, rel=1e-3)


def test_asymmetry_curves_the_vehicle():
    # Equal volts, left track 2 % slower: the vehicle veers left.
    symmetric = vehicle()
    drive(symmetric, 2.0, 2.0, 20.0)
    asym = vehicle(
        dataclasses.replace(IDEAL, left_speed_at_max_mps=0.198, right_speed_at_max_mps=0.202)
    )
    drive(asym, 2.0, 2.0, 20.0)
    assert symmetric.truth.heading_rad == 0.0
    assert asym.truth.heading_rad > 0.01


def test_hydraulic_lag():
    # A step to 5 V: after one time constant (0.2 s) the track is at 63 % of its speed.
    v = vehicle()
    drive(v, 5.0, 5.0, 0.2, dt=0.01)
    assert v.ground_speeds_mps[0] == pytest.approx(0.20 * (1 - math.exp(-1)), rel=0.02)
    no_lag = vehicle(dataclasses.replace(IDEAL, lag_s=1e-6))
    drive(no_lag, 5.0, 5.0, 0.2, dt=0.01)
    assert no_lag.ground_speeds_mps[0] == pytest.approx(0.20)


def test_slack_encoder_counts_motion_that_did_not_happen():
    # Slack taken up backwards, 16 mm gap: driving forward, the wheel (and its
    # encoder) turns 16 mm before the ground moves.
    slack = dataclasses.replace(IDEAL, left_slack_m=0.016, right_slack_m=0.016)
    v = PhysicalVehicle(slack, np.random.default_rng(0), slack_engagement=(-1, -1))
    start = v.read().left_counts
    drive(v, 1.0, 1.0, 3.0)
    counted_m = ((v.read().left_counts - start) % 4096) * math.pi * 0.30 / 4096
    assert counted_m - v.truth.x_m == pytest.approx(0.016, abs=0.0005)
    # Taken up forward already: no difference.
    w = vehicle(slack)
    start = w.read().left_counts
    drive(w, 1.0, 1.0, 3.0)
    counted_m = ((w.read().left_counts - start) % 4096) * math.pi * 0.30 / 4096
    assert counted_m - w.truth.x_m == pytest.approx(0.0, abs=0.0005)


def test_skid_steering_turns_less_than_the_tracks_say():
    # Tracks 0.045 and 0.09 m/s, r = 0.8 m: without slip ω = 0.045/0.8 = 0.05625 rad/s.
    # χ grows with the speed difference: 1 + 0.1·(0.045/0.04) = 1.1125, so ω = 0.05056.
    no_slip = vehicle()
    slip = vehicle(dataclasses.replace(IDEAL, expansion_ref=1.1))
    for v in (no_slip, slip):
        # 0.045 m/s is 0.5 + 0.045/0.04444 V; 0.09 m/s is 0.5 + 2.025 V
        drive(v, 0.5 + 0.045 / (0.2 / 4.5), 0.5 + 0.09 / (0.2 / 4.5), 10.0)
    assert no_slip.omega_radps == pytest.approx(0.045 / 0.8, rel=1e-3)
    assert slip.omega_radps == pytest.approx(0.045 / 0.8 / 1.1125, rel=1e-3)


def test_icr_offset_skids_sideways():
    v = vehicle(dataclasses.replace(IDEAL, icr_offset_m=0.15))
    w = vehicle()
    for veh in (v, w):
        drive(veh, 0.5 + 0.045 / (0.2 / 4.5), 0.5 + 0.09 / (0.2 / 4.5), 20.0)
    # Same heading, different position: the lateral skid v_y = -x_icr·ω.
    assert v.truth.heading_rad == pytest.approx(w.truth.heading_rad)
    assert math.hypot(v.truth.x_m - w.truth.x_m, v.truth.y_m - w.truth.y_m) > 0.1


def test_slip_region_slips_more():
    region = SlipRegion(
        x_min_m=-10,
        y_min_m=-10,
        x_max_m=10,
        y_max_m=10,
        expansion_scale=3.0,
        longitudinal_slip=0.05,
    )
    plain = vehicle(dataclasses.replace(IDEAL, expansion_ref=1.1))
    slippery = vehicle(dataclasses.replace(IDEAL, expansion_ref=1.1, slip_regions=(region,)))
    for v in (plain, slippery):
        drive(v, 1.5, 2.5, 10.0)
    assert abs(slippery.truth.heading_rad) < abs(plain.truth.heading_rad)
    straight = vehicle(dataclasses.replace(IDEAL, slip_regions=(region,)))
    drive(straight, 2.0, 2.0, 10.0)
    reference = vehicle()
    drive(reference, 2.0, 2.0, 10.0)
    assert straight.truth.x_m == pytest.approx(0.95 * reference.truth.x_m, rel=1e-3)


def test_gyro_bias_drifts():
    # At rest the gyro reads bias + drift·t: 1.98 °/s per hour over an hour.
    drift = math.radians(1.98) / 3600
    v = vehicle(dataclasses.replace(IDEAL, gyro_drift_radps_per_s=drift, adc_volts_per_count=1e-9))
    rate = lambda: v.read().gyro_volts * math.radians(50) / 2.5  # noqa: E731
    before = rate()
    drive(v, 0.0, 0.0, 3600.0, dt=1.0)
    assert rate() - before == pytest.approx(math.radians(1.98), rel=1e-6)


def test_gyro_scale_quantisation_and_saturation():
    # Spin in place: scale error 1 %, output on a 12-bit grid, clipped at 2.5 V.
    v = vehicle(dataclasses.replace(IDEAL, gyro_scale_error=0.01))
    drive(v, -1.0, 1.0, 5.0)
    r = v.read()
    lsb = 10.0 / 4096
    assert r.gyro_volts / lsb == pytest.approx(round(r.gyro_volts / lsb), abs=1e-9)
    rate = r.gyro_volts * math.radians(50) / 2.5
    assert rate == pytest.approx(1.01 * v.omega_radps, abs=lsb * math.radians(50) / 2.5)
    fast = vehicle(dataclasses.replace(IDEAL, track_distance_m=0.1))
    drive(fast, -5.0, 5.0, 3.0)
    assert fast.read().gyro_volts == 2.5


def test_encoder_wraps():
    v = vehicle()
    counts = []
    v.write(Outputs(3.0, 3.0, False, False))
    for _ in range(400):  # 20 s at 0.11 m/s: 2.3 wheel turns
        counts.append(v.read().left_counts)
        v.advance(0.05)
    counts.append(v.read().left_counts)
    assert all(0 <= c < 4096 for c in counts)
    pairs = list(itertools.pairwise(counts))
    assert sum(1 for a, b in pairs if b < a) >= 2  # 2.3 turns from a random phase
    unwrapped = sum(unwrap_counts(a, b, 4096) for a, b in pairs)
    assert unwrapped * math.pi * 0.30 / 4096 == pytest.approx(v.truth.x_m, abs=0.001)


def test_periods_jitter_within_five_ms():
    v = PhysicalVehicle(paper_profile(), np.random.default_rng(3))
    periods = v.periods()
    sample = [next(periods) for _ in range(2000)]
    assert min(sample) >= 0.045 and max(sample) <= 0.055
    assert np.std(sample) > 0.002
    assert np.mean(sample) == pytest.approx(0.05, abs=2e-4)
    still = PhysicalVehicle(IDEAL, np.random.default_rng(3)).periods()
    assert {next(still) for _ in range(10)} == {0.05}


def test_same_seed_same_run_bit_for_bit():
    def trace(seed):
        v = PhysicalVehicle(paper_profile(), np.random.default_rng(seed))
        out = []
        v.write(Outputs(2.0, 2.5, False, False))
        for dt, _ in zip(v.periods(), range(200), strict=False):
            out.append(v.read())
            v.advance(dt)
        return out, v.truth

    assert trace(7) == trace(7)
    assert trace(7) != trace(8)


def test_units_differ_within_tolerances():
    p = paper_profile()
    units = [p.sample_unit(np.random.default_rng(k)) for k in range(200)]
    d = np.array([u.left_effective_diameter_m for u in units])
    assert d.std() / d.mean() == pytest.approx(0.003, rel=0.3)
    assert len({u.expansion_ref for u in units}) == 200


def test_truth_is_not_in_the_readings():
    # The controller's view has no truth in it: only raw signals.
    r = vehicle().read()
    assert set(dataclasses.asdict(r)) == {
        "left_counts",
        "right_counts",
        "gyro_volts",
        "estop_closed",
        "legs_up",
        "legs_down",
        "fixes",
    }


def test_legs_take_their_travel_time_and_block_motion():
    v = vehicle()
    v.write(Outputs(0.0, 0.0, True, False))
    for _ in range(30):  # 1.5 s of 3 s
        v.advance(0.05)
    r = v.read()
    assert not r.legs_up and not r.legs_down
    for _ in range(40):
        v.advance(0.05)
    assert v.read().legs_down
    drive(v, 5.0, 5.0, 2.0)
    assert v.truth.x_m == 0.0


def test_profile_names():
    assert profile_by_name("paper").name == "paper"
    with pytest.raises(KeyError, match="known profiles: ideal, paper"):
        profile_by_name("nope")
