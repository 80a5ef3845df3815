"""One drive of the evaluation: simulate the daemon and the chair with a driver, score it.

A ``DriveJob`` holds everything a worker process needs (it is picklable); ``run_drive``
returns the drive's row of ``results.json`` (``REQUIRED_KEYS`` and the rest, no timings:
two runs of the same job give the same row) and, when asked, its trace for the plots.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from daemon.config.settings import load_config
from daemon.tools.evaluate.metrics import drive_metrics
from daemon.tools.sim.people import HumanDriver, HumanDriverParams
from daemon.tools.sim.simulation import SimResult, Simulation
from drivers.whill_sim.model import WhillParams

RESULTS_SCHEMA = 2
"""The version of ``results.json`` (its ``schema`` key): raised when a key changes meaning or
goes away, not when one is added. 2: ``v_m`` is the paper's number in the row's
``speed_units`` (km/h or m/s; ``v_m_mps`` is the speed driven); in 1 it was always m/s."""
REQUIRED_KEYS = (
    "route",
    "route_scale",
    "speed_units",
    "v_m",
    "v_m_mps",
    "driver",
    "assist",
    "seed",
    "effort_count",
    "effort_count_en_route",
    "path_rms_m",
    "path_max_m",
    "jerk_rms_mps3",
    "max_lateral_accel_mps2",
    "time_s",
    "finished",
    "trouble_releases",
    "ticks",
    "ticks_driving",
    "clip_ticks",
    "clip_ticks_driving",
)
_DRIVER_SEED_SALT = 0x5EED  # driver noise and chair noise come from different streams
_NEUTRAL_STOP_CAUSE = "stick-neutral-or-shutdown"  # daemon.tools.sim.simulation's label
_METRIC_KEYS = (
    "effort_count",
    "effort_count_en_route",
    "path_rms_m",
    "path_max_m",
    "jerk_rms_mps3",
    "curvature_variation_per_m",
    "max_lateral_accel_mps2",
    "max_speed_mps",
    "mean_speed_mps",
    "time_s",
)


@dataclass(frozen=True, slots=True)
class DriveJob:
    """Everything a worker process needs for one drive (picklable)."""

    key: str
    speed_units: str
    route: str
    route_scale: float
    route_points: NDArray[np.float64]
    v_m: float
    v_m_mps: float
    assist: bool
    seed: int
    driver: str
    driver_params: HumanDriverParams
    config_path: str | None
    overrides: tuple[str, ...]
    whill: WhillParams
    duration_s: float
    keep_trace: bool


@dataclass(frozen=True, slots=True)
class DriveOutcome:
    key: str
    row: dict[str, Any]
    trace: NDArray[np.float64] | None
    wall_s: float
    cpu_s: float = 0.0
    """The worker's CPU seconds for the drive: its cost on a shared machine, where the wall
    time also counts the other jobs."""


def driver_rng(seed: int) -> np.random.Generator:
    return np.random.default_rng([seed, _DRIVER_SEED_SALT])


def _r(value: float, digits: int = 4) -> float | None:
    return round(value, digits) if math.isfinite(value) else None


def stop_accounting(
    result: SimResult, trace: NDArray[np.float64], deadband: float
) -> dict[str, int]:
    """The simulation's stop records, with the stops the driver called off told apart.

    A centred stick starts a controlled stop; a driver who deflects the stick again before
    the chair stands still has called it off (the daemon resumes, as it should), so that
    record only closes at some later standstill and ``SimResult.stops_late`` counts it as
    late. Here such a stop is ``stops_resumed``; ``stops_late`` counts only the others
    whose standstill came after their deadline (or never; a finished run's end counts as
    the standstill of a record still open, see below); ``stops_late_raw`` is the
    simulation's own count.
    """
    t = trace[:, 0] if trace.shape[0] else np.empty(0)
    stick = np.hypot(trace[:, 6], trace[:, 7]) if trace.shape[0] else np.empty(0)
    resumed = late = 0
    for stop in result.stops:
        t0 = stop.t_detect_us / 1e6
        t1 = math.inf if stop.t_standstill_us is None else stop.t_standstill_us / 1e6
        if stop.cause == _NEUTRAL_STOP_CAUSE:
            between = (t > t0) & (t < t1)
            if np.any(stick[between] > deadband):
                resumed += 1
                continue
        latency_ms = stop.latency_ms
        if latency_ms is None and result.finished:
            # A finished run ends at the chair's standstill, which can fall between two
            # ticks, before the record is closed: the end bounds the latency from above.
            latency_ms = (result.duration_s - t0) * 1000.0
        if latency_ms is None or latency_ms > stop.deadline_ms:
            late += 1
    return {
        "stops": len(result.stops),
        "stops_resumed": resumed,
        "stops_late": late,
        "stops_late_raw": result.stops_late,
    }


def _identity(job: DriveJob, n: float, finished: bool) -> dict[str, Any]:
    return {
        "route": job.route,
        "route_scale": job.route_scale,
        "speed_units": job.speed_units,
        "v_m": job.v_m,
        "v_m_mps": round(job.v_m_mps, 6),
        "driver": job.driver,
        "assist": job.assist,
        "seed": job.seed,
        "n": n,
        "finished": finished,
    }


def _metrics(trace: NDArray[np.float64], route: NDArray[np.float64]) -> dict[str, Any]:
    if trace.shape[0] == 0:
        return {k: None for k in _METRIC_KEYS}
    m = drive_metrics(trace, route)
    return {
        "effort_count": m.effort_count,
        "effort_count_en_route": m.effort_count_en_route,
        "path_rms_m": _r(m.path_rms_m),
        "path_max_m": _r(m.path_max_m),
        "jerk_rms_mps3": _r(m.jerk_rms_mps3),
        "curvature_variation_per_m": _r(m.curvature_variation_per_m),
        "max_lateral_accel_mps2": _r(m.max_lateral_accel_mps2),
        "max_speed_mps": _r(m.max_speed_mps),
        "mean_speed_mps": _r(m.mean_speed_mps),
        "time_s": _r(m.time_s, 2),
    }


def run_drive(job: DriveJob) -> DriveOutcome:
    """One drive of the experiment: simulate, score, and (optionally) keep the trace."""
    start, start_cpu = time.monotonic(), time.process_time()
    cfg = load_config(job.config_path, job.overrides, simulation=True)
    driver = HumanDriver(job.route_points, job.driver_params, driver_rng(job.seed))
    sim = Simulation(
        cfg, driver, whill=job.whill, seed=job.seed, duration_s=job.duration_s, keep_trace=True
    )
    crashed = ""
    try:
        result = sim.run()
    except Exception as exc:  # a crash is a result to report, not a reason to lose the rest
        result = sim.result
        result.crashed = True
        crashed = repr(exc)
    trace = np.asarray(result.trace, dtype=np.float64).reshape(-1, 9)
    faults: dict[str, int] = {}
    for fault in result.faults_detected:
        faults[fault["code"]] = faults.get(fault["code"], 0) + 1
    row = _identity(job, cfg.controller.params.n, bool(result.finished))
    row.update(_metrics(trace, job.route_points))
    row.update(
        sim_duration_s=round(result.duration_s, 2),
        releases=driver.releases,
        trouble_releases=driver.trouble_releases,
        faults=faults,
        limit_violations=result.limit_violations,
        **stop_accounting(result, trace, cfg.controller.config.stick_deadband),
        crashed=result.crashed,
        envelope_clips=result.envelope_clips,
        ticks=result.ticks,
        ticks_driving=result.ticks_driving,
        clip_ticks=dict(result.clip_ticks),
        clip_ticks_driving=dict(result.clip_ticks_driving),
    )
    if crashed:
        row["crash"] = crashed
    return DriveOutcome(
        key=job.key,
        row=row,
        trace=trace if job.keep_trace else None,
        wall_s=time.monotonic() - start,
        cpu_s=time.process_time() - start_cpu,
    )


__all__ = [
    "REQUIRED_KEYS",
    "RESULTS_SCHEMA",
    "DriveJob",
    "DriveOutcome",
    "driver_rng",
    "run_drive",
    "stop_accounting",
]
