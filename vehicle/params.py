"""Parameters of the controller core: geometry, sensors, valves, gains, profiles, limits.

Every value lives here, once, in a frozen keyword-only dataclass with its unit in
its name. The paper's values (Matikainen & Lehtinen, VTT) are the defaults. A value
the paper does not give is marked ``assumption`` in its field's comment: it is the
project's own choice and can be revisited (see ``../shared/paper/reading-notes.md``,
"What the paper does not give").
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

__all__ = [
    "CONTROLLERS",
    "ControllerParams",
    "CurveMoveParams",
    "EncoderParams",
    "FusionParams",
    "GeometryParams",
    "GyroParams",
    "LegParams",
    "LinearMoveParams",
    "RegulatorGains",
    "SensorCheckParams",
    "ValveCurve",
]


@dataclass(frozen=True, kw_only=True)
class GeometryParams:
    """Geometry of the carrier used by the estimators and the kinematics."""

    wheel_diameter_m: float = 0.30  # D of eq. (1); assumption (models.md suggests 0.30 m)
    track_distance_m: float = 0.80  # r of eq. (3)-(5); assumption (models.md suggests 0.80 m)
    # R_x, R_y of eq. (15)-(16): the displacement of a 90° left turn from (0, 0, 0°),
    # measured by the paper at the 1.5 m radius: (1.8 m, 1.5 m). They scale with the
    # commanded radius (plan-format.md), so they are stored as ratios to it.
    turn_along_ratio: float = 1.8 / 1.5  # paper: R_x = 1.8 m at R = 1.5 m
    turn_cross_ratio: float = 1.5 / 1.5  # paper: R_y = 1.5 m at R = 1.5 m
    # A calibrated unit's effective diameters, each track its own (trackpilot
    # calibrate); None: the drawing's ``wheel_diameter_m``.
    left_wheel_diameter_m: float | None = None
    right_wheel_diameter_m: float | None = None

    @property
    def left_diameter_m(self) -> float:
        return self.left_wheel_diameter_m or self.wheel_diameter_m

    @property
    def right_diameter_m(self) -> float:
        return self.right_wheel_diameter_m or self.wheel_diameter_m

    # A calibrated unit may turn right differently from left (its tracks and valves
    # differ); None: the right turn mirrors the left.
    right_turn_along_ratio: float | None = None
    right_turn_cross_ratio: float | None = None

    def turn_displacement_m(self, radius_m: float, direction: int = 1) -> tuple[float, float]:
        """(R_x, R_y) of eq. (15)-(16) for a turn at ``radius_m``, left (+1) or right (-1)."""
        if direction < 0:
            along = self.right_turn_along_ratio or self.turn_along_ratio
            cross = self.right_turn_cross_ratio or self.turn_cross_ratio
            return (along * radius_m, cross * radius_m)
        return (self.turn_along_ratio * radius_m, self.turn_cross_ratio * radius_m)


@dataclass(frozen=True, kw_only=True)
class EncoderParams:
    """The 12-bit absolute encoder on each driving wheel (eq. 1)."""

    counts_per_turn: int = 4096  # 12 bits; the paper divides by 4095, its largest output
    # Fastest physical track speed: the valves give about 0.2 m/s at 5 V, so anything
    # well above that in one sample is a jump, not motion. Assumption: 2.5x margin.
    max_track_speed_mps: float = 0.5
    # Consecutive failed reads tolerated (the next good read spans the gap, so no
    # distance is lost) before the encoder is declared faulty. Assumption.
    max_missed_reads: int = 3
    # The hydraulic drive cannot change a track's speed faster than this; a larger
    # change between two readings (beyond one count of quantisation each) is a noisy
    # encoder. Assumption: 0.2 m/s reached in about 0.2 s is 1 m/s², with margin.
    max_track_accel_mps2: float = 1.5


@dataclass(frozen=True, kw_only=True)
class GyroParams:
    """The gas rate gyroscope: ±2.5 V for ±50 °/s (paper, section 2)."""

    full_scale_volts: float = 2.5
    full_scale_rate_radps: float = math.radians(50.0)
    # The gyro's scale: what it reads per unit of true rate (1 by its data sheet; a
    # calibrated unit's own value from trackpilot calibrate).
    scale: float = 1.0
    # How fast the bias drifts (the paper saw 1.98 °/s per hour): the estimate made at
    # rest is carried forward at this rate while the vehicle moves. 0 by the data
    # sheet; a calibrated unit's own value from trackpilot calibrate.
    drift_radps_per_s: float = 0.0
    # A reading this close to full scale is saturated: the true rate is unknown.
    saturation_fraction: float = 0.98  # assumption
    # The paper averages the ten samples before a move; when the vehicle has stood
    # longer we average more (the bias error falls as 1/sqrt(samples)).
    bias_min_samples: int = 10  # paper
    bias_max_samples: int = (
        1200  # 60 s at 50 ms; assumption (drift ~2 °/s/h makes older data stale)
    )
    # Samples taken right after stopping still see the vehicle rocking. Assumption.
    rest_settle_s: float = 0.25


@dataclass(frozen=True, kw_only=True)
class ValveCurve:
    """One track's valve characteristic (paper Fig. 1): track speed against valve volts.

    Piecewise linear with a dead band: no motion for ``|u| <= dead_band_volts``, then
    speed rising linearly to ``speed_at_max_mps`` at ``max_volts``. The curve is not
    given numerically in the text: the numbers are assumptions (models.md's starting
    values), to be replaced by the measured curve of each track.
    """

    dead_band_volts: float = 0.5  # assumption
    speed_at_max_mps: float = 0.20  # assumption: 0.20 m/s at 5 V
    max_volts: float = 5.0  # paper: the valve input is limited to ±5 V
    # An order below this is "stop": avoids a valve chattering across its dead band
    # around zero speed. Assumption.
    min_speed_mps: float = 0.002

    @property
    def gain_mps_per_volt(self) -> float:
        """Slope of the curve outside the dead band."""
        return self.speed_at_max_mps / (self.max_volts - self.dead_band_volts)


@dataclass(frozen=True, kw_only=True)
class RegulatorGains:
    """Gains of an incremental PI regulator, eq. (6) or (12)."""

    kp: float  # dimensionless (output per unit of error)
    ki_per_s: float  # integral gain, 1/s (multiplied by the period T)


@dataclass(frozen=True, kw_only=True)
class LinearMoveParams:
    """Linear moves (paper 3.3) and their heading hold, eq. (8)."""

    cruise_speed_mps: float = 0.07  # paper
    ramp_time_s: float = 1.5  # paper: accelerated to cruise speed over 1.5 s
    creep_speed_mps: float = 0.01  # assumption: "decelerate to a certain value"
    creep_distance_m: float = 0.01  # assumption: distance driven at creep speed
    # Gains of eq. (8): K_PL^ω (dimensionless) and K_PL^Ω (1/s). Assumptions.
    k_omega: float = 0.5
    k_heading_per_s: float = 0.6
    # Most angular speed the heading hold may order: a straight line is no place for
    # a sharp correction. Assumption.
    max_omega_radps: float = 0.05


@dataclass(frozen=True, kw_only=True)
class CurveMoveParams:
    """Curved moves (paper 3.4) and the angular speed PI, eq. (12)-(13)."""

    cruise_rate_radps: float = 0.045  # paper
    radius_m: float = 1.5  # paper
    ramp_time_s: float = 1.5  # assumption: the paper gives a ramp but not its length
    closing_rate_radps: float = 0.01  # assumption: "a closing speed near the final heading"
    closing_angle_rad: float = math.radians(1.0)  # assumption: turned at closing speed
    gains: RegulatorGains = field(
        default_factory=lambda: RegulatorGains(kp=0.3, ki_per_s=0.8)  # assumption
    )


@dataclass(frozen=True, kw_only=True)
class LegParams:
    """Support legs: one output to lower, one to raise, an end switch at each end."""

    timeout_s: float = 15.0  # assumption: hydraulic legs take a few seconds


@dataclass(frozen=True, kw_only=True)
class SensorCheckParams:
    """Plausibility checks of the sensors against each other (all assumptions).

    A sensor fault must be flagged, not integrated (reliability.md). Each check
    compares a sensor with what the rest of the vehicle says, over a short window,
    so that one odd reading does not stop a mission but a failed sensor does.
    """

    # An encoder that shows no motion while its track is ordered at least this fast
    # for this long is stuck (the valves' lag is about 0.2 s).
    stuck_order_mps: float = 0.02
    stuck_after_s: float = 0.5
    # In a curve, once started, the gyro must agree with the tracks: the ratio
    # gyro rate / track rate is 1/χ, with χ the skid-steering expansion factor
    # (1.1-1.5 on hard floors). Outside [min, max] for ``gyro_disagree_after_s``
    # the gyro is not measuring the vehicle (stuck, dead).
    gyro_track_min_ratio: float = 0.4
    gyro_track_max_ratio: float = 1.6
    gyro_check_min_track_radps: float = 0.01  # below this the ratio means nothing
    gyro_disagree_after_s: float = 0.5
    # A turn starting with slack in its tracks turns the wheels (and encoders) up to
    # about 1.4 s before the body rotates: the ratio is not judged before this.
    gyro_check_from_s: float = 2.0
    # With both encoders still, the vehicle does not rotate: a gyro that says it does,
    # by more than this for ``gyro_still_after_s``, is stuck or failing. It must fire
    # before the bias estimator (settle + ten samples, 0.75 s) would absorb the error.
    gyro_still_limit_radps: float = math.radians(1.0)
    gyro_still_after_s: float = 0.4
    # The rate of a 1000 kg carrier changes slowly: the RMS of the difference between
    # consecutive gyro samples over the window is the gyro's noise (√2·σ). Above
    # this limit the gyro is failing. The paper's own curve results bound a working
    # one's noise to a few hundredths of °/s a sample (docs/simulator.md: 0.2 °/s
    # would leave a 90° turn 164 mm off, the paper ±30 mm); the lag-free ideal test
    # plant shows up to 1.5 °/s of real rate chatter.
    gyro_noise_limit_radps: float = math.radians(3.0)
    gyro_noise_window: int = 10


@dataclass(frozen=True, kw_only=True)
class FusionParams:
    """The filter that fuses external measurements with dead reckoning (vehicle/fusion.py).

    The dead-reckoning uncertainties are the simulated ``paper`` profile's spreads as
    random walks (assumptions: the real errors are partly systematic, which the
    calibration removes; these are their sizes per metre or radian).
    """

    start_sigma_m: float = 0.002  # the operator's start pose, 1σ per axis
    start_sigma_rad: float = math.radians(0.1)
    # At power-up nobody has told the controller where it stands: its estimate is a
    # placeholder with this uncertainty until a set pose, or measurements bring the
    # position and heading under ``known_sigma_m`` and ``known_sigma_rad`` (1σ).
    unknown_sigma_m: float = 100.0
    unknown_sigma_rad: float = math.pi
    known_sigma_m: float = 0.05
    known_sigma_rad: float = math.radians(1.0)
    bias_sigma_radps: float = math.radians(0.01)  # residual bias after the estimate at rest
    bias_walk_var_radps2_per_s: float = math.radians(0.002) ** 2  # bias instability
    line_along_var_m2_per_m: float = 0.003**2  # 0.3 % of the wheel diameter
    line_cross_var_m2_per_m: float = 0.001**2
    line_heading_var_rad2_per_m: float = 0.006**2  # a 0.2 % diameter difference over 0.8 m
    curve_position_var_m2_per_rad: float = 0.02**2  # R_x, R_y vary with the floor
    curve_heading_var_rad2_per_rad: float = 0.01**2  # gyro scale and A/D
    heading_var_rad2_per_s: float = 0.0  # heading noise while standing (none: legs down)
    # The tracks' slack is known only to its unit's spread (the profile: 20 % of 16 mm):
    # the wheel travel a gap absorbs after a reversal is that uncertain, along and, the
    # two tracks' gaps differing, in heading (a few milliradians a reversal).
    slack_sigma_m: float = 0.2 * 0.016
    # A measurement further than this from the estimate (squared Mahalanobis
    # distance) is an outlier or a wrong landmark: rejected and reported (5σ).
    gate_chi2: float = 25.0
    # How far back a measurement may have been taken: the total station's latency
    # is tens of milliseconds; a robot's sighting at rest may take a second or two.
    history_s: float = 3.0


@dataclass(frozen=True, kw_only=True)
class ImprovedParams:
    """Options beyond the paper's controller (issue 8, "drive better"); each off at 0.

    - ``slack_m``: the tracks' slack (backlash). After a change of a track's
      direction, the first ``slack_m`` of wheel travel turns the wheel in its gap
      without moving the vehicle, so the estimate does not count it (half of it at
      power-up, when where the gap stands is unknown). This is the paper's manual
      slack take-up, done in software before every move and after every reversal.
    - ``cross_track_per_m``: a line holds the line itself, not only its starting
      heading: eq. (8) gains ``K_y·(lateral offset from the line)``, so that a small
      heading error does not become a lateral error growing with distance.
    - ``turn_bias_samples``: a turn waits for at least this many samples at rest for
      its gyro bias (the paper's ten leave an error of the A/D's size).
    - ``fusion``: external measurements (a total station, the robot's sightings of
      landmarks) are fused with dead reckoning by an EKF (``vehicle/fusion.py``);
      without it the controller refuses them.
    - ``expansion_per_mps``: eq. (11) with skid. A skid-steered body turns by the
      tracks' difference over ``B·χ``, not ``B``: the instantaneous centres of
      rotation spread with the turning speed (Martínez, Mandow et al. 2005), as
      ``χ = 1 + expansion_per_mps·|v_r - v_l|`` up to ``expansion_max``. The paper's
      eq. (11) (χ = 1) over-counts every correcting rotation a line makes;
      ``trackpilot calibrate`` measures the unit's growth from its turns, where the
      gyro gives the rotation and the tracks their difference.

    With ``slack_m`` set, the first move after power-up begins with a physical
    take-up (below); afterwards the gap's place is known and followed.
    """

    slack_m: float = 0.0
    cross_track_per_m: float = 0.0
    turn_bias_samples: int = 0
    fusion: FusionParams | None = None
    # Physical take-up at power-up, where the gap stands unknown: each track in turn
    # creeps in the first move's direction until the gyro sees the vehicle pivot on
    # it; the gap is then known. Assumptions: creep and pivot threshold.
    takeup_speed_mps: float = 0.01
    takeup_pivot_radps: float = math.radians(0.2)
    expansion_per_mps: float = 0.0  # s/m; 0: the paper's eq. (11)
    expansion_max: float = 1.6  # models.md: χ 1.1-1.5 on hard floors
    # The skid's other half: the centre of rotation sits this far ahead of the
    # tracks' midpoint, so a rotation in a line slides the body sideways by
    # -icr_offset_m·Δθ (eq. 9-10 without it put the correction's skid into the error).
    icr_offset_m: float = 0.0

    @property
    def holds_line(self) -> bool:
        """Whether a line's planned line (``Line.reference``) is held, not only its heading."""
        return self.cross_track_per_m > 0


