"""What running once per period costs: the same code on a cold CPU against back to back.

The real-time figures (``tick_compute_us``) show a tick taking several times the CPU that the
replay figures imply for the same ``run_tick``. The difference is not the daemon's: on this
machine, Python code that runs once every 10 ms, the thread asleep in between, runs several
times slower than the same code run back to back (caches, branch predictors and TLBs are
cold after the sleep; on a virtual machine the host runs other guests meanwhile). Two probes
measure it, both on the thread's CPU clock (``time.thread_time_ns``) so that time given to
other processes is not counted:

- ``machine.cold_factor_{100,500}hz``: a fixed pure-Python workload (arithmetic, a dict and a
  list, about 15 us hot: no code of ours), the median CPU time of one run after sleeping one
  period over the median back to back. It describes the machine, not either daemon.
- ``tick_cpu_us.{hot,paced_100hz}``: one tick of each daemon on a recorded drive (its frames
  handed over first, as replay does: ``DaemonCore.on_frame`` and ``run_tick`` for
  wheelassist; ``BaselineDaemon.handle`` and ``tick_once`` for the baseline), the tick alone
  timed: every tick back to back, and a slice of the drive with a 10 ms sleep before each
  tick's frames.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import can

from daemon.tools.bench.stats import Distribution, distribution, median, ratio


def _workload() -> float:
    total = 0.0
    seen: dict[int, float] = {}
    items: list[float] = []
    for i in range(300):
        total += i * 0.5
        seen[i % 17] = total
        if i % 3 == 0:
            items.append(total)
    return total + len(items)


def _cpu_us(fn: Callable[[], object]) -> float:
    t0 = time.thread_time_ns()
    fn()
    return (time.thread_time_ns() - t0) / 1000.0


def cold_factor(period_s: float, runs: int) -> dict[str, float]:
    """Median CPU of ``_workload`` after sleeping ``period_s`` over its median back to back."""
    for _ in range(50):
        _workload()
    hot = median([_cpu_us(_workload) for _ in range(runs)])
    paced = []
    for _ in range(runs):
        time.sleep(period_s)
        paced.append(_cpu_us(_workload))
    cold = median(paced)
    return {"hot_us": hot, "paced_us": cold, "factor": ratio(cold, hot) or float("nan")}


class _Stepper:
    """One daemon driven through a recording: ``feed`` a received frame, ``tick`` at a
    recorded WheelCommand, ``start`` at a fresh DAEMON_START."""

    feed: Callable[[can.Message], None]
    tick: Callable[[int], None]
    start: Callable[[], None]
    restart: Callable[[], None]


def _wheelassist() -> _Stepper:
    from daemon.config.settings import load_config
    from daemon.protocol.framed import DaemonCore
    from drivers.can.codec import Codec

    settings = load_config(None, ["recording.enabled=false"]).tick_settings()
    codec = Codec.from_dbc()
    s = _Stepper()
    box: list[DaemonCore] = []

    def feed(msg: can.Message) -> None:
        if box:
            box[0].on_frame(
                msg.arbitration_id,
                msg.data,
                round(msg.timestamp * 1e6),
                is_extended=msg.is_extended_id,
                is_remote=msg.is_remote_frame,
                is_error=msg.is_error_frame,
            )

    def tick(t_us: int) -> None:
        box[0].run_tick(t_us)

    def start() -> None:
        box[:] = [DaemonCore(settings, codec)]

    def restart() -> None:
        if box:
            box[0].peer_restarted()

    s.feed, s.tick, s.start, s.restart = feed, tick, start, restart
    return s


def _baseline() -> _Stepper:
    from daemon.config.settings import load_config
    from daemon.tools.bench.baseline import BaselineDaemon

    cfg = load_config(None, ["recording.enabled=false"])
    s = _Stepper()
    box: list[BaselineDaemon] = []

    def feed(msg: can.Message) -> None:
        if box:
            box[0].handle(msg, round(msg.timestamp * 1e6))

    def tick(t_us: int) -> None:
        box[0].tick_once(t_us, t_us)

    def start() -> None:
        box[:] = [BaselineDaemon(cfg, None)]

    def restart() -> None:
        if box:
            box[0].counters.reset()

    s.feed, s.tick, s.start, s.restart = feed, tick, start, restart
    return s


def _messages(paths: Sequence[Path]) -> Iterator[can.Message]:
    for p in paths:
        yield from can.LogReader(str(p))


def _ticks(stepper: _Stepper, paths: Sequence[Path], pace_s: float, limit: int) -> list[float]:
    """CPU (us) of each tick's call alone; ``pace_s`` > 0 sleeps that long before each tick's
    frames. Stops after ``limit`` ticks (the recording is read as it goes: an hour of it does
    not fit in memory as messages)."""
    from daemon.protocol.framed import START_FRESH, LogKind
    from drivers.can.codec import Codec

    codec = Codec.from_dbc()
    wheel_id = codec.arbitration_id("WheelCommand")
    log_id = codec.arbitration_id("LogEvent")
    started = False
    out: list[float] = []
    pending: list[can.Message] = []
    for msg in _messages(paths):
        if msg.is_rx:
            pending.append(msg)
            continue
        arb = msg.arbitration_id
        if arb == log_id and msg.data[0] == LogKind.DAEMON_START:
            if msg.data[1] | msg.data[2] << 8 == START_FRESH:
                stepper.start()
                started = True
            else:
                stepper.restart()
            pending.clear()
        elif arb == wheel_id and started:
            if pace_s > 0:
                time.sleep(pace_s)
            for m in pending:
                stepper.feed(m)
            pending.clear()
            t_us = round(msg.timestamp * 1e6)
            t0 = time.thread_time_ns()
            stepper.tick(t_us)
            out.append((time.thread_time_ns() - t0) / 1000.0)
            if len(out) >= limit:
                break
    return out


def run(
    paths: Sequence[Path], *, hot_ticks: int, paced_ticks: int, cold_runs: int
) -> dict[str, Any]:
    """Flat figures: ``machine.cold_factor_*`` and ``tick_cpu_us.*`` (see the module doc)."""
    out: dict[str, Any] = {}
    for hz in (100, 500):
        c = cold_factor(1.0 / hz, cold_runs)
        out[f"machine.cold_factor_{hz}hz"] = c["factor"]
        out[f"machine.cold_workload_us_{hz}hz"] = {"hot": c["hot_us"], "paced": c["paced_us"]}
    figures: dict[str, dict[str, Distribution]] = {"hot": {}, "paced_100hz": {}}
    for impl, make in (("wheelassist", _wheelassist), ("baseline", _baseline)):
        figures["hot"][impl] = distribution(_ticks(make(), paths, 0.0, hot_ticks))
        figures["paced_100hz"][impl] = distribution(_ticks(make(), paths, 0.01, paced_ticks))
    for mode, by_impl in figures.items():
        wa, bl = by_impl["wheelassist"], by_impl["baseline"]
        out[f"tick_cpu_us.{mode}.wheelassist"] = wa
        out[f"tick_cpu_us.{mode}.baseline"] = bl
        out[f"tick_cpu_us.{mode}.ratio"] = {k: ratio(wa[k], bl[k]) for k in wa}
    return out
