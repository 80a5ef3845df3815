"""Effort with and without the arrival (daemon.tools.evaluate.metrics) on synthetic traces."""

from __future__ import annotations

import numpy as np
import pytest

from daemon.tools.evaluate.metrics import (
    ARRIVAL_RADIUS_M,
    drive_metrics,
    effort_count,
    effort_count_en_route,
)

ROUTE = np.array([[0.0, 0.0], [10.0, 0.0]])
FINISH = ROUTE[-1]


def _along(forward: list[float], x_m: list[float]) -> tuple[np.ndarray, np.ndarray]:
    xy = np.column_stack((np.asarray(x_m, dtype=float), np.zeros(len(x_m))))
    return np.asarray(forward, dtype=float), xy


def test_the_arrival_is_not_an_effort() -> None:
    forward, xy = _along([0.0, 1.0, 1.0, 1.0, 0.0, 0.0], [0.0, 1.0, 5.0, 9.6, 9.9, 10.0])
    assert effort_count(forward) == 1
    assert effort_count_en_route(forward, xy, FINISH) == 0


def test_a_let_go_on_the_way_counts_and_the_arrival_does_not() -> None:
    forward, xy = _along(
        [0.0, 1.0, 0.0, 0.0, 0.8, 1.0, 0.0, 0.0], [0.0, 2.0, 4.0, 4.1, 5.0, 9.0, 9.8, 9.9]
    )
    assert effort_count(forward) == 2
    assert effort_count_en_route(forward, xy, FINISH) == 1


def test_a_last_fall_far_from_the_finish_is_an_effort() -> None:
    # The driver let go half-way and never pushed again (the drive did not arrive).
    forward, xy = _along([0.0, 1.0, 1.0, 0.0, 0.0], [0.0, 2.0, 5.0, 5.2, 5.2])
    assert effort_count_en_route(forward, xy, FINISH) == 1 == effort_count(forward)


def test_a_small_push_after_the_last_fall_is_still_the_arrival() -> None:
    # A tremor driver lets go 0.8 m short, then rolls the rest at 0.15 (never re-arming).
    forward, xy = _along([0.0, 1.0, 0.0, 0.15, 0.15, 0.0], [8.0, 9.0, 9.2, 9.5, 9.9, 10.0])
    assert effort_count(forward) == 1
    assert effort_count_en_route(forward, xy, FINISH) == 0


def test_a_fall_at_the_end_point_with_the_route_still_to_drive_is_an_effort() -> None:
    # A figure-eight passes its end point half-way: a let-go there, then a crawl at 0.4
    # (never re-arming) all the way round, is an effort, not the arrival.
    x = [9.0, 10.0, 10.0, 6.0, 2.0, 6.0, 9.9]
    y = [0.0, 0.0, 0.0, 3.0, 0.0, -3.0, 0.0]
    forward = np.array([1.0, 1.0, 0.0, 0.4, 0.4, 0.4, 0.0])
    xy = np.column_stack((x, y))
    assert effort_count(forward) == 1
    assert effort_count_en_route(forward, xy, FINISH) == 1


def test_the_arrival_radius_is_inclusive_and_bounded() -> None:
    forward = np.array([1.0, 0.0])
    at_edge = np.array([[10.0 - ARRIVAL_RADIUS_M, 0.0]] * 2)
    beyond = np.array([[10.0 - ARRIVAL_RADIUS_M - 0.01, 0.0]] * 2)
    assert effort_count_en_route(forward, at_edge, FINISH) == 0
    assert effort_count_en_route(forward, beyond, FINISH) == 1
    # Close enough, but a whole radius driven after the fall: not the arrival.
    rolled = np.array([[9.5, 0.0], [9.5 - ARRIVAL_RADIUS_M, 0.0]])
    assert effort_count_en_route(forward, rolled, FINISH) == 1


def test_no_falls_and_mismatched_lengths() -> None:
    forward, xy = _along([0.0, 0.3, 0.0], [0.0, 1.0, 2.0])
    assert effort_count_en_route(forward, xy, FINISH) == 0
    with pytest.raises(ValueError, match="one sample each"):
        effort_count_en_route(forward, xy[:2], FINISH)


def test_drive_metrics_carries_both_counts() -> None:
    t = np.arange(0.0, 12.0, 0.01)
    x = np.clip(t - 1.0, 0.0, 10.0)
    v = np.gradient(x, t)
    forward = np.where((t > 0.5) & (t < 4.0), 1.0, 0.0)  # a let-go at 4 s, x = 3 m
    forward = np.where((t > 5.0) & (t < 10.95), 1.0, forward)  # and the arrival
    zeros = np.zeros_like(t)
    trace = np.column_stack([t, x, zeros, zeros, v, zeros, forward, zeros, zeros])
    m = drive_metrics(trace, ROUTE)
    assert (m.effort_count, m.effort_count_en_route) == (2, 1)
