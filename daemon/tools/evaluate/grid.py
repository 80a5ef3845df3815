"""The experiment's grid, its identity, and the resumable store of finished drives.

``Experiment.jobs`` lists every drive: speed reading x route x v_m x driver profile x
{without, with} x seed, each a ``DriveJob`` with the overrides of its reading
(``daemon.tools.evaluate.speeds``). ``identity`` names the experiment: a hash of the job
list (every job's overrides, chair, driver parameters, route points and duration, and the
config file's bytes) and of the code (``code_version``), with the arguments that made it,
so that a different experiment can be told apart and what differs said.

``DriveStore`` keeps ``DIR/drives.jsonl``: the identity on its first line, then one JSON line
per finished drive (its key, its row, its wall time), each written with one ``write`` on a
file opened for appending and fsynced before the next drive is taken as done, so a drive is
either wholly on disk or not at all; a line cut short by a crash is dropped when the store
is opened again. The traces the plots need are written beside it (``traces/KEY.npy``, by a
rename) before their line. A rerun with the same arguments and DIR skips what is stored; a
different experiment is refused (``StoreMismatchError``) unless ``fresh``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from daemon.config.settings import Config, load_config
from daemon.tools.evaluate.drive import DriveJob, DriveOutcome, run_drive
from daemon.tools.evaluate.speeds import SpeedUnits, reading_whill, run_overrides, v_m_mps
from daemon.tools.sim import population
from daemon.tools.sim.routes import route_length_m

STORE_NAME = "drives.jsonl"
TRACES_DIR = "traces"
_STANDSTILL_MARGIN_S = 30.0
_CAP_FACTOR = 8.0
_SOURCE_SUFFIXES = (".py", ".dbc", ".yaml")


@dataclass(frozen=True, slots=True)
class Reading:
    """One reading of v_m: its units, the v_m values (in those units) and the route scale."""

    units: SpeedUnits
    v_m: tuple[float, ...]
    route_scale: float


@dataclass(frozen=True, slots=True)
class Experiment:
    routes: tuple[tuple[str, NDArray[np.float64]], ...]
    """Name and points of each route, unscaled."""
    readings: tuple[Reading, ...]
    drivers: tuple[str, ...]
    seeds: tuple[int, ...]
    config_path: str | None
    user_overrides: tuple[str, ...]

    def jobs(self, base: Config, plot_seed: int | None) -> list[DriveJob]:
        """Every drive; the plot seed's drives of the first profile keep their trace."""
        out: list[DriveJob] = []
        for reading in self.readings:
            for name, points in self.routes:
                out += self._route_jobs(
                    base, reading, name, points * reading.route_scale, plot_seed
                )
        return out

    def _route_jobs(
        self,
        base: Config,
        reading: Reading,
        name: str,
        points: NDArray[np.float64],
        plot_seed: int | None,
    ) -> list[DriveJob]:
        length_m = route_length_m(points)
        out: list[DriveJob] = []
        for v_m in reading.v_m:
            speed_mps = v_m_mps(v_m, reading.units)
            for assist in (False, True):
                overrides = tuple(
                    run_overrides(speed_mps, base, self.user_overrides, assist, reading.units)
                )
                cfg = load_config(self.config_path, overrides, simulation=True)
                whill = reading_whill(speed_mps, reading.units, cfg)
                for driver in self.drivers:
                    params = population.driver_params(population.PROFILES[driver], speed_mps)
                    duration_s = drive_cap_s(length_m, speed_mps * params.cruise_fraction)
                    for seed in self.seeds:
                        out.append(
                            DriveJob(
                                key=job_key(reading, name, v_m, driver, seed, assist),
                                speed_units=reading.units,
                                route=name,
                                route_scale=reading.route_scale,
                                route_points=points,
                                v_m=v_m,
                                v_m_mps=speed_mps,
                                assist=assist,
                                seed=seed,
                                driver=driver,
                                driver_params=params,
                                config_path=self.config_path,
                                overrides=overrides,
                                whill=whill,
                                duration_s=duration_s,
                                keep_trace=seed == plot_seed and driver == self.drivers[0],
                            )
                        )
        return out

    def describe(self) -> dict[str, Any]:
        """The arguments that made the experiment (what ``identity`` compares and reports)."""
        return {
            "speed_units": [r.units for r in self.readings],
            "v_m": {r.units: list(r.v_m) for r in self.readings},
            "route_scale": {r.units: r.route_scale for r in self.readings},
            "routes": [name for name, _ in self.routes],
            "drivers": list(self.drivers),
            "seeds": list(self.seeds),
            "config": self.config_path,
            "user_overrides": list(self.user_overrides),
        }


