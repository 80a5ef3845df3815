"""The evaluation's paired statistics (daemon.tools.evaluate.stats) against known values.

The Wilcoxon values are checked three ways: against scipy's documented example (the
differences of Fisher's Zea mays data, ``scipy.stats.wilcoxon`` docs: two-sided exact p
0.041259765625, statistic 24), against a brute-force enumeration of every sign pattern, and
for the normal approximation against the zero- and tie-corrected formula written out here.
"""

from __future__ import annotations

import itertools
import math
from typing import Any

import numpy as np
import pytest

from daemon.tools.evaluate import stats
from daemon.tools.evaluate.stats import (
    Stratum,
    average_ranks,
    bootstrap_ratio,
    exact_signed_rank_counts,
    holm,
    pair_rows,
    stats_document,
    wilcoxon_signed_rank,
)

ZEA_MAYS_D = [6, 8, 14, 16, 23, 24, 28, 29, 41, -48, 49, 56, 60, -67, 75]


def _brute_force_p(d: list[float]) -> float:
    """Two-sided exact p by enumerating all 2^n sign patterns of the ranks (no ties)."""
    ranks = average_ranks(np.abs(np.asarray(d, dtype=float)))
    observed = sum(r for r, x in zip(ranks, d, strict=True) if x > 0)
    total = ranks.sum()
    low = min(observed, total - observed)
    hits = sum(
        1
        for signs in itertools.product((0, 1), repeat=len(d))
        if sum(r for r, s in zip(ranks, signs, strict=True) if s) <= low + 1e-9
    )
    return min(1.0, 2.0 * hits / 2 ** len(d))


def _normal_p(d: list[float]) -> float:
    """Pratt zeros, tie-corrected variance, no continuity correction, written out."""
    n = len(d)
    n0 = sum(1 for x in d if x == 0)
    ranks = average_ranks(np.abs(np.asarray(d, dtype=float)))
    w_plus = sum(r for r, x in zip(ranks, d, strict=True) if x > 0)
    mean = (n * (n + 1) - n0 * (n0 + 1)) / 4
    var = (n * (n + 1) * (2 * n + 1) - n0 * (n0 + 1) * (2 * n0 + 1)) / 24
    nonzero = [r for r, x in zip(ranks, d, strict=True) if x != 0]
    for value in set(nonzero):
        t = nonzero.count(value)
        var -= (t**3 - t) / 48
    z = (w_plus - mean) / math.sqrt(var)
    return math.erfc(abs(z) / math.sqrt(2))


def test_exact_matches_scipys_documented_example() -> None:
    res = wilcoxon_signed_rank(ZEA_MAYS_D)
    assert res.method == "exact"
    assert min(res.w_plus, res.w_minus) == 24.0
    assert res.p_value == pytest.approx(0.041259765625, abs=1e-12)
    assert res.p_value == pytest.approx(_brute_force_p(ZEA_MAYS_D), abs=1e-12)


@pytest.mark.parametrize(
    "d",
    [
        [1.0, -2.0, 3.0, 4.0, -5.0],
        [0.3, 0.1, 0.2],
        [-1.5, -2.5, -3.5, -0.5, 4.5, -5.5, -6.5, -7.5],
        [2.0, 4.0, 8.0, -16.0, 32.0, 64.0, 128.0, 256.0, -512.0, 1024.0, 3.0],
    ],
)
def test_exact_matches_enumeration(d: list[float]) -> None:
    assert wilcoxon_signed_rank(d).p_value == pytest.approx(_brute_force_p(d), abs=1e-12)


def test_exact_counts_sum_to_every_sign_pattern() -> None:
    for n in (1, 5, 12):
        counts = exact_signed_rank_counts(n)
        assert sum(counts) == 2**n
        assert counts == counts[::-1]  # W+ is symmetric about n(n+1)/4
    assert exact_signed_rank_counts(3) == [1, 1, 1, 2, 1, 1, 1]


