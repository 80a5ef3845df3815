"""Drift-free periodic scheduling for the control tick, on a monotonic clock.

Deadlines are ``start + k * period`` (never ``last + period``), so lateness does not accumulate.
asyncio's epoll waits round their timeouts up to whole milliseconds, which alone would make
every tick up to 1 ms late; the ticker therefore wakes ``early_wake_us`` before the deadline and
sleeps the remainder with ``time.sleep`` (clock_nanosleep, sub-millisecond accurate), blocking the
loop for at most that short remainder. A tick later than half a period is counted as missed;
when the loop fell behind by whole periods, those deadlines are skipped rather than run in a
burst (a burst of stale ticks would only send stale commands).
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

    @property
    def late_us(self) -> int:
        return self.started_us - self.scheduled_us


class Ticker:
    def __init__(
        self,
        period_us: int,
        *,
        clock: Clock = monotonic_us,
        early_wake_us: int = 1500,
    ) -> None:
        if period_us <= 0:
            raise ValueError("period_us must be positive")
        self.period_us = period_us
        self._clock = clock
        self._early_wake_us = min(early_wake_us, period_us // 2)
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
        if now - deadline >= self.period_us:
            behind = (now - deadline) // self.period_us
            self.skipped += behind
            self._index += behind
            deadline = self._start_us + self._index * self.period_us
        coarse_s = (deadline - now - self._early_wake_us) / 1e6
        if coarse_s > 0:
            await asyncio.sleep(coarse_s)
        remaining_us = deadline - self._clock()
        if remaining_us > 0:
            time.sleep(remaining_us / 1e6)
        started = self._clock()
        timing = TickTiming(self._index, deadline, started)
        late = timing.late_us
        self.max_late_us = max(self.max_late_us, late)
        if late > self.period_us // 2:
            self.missed += 1
        self._index += 1
        return timing
