"""Paired statistics of the evaluation (``stats.json``): numpy and the standard library only.

The unit of evidence is a *pair*: the same driver profile, seed, route (and scale), v_m and
speed reading, driven once without assistance and once with (``pair_key``). For every metric:

- the **with / without ratio of means** (< 1: assistance lowered it). For the continuous
  metrics (``MEAN_METRICS``) this is mean(with) / mean(without) over the pairs; for the
  effort counts (``RATE_METRICS``) it is the **rate ratio** sum(with) / sum(without), the
  falls of the stick per drive with assistance against without. Over the same pairs both
  are one number (the means share their count), so one function computes both;
- a **bootstrap 95 % interval** of that ratio (percentile method, ``BOOTSTRAP_RESAMPLES``
  resamples of the pairs with replacement, seeded per group and metric so every run gives
  the same interval). A group that pools several cells (route x scale x v_m) is resampled
  *within* each cell (stratified), so every resample keeps the design's balance; the
  profiles of a cell are resampled together, as the sample of people they stand for. A
  cell with fewer than ``MIN_STRATUM_PAIRS`` pairs has no spread to resample, so no
  interval is given (null) rather than one that is too narrow;
- a **Wilcoxon signed-rank test** of the paired differences d = with - without (two-sided).
  Zeros are kept in the ranking and then dropped (Pratt 1959), the right treatment for
  small integer counts where many pairs tie at 0. Without zeros or ties and with at most
  ``EXACT_MAX_PAIRS`` pairs the p-value comes from the exact null distribution of W+ (all
  2^n sign patterns, counted by dynamic programming); otherwise from the normal
  approximation with the zero correction of the mean and variance and the tie correction
  of the variance (Cureton 1967; the computation scipy.stats.wilcoxon does with
  ``zero_method="pratt"``, no continuity correction);
- the **Holm** step-down adjustment of the metrics' p-values within each group (one family
  per group: a profile's or the pool's set of metrics), so "some metric improved" is not
  found by looking at seven.

A ratio whose denominator is zero (no falls of the stick without assistance) is undefined
and written as null, as are the resamples that hit one (counted in ``undefined_resamples``).
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

STATS_SCHEMA = 1
"""The version of ``stats.json`` (its ``schema`` key): raised when a key changes meaning."""
MEAN_METRICS = (
    "path_rms_m",
    "path_max_m",
    "jerk_rms_mps3",
    "curvature_variation_per_m",
    "time_s",
)
RATE_METRICS = ("effort_count", "effort_count_en_route")
METRICS = (*MEAN_METRICS, *RATE_METRICS)
BOOTSTRAP_RESAMPLES = 4000
BOOTSTRAP_SEED = 0x57A75
CONFIDENCE = 0.95
MIN_STRATUM_PAIRS = 2
"""A stratum with fewer pairs has no spread to resample: no interval (null) is given."""
EXACT_MAX_PAIRS = 25
"""Up to this many non-zero, untied differences the exact null distribution is used (its
counts reach 2^25; beyond, the normal approximation is within 0.001 of it)."""
PAIR_FIELDS = ("speed_units", "route", "route_scale", "v_m", "driver", "seed")
"""What makes two drives a pair (with ``assist`` False and True)."""


# ------------------------------------------------------------------ Wilcoxon signed-rank


@dataclass(frozen=True, slots=True)
class SignedRank:
    """A two-sided Wilcoxon signed-rank test of paired differences."""

    pairs: int
    zeros: int
    w_plus: float
    w_minus: float
    p_value: float
    method: str
    """``exact``, ``normal`` (the approximation), or ``none`` (every difference zero, or no
    pairs: nothing to test, p = 1)."""


def average_ranks(values: FloatArray) -> FloatArray:
    """Ranks 1..n of ``values``, ties given the mean of the ranks they span."""
    order = np.argsort(values, kind="stable")
    ranks = np.empty(values.size)
    sorted_vals = values[order]
    i = 0
    while i < values.size:
        j = i
        while j + 1 < values.size and sorted_vals[j + 1] == sorted_vals[i]:
            j += 1
        ranks[order[i : j + 1]] = 0.5 * (i + j) + 1.0
        i = j + 1
    return ranks


def exact_signed_rank_counts(n: int) -> list[int]:
    """counts[w]: how many of the 2^n sign patterns of ranks 1..n give W+ = w."""
    counts = [1] + [0] * (n * (n + 1) // 2)
    top = 0
    for rank in range(1, n + 1):
        top += rank
        for w in range(top, rank - 1, -1):
            counts[w] += counts[w - rank]
    return counts


def _exact_p(w_plus: float, n: int) -> float:
    counts = exact_signed_rank_counts(n)
    total = float(2**n)
    low = min(w_plus, n * (n + 1) / 2.0 - w_plus)
    tail = sum(counts[: math.floor(low + 1e-9) + 1]) / total
    return min(1.0, 2.0 * tail)


def wilcoxon_signed_rank(differences: Iterable[float]) -> SignedRank:
    """The test of the module docstring on ``differences`` (non-finite ones left out)."""
    d = np.asarray([x for x in differences if math.isfinite(x)], dtype=np.float64)
    zeros = int(np.sum(d == 0.0))
    if d.size == zeros:
        return SignedRank(int(d.size), zeros, 0.0, 0.0, 1.0, "none")
    ranks = average_ranks(np.abs(d))
    w_plus = float(np.sum(ranks[d > 0.0]))
    w_minus = float(np.sum(ranks[d < 0.0]))
    nonzero_ranks = ranks[d != 0.0]
    tied = np.unique(nonzero_ranks).size < nonzero_ranks.size
    if zeros == 0 and not tied and d.size <= EXACT_MAX_PAIRS:
        return SignedRank(int(d.size), 0, w_plus, w_minus, _exact_p(w_plus, d.size), "exact")
    n, n0 = float(d.size), float(zeros)
    mean = (n * (n + 1.0) - n0 * (n0 + 1.0)) / 4.0
    var24 = n * (n + 1.0) * (2.0 * n + 1.0) - n0 * (n0 + 1.0) * (2.0 * n0 + 1.0)
    _, tie_sizes = np.unique(nonzero_ranks, return_counts=True)
    var24 -= 0.5 * float(np.sum(tie_sizes * (tie_sizes * tie_sizes - 1.0)))
    sd = math.sqrt(var24 / 24.0) if var24 > 0.0 else 0.0
    if sd == 0.0:
        return SignedRank(int(d.size), zeros, w_plus, w_minus, 1.0, "normal")
    z = (w_plus - mean) / sd
    p = min(1.0, math.erfc(abs(z) / math.sqrt(2.0)))
    return SignedRank(int(d.size), zeros, w_plus, w_minus, p, "normal")


def holm(p_values: Sequence[float]) -> list[float]:
    """Holm's step-down adjusted p-values, in the order given (NaN stays NaN, uncounted)."""
    index = [i for i, p in enumerate(p_values) if math.isfinite(p)]
    order = sorted(index, key=lambda i: p_values[i])
    m = len(order)
    adjusted = [math.nan] * len(p_values)
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (m - rank) * p_values[i]))
        adjusted[i] = running
    return adjusted


