"""``wheelassist evaluate``: the paper's experiment (Section V) re-created with simulated drivers.

For every speed reading of v_m (``--speed-units``: the paper's numbers as km/h, nothing
lifted, or as m/s with the limits lifted; ``daemon.tools.evaluate.speeds``), route (the
projected Viviani curve and the sharp spiral, scaled by ``--route-scale``, or a route CSV),
v_m, driver profile (``--drivers``, ``daemon.tools.sim.population``) and seed, the same
simulated person drives the full daemon + simulated WHILL twice: with assistance
(``controller.n`` as the preset or ``--set`` gives it) and without (n = 1). Each drive is
stored as it finishes (``daemon.tools.evaluate.grid.DriveStore``, ``DIR/drives.jsonl``), so
an interrupted run resumes; then the results go to ``DIR``:

- ``results.json``: ``{"schema": RESULTS_SCHEMA, "runs": [...]}``, one object per drive in
  the job order, no timings (two runs with the same arguments give the same bytes);
- ``stats.json``: the paired statistics (``daemon.tools.evaluate.stats``), per reading,
  pooled, per profile and per cell;
- ``experiment.json``: what was run (readings, lifted overrides, drivers, seeds, the
  experiment's identity, wall time and the cost per drive);
- ``results.md``: the tables (``daemon.tools.evaluate.tables``);
- PNG plots unless ``--no-plots`` (``daemon.tools.evaluate.plots``).

Which grid: ``--full`` runs every route x v_m x both readings x the reported profiles;
explicit ``--route``/``--route-file``, ``--v-m`` and ``--seeds`` without ``--drivers`` run
today's reference profile only; otherwise the reported profiles on the cells given, the
rest from the default run (``DEFAULT_ROUTES`` x ``DEFAULT_V_M``, docs/evaluation.md).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from daemon.config.loader import ConfigError
from daemon.config.settings import Config, load_config
from daemon.tools.evaluate.drive import REQUIRED_KEYS, RESULTS_SCHEMA, DriveJob, DriveOutcome
from daemon.tools.evaluate.grid import (
    DriveStore,
    Experiment,
    Reading,
    StoreMismatchError,
    identity,
    run_jobs,
)
from daemon.tools.evaluate.speeds import (
    DEFAULT_ROUTE_SCALE,
    PAPER_V_M,
    SPEED_UNITS,
    SpeedUnits,
    lifted_overrides,
    lifted_whill,
    reading_note,
    reading_problems,
    v_m_mps,
)
from daemon.tools.evaluate.stats import stats_document
from daemon.tools.evaluate.tables import results_markdown
from daemon.tools.sim import population
from daemon.tools.sim.routes import load_route_csv
from daemon.tools.sim.simulation import make_route

PAPER_ROUTES = ("viviani", "spiral")
DEFAULT_ROUTES = ("viviani",)
DEFAULT_V_M = (3.5,)
"""The default run's cells (no --full, no grid flags): the figure-eight at the paper's top
v_m (3.5 km/h in the default reading), every reported profile, ``DEFAULT_SEEDS`` seeds:
about 4 CPU seconds a drive, 3.5 minutes on two idle cores (docs/evaluation.md, "Cost")."""
FULL_V_M = (PAPER_V_M[0], PAPER_V_M[1], PAPER_V_M[-1])
"""The v_m of --full, in each reading's units: the paper's lowest, middle and top. All five
would be ~2.4 h on two idle cores (about 170 CPU s per profile x seed x arm, measured);
these three ~1.5 h (docs/evaluation.md, "Resuming, and the cost")."""
DEFAULT_SEEDS = 5
DEFAULT_UNITS: SpeedUnits = "kmh"


# ------------------------------------------------------------------ the arguments


def _routes(args: argparse.Namespace) -> list[tuple[str, NDArray[np.float64]]]:
    names: list[str] = list(args.route or [])
    if not names and not args.route_file:
        names = list(DEFAULT_ROUTES if not args.full else PAPER_ROUTES)
    routes = [(name, make_route(name)) for name in dict.fromkeys(names)]
    if args.route_file:
        try:
            points = load_route_csv(args.route_file)
        except (ValueError, OSError) as exc:
            raise ConfigError([f"--route-file: {exc}"]) from None
        routes.append((Path(args.route_file).stem, points))
    return routes


def _drivers(args: argparse.Namespace) -> tuple[str, ...]:
    if args.drivers is not None:
        try:
            return population.select(args.drivers)
        except ValueError as exc:
            raise ConfigError([f"--drivers: {exc}"]) from None
    explicit = bool(args.route or args.route_file) and args.v_m is not None
    if explicit and args.seeds is not None and not args.full:
        return (population.REFERENCE,)
    return tuple(population.REPORTED)


def _readings(args: argparse.Namespace, builtin_only: bool, base: Config) -> tuple[Reading, ...]:
    units: tuple[SpeedUnits, ...] = (
        SPEED_UNITS if args.full else (args.speed_units or DEFAULT_UNITS,)
    )
    if args.full:
        v_ms: tuple[float, ...] = FULL_V_M
    else:
        v_ms = tuple(dict.fromkeys(args.v_m or DEFAULT_V_M))
    bad = [v for v in v_ms if not (math.isfinite(v) and v > 0.0)]
    if bad:
        raise ConfigError([f"--v-m: {v!r} is not a positive speed" for v in bad])
    out = []
    for u in units:
        problems = reading_problems(v_ms, u, base)
        if problems:
            raise ConfigError(problems)
        # A route file's metres are its own: the reading's default scale is for the paper's.
        default = DEFAULT_ROUTE_SCALE[u] if builtin_only else 1.0
        scale = args.route_scale if args.route_scale is not None else default
        out.append(Reading(units=u, v_m=v_ms, route_scale=scale))
    return tuple(out)


def experiment_from_args(args: argparse.Namespace, base: Config) -> Experiment:
    """The grid the command line asks for (module docstring)."""
    routes = _routes(args)
    seeds_n = args.seeds if args.seeds is not None else DEFAULT_SEEDS
    return Experiment(
        routes=tuple(routes),
        readings=_readings(args, not args.route_file, base),
        drivers=_drivers(args),
        seeds=tuple(range(args.seed_offset, args.seed_offset + seeds_n)),
        config_path=args.config,
        user_overrides=tuple(args.overrides),
    )


# ------------------------------------------------------------------ the outputs


def notes(experiment: Experiment, base: Config) -> dict[str, str]:
    return {r.units: reading_note(r.units, r.v_m, base, r.route_scale) for r in experiment.readings}


def cost_per_drive(jobs: Sequence[DriveJob], store: DriveStore) -> dict[str, Any]:
    """Mean wall and CPU seconds per drive, by reading and v_m (experiment.json, the docs)."""
    costs: dict[str, dict[str, list[tuple[float, float]]]] = {}
    for job in jobs:
        cost = store.costs[job.key]
        costs.setdefault(job.speed_units, {}).setdefault(f"{job.v_m:g}", []).append(cost)
    return {
        u: {
            v: {
                "wall_s": round(sum(c[0] for c in cs) / len(cs), 2),
                "cpu_s": round(sum(c[1] for c in cs) / len(cs), 2),
                "drives": len(cs),
            }
            for v, cs in by_v.items()
        }
        for u, by_v in costs.items()
    }


def _meta(
    experiment: Experiment,
    base: Config,
    jobs: Sequence[DriveJob],
    store: DriveStore,
    ident: Mapping[str, Any],
    timing: Mapping[str, Any],
) -> dict[str, Any]:
    readings = []
    for r in experiment.readings:
        entry: dict[str, Any] = {
            "speed_units": r.units,
            "lifted": r.units == "mps",
            "route_scale": r.route_scale,
            "v_m": list(r.v_m),
            "v_m_mps": [round(v_m_mps(v, r.units), 6) for v in r.v_m],
            "note": reading_note(r.units, r.v_m, base, r.route_scale),
        }
        if r.units == "mps":
            entry["lifted_overrides"] = {
                f"{v:g}": lifted_overrides(v_m_mps(v, r.units), base) for v in r.v_m
            }
        readings.append(entry)
    profiles = {
        name: {
            "summary": population.PROFILES[name].summary,
            "role": population.PROFILES[name].role,
            "params": dataclasses.asdict(population.PROFILES[name].params),
        }
        for name in experiment.drivers
    }
    return {
        "config": experiment.config_path,
        "user_overrides": list(experiment.user_overrides),
        "routes": [name for name, _ in experiment.routes],
        "readings": readings,
        "drivers": profiles,
        "seeds": list(experiment.seeds),
        "identity": dict(ident),
        **timing,
        "cost_per_drive": cost_per_drive(jobs, store),
    }


def _write_outputs(out: Path, documents: Mapping[str, Any], table: str) -> str | None:
    """results.json, stats.json, experiment.json and results.md; what could not be written,
    or None. On a failure the results are still on stdout (the table is printed first)."""
    try:
        for name, document in documents.items():
            (out / name).write_text(json.dumps(document, indent=1) + "\n")
        (out / "results.md").write_text(table)
    except OSError as exc:
        return f"cannot write the results into {out} ({exc}); the table above has them"
    return None


def _plot_traces(
    jobs: Sequence[DriveJob], fresh: Mapping[str, DriveOutcome], store: DriveStore
) -> dict[tuple[str, str, float, bool], NDArray[np.float64]]:
    traces = {}
    for job in jobs:
        if not job.keep_trace:
            continue
        outcome = fresh.get(job.key)
        trace = outcome.trace if outcome is not None else store.trace(job.key)
        if trace is not None:
            traces[(job.speed_units, job.route, job.v_m, job.assist)] = trace
    return traces


def _write_plots_or_say_why(
    out: Path,
    routes: Sequence[tuple[str, NDArray[np.float64]]],
    rows: Sequence[Mapping[str, Any]],
    traces: Mapping[tuple[str, str, float, bool], NDArray[np.float64]],
) -> str | None:
    """The plots; why they could not all be drawn, or None. The command line checked
    matplotlib before the drives (``daemon.cli``); this is what is left: a backend that
    fails as it loads, a full disk."""
    from daemon.tools.evaluate import plots

    try:
        for p in plots.write_plots(out, routes, rows, traces):
            print(f"wrote {p}")
    except (ImportError, OSError) as exc:
        return f"the plots could not be written ({exc}); the results were"
    return None


# ------------------------------------------------------------------ the command


def _progress(done: int, total: int, o: DriveOutcome) -> None:
    r = o.row
    print(
        f"[{done:4d}/{total}] {r['speed_units']} {r['route']} v_m={r['v_m']:g} "
        f"{r['driver']} {'with   ' if r['assist'] else 'without'} seed {r['seed']}: "
        f"effort {r.get('effort_count')} ({r.get('effort_count_en_route')} en route), "
        f"path RMS {r.get('path_rms_m')} m, time {r.get('time_s')} s"
        f"{'' if r['finished'] else ' (not finished)'} [{o.wall_s:.1f} s]",
        flush=True,
    )


def _prepare(args: argparse.Namespace) -> tuple[Experiment, Config, list[DriveJob]]:
    base = load_config(args.config, tuple(args.overrides), simulation=True)
    experiment = experiment_from_args(args, base)
    plot_seed = None if args.no_plots else experiment.seeds[0]
    try:
        jobs = experiment.jobs(base, plot_seed)
    except ConfigError as err:
        # A v_m the simulation ceilings forbid (e.g. limits.max_forward_mps <= 3.5 m/s).
        raise ConfigError([f"evaluate: {p}" for p in err.problems]) from None
    return experiment, base, jobs


def _usage(message: str) -> int:
    from daemon.exitcodes import ExitCode

    print(f"wheelassist evaluate: {message}", file=sys.stderr)
    return ExitCode.USAGE


def _open_store(out: Path, ident: Mapping[str, Any], fresh: bool) -> DriveStore | str:
    """DIR (created) and its store; or why not, for a usage error before any drive."""
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:  # the parser checked it (daemon.cliargs); it changed since
        return f"--out {out}: {exc.strerror or exc}"
    try:
        return DriveStore(out, dict(ident), fresh=fresh)
    except StoreMismatchError as exc:
        return str(exc)
    except OSError as exc:
        return f"--out {out}: cannot keep the drives there ({exc.strerror or exc})"


def _announce(experiment: Experiment, jobs: Sequence[DriveJob], store: DriveStore) -> int:
    """The grid on the console, with how much of it is stored; the number of workers."""
    workers = max(1, min(2, os.cpu_count() or 1))
    stored = sum(1 for j in jobs if j.key in store.done)
    print(
        f"{len(jobs)} drives: {len(experiment.readings)} reading(s) x "
        f"{len(experiment.routes)} route(s) x {len(experiment.readings[0].v_m)} v_m x "
        f"{len(experiment.drivers)} driver(s) x 2 x {len(experiment.seeds)} seed(s) "
        f"(seeds {experiment.seeds[0]}..{experiment.seeds[-1]}); {stored} stored in "
        f"{store.path} already; {workers} worker(s)",
        flush=True,
    )
    return workers


def _stats(
    rows: Sequence[Mapping[str, Any]], experiment: Experiment, reading_notes: Mapping[str, str]
) -> dict[str, Any]:
    """stats.json, each reading labelled (lifted or not, its route scale and note)."""
    stats = stats_document(rows)
    for entry in stats["readings"]:
        units = entry["speed_units"]
        reading = next(r for r in experiment.readings if r.units == units)
        entry.update(
            lifted=units == "mps", route_scale=reading.route_scale, note=reading_notes[units]
        )
    return stats


def _verdict(rows: Sequence[Mapping[str, Any]]) -> int:
    from daemon.exitcodes import ExitCode

    broken = [
        r for r in rows if r.get("crashed") or r.get("limit_violations") or r.get("stops_late")
    ]
    if broken:
        print(
            f"wheelassist evaluate: {len(broken)} drive(s) crashed, broke a limit or stopped late",
            file=sys.stderr,
        )
        return ExitCode.FAILURE
    return ExitCode.OK


def main(args: argparse.Namespace) -> int:
    from daemon.exitcodes import ExitCode

    experiment, base, jobs = _prepare(args)
    out = Path(args.out)
    ident = identity(experiment, jobs)
    store = _open_store(out, ident, args.fresh)
    if isinstance(store, str):
        return _usage(store)
    reading_notes = notes(experiment, base)
    for note in reading_notes.values():
        print(note)
    stored = sum(1 for j in jobs if j.key in store.done)
    workers = _announce(experiment, jobs, store)
    fresh: dict[str, DriveOutcome] = {}

    def progress(done: int, total: int, o: DriveOutcome) -> None:
        fresh[o.key] = o
        _progress(done, total, o)

    start = time.monotonic()
    try:
        ran = run_jobs(jobs, workers, store, progress)
    except KeyboardInterrupt:
        print(
            f"wheelassist evaluate: interrupted; {len(store.done)} of {len(jobs)} drives are "
            f"stored in {store.path}: the same command resumes",
            file=sys.stderr,
        )
        raise
    wall_s = time.monotonic() - start
    rows = [store.done[j.key] for j in jobs]
    stats = _stats(rows, experiment, reading_notes)
    timing = {"wall_s": round(wall_s, 1), "drives_run": ran, "drives_stored_before": stored}
    table = results_markdown(rows, reading_notes, stats)
    print(table)
    documents = {
        "results.json": {"schema": RESULTS_SCHEMA, "runs": rows},
        "stats.json": stats,
        "experiment.json": _meta(experiment, base, jobs, store, ident, timing),
    }
    unwritten = _write_outputs(out, documents, table)
    if not args.no_plots and not unwritten:
        traces = _plot_traces(jobs, fresh, store)
        unwritten = _write_plots_or_say_why(out, experiment.routes, rows, traces)
    if unwritten:
        print(f"wheelassist evaluate: {unwritten}", file=sys.stderr)
        return ExitCode.FAILURE
    print(
        f"wrote {out / 'results.json'}, {out / 'stats.json'}, {out / 'results.md'} "
        f"({ran} drives in {wall_s:.0f} s)"
    )
    return _verdict(rows)


__all__ = [
    "DEFAULT_ROUTES",
    "DEFAULT_SEEDS",
    "DEFAULT_V_M",
    "FULL_V_M",
    "PAPER_ROUTES",
    "REQUIRED_KEYS",
    "RESULTS_SCHEMA",
    "experiment_from_args",
    "lifted_overrides",
    "lifted_whill",
    "main",
    "notes",
]
