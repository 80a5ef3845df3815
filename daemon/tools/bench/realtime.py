"""One real-time run in a fresh process: one daemon, one tick rate, a list of traffic segments.

``python -m daemon.tools.bench.realtime --impl wheelassist|baseline --hz 100 --segments JSON``
prints one JSON document on stdout. A fresh process per run, so that neither daemon inherits the
other's heap, threads or imports, and resident memory can be attributed.

The daemon under test runs in the main thread (the real ``daemon.runtime.service.Service``, or
``daemon.tools.bench.baseline.BaselineDaemon``) on python-can's in-process ``virtual`` bus; the
simulated chair and the flooding node run in their own threads (``daemon.tools.bench.traffic``),
and a control thread steps through the segments (set the flood, settle, measure). What each
figure means and how the instrumentation keeps the same cost for both daemons is in
docs/bench.md ("Real-time runs", "Instrumentation").
"""

from __future__ import annotations

import argparse
import array
import asyncio
import itertools
import json
import math
import os
import sys
import threading
import time
import uuid
from collections.abc import Callable
from typing import Any, NoReturn

import can
import numpy as np

from daemon.exitcodes import ExitCode
from daemon.tools.bench.replaybench import drive_script
from daemon.tools.bench.stats import distribution
from daemon.tools.bench.traffic import CHAIR_PERIOD_US, ChairThread, Flooder, monotonic_us
from daemon.tools.sim.routes import ScriptedJoystick
from drivers.can.codec import Codec
from drivers.whill_sim.model import WhillModel
from drivers.whill_sim.node import WhillNode

CHAIR_PHASE_US = CHAIR_PERIOD_US // 2
STAMPS_KEPT = 64


class TickLog:
    """Per-tick records in flat integer arrays (no per-tick objects: RSS stays the daemon's)."""

    def __init__(self) -> None:
        self.index = array.array("q")
        self.scheduled = array.array("q")
        self.started = array.array("q")
        self.sent = array.array("q")
        self.joy_stamp = array.array("q")
        self.anchor = threading.Event()
        self.anchor_us = 0
        self._stamps: dict[int, int] = {}

    def tick(self, index: int, scheduled_us: int, started_us: int) -> None:
        if not self.anchor.is_set():
            self.anchor_us = scheduled_us
            self.anchor.set()
        self.index.append(index)
        self.scheduled.append(scheduled_us)
        self.started.append(started_us)
        self.sent.append(-1)
        self.joy_stamp.append(-1)

    def sent_now(self, joystick_t_us: int | None) -> None:
        """The current tick's WheelCommand send returned; ``joystick_t_us``: receive time of
        the joystick sample it was built from."""
        self.sent[-1] = monotonic_us()
        if joystick_t_us is not None:
            self.joy_stamp[-1] = self.stamp_of(joystick_t_us)

    def stamp_of(self, receive_t_us: int) -> int:
        """Bus timestamp of the joystick frame received at ``receive_t_us`` (-1: unknown)."""
        return self._stamps.get(receive_t_us, -1)

    def joystick_frame(self, receive_t_us: int, bus_stamp_us: int) -> None:
        stamps = self._stamps
        stamps[receive_t_us] = bus_stamp_us
        if len(stamps) > STAMPS_KEPT:
            del stamps[next(iter(stamps))]


# ------------------------------------------------------------------------- the two daemons


class Harness:
    """What the control thread needs of a daemon under test."""

    log: TickLog
    bus: can.BusABC

    def run(self) -> None:  # pragma: no cover - interface
        raise NotImplementedError