# ------------------------------------------------------------------ ratios and the bootstrap


@dataclass(frozen=True, slots=True)
class Stratum:
    """The paired values of one cell: ``without[i]`` and ``with_[i]`` are one pair."""

    without: FloatArray
    with_: FloatArray


def ratio_of_sums(without_sum: float, with_sum: float) -> float:
    """with / without; NaN when without is 0 (undefined, whatever with is)."""
    return with_sum / without_sum if without_sum != 0.0 else math.nan


@dataclass(frozen=True, slots=True)
class Interval:
    low: float
    high: float
    undefined_resamples: int


def bootstrap_ratio(strata: Sequence[Stratum], seed: Sequence[int], resamples: int) -> Interval:
    """Percentile interval (``CONFIDENCE``) of sum(with) / sum(without) over the pairs,
    resampled with replacement within each stratum (module docstring)."""
    rng = np.random.default_rng(list(seed))
    total_without = np.zeros(resamples)
    total_with = np.zeros(resamples)
    for s in strata:
        n = s.without.size
        if n == 0:
            continue
        idx = rng.integers(0, n, size=(resamples, n))
        total_without += s.without[idx].sum(axis=1)
        total_with += s.with_[idx].sum(axis=1)
    defined = total_without != 0.0
    if not np.any(defined):
        return Interval(math.nan, math.nan, resamples)
    ratios = total_with[defined] / total_without[defined]
    tail = 100.0 * (1.0 - CONFIDENCE) / 2.0
    low, high = np.percentile(ratios, [tail, 100.0 - tail])
    return Interval(float(low), float(high), int(resamples - np.sum(defined)))


