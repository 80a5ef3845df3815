"""Clocks in integer microseconds, and a frame's bus timestamp mapped onto the reader's clock.

``ArrivalStamper.stamp`` turns the interface's own receive timestamp (the kernel's on SocketCAN,
the wall clock; or a sender's monotonic stamp passed on by python-can's virtual bus) into the
time the frame arrived on the reader's clock, or says it is not plausible (the reader then uses
its read time). A late reader would otherwise stamp a whole burst with its own lateness. The
offset between the wall clock and the reader's clock is measured at ``measure_offset`` and again,
at most once a second, when the wall clock was stepped. docs/protocol.md has the rules.
"""

from __future__ import annotations

import time
from collections.abc import Callable

BUS_STAMP_MAX_AGE_US = 500_000
"""A bus timestamp further than this before the read is not trusted (another clock, most
likely; a reader that late has reported READER_STALLED anyway)."""
BUS_STAMP_MAX_AHEAD_US = 2_000
"""A bus timestamp up to this far after the read is the clock offset's measurement error:
the frame is stamped with the read time. Further ahead it is not trusted."""
_OFFSET_REMEASURE_US = 1_000_000
"""At most once a second: a wall-clock stamp that no longer maps plausibly re-measures the
offset (the wall clock was stepped)."""


def wall_us() -> int:
    return time.time_ns() // 1000


def monotonic_us() -> int:
    return time.monotonic_ns() // 1000


class ArrivalStamper:
    """Maps bus timestamps onto ``clock_us``; not thread-safe (the reader thread owns it)."""

    __slots__ = ("_clock_us", "_offset_measured_us", "_wall_clock_us", "_wall_offset_us")

    def __init__(
        self, *, clock_us: Callable[[], int], wall_clock_us: Callable[[], int] = wall_us
    ) -> None:
        self._clock_us = clock_us
        self._wall_clock_us = wall_clock_us
        self._wall_offset_us = 0
        """Wall clock minus the reader's clock (``measure_offset``)."""
        self._offset_measured_us: int | None = None

    def measure_offset(self) -> None:
        """Wall clock minus the reader's clock, read between two readings of the latter."""
        before = self._clock_us()
        wall = self._wall_clock_us()
        after = self._clock_us()
        self._wall_offset_us = wall - (before + after) // 2
        self._offset_measured_us = after

    def stamp(self, bus_us: int, read_us: int) -> tuple[int, bool]:
        """(arrival time, True) for a plausible bus timestamp, else (``read_us``, False)."""
        for offset in (self._wall_offset_us, 0):
            age = read_us - (bus_us - offset)
            if 0 <= age <= BUS_STAMP_MAX_AGE_US:
                return bus_us - offset, True
            if -BUS_STAMP_MAX_AHEAD_US <= age < 0:
                return read_us, True
        measured = self._offset_measured_us
        if measured is None or abs(read_us - measured) >= _OFFSET_REMEASURE_US:
            self.measure_offset()
            age = read_us - (bus_us - self._wall_offset_us)
            if -BUS_STAMP_MAX_AHEAD_US <= age <= BUS_STAMP_MAX_AGE_US:
                return min(bus_us - self._wall_offset_us, read_us), True
        return read_us, False


__all__ = [
    "BUS_STAMP_MAX_AGE_US",
    "BUS_STAMP_MAX_AHEAD_US",
    "ArrivalStamper",
    "monotonic_us",
    "wall_us",
]
