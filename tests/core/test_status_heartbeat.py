"""The 10 Hz AssistStatus heartbeat keeps its rate when the clock goes backwards.

``tick`` schedules the next status at a due time; after the clock went back that due time lay
as far in the future as the clock jumped, and no status was due until the clock caught up (an
hour back: an hour without AssistStatus). A due time further ahead than one status period is
re-based now. Pure tick, simulated time.
"""

from __future__ import annotations

import itertools

from daemon.config.settings import load_config
from daemon.core.tick import TickInputs, initial_state, tick

T0_US = 10_000_000_000  # far from zero, so an hour back stays positive
TICK_US = 10_000


def _due_times(state_ticks: list[int], start: int = 0) -> list[int]:
    """The ticks (from index ``start`` on) at which a status was due."""
    cfg = load_config()
    state = initial_state(cfg.tick_settings())
    due = [tick(state, TickInputs(), t).status_due for t in state_ticks]
    return [t for i, t in enumerate(state_ticks) if due[i] and i >= start]


def _status_period_us() -> int:
    return round(1e6 / load_config().timing.status_hz)


def test_steady_ticks_give_one_status_per_period() -> None:
    period = _status_period_us()
    due = _due_times([T0_US + i * TICK_US for i in range(1000)])
    assert len(due) == 1000 * TICK_US // period
    assert {b - a for a, b in itertools.pairwise(due)} == {period}


def test_jittered_ticks_keep_the_rate_and_are_never_rebased() -> None:
    period = _status_period_us()
    # +-4 ms of jitter around the 10 ms ticks: the due time stays within one period ahead, so
    # the re-basing never fires and the schedule keeps its phase (100 status in 10 s).
    jitter = [0, 4000, -3000, 2000, -4000, 1000, 3000, -2000, 0, -1000]
    ticks = [T0_US + i * TICK_US + jitter[i % len(jitter)] for i in range(1000)]
    due = _due_times(ticks)
    assert len(due) == 1000 * TICK_US // period
    gaps = [b - a for a, b in itertools.pairwise(due)]
    assert min(gaps) >= period - 8000 and max(gaps) <= period + 8000, (min(gaps), max(gaps))


def test_a_clock_that_jumps_back_keeps_the_heartbeat_going() -> None:
    period = _status_period_us()
    before = [T0_US + i * TICK_US for i in range(300)]
    for back_us in (3_600_000_000, 150_000):  # an hour, and a step just past one period
        jump_us = before[-1] + TICK_US - back_us
        after = [jump_us + i * TICK_US for i in range(300)]
        due_after = _due_times(before + after, start=len(before))
        # Without the re-basing: none for an hour (the first case), or a pause of up to
        # 150 ms + one period (the second).
        assert due_after and due_after[0] == jump_us, (back_us, due_after[:2])
        gaps = {b - a for a, b in itertools.pairwise(due_after)}
        assert gaps == {period}, (back_us, gaps)
        assert len(due_after) == 300 * TICK_US // period
