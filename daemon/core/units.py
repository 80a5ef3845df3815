"""Physical constants and angle arithmetic shared by the core, the plant model and the tools."""

from __future__ import annotations

import math

GRAVITY_MPS2 = 9.80665
"""Standard gravity (m/s^2)."""

_TWO_PI = 2.0 * math.pi


def wrap_angle_rad(angle_rad: float) -> float:
    """``angle_rad`` wrapped into (-pi, pi]; NaN for a non-finite angle (never raises).

    ``math.remainder`` is exact, so the wrapped angle carries no rounding of its own.
    """
    if not math.isfinite(angle_rad):
        return math.nan
    wrapped = math.remainder(angle_rad, _TWO_PI)
    return math.pi if wrapped <= -math.pi else wrapped
