"""The one pose type and the one angle wrap of the project.

Every pose, estimated, true (simulated) or planned, is a :class:`Pose`; every
heading that is reported, logged or recorded is wrapped by :func:`wrap_angle` to
(-π, π], so a westward heading reads +180°, never -180° in one place and 181° in
another.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

__all__ = ["CHI2_2D_95", "Pose", "PoseCovariance", "wrap_angle", "wrap_angles"]


def wrap_angle(angle_rad: float) -> float:
    """Wrap an angle to (-π, π]."""
    return math.pi - (math.pi - angle_rad) % (2.0 * math.pi)


def wrap_angles(angles_rad: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """:func:`wrap_angle` of every element (a batch of vehicles, a column of a log)."""
    wrapped: npt.NDArray[np.float64] = np.pi - np.remainder(np.pi - angles_rad, 2.0 * np.pi)
    return wrapped


@dataclass(frozen=True, slots=True)
class Pose:
    """A pose in the site frame: metres, radians counter-clockwise from the x axis."""

    x_m: float
    y_m: float
    heading_rad: float

    def wrapped(self) -> Pose:
        """The same pose with its heading in (-π, π]."""
        return Pose(self.x_m, self.y_m, wrap_angle(self.heading_rad))


# chi-square with two degrees of freedom at 95 %: the circle holding 95 % of the
# position's probability along its worse axis is sqrt(5.991 * largest eigenvalue).
CHI2_2D_95 = 5.991


class PoseCovariance(NamedTuple):
    """The estimate's uncertainty: the position's covariance and the heading's variance."""

    xx_m2: float
    xy_m2: float
    yy_m2: float
    heading_rad2: float

    @property
    def radius95_m(self) -> float:
        """The radius holding the position with 95 % probability along its worse axis."""
        half = 0.5 * (self.xx_m2 + self.yy_m2)
        spread = math.hypot(0.5 * (self.xx_m2 - self.yy_m2), self.xy_m2)
        return math.sqrt(CHI2_2D_95 * max(0.0, half + spread))
