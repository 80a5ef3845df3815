"""Differential-drive geometry: body velocities to wheel speeds and back.

The paper's wheel matrix (Eq:Kinematicofvehicle, read with the wheels' linear rim speeds, see
controller-notes.md) is u_v = (v_r + v_l) / 2, u_omega = (v_r - v_l) / l. On the bus the wheels
speak in rad/s of the wheel, so each conversion goes through that wheel's effective radius:
the nominal radius times a per-wheel calibration multiplier (as ROS 2's diff_drive_controller's
``left_wheel_radius_multiplier`` / ``right_wheel_radius_multiplier``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from daemon.core.command import Command
from daemon.core.params import param


@dataclass(frozen=True, slots=True)
class Vehicle:
    """Chair geometry. WHILL Model C defaults: track 0.5 m, wheel radius 0.133 m."""

    track_m: float = param(
        0.5, unit="m", lo=0.2, hi=1.5, doc="distance between the drive wheels' contact points (l)"
    )
    wheel_radius_m: float = param(
        0.133, unit="m", lo=0.05, hi=0.5, doc="nominal drive wheel radius (R, R_v in the paper)"
    )
    left_radius_multiplier: float = param(
        1.0, lo=0.8, hi=1.2, doc="calibration: effective left radius / nominal radius"
    )
    right_radius_multiplier: float = param(
        1.0, lo=0.8, hi=1.2, doc="calibration: effective right radius / nominal radius"
    )
    motor_time_constant_s: float = param(
        0.1, unit="s", lo=0.005, hi=1.0, doc="first-order time constant of the wheel motors"
    )

    @property
    def left_radius_m(self) -> float:
        return self.wheel_radius_m * self.left_radius_multiplier

    @property
    def right_radius_m(self) -> float:
        return self.wheel_radius_m * self.right_radius_multiplier


def geometry_usable(vehicle: Vehicle) -> bool:
    """Track and both effective radii finite and positive: the conversions below are defined."""
    values = (vehicle.track_m, vehicle.left_radius_m, vehicle.right_radius_m)
    return all(math.isfinite(x) and x > 0.0 for x in values)


def wheel_speeds_radps(command: Command, vehicle: Vehicle) -> tuple[float, float]:
    """(left, right) wheel angular speeds in rad/s for a body command."""
    half_track_m = vehicle.track_m / 2.0
    left_rim_mps = command.v_mps - command.omega_radps * half_track_m
    right_rim_mps = command.v_mps + command.omega_radps * half_track_m
    return left_rim_mps / vehicle.left_radius_m, right_rim_mps / vehicle.right_radius_m


def body_from_wheels(left_radps: float, right_radps: float, vehicle: Vehicle) -> Command:
    """Body velocities from wheel angular speeds (the inverse of ``wheel_speeds_radps``)."""
    left_rim_mps = left_radps * vehicle.left_radius_m
    right_rim_mps = right_radps * vehicle.right_radius_m
    return Command(
        v_mps=(right_rim_mps + left_rim_mps) / 2.0,
        omega_radps=(right_rim_mps - left_rim_mps) / vehicle.track_m,
    )
