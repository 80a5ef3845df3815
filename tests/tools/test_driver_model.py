"""The human-like driver (daemon.tools.sim.people.HumanDriver) in a plain kinematic loop
(tests/support/kinematic.py): these tests check the person, not the chair."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import numpy as np
import pytest
from kinematic import FRAME_US, Pose, drive, straight

from daemon.tools.evaluate.metrics import effort_count, path_errors_m
from daemon.tools.sim.people import HumanDriver, HumanDriverParams, RoutePlan, param_problems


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


# ------------------------------------------------------------------ steering trouble

_NOVICE = HumanDriverParams(
    v_m_mps=2.5,
    stick_noise_std=0.0,
    plans_speed=False,
    lets_go_for_trouble=True,
    trouble_heading_rad=0.8,
    trouble_lateral_m=0.5,
    reaim_s=1.5,
)


def _scripted_pose_drive(
    params: HumanDriverParams, pose_at: Callable[[float], Pose], duration_s: float
) -> tuple[np.ndarray, HumanDriver]:
    """The driver sampled along a pose the test moves (not the stick); rows (t, |stick|)."""
    driver = HumanDriver(straight(200.0), params, np.random.default_rng(0))
    rows = []
    for k in range(round(duration_s / (FRAME_US * 1e-6))):
        t = k * FRAME_US * 1e-6
        s = driver.sample(k * FRAME_US, pose_at(t))
        rows.append((t, math.hypot(s.forward, s.side)))
    return np.array(rows), driver


def _off_course(
    t_turn_s: float, t_back_s: float, heading_rad: float, lateral_m: float
) -> Callable[[float], Pose]:
    """Along the line at 1 m/s from t = 1 s, and off course (heading turned, offset to the
    left) from t_turn_s until t_back_s: the chair keeps rolling, only not where wanted."""

    def pose_at(t: float) -> Pose:
        off = t_turn_s <= t < t_back_s
        return Pose(max(0.0, t - 1.0), lateral_m if off else 0.0, heading_rad if off else 0.0)

    return pose_at


def _neutral_spans(rows: np.ndarray) -> list[tuple[float, float]]:
    """(start, end) of every span with the stick exactly centred after the start delay."""
    t, r = rows[:, 0], rows[:, 1]
    spans, start = [], None
    for ti, ri in zip(t, r, strict=True):
        if ti < 1.5:
            continue
        if ri == 0.0 and start is None:
            start = ti
        elif ri != 0.0 and start is not None:
            spans.append((start, ti))
            start = None
    if start is not None:
        spans.append((start, float(t[-1])))
    return spans


@pytest.mark.parametrize(
    ("heading_rad", "lateral_m"), [(1.2, 0.0), (0.0, 0.8)], ids=["heading", "lateral"]
)
def test_trouble_let_go_is_release_neutral_reaim_push(heading_rad: float, lateral_m: float) -> None:
    t_turn = 4.0
    rows, driver = _scripted_pose_drive(
        _NOVICE, _off_course(t_turn, 12.0, heading_rad, lateral_m), 9.0
    )
    spans = _neutral_spans(rows)
    assert driver.trouble_releases == 1 and driver.releases == 0
    assert len(spans) == 1
    start, end = spans[0]
    # Seen after the reaction delay; then neutral for the whole re-aim time, then pushed again.
    assert t_turn + _NOVICE.reaction_delay_s <= start <= t_turn + _NOVICE.reaction_delay_s + 0.05
    assert end - start >= _NOVICE.reaim_s
    assert end - start == pytest.approx(_NOVICE.reaim_s, abs=0.02)
    assert np.max(rows[rows[:, 0] > end + 0.5, 1]) > 0.2  # re-aimed and steering again


def test_one_let_go_per_trouble_until_back_on_course() -> None:
    # Still off course after the re-aim: no second let-go (the driver re-aims from where the
    # chair stopped); back on course and off again: a second one.
    p = _NOVICE
    first = _off_course(3.0, 8.0, 1.2, 0.0)

    def pose_at(t: float) -> Pose:
        return first(t) if t < 10.0 else Pose(t - 1.0, 0.0, -1.2)

    rows, driver = _scripted_pose_drive(p, pose_at, 12.0)
    assert driver.trouble_releases == 2
    assert [round(s) for s, _ in _neutral_spans(rows)] == [3, 10]


def test_no_trouble_let_go_without_the_habit_or_within_tolerance() -> None:
    calm = dataclasses.replace(_NOVICE, lets_go_for_trouble=False)
    _, driver = _scripted_pose_drive(calm, _off_course(4.0, 12.0, 1.2, 0.8), 9.0)
    assert driver.trouble_releases == 0
    _, driver = _scripted_pose_drive(_NOVICE, _off_course(4.0, 12.0, 0.4, 0.3), 9.0)
    assert driver.trouble_releases == 0


def test_without_preview_cruises_into_a_corner() -> None:
    # The same square corner at v_m = 2: the previewing driver brakes before it, the driver
    # without a speed plan arrives at cruise (forward only fades with the bearing).
    route = l_route(12.0)
    base = HumanDriverParams(v_m_mps=2.0, stick_noise_std=0.0)
    ahead, _, _ = drive(route, base, duration_s=12.0)
    blind, _, _ = drive(route, dataclasses.replace(base, plans_speed=False), duration_s=12.0)

    def forward_at(rows: np.ndarray, x_m: float) -> float:
        return float(rows[np.argmax(rows[:, 1] >= x_m), 5])

    assert forward_at(blind, 9.5) > 0.95
    assert forward_at(ahead, 9.5) < 0.8
    half = dataclasses.replace(base, plans_speed=False, cruise_fraction=0.5, speed_gain_per_mps=0.0)
    rows, _, _ = drive(route, half, duration_s=12.0)
    assert forward_at(rows, 6.0) == pytest.approx(0.5, abs=0.02)


def test_novice_lets_go_at_square_corners_not_on_a_straight() -> None:
    # Kinematic loop (the daemon's version is tests/integration/test_population_drives.py).
    _, _, driver = drive(straight(40.0), _NOVICE, seed=1)
    assert driver.finished and driver.trouble_releases == 0
    _, _, driver = drive(l_route(12.0), _NOVICE, seed=1)
    assert driver.finished and driver.trouble_releases >= 1


# ------------------------------------------------------------------ tremor, validation


def test_rhythmic_tremor_has_its_frequency_and_amplitude() -> None:
    p = HumanDriverParams(v_m_mps=1.0, stick_noise_std=0.0, tremor_amplitude=0.1, tremor_hz=6.0)
    rows, _, _ = drive(straight(40.0), p, seed=3, duration_s=12.0)
    t, side = rows[:, 0], rows[:, 6]
    steady = side[(t > 4.0) & (t < 10.0)]
    spectrum = np.abs(np.fft.rfft(steady - np.mean(steady)))
    freqs = np.fft.rfftfreq(steady.size, d=FRAME_US * 1e-6)
    assert freqs[int(np.argmax(spectrum))] == pytest.approx(6.0, abs=0.2)
    assert np.std(steady) == pytest.approx(0.1 / math.sqrt(2.0), rel=0.25)


def test_stick_stays_within_the_unit_circle_with_tremor() -> None:
    p = HumanDriverParams(v_m_mps=2.0, stick_noise_std=0.2, tremor_amplitude=0.5, tremor_hz=4.0)
    _, samples, _ = drive(l_route(12.0), p, seed=4, duration_s=20.0)
    assert max(math.hypot(s.forward, s.side) for s in samples) <= 1.0 + 1e-12
    assert max(s.forward for s in samples) > 0.9  # the gate was reached, not avoided


@pytest.mark.parametrize(
    ("field", "value"),
    [("reaction_delay_s", -0.1), ("trouble_heading_rad", 4.0), ("tremor_hz", math.nan)],
)
def test_out_of_range_habits_are_refused_by_name(field: str, value: float) -> None:
    params = dataclasses.replace(HumanDriverParams(), **{field: value})
    assert any(problem.startswith(field) for problem in param_problems(params))
    with pytest.raises(ValueError, match=field):
        HumanDriver(straight(), params)


def test_a_flag_must_be_a_bool() -> None:
    params = dataclasses.replace(HumanDriverParams(), plans_speed=1)  # type: ignore[arg-type]
    assert param_problems(params) == ["plans_speed: expected true or false, got 1"]
