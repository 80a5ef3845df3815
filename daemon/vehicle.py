"""Differential-drive geometry: body velocities to wheel speeds and back.

The paper's wheel matrix (Eq:Kinematicofvehicle, read with the wheels' linear rim speeds, see
controller-notes.md) is u_v = (v_r + v_l) / 2, u_omega = (v_r - v_l) / l. On the bus the wheels
speak in rad/s of the wheel, so each conversion goes through that wheel's effective radius:
the nominal radius times a per-wheel calibration multiplier (as ROS 2's diff_drive_controller's
``left_wheel_radius_multiplier`` / ``right_wheel_radius_multiplier``).
"""

from __future__ import annotations

from dataclasses import dataclass

from daemon.command import Command


@dataclass(frozen=True, slots=True)
class Vehicle:
    """Chair geometry. WHILL Model C defaults: track 0.5 m, wheel radius 0.133 m."""

    track_m: float = 0.5
    wheel_radius_m: float = 0.133
    left_radius_multiplier: float = 1.0
    right_radius_multiplier: float = 1.0

    @property
    def left_radius_m(self) -> float:
        return self.wheel_radius_m * self.left_radius_multiplier

    @property
    def right_radius_m(self) -> float:
        return self.wheel_radius_m * self.right_radius_multiplier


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
