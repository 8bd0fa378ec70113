"""Parameters of the simulated track vehicle: one frozen dataclass, and per-unit variation.

The physics and starting values follow ``../shared/design/models.md``; the ``paper``
profile is calibrated so that the paper's controller, driving it, lands near the
paper's results (``docs/simulator.md`` gives every choice and the resulting
table). A real vehicle differs from its drawing: ``Tolerances`` are the 1σ
unit-to-unit spreads of the systematic parameters, and ``sample_unit`` draws one
unit from them, so that repeated runs differ as real vehicles do.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

__all__ = ["SlipRegion", "Tolerances", "VehicleProfile", "paper_profile", "profile_by_name"]


@dataclass(frozen=True, kw_only=True)
class SlipRegion:
    """An axis-aligned floor region with more slip (dust, a wet screed, plastic sheet)."""

    x_min_m: float
    y_min_m: float
    x_max_m: float
    y_max_m: float
    expansion_scale: float = 2.0  # multiplies (χ - 1): the turn slips this much more
    longitudinal_slip: float = 0.01  # fraction of track speed lost to the floor

    def contains(self, x_m: float, y_m: float) -> bool:
        """True when the point lies inside the region."""
        return self.x_min_m <= x_m <= self.x_max_m and self.y_min_m <= y_m <= self.y_max_m


@dataclass(frozen=True, kw_only=True)
class Tolerances:
    """1σ unit-to-unit spread of each systematic parameter (zero: every unit identical)."""

    wheel_diameter_frac: float = 0.0  # common scale of both effective diameters
    wheel_diameter_diff_frac: float = 0.0  # left/right difference of the effective diameters
    valve_gain_frac: float = 0.0  # per track
    dead_band_volts: float = 0.0  # per track
    expansion: float = 0.0  # χ at the reference turning speed
    icr_offset_m: float = 0.0
    gyro_scale_frac: float = 0.0
    gyro_bias_radps: float = 0.0  # turn-on bias
    gyro_drift_radps_per_s: float = 0.0  # bias drift rate over a mission
    slack_frac: float = 0.0  # per track, as a fraction of the nominal gap


@dataclass(frozen=True, kw_only=True)
class VehicleProfile:
    """Every parameter of the simulated vehicle, with its unit in its name."""

    name: str = "paper"
    # --- geometry: what the tracks really do on the floor
    nominal_wheel_diameter_m: float = 0.30  # what the encoder's wheel is drawn as
    left_effective_diameter_m: float = 0.30  # rolling diameter on the floor
    right_effective_diameter_m: float = 0.30
    track_distance_m: float = 0.80
    footprint_length_m: float = 2.2
    footprint_width_m: float = 1.3
    # --- valves and hydraulic drive, per track (models.md: dead band, gain, lag)
    left_dead_band_volts: float = 0.5
    right_dead_band_volts: float = 0.5
    left_speed_at_max_mps: float = 0.20 * (1.0 - 0.01)  # 2 % asymmetry, left slower
    right_speed_at_max_mps: float = 0.20 * (1.0 + 0.01)
    max_volts: float = 5.0
    lag_s: float = 0.2  # first-order lag of each track drive
    # --- slack between the driving wheel (with the encoder) and the ground
    left_slack_m: float = 0.016
    right_slack_m: float = 0.016
    # --- skid steering (Mandow et al. 2007): ICR expansion χ grows with turning
    expansion_ref: float = 1.1  # χ at the reference track-speed difference
    expansion_ref_dv_mps: float = 0.04  # |v_r - v_l| of the paper's 1.5 m curve
    expansion_max: float = 1.6
    icr_offset_m: float = 0.15  # longitudinal ICR offset: lateral skid v_y = -x_icr·ω
    slip_regions: tuple[SlipRegion, ...] = ()
    # --- the gyro: scale, bias, drift, noise, A/D, saturation
    gyro_full_scale_volts: float = 2.5
    gyro_full_scale_rate_radps: float = math.radians(50.0)
    gyro_scale_error: float = 0.0
    gyro_bias_radps: float = math.radians(0.3)
    # Power-up to power-up: the bias a gyro comes up with varies around the unit's.
    gyro_turn_on_bias_radps: float = 0.0
    gyro_drift_radps_per_s: float = 0.0  # bias drift rate; the paper saw 1.98 °/s per hour
    gyro_bias_walk_radps_per_sqrt_s: float = math.radians(0.002)  # bias instability
    gyro_noise_radps: float = math.radians(0.02)  # white noise, σ of one 50 ms sample
    adc_volts_per_count: float = 10.0 / 4096  # RTI-820: 12 bits over ±5 V (assumption)
    # --- the encoders
    counts_per_turn: int = 4096
    # --- the loop: 50 ms on 5 ms clock ticks, so 50 ± 5 ms
    period_s: float = 0.05
    period_jitter_s: float = 0.005
    internal_step_s: float = 0.01  # truth is integrated at this finer step
    # --- the legs
    leg_travel_s: float = 3.0
    # --- unit-to-unit variation
    tolerances: Tolerances = field(default_factory=Tolerances)

    def sample_unit(self, rng: np.random.Generator) -> VehicleProfile:
        """One unit of this design: each systematic parameter drawn from its tolerance."""
        t = self.tolerances
        z = rng.standard_normal(13)
        common = 1.0 + t.wheel_diameter_frac * z[0]
        diff = t.wheel_diameter_diff_frac * z[1]
        return replace(
            self,
            name=f"{self.name} (unit)",
            left_effective_diameter_m=self.left_effective_diameter_m * common * (1 - diff / 2),
            right_effective_diameter_m=self.right_effective_diameter_m * common * (1 + diff / 2),
            left_speed_at_max_mps=self.left_speed_at_max_mps * (1 + t.valve_gain_frac * z[2]),
            right_speed_at_max_mps=self.right_speed_at_max_mps * (1 + t.valve_gain_frac * z[3]),
            left_dead_band_volts=max(0.0, self.left_dead_band_volts + t.dead_band_volts * z[4]),
            right_dead_band_volts=max(0.0, self.right_dead_band_volts + t.dead_band_volts * z[5]),
            expansion_ref=max(1.0, self.expansion_ref + t.expansion * z[6]),
            icr_offset_m=self.icr_offset_m + t.icr_offset_m * z[7],
            gyro_scale_error=self.gyro_scale_error + t.gyro_scale_frac * z[8],
            gyro_bias_radps=self.gyro_bias_radps + t.gyro_bias_radps * z[9],
            gyro_drift_radps_per_s=self.gyro_drift_radps_per_s + t.gyro_drift_radps_per_s * z[10],
            left_slack_m=max(0.0, self.left_slack_m * (1 + t.slack_frac * z[11])),
            right_slack_m=max(0.0, self.right_slack_m * (1 + t.slack_frac * z[12])),
            tolerances=Tolerances(),
        )


def paper_profile() -> VehicleProfile:
    """The ``paper`` profile: calibrated against the paper's results (docs/simulator.md)."""
    return VehicleProfile(
        name="paper",
        # Assumption: about one step of the 12-bit A/D (0.05 °/s) from power-up to power-up.
        gyro_turn_on_bias_radps=math.radians(0.05),
        tolerances=Tolerances(
            wheel_diameter_frac=0.003,
            wheel_diameter_diff_frac=0.002,
            valve_gain_frac=0.03,
            dead_band_volts=0.05,
            expansion=0.002,
            icr_offset_m=0.002,
            gyro_scale_frac=0.002,
            gyro_bias_radps=math.radians(0.1),
            gyro_drift_radps_per_s=math.radians(1.98) / 3600.0,  # the paper's figure as 1σ
            slack_frac=0.2,
        ),
    )


def ideal_profile() -> VehicleProfile:
    """No variation, no noise, no slack, no slip: the physical model's ideal corner."""
    return VehicleProfile(
        name="ideal",
        left_speed_at_max_mps=0.20,
        right_speed_at_max_mps=0.20,
        left_slack_m=0.0,
        right_slack_m=0.0,
        expansion_ref=1.0,
        icr_offset_m=0.0,
        gyro_bias_radps=0.0,
        gyro_turn_on_bias_radps=0.0,
        gyro_drift_radps_per_s=0.0,
        gyro_bias_walk_radps_per_sqrt_s=0.0,
        gyro_noise_radps=0.0,
        period_jitter_s=0.0,
    )


_PROFILES = {"paper": paper_profile, "ideal": ideal_profile}


def profile_by_name(name: str) -> VehicleProfile:
    """A named profile; raises ``KeyError`` naming the known ones."""
    try:
        return _PROFILES[name]()
    except KeyError:
        known = ", ".join(sorted(_PROFILES))
        raise KeyError(f"no vehicle profile {name!r}; known profiles: {known}") from None