# The controller cores a vehicle can run: the paper's, and the improved one.
CONTROLLERS = ("paper", "improved")


def improved_params() -> ImprovedParams:
    """The improved controller's settings (assumptions: the paper profile's nominal
    16 mm slack; a cross-track gain that closes an offset over a few metres; χ = 1.1
    at the 0.04 m/s track difference of the paper's 1.5 m curve and the centre of
    rotation 0.15 m ahead, models.md, until a calibration measures the unit's)."""
    return ImprovedParams(
        slack_m=0.016,
        cross_track_per_m=0.6,
        turn_bias_samples=60,
        fusion=FusionParams(),
        expansion_per_mps=0.1 / 0.04,
        icr_offset_m=0.15,
    )


@dataclass(frozen=True, kw_only=True)
class ControllerParams:
    """All parameters of the controller core, in one place."""

    geometry: GeometryParams = field(default_factory=GeometryParams)
    encoder: EncoderParams = field(default_factory=EncoderParams)
    gyro: GyroParams = field(default_factory=GyroParams)
    valve_left: ValveCurve = field(default_factory=ValveCurve)
    valve_right: ValveCurve = field(default_factory=ValveCurve)
    track_gains: RegulatorGains = field(
        default_factory=lambda: RegulatorGains(kp=0.5, ki_per_s=4.0)  # eq. (6); assumption
    )
    linear: LinearMoveParams = field(default_factory=LinearMoveParams)
    curve: CurveMoveParams = field(default_factory=CurveMoveParams)
    legs: LegParams = field(default_factory=LegParams)
    checks: SensorCheckParams = field(default_factory=SensorCheckParams)
    # A move is complete once both tracks have read below this speed for
    # ``stopped_hold_s``: the command is reported done only with the vehicle at rest.
    stopped_speed_mps: float = 0.001  # assumption
    stopped_hold_s: float = 0.2  # assumption
    # A stop must not take longer than this (the tracks still turning after the
    # orders went to zero is a fault). Assumption.
    stop_timeout_s: float = 3.0
    nominal_period_s: float = 0.05  # paper: 50 ms
    # A period longer than this means the loop stalled: stop. ArduPilot treats a main
    # loop stalled for 200 ms as a failure (reliability.md). Assumption.
    max_period_s: float = 0.2
    # The paper's controller by default; ``improved_params()`` for the improved one.
    improved: ImprovedParams = field(default_factory=ImprovedParams)