def _wheelassist(cfg: Any, log: TickLog, joystick_id: int, wheel_id: int) -> Harness:
    import daemon.runtime.service as service_module
    from daemon.protocol.framed import CHAIR_MESSAGES
    from daemon.runtime.notify import Notifier
    from daemon.runtime.scheduler import Ticker, TickTiming
    from drivers.can.bus import open_bus
    from drivers.can.source import Frame

    codec = Codec.from_dbc()
    bus = open_bus(cfg.bus, receive_ids=[codec.arbitration_id(n) for n in CHAIR_MESSAGES])

    class TimedTicker(Ticker):
        async def wait(self) -> TickTiming:
            timing = await super().wait()
            log.tick(timing.index, timing.scheduled_us, timing.started_us)
            return timing

    class TimedService(service_module.Service):
        def _open(self) -> None:
            super()._open()
            source, sender = self.frame_source, self.frame_sender
            assert source is not None and sender is not None
            poll, send = source.poll, sender.send
            state_of = self.core

            service = self

            def timed_poll() -> Any:
                items = poll()
                floor_us = service.stamp_floor_us  # the least stamp the core will see
                for item in items:
                    if type(item) is Frame and item.arbitration_id == joystick_id:
                        log.joystick_frame(max(item.t_us, floor_us), item.bus_timestamp_us)
                return items

            def timed_send(arbitration_id: int, data: bytes, **kw: Any) -> Any:
                err = send(arbitration_id, data, **kw)
                if arbitration_id == wheel_id:
                    joy = state_of.state.joystick
                    log.sent_now(None if joy is None else joy.t_us)
                return err

            source.poll = timed_poll  # type: ignore[method-assign]
            sender.send = timed_send  # type: ignore[method-assign]

    service = TimedService(cfg, bus=bus, notifier=Notifier(""))

    class Run(Harness):
        def run(self) -> None:
            # The service builds its Ticker by this module-level name: swap it for the run.
            names = vars(service_module)
            saved = names["Ticker"]
            names["Ticker"] = TimedTicker
            try:
                asyncio.run(service.run())
            finally:
                names["Ticker"] = saved

    harness = Run()
    harness.log = log
    harness.bus = bus
    return harness


def _baseline(cfg: Any, log: TickLog, joystick_id: int, channel: str) -> Harness:
    from daemon.tools.bench.baseline import BaselineDaemon

    bus = can.Bus(interface="virtual", channel=channel, preserve_timestamps=True)

    class TimedBaseline(BaselineDaemon):
        ticks_started = 0

        def on_message_received(self, msg: can.Message) -> None:
            t_us = monotonic_us()
            if msg.arbitration_id == joystick_id:
                log.joystick_frame(t_us, round(msg.timestamp * 1e6))
            self.handle(msg, t_us)

        def on_tick(self, scheduled_us: int, started_us: int, sent_us: int) -> None:
            log.tick(self.ticks_started, scheduled_us, started_us)
            self.ticks_started += 1
            log.sent[-1] = sent_us
            joy = self.state.joystick
            if joy is not None:
                log.joy_stamp[-1] = log.stamp_of(joy.t_us)

    daemon = TimedBaseline(cfg, bus)
    stop = threading.Event()

    class Run(Harness):
        def run(self) -> None:
            daemon.run(stop)

    harness = Run()
    harness.log = log
    harness.bus = bus
    return harness


# -------------------------------------------------------------------------- measuring


def rss_mb() -> float:
    with open("/proc/self/status", encoding="ascii") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return math.nan


def _machine_busy_ns() -> int:
    with open("/proc/stat", encoding="ascii") as f:
        fields = [int(x) for x in f.readline().split()[1:]]
    busy = sum(fields[:8]) - fields[3] - fields[4]  # all but idle and iowait (no guests)
    return busy * 1_000_000_000 // os.sysconf("SC_CLK_TCK")


def _thread_cpu_ns(ident: int) -> int | None:
    try:
        return time.clock_gettime_ns(time.pthread_getcpuclockid(ident))
    except (OSError, ProcessLookupError):
        return None


class Snapshot:
    def __init__(self, harness_idents: set[int]) -> None:
        self.wall_ns = time.monotonic_ns()
        self.process_ns = time.process_time_ns()
        self.machine_ns = _machine_busy_ns()
        self.threads: dict[int, tuple[bool, int]] = {}
        self.main_ident = threading.main_thread().ident
        for t in threading.enumerate():
            ident = t.ident
            if ident is None:
                continue
            cpu = _thread_cpu_ns(ident)
            if cpu is not None:
                self.threads[ident] = (ident in harness_idents, cpu)


