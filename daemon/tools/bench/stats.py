"""Small statistics helpers shared by the benchmark's parts (no numpy: plain and exact)."""

from __future__ import annotations

import math
from collections.abc import Sequence

Distribution = dict[str, float]


def percentile(sorted_values: Sequence[float], q: float) -> float:
    """Nearest-rank percentile (q in [0, 100]) of an already sorted sequence; NaN if empty."""
    n = len(sorted_values)
    if n == 0:
        return math.nan
    rank = max(1, math.ceil(q / 100.0 * n))
    return float(sorted_values[min(rank, n) - 1])


def distribution(values: Sequence[float], scale: float = 1.0) -> Distribution:
    """``{"p50", "p99", "max"}`` of ``values`` times ``scale`` (all NaN when there are none)."""
    s = sorted(values)
    return {
        "p50": percentile(s, 50) * scale,
        "p99": percentile(s, 99) * scale,
        "max": (float(s[-1]) if s else math.nan) * scale,
    }


def median(values: Sequence[float]) -> float:
    s = sorted(values)
    n = len(s)
    if n == 0:
        return math.nan
    mid = n // 2
    return float(s[mid]) if n % 2 else (s[mid - 1] + s[mid]) / 2.0


def ratio(a: float, b: float) -> float | None:
    """a / b, or None where it means nothing (b zero or either not finite)."""
    if not (math.isfinite(a) and math.isfinite(b)) or b == 0:
        return None
    return a / b


def ratio_of(
    a: float | Distribution, b: float | Distribution
) -> float | dict[str, float | None] | None:
    """Element-wise ``ratio`` for distributions, plain ``ratio`` for numbers."""
    if isinstance(a, dict) and isinstance(b, dict):
        return {k: ratio(a[k], b[k]) for k in a}
    if isinstance(a, int | float) and isinstance(b, int | float):
        return ratio(float(a), float(b))
    raise TypeError(f"cannot divide {a!r} by {b!r}")
