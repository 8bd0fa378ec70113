"""A unit's calibration: its own systematic parameters, applied to the controller core.

``trackpilot calibrate`` estimates them from runs with measured poses and writes
them as a small JSON file (the vehicle profile); ``trackpilot run --calibration``,
``sim umbmark``/``sim paper`` and ``predict`` take it. The values replace the
drawing's: each track's effective wheel diameter (eq. 1), the track distance
(eq. 11), the turn's displacement ratios R_x/R, R_y/R (eq. 15-16) for left and right
turns, the gyro's scale and drift, and eq. (11)'s skid growth (the improved
controller's).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, replace
from pathlib import Path

from vehicle.errors import ExitCode, TrackpilotError
from vehicle.params import ControllerParams

__all__ = ["CalibrationError", "VehicleCalibration", "apply_calibration", "calibration_sigma"]

FORMAT = "trackpilot-calibration-1"

# What a calibration may say before it is refused as a mistake: a few per cent from
# the drawing for diameters and the gyro, a quarter for the turn's ratios.
_LIMITS = {
    "left_wheel_diameter_m": (0.1, 1.0),
    "right_wheel_diameter_m": (0.1, 1.0),
    "track_distance_m": (0.2, 3.0),
    "turn_along_ratio": (0.5, 2.0),
    "turn_cross_ratio": (0.5, 2.0),
    "right_turn_along_ratio": (0.5, 2.0),
    "right_turn_cross_ratio": (0.5, 2.0),
    "gyro_scale": (0.8, 1.2),
    "gyro_drift_radps_per_s": (-1e-3, 1e-3),  # ±200 °/s per hour: beyond any gas gyro
}


# χ = 1 + k·|Δv|: beyond 20 s/m a 0.04 m/s turn would skid with χ = 1.8, past any floor.
MAX_EXPANSION_PER_MPS = 20.0


class CalibrationError(TrackpilotError):
    """A calibration file that cannot be used; the message says why."""

    exit_code = ExitCode.USAGE


@dataclass(frozen=True, kw_only=True)
class VehicleCalibration:
    """The calibrated parameters (SI units, as their names say)."""

    left_wheel_diameter_m: float
    right_wheel_diameter_m: float
    track_distance_m: float
    turn_along_ratio: float  # left turns
    turn_cross_ratio: float
    right_turn_along_ratio: float
    right_turn_cross_ratio: float
    gyro_scale: float
    gyro_drift_radps_per_s: float
    # Eq. (11)'s skid growth, s/m (the improved controller's; None: not measured).
    expansion_per_mps: float | None = None

    @staticmethod
    def of(params: ControllerParams) -> VehicleCalibration:
        """The parameters a controller runs with now."""
        g = params.geometry
        return VehicleCalibration(
            left_wheel_diameter_m=g.left_diameter_m,
            right_wheel_diameter_m=g.right_diameter_m,
            track_distance_m=g.track_distance_m,
            turn_along_ratio=g.turn_along_ratio,
            turn_cross_ratio=g.turn_cross_ratio,
            right_turn_along_ratio=g.right_turn_along_ratio or g.turn_along_ratio,
            right_turn_cross_ratio=g.right_turn_cross_ratio or g.turn_cross_ratio,
            gyro_scale=params.gyro.scale,
            gyro_drift_radps_per_s=params.gyro.drift_radps_per_s,
            expansion_per_mps=params.improved.expansion_per_mps or None,
        )

    def to_json(self) -> dict[str, float | str]:
        return {"format": FORMAT, **asdict(self)}

    def to_json_values(self) -> dict[str, float]:
        return asdict(self)

    def save(self, path: Path, extra: dict[str, object] | None = None) -> None:
        path.write_text(
            json.dumps({**self.to_json(), **(extra or {})}, indent=1) + "\n", encoding="utf-8"
        )

    @staticmethod
    def load(path: Path) -> VehicleCalibration:
        """Read a calibration file; :class:`CalibrationError` saying what is wrong."""
        data = _read_json(path)
        if not isinstance(data, dict) or data.get("format") != FORMAT:
            raise CalibrationError(
                f'{path} is not a trackpilot calibration (no "format": "{FORMAT}"); '
                "make one with `trackpilot calibrate RUN_DIR ... -o FILE`"
            )
        values = {}
        for key, (low, high) in _LIMITS.items():
            value = data.get(key)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise CalibrationError(f"{path}: '{key}' must be a number")
            if not (math.isfinite(value) and low <= value <= high):
                raise CalibrationError(
                    f"{path}: '{key}' is {value}, outside [{low}, {high}]: not a plausible "
                    "calibration; calibrate again"
                )
            values[key] = float(value)
        expansion = data.get("expansion_per_mps")
        if expansion is not None and (
            isinstance(expansion, bool)
            or not isinstance(expansion, int | float)
            or not (math.isfinite(expansion) and 0.0 <= expansion <= MAX_EXPANSION_PER_MPS)
        ):
            raise CalibrationError(
                f"{path}: 'expansion_per_mps' is {expansion!r}, not a number in "
                f"[0, {MAX_EXPANSION_PER_MPS:g}] s/m (or null); calibrate again"
            )
        return VehicleCalibration(
            **values, expansion_per_mps=None if expansion is None else float(expansion)
        )


def _read_json(path: Path) -> object:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise CalibrationError(f"cannot read {path}: {exc.strerror or exc}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise CalibrationError(f"{path} is not JSON: {exc}") from None


def calibration_sigma(path: Path) -> dict[str, float]:
    """The 1σ of each calibrated value, from the fit that ``trackpilot calibrate`` writes
    beside them (``"fit"``); empty for a calibration without one (taken as exact)."""
    data = _read_json(path)
    fit = data.get("fit") if isinstance(data, dict) else None
    parameters = fit.get("parameters") if isinstance(fit, dict) else None
    if not isinstance(parameters, dict):
        return {}
    sigma = {}
    for key in _LIMITS:
        entry = parameters.get(key)
        value = entry.get("sigma") if isinstance(entry, dict) else None
        if value is None:
            continue
        if (
            isinstance(value, bool)
            or not isinstance(value, int | float)
            or not (math.isfinite(value) and value >= 0)
        ):
            raise CalibrationError(
                f"{path}: the fit's sigma of '{key}' must be a number >= 0; calibrate again"
            )
        sigma[key] = float(value)
    return sigma


def apply_calibration(params: ControllerParams, cal: VehicleCalibration) -> ControllerParams:
    """``params`` with the calibrated values in place of the drawing's (the skid's growth
    only for a controller whose eq. (11) has it: the improved one)."""
    if cal.expansion_per_mps is not None and params.improved.expansion_per_mps > 0.0:
        params = replace(
            params, improved=replace(params.improved, expansion_per_mps=cal.expansion_per_mps)
        )
    return replace(
        params,
        geometry=replace(
            params.geometry,
            left_wheel_diameter_m=cal.left_wheel_diameter_m,
            right_wheel_diameter_m=cal.right_wheel_diameter_m,
            track_distance_m=cal.track_distance_m,
            turn_along_ratio=cal.turn_along_ratio,
            turn_cross_ratio=cal.turn_cross_ratio,
            right_turn_along_ratio=cal.right_turn_along_ratio,
            right_turn_cross_ratio=cal.right_turn_cross_ratio,
        ),
        gyro=replace(
            params.gyro, scale=cal.gyro_scale, drift_radps_per_s=cal.gyro_drift_radps_per_s
        ),
    )
