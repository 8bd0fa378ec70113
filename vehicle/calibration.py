"""A unit's calibration: its own systematic parameters, applied to the controller core.

``trackpilot calibrate`` estimates them from runs with measured poses and writes
them as a small JSON file (the vehicle profile); ``trackpilot run --calibration``,
``sim umbmark``/``sim paper`` and ``predict`` take it. The values replace the
drawing's: each track's effective wheel diameter (eq. 1), the track distance
(eq. 11), the turn's displacement ratios R_x/R, R_y/R (eq. 15-16) for left and right
turns, and the gyro's
scale.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, replace
from pathlib import Path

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


class CalibrationError(Exception):
    """A calibration file that cannot be used; the message says why."""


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
        return VehicleCalibration(**values)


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
    """``params`` with the calibrated values in place of the drawing's."""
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