def test_normal_approximation_of_the_documented_example(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(stats, "EXACT_MAX_PAIRS", 0)
    res = wilcoxon_signed_rank(ZEA_MAYS_D)
    assert res.method == "normal"
    # mean 60, variance 15*16*31/24 = 310: z = (96 - 60)/sqrt(310)
    assert res.p_value == pytest.approx(math.erfc(36 / math.sqrt(310) / math.sqrt(2)), rel=1e-12)
    assert res.p_value == pytest.approx(0.0408881329, abs=1e-9)


def test_zeros_and_ties_take_the_corrected_normal_approximation() -> None:
    d = [0.0, 0.0, 1.0, -1.0, 2.0, 2.0, 3.0, -3.0, 4.0, 5.0]
    res = wilcoxon_signed_rank(d)
    assert res.method == "normal" and res.zeros == 2 and res.pairs == 10
    # By hand: ranks of |d| with the zeros 1.5, 1.5; ones 3.5; twos 5.5; threes 7.5; 9; 10.
    assert (res.w_plus, res.w_minus) == (41.0, 11.0)
    mean = (110 - 6) / 4
    var = (2310 - 30 - 0.5 * (6 + 6 + 6)) / 24
    assert res.p_value == pytest.approx(math.erfc((41 - mean) / math.sqrt(var) / math.sqrt(2)))
    assert res.p_value == pytest.approx(_normal_p(d), rel=1e-12)
    assert res.p_value == pytest.approx(0.12307, abs=1e-5)


def test_ties_alone_leave_the_exact_distribution() -> None:
    d = [1.0, 1.0, 2.0, 3.0, -4.0, 5.0, 6.0]
    res = wilcoxon_signed_rank(d)
    assert res.method == "normal"
    assert res.p_value == pytest.approx(_normal_p(d), rel=1e-12)


def test_all_zero_or_empty_differences_test_nothing() -> None:
    for d in ([0.0, 0.0, 0.0], [], [math.nan]):
        res = wilcoxon_signed_rank(d)
        assert (res.p_value, res.method) == (1.0, "none")


def test_a_consistent_shift_is_significant_and_its_sign_does_not_matter() -> None:
    d = [-0.1 - 0.01 * i for i in range(30)]
    down = wilcoxon_signed_rank(d)
    up = wilcoxon_signed_rank([-x for x in d])
    assert down.p_value < 1e-5
    assert down.p_value == pytest.approx(up.p_value)


def test_holm_step_down() -> None:
    # sorted 0.005, 0.01, 0.03, 0.04 -> 4x, 3x, 2x, 1x, made monotone
    assert holm([0.01, 0.04, 0.03, 0.005]) == pytest.approx([0.03, 0.06, 0.06, 0.02])
    assert holm([0.5, 0.9]) == pytest.approx([1.0, 1.0])
    adjusted = holm([0.02, math.nan, 0.01])
    assert math.isnan(adjusted[1])
    assert adjusted[0] == pytest.approx(0.02) and adjusted[2] == pytest.approx(0.02)


def _stratum(without: list[float], with_: list[float]) -> Stratum:
    return Stratum(without=np.array(without, dtype=float), with_=np.array(with_, dtype=float))


def test_bootstrap_is_seeded_and_brackets_the_ratio() -> None:
    rng = np.random.default_rng(3)
    without = rng.uniform(1.0, 2.0, 40)
    with_ = 0.8 * without + rng.normal(0.0, 0.05, 40)
    strata = [_stratum(list(without), list(with_))]
    a = bootstrap_ratio(strata, (1, 2), 2000)
    b = bootstrap_ratio(strata, (1, 2), 2000)
    assert a == b
    point = with_.sum() / without.sum()
    assert a.low < point < a.high
    assert a.low > 0.75 and a.high < 0.85 and a.undefined_resamples == 0
    assert bootstrap_ratio(strata, (9, 9), 2000) != a  # another seed, another interval


def test_stratified_bootstrap_keeps_each_cell() -> None:
    """Two cells of very different size: a resample that mixed them would swing the pooled
    ratio; within-cell resampling of two constant-ratio cells cannot move it at all."""
    strata = [_stratum([10.0] * 5, [5.0] * 5), _stratum([1.0] * 5, [1.0] * 5)]
    interval = bootstrap_ratio(strata, (0,), 500)
    assert interval.low == pytest.approx(30 / 55)
    assert interval.high == pytest.approx(30 / 55)


def test_a_zero_denominator_is_undefined_not_infinite() -> None:
    interval = bootstrap_ratio([_stratum([0.0, 0.0], [1.0, 0.0])], (0,), 100)
    assert math.isnan(interval.low) and interval.undefined_resamples == 100
    assert math.isnan(stats.ratio_of_sums(0.0, 3.0))


def _row(driver: str, seed: int, assist: bool, path: float, effort: int) -> dict[str, Any]:
    return {
        "speed_units": "kmh",
        "route": "viviani",
        "route_scale": 0.5,
        "v_m": 3.5,
        "driver": driver,
        "seed": seed,
        "assist": assist,
        "path_rms_m": path,
        "path_max_m": 2 * path,
        "jerk_rms_mps3": 1.0,
        "curvature_variation_per_m": 0.5,
        "time_s": 30.0,
        "effort_count": effort,
        "effort_count_en_route": effort - 1,
    }


def _rows() -> list[dict[str, Any]]:
    rows = []
    for driver in ("a", "b"):
        for seed in range(6):
            base = 0.1 + 0.01 * seed + (0.05 if driver == "b" else 0.0)
            rows.append(_row(driver, seed, False, base, 4 + seed % 2))
            rows.append(_row(driver, seed, True, 0.8 * base, 2 + seed % 2))
    return rows


def test_pairs_are_same_driver_seed_and_cell() -> None:
    rows = _rows()
    pairs = pair_rows([*rows, _row("c", 0, True, 0.1, 1)])  # no partner: dropped
    assert len(pairs) == 12
    for without, with_ in pairs:
        assert not without["assist"] and with_["assist"]
        assert (without["driver"], without["seed"]) == (with_["driver"], with_["seed"])


def test_stats_document_pooled_per_profile_and_rates() -> None:
    doc = stats_document(_rows(), resamples=500)
    (reading,) = doc["readings"]
    assert reading["speed_units"] == "kmh" and reading["drivers"] == ["a", "b"]
    pooled = reading["pooled"]
    assert pooled["pairs"] == 12 and pooled["strata"] == 1  # one cell, both profiles
    path = pooled["metrics"]["path_rms_m"]
    assert path["ratio"] == pytest.approx(0.8, abs=1e-4)
    assert path["ci95"][0] <= 0.8 <= path["ci95"][1]
    # Every pair lower with assistance (two tie: a's seed 5 and b's seed 0, normal approx.)
    assert path["wilcoxon"]["w_plus"] == 0.0 and path["wilcoxon"]["p"] < 0.005
    assert path["p_holm"] >= path["wilcoxon"]["p"]
    effort = pooled["metrics"]["effort_count"]
    assert effort["kind"] == "rate"
    assert (effort["sum_without"], effort["sum_with"]) == (54.0, 30.0)
    assert effort["ratio"] == pytest.approx(30 / 54, abs=1e-4)
    en_route = pooled["metrics"]["effort_count_en_route"]
    assert en_route["ratio"] == pytest.approx(18 / 42, abs=1e-4)
    # No change at all: ratio 1, nothing to test.
    jerk = pooled["metrics"]["jerk_rms_mps3"]
    assert jerk["ratio"] == 1.0 and jerk["wilcoxon"]["method"] == "none"
    assert set(reading["per_driver"]) == {"a", "b"}
    assert reading["per_driver"]["a"]["pairs"] == 6
    assert [c["route"] for c in reading["per_cell"]] == ["viviani"]


def test_stats_document_is_the_same_every_time() -> None:
    import json

    first = json.dumps(stats_document(_rows(), resamples=300))
    assert json.dumps(stats_document(_rows(), resamples=300)) == first


def test_a_cell_of_one_pair_gives_no_interval() -> None:
    rows = _rows()[:4]  # profile a, seeds 0 and 1
    rows += [dict(r, route="spiral") for r in _rows()[:2]]  # a spiral cell of one pair
    doc = stats_document(rows, resamples=200)
    pooled = doc["readings"][0]["pooled"]
    path = pooled["metrics"]["path_rms_m"]
    assert pooled["strata"] == 2 and path["smallest_stratum"] == 1
    assert path["ci95"] == [None, None] and path["ratio"] == pytest.approx(0.8, abs=1e-4)
    cells = {c["route"]: c for c in doc["readings"][0]["per_cell"]}
    assert cells["viviani"]["metrics"]["path_rms_m"]["ci95"][0] is not None
    assert cells["spiral"]["metrics"]["path_rms_m"]["ci95"] == [None, None]