# ------------------------------------------------------------------ pairing rows


def pair_key(row: Mapping[str, Any]) -> tuple[Any, ...]:
    return tuple(row.get(k) for k in PAIR_FIELDS)


def pair_rows(rows: Iterable[Mapping[str, Any]]) -> list[tuple[Mapping[str, Any], ...]]:
    """(without, with) per pair key, in first-seen order; drives without a partner dropped."""
    arms: dict[tuple[Any, ...], dict[bool, Mapping[str, Any]]] = {}
    for row in rows:
        arms.setdefault(pair_key(row), {})[bool(row.get("assist"))] = row
    return [(a[False], a[True]) for a in arms.values() if False in a and True in a]


def _value(row: Mapping[str, Any], metric: str) -> float:
    v = row.get(metric)
    return float(v) if isinstance(v, int | float) and math.isfinite(v) else math.nan


def _strata(
    pairs: Sequence[tuple[Mapping[str, Any], ...]], metric: str, by: Sequence[str]
) -> list[Stratum]:
    cells: dict[tuple[Any, ...], list[tuple[float, float]]] = {}
    for without, with_ in pairs:
        a, b = _value(without, metric), _value(with_, metric)
        if math.isfinite(a) and math.isfinite(b):
            cells.setdefault(tuple(without.get(k) for k in by), []).append((a, b))
    return [
        Stratum(
            without=np.array([a for a, _ in vals], dtype=np.float64),
            with_=np.array([b for _, b in vals], dtype=np.float64),
        )
        for vals in cells.values()
    ]


def _none_if_nan(value: float, digits: int = 4) -> float | None:
    return round(value, digits) if math.isfinite(value) else None


def metric_summary(
    pairs: Sequence[tuple[Mapping[str, Any], ...]],
    metric: str,
    by: Sequence[str],
    seed: Sequence[int],
    resamples: int = BOOTSTRAP_RESAMPLES,
) -> dict[str, Any]:
    """One metric of one group: the ratio, its interval and the signed-rank test."""
    strata = _strata(pairs, metric, by)
    smallest = min((s.without.size for s in strata), default=0)
    without = np.concatenate([s.without for s in strata]) if strata else np.empty(0)
    with_ = np.concatenate([s.with_ for s in strata]) if strata else np.empty(0)
    n = int(without.size)
    ratio = ratio_of_sums(float(without.sum()), float(with_.sum()))
    if smallest >= MIN_STRATUM_PAIRS:
        interval = bootstrap_ratio(strata, seed, resamples)
    else:  # a one-pair cell resamples to itself: the interval would be too narrow
        interval = Interval(math.nan, math.nan, 0)
    test = wilcoxon_signed_rank((with_ - without).tolist())
    out: dict[str, Any] = {
        "kind": "rate" if metric in RATE_METRICS else "mean",
        "pairs": n,
        "mean_without": _none_if_nan(float(without.mean()) if n else math.nan),
        "mean_with": _none_if_nan(float(with_.mean()) if n else math.nan),
    }
    if metric in RATE_METRICS:
        out.update(sum_without=float(without.sum()), sum_with=float(with_.sum()))
    out.update(
        ratio=_none_if_nan(ratio),
        ci95=[_none_if_nan(interval.low), _none_if_nan(interval.high)],
        smallest_stratum=smallest,
        undefined_resamples=interval.undefined_resamples,
        wilcoxon={
            "pairs": test.pairs,
            "zeros": test.zeros,
            "w_plus": test.w_plus,
            "w_minus": test.w_minus,
            "p": _none_if_nan(test.p_value, 6),
            "method": test.method,
        },
    )
    return out


def _seed(label: str, metric: str) -> tuple[int, int, int]:
    """A resampling seed of its own per group and metric, independent of the order."""
    return (BOOTSTRAP_SEED, zlib.crc32(label.encode()), zlib.crc32(metric.encode()))


