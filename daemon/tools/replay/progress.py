"""The progress display of ``replay``: tqdm's bar over the bytes of the log, or a percentage.

Shown only on a terminal (never in a pipe or a test's captured output), and at most four times
a second for the fallback; the replay calls ``ProgressFn`` every ``PROGRESS_EVERY + 1`` frames
and once at the end, so a display never costs the per-frame loop more than a bit test.
"""

from __future__ import annotations

import importlib
import sys
import time
from collections.abc import Callable
from typing import IO, Any

ProgressFn = Callable[[int, int], None]
"""Called with (bytes read, total bytes) every few thousand frames and once at the end."""
PROGRESS_EVERY = 0x3FFF  # frames between progress reports (a power of two minus one)


class _Percent:
    """The fallback progress line (no tqdm): a percentage on stderr, at most 4 times a second."""

    def __init__(self, stream: IO[str]) -> None:
        self.stream = stream
        self._last = 0.0
        self._shown = -1

    def __call__(self, done: int, total: int) -> None:
        now = time.monotonic()
        pct = 100 * done // total if total > 0 else 100
        if pct == self._shown or (now - self._last < 0.25 and done < total):
            return
        self._last, self._shown = now, pct
        end = "\n" if done >= total else ""
        self.stream.write(f"\rreplay {pct:3d} %{end}")
        self.stream.flush()


class _Tqdm:
    """tqdm's bar over the bytes of the log."""

    def __init__(self, tqdm: Any, stream: IO[str]) -> None:
        self.bar: Any = None
        self.tqdm = tqdm
        self.stream = stream

    def __call__(self, done: int, total: int) -> None:
        if self.bar is None:
            self.bar = self.tqdm(
                total=total, unit="B", unit_scale=True, desc="replay", file=self.stream
            )
        self.bar.update(done - self.bar.n)
        if done >= total:
            self.bar.close()


def make_progress(enabled: bool = True, stream: IO[str] | None = None) -> ProgressFn | None:
    """A progress display on ``stream`` (stderr): tqdm's bar if installed, else a percentage;
    None when disabled or when the stream is not a terminal."""
    s = stream if stream is not None else sys.stderr
    if not enabled or not s.isatty():
        return None
    try:
        tqdm = importlib.import_module("tqdm").tqdm
    except ImportError:
        return _Percent(s)
    return _Tqdm(tqdm, s)


__all__ = ["PROGRESS_EVERY", "ProgressFn", "make_progress"]
