"""The human-like driver (daemon.tools.sim.people.HumanDriver) in a plain kinematic loop.

The loop is a unicycle with the user-only stick mapping of controller-notes choice 4
(v = v_max Forward, omega = omega_max (-Side)) and a first-order motor lag, so these tests
need neither the daemon nor the bus: they check the person, not the chair.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest

from daemon.tools.evaluate.metrics import effort_count, path_errors_m
from daemon.tools.sim.people import HumanDriver, HumanDriverParams, RoutePlan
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
    return np.column_stack((np.linspace(0.0, length_m, 201), np.zeros(201)))


def circle(radius_m: float = 4.0) -> np.ndarray:
    # Starts at the origin heading +x, turning left, one full lap.
    phi = np.linspace(0.0, 2.0 * math.pi, 721)
    return np.column_stack((radius_m * np.sin(phi), radius_m - radius_m * np.cos(phi)))


def l_route(leg_m: float = 12.0) -> np.ndarray:
    first = np.column_stack((np.linspace(0.0, leg_m, 121), np.zeros(121)))
    second = np.column_stack((np.full(120, leg_m), np.linspace(0.1, leg_m, 120)))
    return np.concatenate((first, second))


def test_seeded_repeatability() -> None:
    params = HumanDriverParams(v_m_mps=1.5)
    a, _, _ = drive(circle(), params, seed=7, duration_s=15.0)
    b, _, _ = drive(circle(), params, seed=7, duration_s=15.0)
    c, _, _ = drive(circle(), params, seed=8, duration_s=15.0)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a[:, 5:], c[:, 5:])  # the tremor differs with the seed


def test_starts_neutral_for_the_start_delay() -> None:
    rows, samples, _ = drive(straight(), HumanDriverParams(v_m_mps=1.0), duration_s=3.0)
    early = [s for s, t in zip(samples, rows[:, 0], strict=True) if t < 1.0]
    assert early and all(s.forward == 0.0 and s.side == 0.0 for s in early)
    assert max(s.forward for s in samples) > 0.5  # and then drives off


def test_follows_a_straight_route_to_the_end() -> None:
    rows, _, driver = drive(straight(20.0), HumanDriverParams(v_m_mps=1.5), seed=3)
    assert driver.finished
    assert rows[-1, 1] == pytest.approx(20.0, abs=0.6)
    errors = path_errors_m(rows[:, 1:3], straight(20.0))
    assert float(np.max(errors)) < 0.2  # tremor only: there is nothing to steer round


@pytest.mark.parametrize("v_m_mps", [1.0, 2.0])
def test_follows_a_circle(v_m_mps: float) -> None:
    route = circle(4.0)
    rows, _, driver = drive(route, HumanDriverParams(v_m_mps=v_m_mps), seed=1)
    assert driver.finished
    errors = path_errors_m(rows[:, 1:3], route)
    assert float(np.sqrt(np.mean(errors**2))) < 0.25
    assert float(np.max(errors)) < 0.6
    # It went round (heading turned a full lap), not across.
    assert rows[-1, 3] - rows[0, 3] == pytest.approx(2.0 * math.pi, abs=0.6)


def test_lets_go_when_the_chair_does_not_answer() -> None:
    params = HumanDriverParams(v_m_mps=1.5, stick_noise_std=0.0)
    driver = HumanDriver(straight(), params, np.random.default_rng(0))
    stuck = Pose(0.0, 0.0, 0.0)  # a fault stop: the chair never moves
    times, radii = [], []
    for k in range(round(6.0 / (FRAME_US * 1e-6))):
        s = driver.sample(k * FRAME_US, stuck)
        times.append(k * FRAME_US * 1e-6)
        radii.append(math.hypot(s.forward, s.side))
    t, r = np.array(times), np.array(radii)
    deflected = r > 0.3
    # Neutral spans after the start: each one a let-go of release_s.
    edges = np.flatnonzero(np.diff(deflected.astype(int)))
    falls = [t[i + 1] for i in edges if deflected[i]]
    rises = [t[i + 1] for i in edges if not deflected[i]]
    assert driver.releases >= 2
    first_fall = falls[0]
    # Deflected past 0.3 a little after start_delay, then unanswered for release_after_s.
    assert 2.0 <= first_fall <= 2.3
    first_rise_after = min(x for x in rises if x > first_fall)
    # Held neutral release_s (0.5 s), then the stick goes back out (lag: ~0.05 s to 0.3).
    assert first_rise_after - first_fall == pytest.approx(0.5 + 0.05, abs=0.06)
    assert np.all(r[(t > first_fall + 0.005) & (t < first_fall + 0.49)] == 0.0)


def _moving_pose_response(params: HumanDriverParams, t_turn_s: float) -> np.ndarray:
    """A pose driven by the test (not by the stick): along the line at 1 m/s, heading
    turned 0.3 rad to the left at t_turn_s. Returns rows (t, side)."""
    driver = HumanDriver(straight(60.0), params, np.random.default_rng(0))
    rows = []
    for k in range(round(6.0 / (FRAME_US * 1e-6))):
        t = k * FRAME_US * 1e-6
        psi = 0.3 if t >= t_turn_s else 0.0
        rows.append((t, driver.sample(k * FRAME_US, Pose(max(0.0, t - 1.0), 0.0, psi)).side))
    return np.array(rows)


@pytest.mark.parametrize("delay_s", [0.25, 0.5])
def test_reaction_delay_is_visible(delay_s: float) -> None:
    params = HumanDriverParams(v_m_mps=1.5, stick_noise_std=0.0, reaction_delay_s=delay_s)
    t_turn = 3.0
    rows = _moving_pose_response(params, t_turn)
    t, side = rows[:, 0], rows[:, 1]
    # Before the delay has passed the driver has not seen the turn: the stick is still centred.
    assert np.all(side[(t > 1.5) & (t < t_turn + delay_s - 0.005)] == 0.0)
    # Then they steer back right (Side > 0 is right) within a few lag time constants.
    after = side[(t > t_turn + delay_s + 0.3) & (t < t_turn + delay_s + 0.5)]
    assert np.all(after > 0.1)


def test_steering_gain_grows_with_speed() -> None:
    # Same heading error at two speeds: the deflection ratio is K(v2)/K(v1) with
    # K(v) = side_per_rad (1 + overcorrection_per_mps v), v the speed seen along the heading.
    params = HumanDriverParams(
        v_m_mps=3.0, stick_noise_std=0.0, speed_gain_per_mps=0.0, cruise_fraction=0.1
    )
    error_rad = 0.1
    steady = []
    for speed in (0.5, 2.5):
        driver = HumanDriver(straight(200.0), params, np.random.default_rng(0))
        side = 0.0
        for k in range(round(4.0 / (FRAME_US * 1e-6))):
            t = k * FRAME_US * 1e-6
            side = driver.sample(k * FRAME_US, Pose(speed * t, 0.0, error_rad)).side
        steady.append(side)
    seen = [s * math.cos(error_rad) for s in (0.5, 2.5)]
    k_over = params.overcorrection_per_mps
    expected = (1.0 + k_over * seen[1]) / (1.0 + k_over * seen[0])
    assert steady[1] / steady[0] == pytest.approx(expected, rel=1e-3)
    assert steady[0] == pytest.approx(params.side_per_rad * (1 + k_over * seen[0]) * 0.1, rel=1e-3)


def test_speed_plan_slows_for_a_square_corner() -> None:
    p = HumanDriverParams(v_m_mps=3.0)
    plan = RoutePlan(l_route(12.0), p)
    # At the corner: heading change pi/2 judged over corner_window_m.
    corner = math.sqrt(p.comfort_lateral_mps2 / ((math.pi / 2.0) / p.corner_window_m))
    assert plan.planned_speed_mps(12.0) == pytest.approx(corner, rel=0.05)
    # 5 m before it: braking at comfort_decel from the window's edge.
    before = math.sqrt(corner**2 + 2.0 * p.comfort_decel_mps2 * (5.0 - p.corner_window_m / 2))
    assert plan.planned_speed_mps(7.0) == pytest.approx(before, rel=0.05)
    assert plan.planned_speed_mps(1.0) == pytest.approx(3.0)  # cruise: the full v_m


def test_pulls_back_at_a_sharp_corner_only_when_fast() -> None:
    route = l_route(12.0)
    fast, _, driver = drive(route, HumanDriverParams(v_m_mps=3.0), seed=2)
    assert driver.finished
    t, forward = fast[:, 0], fast[:, 5]
    before_end = t < t[-1] - 1.0
    assert effort_count(forward[before_end]) >= 1  # the corner, not the arrival
    # At v_m = 1 the corner speed is close to cruise: no let-go on the way.
    slow, _, driver = drive(route, HumanDriverParams(v_m_mps=1.0), seed=2)
    assert driver.finished
    near_corner = np.hypot(slow[:, 1] - 12.0, slow[:, 2]) < 3.0
    assert np.min(slow[near_corner, 5]) > 0.05
