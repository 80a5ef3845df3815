"""The driver population (daemon.tools.sim.population) on the full daemon and chair.

Every profile drives both of the paper's routes at a moderate v_m through the shipped
configuration (only v_m and the full-forward speed set to it, both inside their shipped
ranges), and finishes; a novice without preview lets go for steering trouble at the spiral's
square corners at the chair's top speed, and not on a straight at the same speed. Each drive
is a few seconds of wall time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pytest

from daemon.config.settings import load_config
from daemon.tools.sim.people import HumanDriver
from daemon.tools.sim.population import PROFILES, driver_params
from daemon.tools.sim.routes import Route, route_length_m, spiral_route
from daemon.tools.sim.simulation import SimResult, Simulation, make_route
from drivers.whill_sim.stick import JoystickSample, PoseLike

MODERATE_V_M_MPS = 1.0
TOP_V_M_MPS = 6.0 / 3.6  # the shipped v_m: the WHILL's 6 km/h


@dataclass
class Watched:
    """A driver whose every sample is recorded with its trouble let-go count and progress."""

    driver: HumanDriver
    rows: list[tuple[float, float, int, float]] = field(default_factory=list)

    @property
    def finished(self) -> bool:  # the simulation ends the drive on it
        return self.driver.finished

    def sample(self, t_us: int, truth: PoseLike) -> JoystickSample:
        s = self.driver.sample(t_us, truth)
        radius = math.hypot(s.forward, s.side)
        self.rows.append(
            (t_us * 1e-6, radius, self.driver.trouble_releases, self.driver.progress_m)
        )
        return s


def _drive(
    name: str, route: Route, v_m_mps: float, seed: int = 1, *, assist: bool = True
) -> tuple[SimResult, Watched]:
    overrides = [f"controller.v_m={v_m_mps:.6g}", f"controller.v_max_mps={v_m_mps:.6g}"]
    if not assist:
        overrides.append("controller.n=1")
    cfg = load_config(None, overrides, simulation=True)
    params = driver_params(PROFILES[name], v_m_mps)
    watched = Watched(HumanDriver(route, params, np.random.default_rng([seed, 0x5EED])))
    duration_s = 30.0 + 4.0 * route_length_m(route) / v_m_mps
    sim = Simulation(cfg, watched, seed=seed, duration_s=duration_s, keep_trace=True)
    return sim.run(), watched


@pytest.mark.parametrize("route", ["viviani", "spiral"])
@pytest.mark.parametrize("name", list(PROFILES))
def test_every_profile_finishes_at_a_moderate_v_m(name: str, route: str) -> None:
    result, watched = _drive(name, make_route(route), MODERATE_V_M_MPS)
    assert result.finished and watched.driver.finished
    assert not result.crashed and result.limit_violations == 0
    assert watched.driver.progress_m == pytest.approx(watched.driver.length_m, abs=0.5)


def _corners_m(route: Route) -> np.ndarray:
    """Arc length of each square corner of a spiral route."""
    seg = np.diff(route, axis=0)
    heading = np.arctan2(seg[:, 1], seg[:, 0])
    turn = np.flatnonzero(np.abs(np.diff(np.unwrap(heading))) > 1.0)
    s_start = np.concatenate(([0.0], np.cumsum(np.hypot(seg[:, 0], seg[:, 1]))))
    return s_start[turn + 1]


def test_a_novice_lets_go_at_square_corners_not_on_a_straight() -> None:
    """The driver's own habit, so the user alone drives (n = 1): where the controller's
    steering moves the let-gos is the evaluation's question, not the driver model's."""
    novice = PROFILES["novice"].params
    line = np.column_stack((np.linspace(0.0, 40.0, 401), np.zeros(401)))
    result, watched = _drive("novice", line, TOP_V_M_MPS, assist=False)
    assert result.finished and watched.driver.trouble_releases == 0

    route = spiral_route()
    result, watched = _drive("novice", route, TOP_V_M_MPS, assist=False)
    assert result.finished
    rows = np.array(watched.rows)
    t, radius, count, progress = rows[:, 0], rows[:, 1], rows[:, 2], rows[:, 3]
    let_gos = np.flatnonzero(np.diff(count) > 0) + 1
    assert len(let_gos) >= 3
    corners = _corners_m(route)
    for i in let_gos:
        # Each let-go is in a corner: within a look-ahead of it (before: the aim point went
        # round; after: the chair overshot).
        assert np.min(np.abs(corners - progress[i])) < 3.0, progress[i]
        # Release -> neutral for the whole re-aim time -> push again.
        after = (t >= t[i]) & (t < t[i] + novice.reaim_s - 0.01)
        assert np.all(radius[after] == 0.0)
        later = (t > t[i] + novice.reaim_s) & (t < t[i] + novice.reaim_s + 1.5)
        assert np.max(radius[later]) > 0.3