def _cpu_between(a: Snapshot, b: Snapshot) -> dict[str, float]:
    wall = b.wall_ns - a.wall_ns
    daemon = harness = main = 0
    for ident, (is_harness, cpu_b) in b.threads.items():
        cpu_a = a.threads.get(ident, (is_harness, 0))[1]
        if is_harness:
            harness += cpu_b - cpu_a
        else:
            daemon += cpu_b - cpu_a
            if ident == b.main_ident:
                main += cpu_b - cpu_a
    process = b.process_ns - a.process_ns
    other = (b.machine_ns - a.machine_ns) - process
    return {
        "cpu_percent_one_core": 100.0 * daemon / wall,
        # The control loop's thread; the rest is the bus reader (wheelassist: AsyncFrameSource's
        # thread; baseline: the Notifier's).
        "cpu_percent_main_thread": 100.0 * main / wall,
        "cpu_percent_reader_thread": 100.0 * (daemon - main) / wall,
        "harness_cpu_percent": 100.0 * harness / wall,
        "other_cpu_percent": max(0.0, 100.0 * other / wall),
    }


def summarise(log: TickLog, lo: int, hi: int, period_us: int) -> dict[str, Any]:
    """Figures of the ticks ``lo:hi`` of ``log``."""
    idx = log.index[lo:hi]
    sched = log.scheduled[lo:hi]
    started = log.started[lo:hi]
    sent = log.sent[lo:hi]
    joy = log.joy_stamp[lo:hi]
    late = [s - d for s, d in zip(started, sched, strict=True)]
    skipped = sum(max(0, b - a - 1) for a, b in itertools.pairwise(idx))
    compute = [e - s for s, e in zip(started, sent, strict=True) if e >= 0]
    ages = [e - j for e, j in zip(sent, joy, strict=True) if e >= 0 and j >= 0]
    return {
        "ticks": len(idx),
        "tick_compute_us": distribution(compute),
        "tick_jitter_us": distribution([abs(x) for x in late]),
        "missed_ticks": sum(1 for x in late if x > period_us // 2) + skipped,
        "skipped_ticks": skipped,
        "input_age_ms": distribution(ages, 1e-3),
        "input_age_samples": len(ages),
    }


def _measure(
    harness: Harness,
    log: TickLog,
    chair_bus: can.BusABC,
    node: WhillNode,
    flooder: Flooder,
    segments: list[dict[str, Any]],
    period_us: int,
    warmup_s: float,
) -> dict[str, Any]:
    """Start the chair and the flooder once the daemon ticks, then measure each segment."""
    if not log.anchor.wait(10.0):
        raise RuntimeError("the daemon did not tick within 10 s")
    now = monotonic_us()
    first = log.anchor_us + CHAIR_PHASE_US
    steps = max(0, -(-(now + 20_000 - first) // CHAIR_PERIOD_US))
    chair = ChairThread(chair_bus, node, first + steps * CHAIR_PERIOD_US)
    chair.start()
    flooder.start()
    harness_idents = {
        t.ident for t in (chair, flooder, threading.current_thread()) if t.ident is not None
    }
    time.sleep(warmup_s)
    out: dict[str, Any] = {"segments": {}}
    for i, seg in enumerate(segments):
        flooder.set(seg["flood_fps"], seg["mode"])
        time.sleep(seg["settle_s"])
        a = Snapshot(harness_idents)
        lo = len(log.index)
        sent_a = flooder.sent
        time.sleep(seg["duration_s"])
        hi = len(log.index)
        b = Snapshot(harness_idents)
        figures = summarise(log, lo, hi, period_us)
        figures.update(_cpu_between(a, b))
        window_s = (b.wall_ns - a.wall_ns) / 1e9
        figures["window_s"] = window_s
        figures["flood_fps_achieved"] = (flooder.sent - sent_a) / window_s
        if i == 0:
            out["process_rss_mb"] = rss_mb()
        out["segments"][seg["name"]] = figures
    flooder.set(0.0)
    out["chair_late_bursts"] = chair.late_bursts
    out["chair_frames_sent"] = chair.frames_sent
    chair.stop.set()
    flooder.stop.set()
    return out


def run(
    impl: str,
    hz: float,
    segments: list[dict[str, Any]],
    warmup_s: float,
    emit: Callable[[str], None] = print,
    priority: str = "SCHED_OTHER",
) -> NoReturn:
    """Measure, ``emit`` the JSON document and end the process (0: ok, 1: an error)."""
    channel = f"bench-{uuid.uuid4().hex[:10]}"
    codec = Codec.from_dbc()
    wheel_id = codec.arbitration_id("WheelCommand")
    joystick_id = codec.arbitration_id("Joystick")
    total_s = warmup_s + sum(s["settle_s"] + s["duration_s"] for s in segments) + 30.0
    chair_bus = can.Bus(
        interface="virtual",
        channel=channel,
        preserve_timestamps=True,
        can_filters=[{"can_id": wheel_id, "can_mask": 0x7FF, "extended": False}],
    )
    node = WhillNode(
        WhillModel(rng=np.random.default_rng(3)),
        ScriptedJoystick(drive_script(total_s, seed=7)),
        codec,
    )
    harness_rss = rss_mb()

    from daemon.config.settings import load_config

    cfg = load_config(
        None,
        [
            "recording.enabled=false",
            "bus.interface=virtual",
            f"bus.channel={channel}",
            f"timing.tick_hz={hz}",
        ],
    )
    log = TickLog()
    if impl == "wheelassist":
        harness = _wheelassist(cfg, log, joystick_id, wheel_id)
    elif impl == "baseline":
        harness = _baseline(cfg, log, joystick_id, channel)
    else:
        raise ValueError(f"unknown implementation {impl!r}")
    from daemon.protocol.framed import CHAIR_MESSAGES

    flooder = Flooder(harness.bus, tuple(codec.arbitration_id(n) for n in CHAIR_MESSAGES))
    period_us = round(1e6 / hz)
    result: dict[str, Any] = {
        "impl": impl,
        "tick_hz": hz,
        "harness_rss_mb": harness_rss,
        "priority": priority,
    }

    def control() -> None:
        try:
            result.update(
                _measure(harness, log, chair_bus, node, flooder, segments, period_us, warmup_s)
            )
            result["warmup_s"] = warmup_s
            result["rss_mb"] = result["process_rss_mb"] - harness_rss
        except BaseException as exc:  # reported in the JSON; the run still ends
            result["error"] = f"{type(exc).__name__}: {exc}"
        # The figures are out: end the process now rather than wait for the daemon's
        # controlled stop (nothing after this point is measured).
        emit(json.dumps(result))
        sys.stdout.flush()
        os._exit(ExitCode.OK if "error" not in result else ExitCode.FAILURE)

    threading.Thread(target=control, name="bench-control", daemon=True).start()
    try:
        harness.run()
        result.setdefault("error", "the daemon stopped before the measurements ended")
    except BaseException as exc:
        result.setdefault("error", f"daemon: {type(exc).__name__}: {exc}")
    emit(json.dumps(result))
    sys.stdout.flush()
    os._exit(ExitCode.FAILURE)


FIFO_PRIORITY = 20
"""systemd/README.md's real-time drop-in for the service: CPUSchedulingPriority=20."""


def set_priority(wanted: str) -> str:
    """Put this process (and every thread it starts) at ``wanted``; what it got, as text."""
    if wanted == "normal":
        return "SCHED_OTHER"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(FIFO_PRIORITY))
    except (PermissionError, OSError) as exc:
        return f"SCHED_OTHER (SCHED_FIFO refused: {exc.strerror})"
    return f"SCHED_FIFO {FIFO_PRIORITY}"


def main(argv: list[str] | None = None) -> NoReturn:
    parser = argparse.ArgumentParser(prog="python -m daemon.tools.bench.realtime")
    parser.add_argument("--impl", required=True, choices=("wheelassist", "baseline"))
    parser.add_argument("--hz", type=float, required=True)
    parser.add_argument("--segments", required=True, help="JSON list of segments")
    parser.add_argument("--warmup", type=float, default=2.0)
    parser.add_argument("--priority", choices=("fifo", "normal"), default="fifo")
    args = parser.parse_args(argv)
    priority = set_priority(args.priority)
    run(args.impl, args.hz, json.loads(args.segments), args.warmup, priority=priority)


if __name__ == "__main__":
    main()
