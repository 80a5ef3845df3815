"""``wheelassist bench --quick`` runs once, so the benchmark cannot rot.

No timing is asserted (benchmarks report, they do not pass or fail): the run must succeed,
the JSON must carry every key docs/bench.md documents, every number must be finite, every
distribution must have p50 <= p99 <= max, and a few things that hold whatever the machine's
speed: both daemons replayed the recorded drive bit-identically to the recorded commands (the
baseline really runs the same controller math), ticks were measured, and the scaling plot
exists.
"""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[2]
README = ROOT / "docs" / "bench.md"


def documented_keys() -> list[str]:
    """The keys listed in docs/bench.md's key table (rows of the form | `key` | ...)."""
    keys: list[str] = []
    in_table = False
    for line in README.read_text(encoding="utf-8").splitlines():
        if line.startswith("<!-- keys:begin -->"):
            in_table = True
        elif line.startswith("<!-- keys:end -->"):
            in_table = False
        elif in_table:
            m = re.match(r"\|\s*`([^`]+)`\s*\|", line)
            if m:
                keys.append(m.group(1))
    return keys


def expand(key: str) -> list[str]:
    """``a.{x,y}.b`` -> ``a.x.b``, ``a.y.b`` (the README writes families that way)."""
    m = re.search(r"\{([^}]+)\}", key)
    if not m:
        return [key]
    out: list[str] = []
    for choice in m.group(1).split(","):
        out += expand(key[: m.start()] + choice.strip() + key[m.end() :])
    return out


@pytest.fixture(scope="module")
def results(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    out = tmp_path_factory.mktemp("bench") / "bench.json"
    proc = subprocess.run(
        [sys.executable, "-m", "daemon.cli", "bench", "--quick", "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=180,
        cwd=ROOT,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    doc: dict[str, Any] = json.loads(out.read_text(encoding="utf-8"))
    return doc


def test_readme_documents_a_key_table() -> None:
    keys = [k for key in documented_keys() for k in expand(key)]
    assert len(keys) > 100, "the README's key table was not found or is nearly empty"
    assert len(keys) == len(set(keys)), "a key is documented twice"


def test_every_documented_key_is_present(results: dict[str, Any]) -> None:
    keys = [k for key in documented_keys() for k in expand(key)]
    missing = [k for k in keys if k not in results]
    assert not missing, f"documented but not produced: {missing}"
    undocumented = sorted(set(results) - set(keys))
    assert not undocumented, f"produced but not documented: {undocumented}"


def _numbers(value: Any) -> list[float]:
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return []
    if isinstance(value, dict):
        return [x for v in value.values() for x in _numbers(v)]
    return [float(value)]


def test_numbers_are_finite_and_distributions_ordered(results: dict[str, Any]) -> None:
    for key, value in results.items():
        for x in _numbers(value):
            assert math.isfinite(x), f"{key}: {value!r}"
        is_distribution = isinstance(value, dict) and set(value) == {"p50", "p99", "max"}
        if is_distribution and not key.endswith(".ratio"):
            assert value["p50"] <= value["p99"] <= value["max"], (key, value)
        if key.endswith(".ratio") and not isinstance(value, dict):
            assert value is None or value >= 0, (key, value)


def test_what_holds_on_any_machine(results: dict[str, Any]) -> None:
    assert results["bench.mode"] == "quick"
    assert results["replay_mismatches.wheelassist"] == 0
    assert results["replay_mismatches.baseline"] == 0
    assert results["replay_core_mismatches.wheelassist"] == 0
    assert results["replay_frames"] > 5000
    for impl in ("wheelassist", "baseline"):
        assert results[f"cpu_percent_one_core.{impl}"] > 0.0
        assert results[f"input_age_ms.{impl}"]["p50"] > 0.0
        # The foreign flood was really sent (at least half of the asked rate, however busy).
        assert results[f"flood_fps_achieved.flood_4000.{impl}"] > 2000
        for mode in ("hot", "paced_100hz"):
            assert results[f"tick_cpu_us.{mode}.{impl}"]["p50"] > 0.0, "ticks were timed"
    assert results["machine.cold_factor_100hz"] > 0.0
    assert results["kernel_filters.result"] == "pass" or str(
        results["kernel_filters.result"]
    ).startswith("skipped")
    assert Path(results["scaling_plot"]).is_file()
