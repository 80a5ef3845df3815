"""Logging for journald, with a rate limit on repeated messages.

Under systemd (``$JOURNAL_STREAM`` or ``$INVOCATION_ID`` set) lines carry no timestamp of their
own, since the journal stamps them; elsewhere they do. A flood of identical faults (say, a
garbage frame every millisecond) must not flood the journal, so messages with the same key are
let through at most once per interval and the number suppressed is reported with the next one.
"""

from __future__ import annotations

import logging
import os
import sys
import time
from collections.abc import Callable


def under_systemd() -> bool:
    return bool(os.environ.get("JOURNAL_STREAM") or os.environ.get("INVOCATION_ID"))


def configure(level: int = logging.INFO, *, stream: object = None) -> None:
    fmt = "%(levelname)s %(name)s: %(message)s"
    if not under_systemd():
        fmt = "%(asctime)s " + fmt
    handler = logging.StreamHandler(stream if stream is not None else sys.stderr)  # type: ignore[arg-type]
    handler.setFormatter(logging.Formatter(fmt))
    root = logging.getLogger()
    root.handlers[:] = [handler]
    root.setLevel(level)


class RateLimitedLog:
    """Logs each key at most once per ``interval_s``; counts what it held back."""

    def __init__(
        self,
        logger: logging.Logger,
        interval_s: float,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self._logger = logger
        self._interval_s = interval_s
        self._clock = clock
        self._last: dict[str, float] = {}
        self._held: dict[str, int] = {}
        self.suppressed_total = 0

    def log(self, level: int, key: str, message: str) -> bool:
        now = self._clock()
        last = self._last.get(key)
        if last is not None and now - last < self._interval_s:
            self._held[key] = self._held.get(key, 0) + 1
            self.suppressed_total += 1
            return False
        held = self._held.pop(key, 0)
        suffix = f" ({held} similar suppressed)" if held else ""
        self._last[key] = now
        self._logger.log(level, "%s%s", message, suffix)
        return True
