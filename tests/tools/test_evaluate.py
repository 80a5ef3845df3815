"""``wheelassist evaluate`` end to end on a tiny setting, and its tables and overrides."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np
import pytest

from daemon.cli import main
from daemon.config.settings import load_config
from daemon.exitcodes import ExitCode
from daemon.tools.evaluate.drive import REQUIRED_KEYS, RESULTS_SCHEMA, stop_accounting
from daemon.tools.evaluate.speeds import lifted_overrides, lifted_whill
from daemon.tools.evaluate.tables import group_means, ratio, results_markdown
from daemon.tools.sim.simulation import SimResult, StopRecord

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def short_route(tmp_path: Path) -> Path:
    """8 m straight, a 90 degree bend of 1.5 m radius, 2 m straight (12.4 m)."""
    rows = ["x_m,y_m"]
    rows += [f"{x:.3f},0.0" for x in [i * 0.5 for i in range(17)]]
    for k in range(1, 13):
        a = (math.pi / 2) * k / 12
        rows.append(f"{8.0 + 1.5 * math.sin(a):.4f},{1.5 - 1.5 * math.cos(a):.4f}")
    rows += [f"9.5,{1.5 + 0.5 * i:.3f}" for i in range(1, 5)]
    path = tmp_path / "short.csv"
    path.write_text("\n".join(rows) + "\n")
    return path


@pytest.fixture(scope="module")
def route_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return short_route(tmp_path_factory.mktemp("route"))


def _run(route_file: Path, out: Path, *extra: str, units: str = "mps", v_m: str = "2") -> int:
    argv = ["evaluate", "--route-file", str(route_file), "--v-m", v_m, "--seeds", "1"]
    argv += ["--speed-units", units]
    return main([*argv, "--seed-offset", "5", "--out", str(out), *extra])


@pytest.mark.integration  # a whole evaluation: drives, metrics, tables, plots
def test_end_to_end_no_plots(
    route_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "ev"
    assert _run(route_file, out, "--no-plots") == ExitCode.OK
    document = json.loads((out / "results.json").read_text())
    assert document["schema"] == RESULTS_SCHEMA
    rows = document["runs"]
    assert len(rows) == 2
    for row in rows:
        assert set(REQUIRED_KEYS) <= set(row)
        assert row["route"] == "short"
        assert row["v_m"] == 2.0 and row["v_m_mps"] == 2.0 and row["speed_units"] == "mps"
        assert row["route_scale"] == 1.0  # a route file's metres are its own
        assert row["driver"] == "reference"  # explicit route, v_m and seeds: today's driver
        assert row["seed"] == 5
        assert row["finished"] is True
        assert isinstance(row["effort_count"], int)
        assert row["path_rms_m"] < 0.5
        assert row["limit_violations"] == 0
        assert row["max_speed_mps"] > 1.67  # the lift worked: faster than a WHILL may go
        assert row["max_speed_mps"] <= 2.0 + 1e-3  # and the envelope held at v_m
        assert 0 < row["ticks_driving"] < row["ticks"]
        for limit, n in row["clip_ticks"].items():
            assert 0 <= row["clip_ticks_driving"][limit] <= n <= row["ticks"]
        assert row["effort_count_en_route"] <= row["effort_count"]
        assert row["trouble_releases"] == 0  # the reference driver never lets go for trouble
    by_assist = {row["assist"]: row for row in rows}
    assert set(by_assist) == {False, True}
    assert by_assist[False]["n"] == 1.0
    assert by_assist[True]["n"] == load_config(None).controller.params.n
    assert not list(out.glob("*.png"))
    table = (out / "results.md").read_text()
    assert "| short | 2 | without |" in table and "| short | 2 | with |" in table
    said = capsys.readouterr().out
    assert "6 km/h" in said and "LIFTED" in said  # it says that it lifted the limits
    assert "Speed reading mps" in table and "LIFTED" in table
    meta = json.loads((out / "experiment.json").read_text())
    (reading,) = meta["readings"]
    assert reading["lifted"] is True and reading["route_scale"] == 1.0
    assert json.loads((out / "stats.json").read_text())["readings"][0]["lifted"] is True


@pytest.mark.integration  # a whole evaluation: drives, metrics, tables
def test_the_kmh_reading_lifts_nothing(route_file: Path, tmp_path: Path) -> None:
    out = tmp_path / "ev"
    assert _run(route_file, out, "--no-plots", units="kmh", v_m="3.5") == ExitCode.OK
    rows = json.loads((out / "results.json").read_text())["runs"]
    base = load_config(None)
    for row in rows:
        assert row["speed_units"] == "kmh" and row["v_m"] == 3.5
        assert row["v_m_mps"] == pytest.approx(3.5 / 3.6, abs=1e-6)
        assert row["finished"] and row["limit_violations"] == 0
        assert row["max_speed_mps"] <= 3.5 / 3.6 + 1e-3  # full stick is v_m, in m/s
    meta = json.loads((out / "experiment.json").read_text())
    (reading,) = meta["readings"]
    assert reading["lifted"] is False and "lifted_overrides" not in reading
    assert "nothing lifted" in reading["note"]
    assert f"{base.limits.max_forward_mps:g} m/s" in reading["note"]
    assert "nothing lifted" in (out / "results.md").read_text()


def test_a_kmh_v_m_above_the_chairs_limit_is_refused(
    route_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "ev"
    cap = "limits.max_forward_mps=0.5"
    assert _run(route_file, out, "--set", cap, units="kmh", v_m="2") == ExitCode.CONFIG
    err = capsys.readouterr().err
    assert "--v-m 2 km/h is 0.556 m/s, above limits.max_forward_mps" in err
    assert "--speed-units mps" in err
    assert not (out / "drives.jsonl").exists()


@pytest.mark.integration  # a whole evaluation: drives, metrics, tables, plots
def test_end_to_end_with_plots(route_file: Path, tmp_path: Path) -> None:
    out = tmp_path / "ev"
    assert _run(route_file, out) == ExitCode.OK
    pngs = sorted(p.name for p in out.glob("*.png"))
    assert pngs == ["effort_smoothness.png", "trajectories_short.png", "velocities_short_vm2.png"]
    for name in pngs:
        assert (out / name).read_bytes()[:8] == PNG_MAGIC
    meta = json.loads((out / "experiment.json").read_text())
    assert meta["seeds"] == [5]
    assert "limits.max_forward_mps=2" in meta["readings"][0]["lifted_overrides"]["2"]


@pytest.mark.integration  # a whole evaluation: drives, metrics, tables
def test_plots_failing_after_the_drives_keep_the_results_and_say_why(
    route_file: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """What the up-front check cannot see (a backend that fails as it loads, a full disk):
    status 1 and one line, the results written, no traceback."""
    import daemon.tools.evaluate.plots as evaluate_plots

    def broken_backend(*_: object) -> list[Path]:
        raise ImportError("cannot load backend 'Agg'")

    monkeypatch.setattr(evaluate_plots, "write_plots", broken_backend)
    out = tmp_path / "ev"
    assert _run(route_file, out) == ExitCode.FAILURE
    err = capsys.readouterr().err
    assert err.startswith(
        "wheelassist evaluate: the plots could not be written (cannot load backend 'Agg'); "
        "the results were"
    )
    assert "Traceback" not in err
    assert len(json.loads((out / "results.json").read_text())["runs"]) == 2
    assert (out / "results.md").exists() and (out / "experiment.json").exists()
    assert (out / "stats.json").exists()


def test_a_v_m_beyond_a_declared_range_is_a_config_error(
    route_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["evaluate", "--route-file", str(route_file), "--v-m", "4", "--out", str(tmp_path)]
    assert main(argv) == ExitCode.CONFIG
    assert "limits.max_forward_mps" in capsys.readouterr().err
    assert not (tmp_path / "results.json").exists()


def test_paper_top_speed_fits_the_declared_ranges() -> None:
    base = load_config(None)
    cfg = load_config(None, lifted_overrides(3.5, base), simulation=True)
    assert cfg.limits.max_forward_mps == 3.5
    assert cfg.controller.params.v_m == 3.5
    assert cfg.controller.config.v_max_mps == 3.5
    assert cfg.limits.max_wheel_rim_mps == 3.5
    # An honest 3.5 m/s wheel must not read as an encoder jump.
    assert cfg.estimator.max_wheel_speed_radps >= 3.5 / cfg.vehicle.wheel_radius_m
    whill = lifted_whill(3.5, cfg)
    assert whill.max_wheel_speed_radps * whill.wheel_radius_m >= 3.5
    # The shipped defaults are a WHILL's.
    assert base.limits.max_forward_mps == pytest.approx(6.0 / 3.6, abs=1e-3)


def test_low_v_m_keeps_the_shipped_rim_limit() -> None:
    base = load_config(None)
    cfg = load_config(None, lifted_overrides(1.0, base), simulation=True)
    assert cfg.limits.max_forward_mps == 1.0
    assert cfg.limits.max_wheel_rim_mps == base.limits.max_wheel_rim_mps


def _row(
    route: str, v_m: float, assist: bool, seed: int, effort: int, rms: float
) -> dict[str, object]:
    return {
        "route": route,
        "v_m": v_m,
        "assist": assist,
        "seed": seed,
        "effort_count": effort,
        "path_rms_m": rms,
        "finished": True,
    }


def test_group_means_and_ratio_table() -> None:
    rows = [
        _row("spiral", 3.0, False, 0, 8, 0.4),
        _row("spiral", 3.0, False, 1, 6, 0.2),
        _row("spiral", 3.0, True, 0, 1, 0.1),
        _row("spiral", 3.0, True, 1, 1, 0.1),
    ]
    means = {(m["route"], m["assist"]): m for m in group_means(rows)}
    assert means[("spiral", False)]["effort_count"] == pytest.approx(7.0)
    assert means[("spiral", False)]["effort_std"] == pytest.approx(math.sqrt(2.0))
    assert means[("spiral", True)]["path_rms_m"] == pytest.approx(0.1)
    table = results_markdown(rows, "note")
    ratio_line = next(line for line in table.splitlines() if line.startswith("| spiral | 3 | 7.00"))
    assert "| 3.00 |" in ratio_line  # path RMS 0.3 / 0.1


def test_ratio_edge_cases() -> None:
    assert ratio(8.0, 1.0) == 8.0
    assert ratio(3.0, 0.0) == math.inf
    assert math.isnan(ratio(0.0, 0.0))
    assert math.isnan(ratio(math.nan, 1.0))


def test_stop_accounting_tells_called_off_stops_apart() -> None:
    result = SimResult()
    # Called off: the stick came back out (0.5 > deadband) before the chair stood still.
    result.stops.append(StopRecord("stick-neutral-or-shutdown", 1_000_000, 1.5, 2000.0, 30_000_000))
    # Genuinely late: no stick between detection and a standstill 3 s later.
    result.stops.append(
        StopRecord("stick-neutral-or-shutdown", 40_000_000, 1.5, 2000.0, 43_000_000)
    )
    # On time, a fault stop.
    result.stops.append(StopRecord("JOYSTICK_TIMEOUT", 50_000_000, 1.0, 2000.0, 51_500_000))
    t = np.arange(0.0, 60.0, 0.01)
    forward = np.where((t > 2.0) & (t < 20.0), 0.5, 0.0)
    trace = np.column_stack([t, *([np.zeros_like(t)] * 5), forward, np.zeros_like(t), t * 0])
    counts = stop_accounting(result, trace, deadband=0.08)
    assert counts == {"stops": 3, "stops_resumed": 1, "stops_late": 1, "stops_late_raw": 2}
    # A record still open when a finished run ends (at standstill): the end bounds it.
    result.stops.append(StopRecord("stick-neutral-or-shutdown", 58_000_000, 1.0, 2000.0))
    result.duration_s, result.finished = 59.5, True
    assert stop_accounting(result, trace, deadband=0.08)["stops_late"] == 1  # 1.5 s: on time
    result.duration_s = 60.5
    assert stop_accounting(result, trace, deadband=0.08)["stops_late"] == 2  # 2.5 s: late
    result.finished = False
    assert stop_accounting(result, trace, deadband=0.08)["stops_late"] == 2  # never stood


def test_full_refuses_the_flags_it_replaces(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "ev"
    argv = ["evaluate", "--full", "--v-m", "2", "--speed-units", "mps", "--out", str(out)]
    assert main(argv) == ExitCode.USAGE
    err = capsys.readouterr().err
    assert "--full runs every route, v_m and speed reading: drop --v-m, --speed-units" in err
    assert not out.exists()


def test_unknown_drivers_and_a_bad_route_scale_are_usage_errors(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "ev"
    assert main(["evaluate", "--drivers", "nobody", "--no-plots", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "--drivers:" in err and "nobody" in err and "Traceback" not in err
    assert not (out / "drives.jsonl").exists()
    for scale in ("0", "-1", "nan", "11"):
        assert main(["evaluate", "--route-scale", scale, "--out", str(out)]) == ExitCode.USAGE
    assert "expected a finite route scale > 0" in capsys.readouterr().err


def _args(*argv: str) -> argparse.Namespace:
    from daemon.cli import build_parser

    return build_parser().parse_args(["evaluate", "--no-plots", *argv])


def test_which_grid_the_flags_choose(route_file: Path) -> None:
    from daemon.tools.evaluate.run import experiment_from_args
    from daemon.tools.sim import population

    base = load_config(None)
    explicit = experiment_from_args(_args("--route", "spiral", "--v-m", "2", "--seeds", "3"), base)
    assert explicit.drivers == (population.REFERENCE,) and explicit.seeds == (0, 1, 2)
    (reading,) = explicit.readings
    assert (reading.units, reading.v_m, reading.route_scale) == ("kmh", (2.0,), 0.5)
    default = experiment_from_args(_args(), base)
    assert default.drivers == population.REPORTED and len(default.drivers) >= 8
    assert len(default.seeds) >= 5
    assert [name for name, _ in default.routes] == ["viviani"]
    assert default.readings[0].v_m == (3.5,) and default.readings[0].units == "kmh"
    full = experiment_from_args(_args("--full"), base)
    assert [r.units for r in full.readings] == ["kmh", "mps"]
    assert all(r.v_m == (1.0, 2.0, 3.5) for r in full.readings)
    assert [name for name, _ in full.routes] == ["viviani", "spiral"]
    assert [r.route_scale for r in full.readings] == [0.5, 1.0]
    assert full.drivers == population.REPORTED and len(full.seeds) >= 5
    mine = experiment_from_args(_args("--route-file", str(route_file), "--v-m", "2"), base)
    assert mine.readings[0].route_scale == 1.0  # a route file's own metres
    assert mine.drivers == population.REPORTED  # no --seeds: not the explicit grid
    scaled = experiment_from_args(_args("--route-scale", "0.25", "--drivers", "tuning"), base)
    assert scaled.readings[0].route_scale == 0.25 and scaled.drivers == population.TUNING
