"""A plain kinematic loop for simulated drivers (tests/tools/test_driver_model.py,
tests/tools/test_population.py): the person, not the chair.

The loop is a unicycle with the user-only stick mapping of controller-notes choice 4
(v = v_max Forward, omega = omega_max (-Side)) and a first-order motor lag, so the tests that
use it need neither the daemon nor the bus.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from daemon.tools.sim.people import HumanDriver, HumanDriverParams
from drivers.whill_sim.stick import JoystickSample

FRAME_US = 10_000


@dataclass(frozen=True, slots=True)
class Pose:
    x_m: float
    y_m: float
    psi_rad: float


def drive(
    route: np.ndarray,
    params: HumanDriverParams,
    seed: int = 0,
    *,
    v_max_mps: float | None = None,
    omega_max_radps: float = 1.5,
    motor_tau_s: float = 0.1,
    duration_s: float = 120.0,
) -> tuple[np.ndarray, list[JoystickSample], HumanDriver]:
    """Close the loop; returns (rows t, x, y, psi, v, forward, side), the samples, the driver."""
    driver = HumanDriver(route, params, np.random.default_rng(seed))
    v_max = params.v_m_mps if v_max_mps is None else v_max_mps
    x, y = float(route[0, 0]), float(route[0, 1])
    psi = math.atan2(route[1, 1] - route[0, 1], route[1, 0] - route[0, 0])
    v = w = 0.0
    dt = FRAME_US * 1e-6
    rows, samples = [], []
    for k in range(round(duration_s / dt)):
        t_us = k * FRAME_US
        s = driver.sample(t_us, Pose(x, y, psi))
        samples.append(s)
        rows.append((t_us * 1e-6, x, y, psi, v, s.forward, s.side))
        if driver.finished and abs(v) < 1e-3:
            break
        follow = 1.0 - math.exp(-dt / motor_tau_s)
        v += (v_max * s.forward - v) * follow
        w += (omega_max_radps * -s.side - w) * follow
        x += v * math.cos(psi) * dt
        y += v * math.sin(psi) * dt
        psi += w * dt
    return np.array(rows), samples, driver


def straight(length_m: float = 20.0) -> np.ndarray:
    """A straight route along +x from the origin, a point every length_m / 200."""
    return np.column_stack((np.linspace(0.0, length_m, 201), np.zeros(201)))
