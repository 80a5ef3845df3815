"""daemon.tools.evaluate.metrics on synthetic traces whose answers are known by hand or by a second
formula."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from daemon.tools.evaluate.metrics import (
    curvature_variation_per_m,
    drive_metrics,
    drive_time_s,
    effort_count,
    jerk_mps3,
    jerk_rms_mps3,
    lateral_accel_mps2,
    path_errors_m,
    rms,
)

# ------------------------------------------------------------------ effort


def test_effort_counts_each_full_fall_once() -> None:
    #            rise  fall  rise  fall  rise  fall
    forward = [0.0, 0.8, 0.0, 1.0, 0.02, 0.6, 0.05, 0.0]
    assert effort_count(forward) == 3


def test_effort_thresholds_are_inclusive() -> None:
    assert effort_count([0.5, 0.05]) == 1
    assert effort_count([0.4999, 0.0]) == 0  # never high enough to arm
    assert effort_count([0.9, 0.0501]) == 0  # never low enough to count


def test_effort_hysteresis_dither_near_zero_counts_once() -> None:
    # After the fall the stick dithers across 0.05 and even up to 0.45: still one fall.
    forward = [0.9, 0.04, 0.07, 0.03, 0.2, 0.45, 0.0, 0.06, 0.01]
    assert effort_count(forward) == 1


def test_effort_partial_dips_do_not_count() -> None:
    # Dips to 0.1 while driving are corrections, not a let-go.
    forward = [0.0, 0.9, 0.1, 0.9, 0.1, 0.8, 0.3, 0.9]
    assert effort_count(forward) == 0


def test_effort_skips_non_finite_samples() -> None:
    assert effort_count([0.9, math.nan, 0.0, math.inf, 0.7, -math.inf, 0.0]) == 2


def _falls_by_symbols(forward: list[float]) -> int:
    """An independent formulation: classify each sample H (>= 0.5), L (<= 0.05) or neither,
    drop the neither, collapse repeats, and count the H -> L transitions."""
    symbols = ["H" if f >= 0.5 else "L" for f in forward if f >= 0.5 or f <= 0.05]
    collapsed = [s for i, s in enumerate(symbols) if i == 0 or s != symbols[i - 1]]
    return sum(1 for a, b in itertools.pairwise(collapsed) if (a, b) == ("H", "L"))


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(min_value=-1.0, max_value=1.0), max_size=80))
def test_effort_matches_symbolic_count(forward: list[float]) -> None:
    assert effort_count(forward) == _falls_by_symbols(forward)


# ------------------------------------------------------------------ path error


def test_path_error_of_an_offset_line_is_the_offset() -> None:
    route = np.array([[0.0, 0.0], [4.0, 0.0], [10.0, 0.0]])
    x = np.linspace(0.0, 10.0, 101)
    for offset in (0.0, 0.3, -1.25):
        errors = path_errors_m(np.column_stack((x, np.full_like(x, offset))), route)
        np.testing.assert_allclose(errors, abs(offset), atol=1e-12)


def test_path_error_beyond_the_end_is_the_distance_to_the_end_point() -> None:
    route = np.array([[0.0, 0.0], [10.0, 0.0]])
    assert path_errors_m([[13.0, 4.0]], route)[0] == pytest.approx(5.0)
    assert path_errors_m([[-3.0, -4.0]], route)[0] == pytest.approx(5.0)


def test_path_error_of_a_concentric_circle_is_the_radius_difference() -> None:
    radius_m, offset_m = 5.0, 0.4
    theta = np.linspace(0.0, 2.0 * math.pi, 2001)
    route = radius_m * np.column_stack((np.cos(theta), np.sin(theta)))
    phase = np.linspace(0.0, 2.0 * math.pi, 301)
    outside = (radius_m + offset_m) * np.column_stack((np.cos(phase), np.sin(phase)))
    # The polygon's chords lie inside the circle by at most R (1 - cos(pi/2000)) ~ 6.2e-6 m.
    np.testing.assert_allclose(path_errors_m(outside, route), offset_m, atol=7e-6)


def test_path_error_non_finite_point_is_nan_and_others_unaffected() -> None:
    route = np.array([[0.0, 0.0], [10.0, 0.0]])
    errors = path_errors_m([[1.0, 2.0], [math.nan, 0.0], [2.0, -1.0]], route)
    assert errors[0] == pytest.approx(2.0)
    assert math.isnan(errors[1])
    assert errors[2] == pytest.approx(1.0)


# ------------------------------------------------------------------ jerk


def test_rms_jerk_of_a_cubic_speed_profile() -> None:
    # v = c t^3: jerk d^2v/dt^2 = 6 c t exactly; compare over the same interior samples.
    dt, c = 0.01, 0.02
    t = np.arange(0.0, 10.0 + dt / 2, dt)
    jerk = jerk_mps3(t, c * t**3, window_s=0.1)
    width = 11  # 0.1 s at 10 ms, already odd
    trim = width // 2 + 2
    expected = 6.0 * c * t[trim:-trim]
    np.testing.assert_allclose(jerk, expected, atol=1e-9)
    assert jerk_rms_mps3(t, c * t**3) == pytest.approx(
        float(np.sqrt(np.mean(expected**2))), rel=1e-9
    )
    # And against the continuous integral over [0, 10]: 6c sqrt(T^2 / 3), within the trim.
    assert jerk_rms_mps3(t, c * t**3) == pytest.approx(6.0 * c * 10.0 / math.sqrt(3.0), rel=0.02)


def test_rms_jerk_of_quadratic_and_ramp() -> None:
    t = np.arange(0.0, 5.0, 0.01)
    assert jerk_rms_mps3(t, 0.3 * t**2 + 0.1 * t) == pytest.approx(0.6, rel=1e-9)
    assert jerk_rms_mps3(t, 0.8 * t) == pytest.approx(0.0, abs=1e-9)


def test_rms_jerk_of_a_slow_manoeuvre_is_barely_touched_by_the_filter() -> None:
    # v = 1 + A sin(w t): jerk = -A w^2 sin(w t), RMS A w^2 / sqrt(2) over whole periods.
    t = np.arange(0.0, 20.0, 0.01)
    amp, w = 0.5, 2.0 * math.pi * 0.2
    expected = amp * w * w / math.sqrt(2.0)
    assert jerk_rms_mps3(t, 1.0 + amp * np.sin(w * t)) == pytest.approx(expected, rel=0.01)


def test_jerk_filter_suppresses_sample_noise() -> None:
    t = np.arange(0.0, 20.0, 0.01)
    clean = 1.0 + 0.5 * np.sin(2.0 * math.pi * 0.2 * t)
    noisy = clean + np.random.default_rng(1).normal(0.0, 0.001, t.size)
    filtered_excess = jerk_rms_mps3(t, noisy) - jerk_rms_mps3(t, clean)
    raw_excess = jerk_rms_mps3(t, noisy, window_s=0.0) - jerk_rms_mps3(t, clean, window_s=0.0)
    assert 0.0 < filtered_excess < raw_excess / 5.0


def test_jerk_short_trace_is_nan_not_an_error() -> None:
    assert math.isnan(jerk_rms_mps3([0.0, 0.01, 0.02], [0.0, 0.1, 0.2]))


# ------------------------------------------------------------------ lateral, curvature, time


def test_lateral_acceleration_of_a_circle() -> None:
    radius_m, speed_mps = 2.5, 1.5
    omega = speed_mps / radius_m
    lat = lateral_accel_mps2(np.full(10, speed_mps), np.full(10, -omega))
    np.testing.assert_allclose(lat, speed_mps**2 / radius_m)


def test_curvature_variation_constant_circle_is_zero_and_a_step_is_its_size() -> None:
    t = np.arange(0.0, 10.0, 0.01)
    v = np.full_like(t, 2.0)
    assert curvature_variation_per_m(t, v, np.full_like(t, 0.5)) == pytest.approx(0.0)
    # Straight for 5 s, then kappa = 0.25 1/m: one step of 0.25 over 2 m/s * ~10 s.
    w = np.where(t < 5.0, 0.0, 0.5)
    distance_m = 2.0 * (t[-1] - t[0])
    assert curvature_variation_per_m(t, v, w) == pytest.approx(0.25 / distance_m)


def test_drive_time_from_first_to_last_motion() -> None:
    t = np.arange(0.0, 10.0, 0.01)
    v = np.where((t >= 2.0) & (t <= 7.5), 1.0, 0.0)
    assert drive_time_s(t, v) == pytest.approx(5.5, abs=0.011)
    assert drive_time_s(t, np.zeros_like(t)) == 0.0


def test_drive_metrics_on_a_synthetic_offset_circle() -> None:
    radius_m, offset_m, speed_mps = 4.0, 0.2, 1.0
    t = np.arange(0.0, 20.0, 0.01)
    omega = speed_mps / (radius_m + offset_m)
    theta = omega * t
    x = (radius_m + offset_m) * np.sin(theta)
    y = radius_m + offset_m - (radius_m + offset_m) * np.cos(theta) - offset_m
    forward = np.where(t < 10.0, 0.9, 0.0)
    trace = np.column_stack(
        (t, x, y, theta, np.full_like(t, speed_mps), np.full_like(t, omega), forward, 0 * t)
    )
    phi = np.linspace(0.0, 2.0 * math.pi, 3001)
    route = np.column_stack((radius_m * np.sin(phi), radius_m - radius_m * np.cos(phi)))
    m = drive_metrics(trace, route)
    assert m.path_rms_m == pytest.approx(offset_m, abs=1e-5)
    assert m.path_max_m == pytest.approx(offset_m, abs=1e-5)
    assert m.max_lateral_accel_mps2 == pytest.approx(speed_mps * omega)
    assert m.jerk_rms_mps3 == pytest.approx(0.0, abs=1e-9)
    assert m.effort_count == 1
    assert m.time_s == pytest.approx(t[-1])
    assert m.mean_speed_mps == pytest.approx(speed_mps)


def test_rms_ignores_non_finite_and_is_nan_when_empty() -> None:
    assert rms([3.0, math.nan, -4.0]) == pytest.approx(math.sqrt(12.5))
    assert math.isnan(rms([]))
