"""The body-frame velocity command shared by the controller, the safety gate and the service.

The vehicle model is the paper's unicycle (Eq:Kinematicofvehicle): u = (u_v, u_omega), with
u_v the linear speed along the chair's heading and u_omega the yaw rate, counter-clockwise
positive like psi.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class Command:
    """A body-frame velocity command (Eq:Kinematicofvehicle's input u)."""

    v_mps: float
    omega_radps: float

    def is_finite(self) -> bool:
        return math.isfinite(self.v_mps) and math.isfinite(self.omega_radps)


STOP = Command(0.0, 0.0)
