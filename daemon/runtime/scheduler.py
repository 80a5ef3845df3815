"""Drift-free periodic scheduling for the control tick, on a monotonic clock.

Deadlines are ``start + k * period`` (never ``last + period``), so lateness does not accumulate.
Each ``wait`` gives the event loop one turn (``asyncio.sleep(0)``: whatever is ready runs,
signal handlers and the bus supervisor included) and then sleeps to the deadline with
``time.sleep`` (clock_nanosleep, sub-millisecond accurate), blocking the loop until then.

Why not an asyncio timer: epoll waits round their timeouts up to whole milliseconds, and the
conversion rounds up twice (asyncio passes ``ceil(t * 1e3) * 1e-3`` on, and for 9 ms that is
0.009000000000000001 s, which epoll gets as 10 ms), so a tick slept in the loop starts up to
2 ms late. Sleeping coarsely in the loop and the rest in clock_nanosleep avoids that but wakes
the thread twice per tick, and on the machine the benchmark runs on a wake-up cost about
100 us of CPU, a quarter of a tick's own work. Nothing else on the loop needs to be served
sooner than within one period: frames are read by their own thread
(``drivers.can.source.AsyncFrameSource``) and taken in by the tick.

A tick later than half a period is counted as missed; when the loop fell behind by whole
periods, those deadlines are skipped rather than run in a burst (a burst of stale ticks would
only send stale commands). A skip does not hide the stall: ``TickTiming.behind_us`` counts from
the first deadline that went unserved, not from the one the tick was moved to, so a loop that
stalled for 300 ms reports 300 ms (``late_us``, measured from the tick's own deadline, stays
under one period after a skip and is the jitter figure).
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable
from dataclasses import dataclass

Clock = Callable[[], int]


def monotonic_us() -> int:
    return time.monotonic_ns() // 1000


@dataclass(slots=True)
class TickTiming:
    """What the ticker measured for one tick: all in integer microseconds."""

    index: int
    scheduled_us: int
    started_us: int
    due_us: int  # the earliest deadline not served before this tick (== scheduled_us unless
    # deadlines were skipped)
    skipped: int = 0  # deadlines skipped right before this tick

    @property
    def late_us(self) -> int:
        """Lateness against this tick's own deadline (jitter; under one period after a skip)."""
        return self.started_us - self.scheduled_us

    @property
    def behind_us(self) -> int:
        """How long the loop has owed a tick: lateness against the first unserved deadline."""
        return self.started_us - self.due_us


class Ticker:
    def __init__(self, period_us: int, *, clock: Clock = monotonic_us) -> None:
        if period_us <= 0:
            raise ValueError("period_us must be positive")
        self.period_us = period_us
        self._clock = clock
        self._start_us: int | None = None
        self._index = 0
        self.missed = 0
        self.skipped = 0
        self.max_late_us = 0

    async def wait(self) -> TickTiming:
        """Wait for the next deadline and return its timing."""
        now = self._clock()
        if self._start_us is None:
            self._start_us = now
        deadline = self._start_us + self._index * self.period_us
        due = deadline
        behind = 0
        if now - deadline >= self.period_us:
            behind = (now - deadline) // self.period_us
            self.skipped += behind
            self._index += behind
            deadline = self._start_us + self._index * self.period_us
        await asyncio.sleep(0)
        remaining_us = deadline - self._clock()
        if remaining_us > 0:
            time.sleep(remaining_us / 1e6)
        started = self._clock()
        timing = TickTiming(self._index, deadline, started, due, behind)
        self.max_late_us = max(self.max_late_us, timing.behind_us)
        if timing.late_us > self.period_us // 2:
            self.missed += 1
        self._index += 1
        return timing