def group_summary(
    label: str,
    pairs: Sequence[tuple[Mapping[str, Any], ...]],
    by: Sequence[str],
    resamples: int = BOOTSTRAP_RESAMPLES,
) -> dict[str, Any]:
    """Every metric of one group, the p-values Holm-adjusted across them."""
    metrics = {m: metric_summary(pairs, m, by, _seed(label, m), resamples) for m in METRICS}
    raw = [m["wilcoxon"]["p"] for m in metrics.values()]
    adjusted = holm([math.nan if p is None else p for p in raw])
    for entry, p_holm in zip(metrics.values(), adjusted, strict=True):
        entry["p_holm"] = _none_if_nan(p_holm, 6)
    cells = {tuple(w.get(k) for k in by) for w, _ in pairs}
    return {"pairs": len(pairs), "strata": len(cells), "metrics": metrics}


CELL_FIELDS = ("route", "route_scale", "v_m")


def reading_summary(
    pairs: Sequence[tuple[Mapping[str, Any], ...]], resamples: int = BOOTSTRAP_RESAMPLES
) -> dict[str, Any]:
    """One speed reading's pairs: pooled over every profile and per profile, each
    stratified by cell (route, scale, v_m; the profiles of a cell are resampled together,
    as a sample of people), and per cell (one stratum)."""
    units = pairs[0][0].get("speed_units") if pairs else None
    drivers = list(dict.fromkeys(w.get("driver") for w, _ in pairs))
    pooled = group_summary(f"{units}/pooled", pairs, CELL_FIELDS, resamples)
    per_profile = {
        str(d): group_summary(
            f"{units}/driver/{d}",
            [p for p in pairs if p[0].get("driver") == d],
            CELL_FIELDS,
            resamples,
        )
        for d in drivers
    }
    cells = list(dict.fromkeys(tuple(w.get(k) for k in CELL_FIELDS) for w, _ in pairs))
    per_cell = []
    for cell in cells:
        members = [p for p in pairs if tuple(p[0].get(k) for k in CELL_FIELDS) == cell]
        label = f"{units}/cell/{'/'.join(str(c) for c in cell)}"
        entry = dict(zip(CELL_FIELDS, cell, strict=True))
        entry.update(group_summary(label, members, (), resamples))
        per_cell.append(entry)
    return {
        "speed_units": units,
        "drivers": drivers,
        "pooled": pooled,
        "per_driver": per_profile,
        "per_cell": per_cell,
    }


def stats_document(
    rows: Sequence[Mapping[str, Any]], resamples: int = BOOTSTRAP_RESAMPLES
) -> dict[str, Any]:
    """``stats.json``: per speed reading, in the rows' order (module docstring)."""
    pairs = pair_rows(rows)
    readings = list(dict.fromkeys(w.get("speed_units") for w, _ in pairs))
    return {
        "schema": STATS_SCHEMA,
        "method": {
            "pairs": "same " + ", ".join(PAIR_FIELDS) + "; without and with assistance",
            "ratio": "with / without: mean(with) / mean(without); effort counts as the rate "
            "ratio sum(with) / sum(without)",
            "bootstrap": {
                "resamples": resamples,
                "seed": BOOTSTRAP_SEED,
                "confidence": CONFIDENCE,
                "interval": "percentile, pairs resampled within each stratum (a cell: route, "
                "route scale, v_m); none (null) when a stratum has fewer than "
                f"{MIN_STRATUM_PAIRS} pairs",
            },
            "wilcoxon": {
                "differences": "with - without",
                "zeros": "pratt",
                "exact_up_to_pairs": EXACT_MAX_PAIRS,
                "otherwise": "normal approximation, zero and tie corrected, no continuity "
                "correction",
                "sides": 2,
            },
            "multiplicity": "Holm across the metrics of each group",
        },
        "readings": [
            reading_summary([p for p in pairs if p[0].get("speed_units") == u], resamples)
            for u in readings
        ],
    }


__all__ = [
    "BOOTSTRAP_RESAMPLES",
    "CONFIDENCE",
    "EXACT_MAX_PAIRS",
    "MEAN_METRICS",
    "METRICS",
    "MIN_STRATUM_PAIRS",
    "PAIR_FIELDS",
    "RATE_METRICS",
    "STATS_SCHEMA",
    "Interval",
    "SignedRank",
    "Stratum",
    "average_ranks",
    "bootstrap_ratio",
    "exact_signed_rank_counts",
    "group_summary",
    "holm",
    "metric_summary",
    "pair_key",
    "pair_rows",
    "ratio_of_sums",
    "reading_summary",
    "stats_document",
    "wilcoxon_signed_rank",
]
