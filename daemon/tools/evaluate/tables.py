"""``results.md``: the means per cell, the without / with ratios, and the paired statistics.

A section per speed reading, each opened by the reading's note (what was lifted, the route
scale). The statistics tables come from ``stats.json`` (``daemon.tools.evaluate.stats``):
with / without ratio, its bootstrap 95 % interval and the Holm-adjusted Wilcoxon p, pooled,
per driver profile and per cell.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

from daemon.tools.evaluate.stats import METRICS

MEAN_COLUMNS = (
    ("effort_count", "effort"),
    ("effort_count_en_route", "effort en route"),
    ("path_rms_m", "path RMS [m]"),
    ("path_max_m", "path max [m]"),
    ("jerk_rms_mps3", "jerk RMS [m/s^3]"),
    ("curvature_variation_per_m", "curv. var. [1/m^2]"),
    ("max_lateral_accel_mps2", "max lat. [m/s^2]"),
    ("max_speed_mps", "max v [m/s]"),
    ("mean_speed_mps", "mean v [m/s]"),
    ("time_s", "time [s]"),
)
"""Columns averaged in results.md, with their headers."""
_RATIO_KEYS = (
    "effort_count",
    "path_rms_m",
    "jerk_rms_mps3",
    "curvature_variation_per_m",
    "max_lateral_accel_mps2",
    "time_s",
)
_STAT_HEADERS = {
    "path_rms_m": "path RMS",
    "path_max_m": "path max",
    "jerk_rms_mps3": "jerk RMS",
    "curvature_variation_per_m": "curv. var.",
    "time_s": "time",
    "effort_count": "effort (rate)",
    "effort_count_en_route": "effort en route (rate)",
}


def finite(values: Iterable[Any]) -> list[float]:
    return [float(v) for v in values if isinstance(v, int | float) and math.isfinite(v)]


def mean(values: Iterable[Any]) -> float:
    vals = finite(values)
    return sum(vals) / len(vals) if vals else math.nan


def std(values: Iterable[Any]) -> float:
    """The sample standard deviation (0 for one value, NaN for none)."""
    vals = finite(values)
    if len(vals) < 2:
        return 0.0 if vals else math.nan
    mu = sum(vals) / len(vals)
    return math.sqrt(sum((v - mu) ** 2 for v in vals) / (len(vals) - 1))


def group_means(rows: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Means (and the effort's sample std) per (speed reading, route, v_m, assist), in
    first-seen order, over every seed and driver profile of the cell."""
    groups: dict[tuple[Any, str, float, bool], list[Mapping[str, Any]]] = {}
    for row in rows:
        key = (row.get("speed_units"), row["route"], row["v_m"], row["assist"])
        groups.setdefault(key, []).append(row)
    out: list[dict[str, Any]] = []
    for (units, route, v_m, assist), members in groups.items():
        entry: dict[str, Any] = {
            "speed_units": units,
            "route": route,
            "v_m": v_m,
            "assist": assist,
            "runs": len(members),
            "drivers": len({m.get("driver") for m in members}),
            "finished": sum(1 for m in members if m.get("finished")),
        }
        for column, _ in MEAN_COLUMNS:
            entry[column] = mean(m.get(column) for m in members)
        entry["effort_std"] = std(m.get("effort_count") for m in members)
        out.append(entry)
    return out


def ratio(without: float, with_: float) -> float:
    """without / with; inf when only ``with_`` is zero, NaN when both are (nothing to compare)."""
    if not (math.isfinite(without) and math.isfinite(with_)):
        return math.nan
    if with_ == 0.0:
        return math.nan if without == 0.0 else math.inf
    return without / with_


def fmt(value: float | None, digits: int = 2) -> str:
    if value is None or math.isnan(value):
        return "-"
    if math.isinf(value):
        return "inf"
    return f"{value:.{digits}f}"