def drive_cap_s(length_m: float, cruise_mps: float) -> float:
    """How long a drive may take before it is cut off (and reported not finished): the route
    at an eighth of the driver's cruise speed (at most 1 m/s), plus start-up and settling.
    Generous, so that a novice who lets go again and again still arrives; a drive that is cut
    off is a result (``finished`` false), never a hang."""
    return _STANDSTILL_MARGIN_S + _CAP_FACTOR * length_m / min(1.0, cruise_mps)


def job_key(reading: Reading, route: str, v_m: float, driver: str, seed: int, assist: bool) -> str:
    arm = "with" if assist else "without"
    return f"{reading.units}/{route}@{reading.route_scale:g}/vm{v_m:g}/{driver}/s{seed}/{arm}"


def _digest(value: Any) -> str:
    text = json.dumps(value, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def _file_digest(path: str | None) -> str | None:
    if path is None:
        return None
    try:
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()
    except OSError:
        return None  # load_config reports an unreadable file before any job exists


def code_version() -> str:
    """The wheelassist version and a hash of the sources the drives run (``daemon`` and
    ``drivers``: Python, DBC and YAML files), so an edited checkout is another experiment."""
    import daemon
    import drivers

    h = hashlib.sha256()
    for package in (daemon, drivers):
        root = Path(next(iter(package.__path__)))
        for path in sorted(root.rglob("*")):
            if path.suffix in _SOURCE_SUFFIXES and "__pycache__" not in path.parts:
                h.update(str(path.relative_to(root.parent)).encode())
                h.update(path.read_bytes())
    try:
        version = metadata.version("wheelassist")
    except metadata.PackageNotFoundError:
        version = "unknown"
    return f"{version}+{h.hexdigest()[:16]}"


def _job_description(job: DriveJob) -> dict[str, Any]:
    return {
        "key": job.key,
        "overrides": list(job.overrides),
        "whill": dataclasses.asdict(job.whill),
        "driver_params": dataclasses.asdict(job.driver_params),
        "route_points": hashlib.sha256(
            np.ascontiguousarray(job.route_points).tobytes()
        ).hexdigest(),
        "duration_s": job.duration_s,
    }


def identity(experiment: Experiment, jobs: Sequence[DriveJob]) -> dict[str, Any]:
    """What names the experiment in ``drives.jsonl`` (module docstring)."""
    return {
        "describe": experiment.describe(),
        "code_version": code_version(),
        "config_sha256": _file_digest(experiment.config_path),
        "jobs_sha256": _digest([_job_description(j) for j in jobs]),
        "drives": len(jobs),
    }


# ------------------------------------------------------------------ the store


class StoreMismatchError(Exception):
    """DIR holds drives of another experiment (or a damaged store); the message says what."""


def _differences(stored: dict[str, Any], now: dict[str, Any]) -> list[str]:
    out = []
    old_args, new_args = stored.get("describe", {}), now["describe"]
    for key in sorted(set(old_args) | set(new_args)):
        if old_args.get(key) != new_args.get(key):
            out.append(f"{key}: stored {old_args.get(key)!r}, now {new_args.get(key)!r}")
    for key, what in (
        ("code_version", "the code version"),
        ("config_sha256", "the config file's contents"),
    ):
        if stored.get(key) != now[key]:
            out.append(f"{what}: stored {stored.get(key)!r}, now {now[key]!r}")
    if not out and stored.get("jobs_sha256") != now["jobs_sha256"]:
        out.append("the job list (driver profiles or overrides resolved differently)")
    return out


class DriveStore:
    """``DIR/drives.jsonl`` and ``DIR/traces`` (module docstring)."""

    def __init__(self, directory: Path, ident: dict[str, Any], *, fresh: bool = False) -> None:
        self.path = directory / STORE_NAME
        self.traces = directory / TRACES_DIR
        self.done: dict[str, dict[str, Any]] = {}
        """key -> the drive's row; ``costs``: key -> (wall s, CPU s)."""
        self.costs: dict[str, tuple[float, float]] = {}
        if fresh:
            self._discard()
        if self.path.exists() and self.path.stat().st_size > 0:
            self._load(ident)
        else:  # new, or created by a run that died before its first line was written
            self.path.unlink(missing_ok=True)
            self._append({"experiment": ident})

    def _discard(self) -> None:
        self.path.unlink(missing_ok=True)
        if self.traces.is_dir():
            for p in self.traces.glob("*.npy"):
                p.unlink()

    def _load(self, ident: dict[str, Any]) -> None:
        data = self.path.read_bytes()
        lines = data.split(b"\n")
        good_bytes = 0
        records: list[dict[str, Any]] = []
        for number, line in enumerate(lines, start=1):
            if not line:
                continue
            try:
                records.append(json.loads(line))
            except ValueError:
                if number < len(lines):  # only the last line can be cut short by a crash
                    raise StoreMismatchError(
                        f"{self.path} line {number} is damaged; --fresh discards the store"
                    ) from None
                break
            good_bytes += len(line) + 1
        if good_bytes < len(data):
            with self.path.open("r+b") as f:  # drop the cut line, so appends start clean
                f.truncate(good_bytes)
        if not records or "experiment" not in records[0]:
            raise StoreMismatchError(f"{self.path} has no experiment line; --fresh discards it")
        differences = _differences(records[0]["experiment"], ident)
        if differences:
            raise StoreMismatchError(
                f"{self.path.parent} holds drives of another experiment ("
                + "; ".join(differences)
                + "); pass --fresh to discard them, or choose another --out"
            )
        for rec in records[1:]:
            self.done[rec["key"]] = rec["row"]
            self.costs[rec["key"]] = (float(rec.get("wall_s", 0.0)), float(rec.get("cpu_s", 0.0)))

    def _append(self, record: dict[str, Any]) -> None:
        line = (json.dumps(record, separators=(",", ":")) + "\n").encode()
        fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        try:
            written = os.write(fd, line)
            if written != len(line):
                raise OSError(f"short write to {self.path} ({written} of {len(line)} bytes)")
            os.fsync(fd)
        finally:
            os.close(fd)

    def _trace_path(self, key: str) -> Path:
        return self.traces / (key.replace("/", "__").replace("@", "_at_") + ".npy")

    def add(self, outcome: DriveOutcome) -> None:
        """The drive on disk: its trace (if any) first, then its line."""
        if outcome.trace is not None:
            self.traces.mkdir(exist_ok=True)
            target = self._trace_path(outcome.key)
            tmp = target.with_suffix(".tmp.npy")
            np.save(tmp, outcome.trace)
            os.replace(tmp, target)
        record = {
            "key": outcome.key,
            "wall_s": round(outcome.wall_s, 3),
            "cpu_s": round(outcome.cpu_s, 3),
            "row": outcome.row,
        }
        self._append(record)
        self.done[outcome.key] = outcome.row
        self.costs[outcome.key] = (outcome.wall_s, outcome.cpu_s)

    def trace(self, key: str) -> NDArray[np.float64] | None:
        path = self._trace_path(key)
        if not path.exists():
            return None
        out: NDArray[np.float64] = np.load(path)
        return out


# ------------------------------------------------------------------ running


Progress = Callable[[int, int, DriveOutcome], None]


def run_jobs(
    jobs: Sequence[DriveJob],
    workers: int,
    store: DriveStore,
    progress: Progress | None = None,
    run: Callable[[DriveJob], DriveOutcome] = run_drive,
) -> int:
    """Run the jobs ``store`` does not hold (in a process pool when ``workers`` > 1), each
    stored as it finishes; returns how many ran."""
    pending = [j for j in jobs if j.key not in store.done]
    # Slow drives first (low speed), so the pool does not wait on one long straggler.
    pending.sort(key=lambda j: j.v_m_mps)
    done = 0

    def finished(outcome: DriveOutcome) -> None:
        nonlocal done
        store.add(outcome)
        done += 1
        if progress is not None:
            progress(done, len(pending), outcome)

    if workers <= 1 or len(pending) <= 1:
        for job in pending:
            finished(run(job))
        return done
    with ProcessPoolExecutor(max_workers=workers) as pool:
        running: set[Future[DriveOutcome]] = set()
        queue = list(pending)
        while queue or running:
            while queue and len(running) < 2 * workers:
                running.add(pool.submit(run, queue.pop(0)))
            complete, running = wait(running, return_when=FIRST_COMPLETED)
            for future in complete:
                finished(future.result())
    return done


__all__ = [
    "STORE_NAME",
    "DriveStore",
    "Experiment",
    "Reading",
    "StoreMismatchError",
    "code_version",
    "identity",
    "job_key",
    "run_jobs",
]