def _means_table(means: Sequence[Mapping[str, Any]], unit: str) -> list[str]:
    lines = [
        f"| route | v_m [{unit}] | assist | runs | finished | effort (std) | "
        + " | ".join(h for k, h in MEAN_COLUMNS if k != "effort_count")
        + " |",
        "|---|---|---|---|---|---|" + "---|" * (len(MEAN_COLUMNS) - 1),
    ]
    for e in means:
        cells = [
            e["route"],
            f"{e['v_m']:g}",
            "with" if e["assist"] else "without",
            str(e["runs"]),
            f"{e['finished']}/{e['runs']}",
            f"{fmt(e['effort_count'], 1)} ({fmt(e['effort_std'], 1)})",
        ]
        for key, _ in MEAN_COLUMNS:
            if key != "effort_count":
                cells.append(fmt(e[key], 1 if key == "time_s" else 2))
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def _ratio_table(means: Sequence[Mapping[str, Any]], unit: str) -> list[str]:
    lines = [
        f"| route | v_m [{unit}] | effort | path RMS | jerk RMS | curv. var. | max lat. | time |",
        "|---|---|---|---|---|---|---|---|",
    ]
    index = {(e["route"], e["v_m"], e["assist"]): e for e in means}
    for e in means:
        w = index.get((e["route"], e["v_m"], True))
        if e["assist"] or w is None:
            continue
        cells = [e["route"], f"{e['v_m']:g}", *(fmt(ratio(e[k], w[k])) for k in _RATIO_KEYS)]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def _p(value: float | None) -> str:
    if value is not None and value < 0.001:
        return "<0.001"
    return fmt(value, 3)


def _stat_cell(m: Mapping[str, Any]) -> str:
    lo, hi = m["ci95"]
    return f"{fmt(m['ratio'])} [{fmt(lo)}, {fmt(hi)}] p={_p(m['p_holm'])}"


def _stats_table(first: str, groups: Sequence[tuple[str, Mapping[str, Any]]]) -> list[str]:
    lines = [
        f"| {first} | pairs | " + " | ".join(_STAT_HEADERS[m] for m in METRICS) + " |",
        "|---|---|" + "---|" * len(METRICS),
    ]
    for label, g in groups:
        cells = [label, str(g["pairs"]), *(_stat_cell(g["metrics"][m]) for m in METRICS)]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def stats_markdown(reading: Mapping[str, Any], unit: str) -> list[str]:
    """The paired statistics of one reading (``stats.reading_summary``)."""
    groups = [("**pooled**", reading["pooled"])]
    groups += [(str(d), g) for d, g in reading["per_driver"].items()]
    cells = [
        (f"{c['route']} (x{c['route_scale']:g}) v_m {c['v_m']:g} {unit}", c)
        for c in reading["per_cell"]
    ]
    return [
        "",
        "### Paired statistics: with / without [bootstrap 95 %] and Holm-adjusted Wilcoxon p",
        "",
        "Ratio < 1: assistance lowered it. Effort as the rate ratio (falls with / without).",
        "",
        *_stats_table("driver", groups),
        "",
        "Per cell, pooled over the driver profiles:",
        "",
        *_stats_table("cell", cells),
    ]


def _unit_label(units: Any) -> str:
    return {"kmh": "km/h", "mps": "m/s"}.get(str(units), "m/s")


def results_markdown(
    rows: Sequence[Mapping[str, Any]],
    notes: str | Mapping[str, str],
    stats: Mapping[str, Any] | None = None,
) -> str:
    """A section per speed reading: its note, the means, the ratios, the statistics."""
    means = group_means(rows)
    readings = list(dict.fromkeys(e["speed_units"] for e in means))
    by_units = {r["speed_units"]: r for r in (stats or {}).get("readings", [])}
    lines = ["# wheelassist evaluate: results", ""]
    for units in readings:
        unit = _unit_label(units)
        note = notes if isinstance(notes, str) else notes.get(str(units), "")
        mine = [e for e in means if e["speed_units"] == units]
        lines += [f"## Speed reading {units or 'mps'} (v_m in {unit})", "", note, ""]
        lines += ["### Means per route, v_m and assistance", "", *_means_table(mine, unit)]
        lines += [
            "",
            "### Without / with assistance (ratio of the means; > 1: assistance lowered it)",
            "",
            *_ratio_table(mine, unit),
        ]
        if units in by_units:
            lines += stats_markdown(by_units[units], unit)
        lines.append("")
    return "\n".join(lines)


__all__ = [
    "MEAN_COLUMNS",
    "fmt",
    "group_means",
    "mean",
    "ratio",
    "results_markdown",
    "stats_markdown",
    "std",
]
