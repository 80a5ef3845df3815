"""The asyncio service against the simulated WHILL in real time, in one process.

Both run in one event loop on a python-can ``virtual`` channel (two Bus objects), so this
exercises the real service code path (guarded reader thread, drift-free ticker, FrameSender,
signals-as-methods) without SocketCAN; the separate-process tier over vcan0 is
``tests/system/test_hil_vcan.py``. Deadlines are generous safety bounds, not benchmarks.
"""

from __future__ import annotations

import asyncio
import math
import time
import uuid
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can
import numpy as np
import pytest

from daemon.config.settings import load_config
from daemon.core.safety import brake_deadline_s
from daemon.runtime.notify import Notifier
from daemon.runtime.recorder import SyncRecorder
from daemon.runtime.service import Recorder, Service
from daemon.tools.replay.run import replay
from daemon.tools.sim.responder import ResponderSummary, SafeStateSummary, run_responder
from daemon.tools.sim.routes import RouteFollower, RouteFollowerParams, ScriptedJoystick
from drivers.whill_sim.model import WhillModel
from drivers.whill_sim.node import WhillNode


def _buses() -> tuple[can.BusABC, can.BusABC]:
    ch = f"svc-{uuid.uuid4().hex[:8]}"
    return (
        can.Bus(interface="virtual", channel=ch),
        can.Bus(interface="virtual", channel=ch),
    )


async def _drive(
    script: list[tuple[float, float, float]],
    *,
    stop_after_s: float,
    duration_s: float,
    recorder: Any = None,
) -> tuple[int, ResponderSummary, Service]:
    cfg = load_config(None, ["bus.interface=virtual", "recording.enabled=false"])
    daemon_bus, chair_bus = _buses()
    service = Service(cfg, bus=daemon_bus, notifier=Notifier(""), recorder=recorder)
    node = WhillNode(WhillModel(rng=np.random.default_rng(3)), ScriptedJoystick(script))
    stop = asyncio.Event()

    async def stop_later() -> None:
        await asyncio.sleep(stop_after_s)
        service.request_shutdown()

    try:
        resp = asyncio.create_task(run_responder(chair_bus, node, duration_s=duration_s, stop=stop))
        stopper = asyncio.create_task(stop_later())
        rc = await asyncio.wait_for(service.run(), timeout=duration_s + 5)
        await asyncio.sleep(0.3)
        stop.set()
        summary = await resp
        await stopper
    finally:
        daemon_bus.shutdown()
        chair_bus.shutdown()
    return rc, summary, service


# The drive+SIGTERM scenario runs on a loaded machine too. Daemon and chair share this one event
# loop, so a stall of the loop (the process kept waiting for a CPU) silences the daemon, and past
# the chair's 100 ms command timeout the chair rightly brakes on its own: the stall, not the
# service, made it. So the scenario asks for no fixed timing: the SIGTERM comes once the chair
# has driven, the end once the chair has timed out; the user lets go when the chair stops
# answering (a person does, and latched faults wait for it); what is judged is the chair's
# motion on its own simulated time.
STRAIGHT = np.array([[0.0, 0.0], [100.0, 0.0]])
SCENARIO_DEADLINE_S = 60.0
STALL_S = 0.08  # the loop stalled this long leaves the chair its 100 ms without a command


@dataclass
class _SigtermRun:
    rc: int
    summary: ResponderSummary
    service: Service
    exit_s: float
    """When ``service.run()`` returned, on the responder's clock (its summary's time base)."""
    stalls: list[tuple[float, float]]
    """(end, length) in s of each stall of the event loop (a 5 ms sleeper woken that much
    late, 2 ms and more), on about the responder's clock (its start read just before)."""

    def explains(self, event: SafeStateSummary) -> bool:
        """The loop stood still for most of the silence before ``event`` (in one stall or a
        few, the loop running between them too briefly to tick)."""
        if event.last_command_at_s is None:
            return False
        lo, hi = event.last_command_at_s - 0.02, event.at_s + 0.05  # about the same clock
        stood_s = sum(max(0.0, min(end, hi) - max(end - length, lo)) for end, length in self.stalls)
        return stood_s >= STALL_S


async def _drive_then_sigterm() -> _SigtermRun:
    cfg = load_config(None, ["bus.interface=virtual", "recording.enabled=false"])
    ch = f"svc-{uuid.uuid4().hex[:8]}"
    # As ``open_bus`` opens the virtual interface: the chair's send times reach the daemon.
    daemon_bus = can.Bus(interface="virtual", channel=ch, preserve_timestamps=True)
    chair_bus = can.Bus(interface="virtual", channel=ch, preserve_timestamps=True)
    service = Service(cfg, bus=daemon_bus, notifier=Notifier(""))
    # Neutral for 1 s, then forward 0.7 (reached at 2.5/s), straight on.
    user = RouteFollower(STRAIGHT, RouteFollowerParams(cruise_forward=0.7))
    node = WhillNode(WhillModel(rng=np.random.default_rng(3)), user)
    start_us = node.now_us
    stop = asyncio.Event()
    stalls: list[tuple[float, float]] = []
    t0 = time.monotonic()

    async def watch_the_loop() -> None:
        while not stop.is_set():
            before = time.monotonic()
            await asyncio.sleep(0.005)
            after = time.monotonic()
            if after - before - 0.005 >= 0.002:
                stalls.append((after - t0, after - before - 0.005))

    async def sigterm_once_driven() -> None:
        while node.model.truth().distance_m < 0.5 or service.stats.commands_sent < 300:
            await asyncio.sleep(0.01)
        service.request_shutdown()

    try:
        resp = asyncio.create_task(
            run_responder(chair_bus, node, duration_s=SCENARIO_DEADLINE_S, stop=stop)
        )
        watcher = asyncio.create_task(watch_the_loop())
        stopper = asyncio.create_task(sigterm_once_driven())
        rc = await asyncio.wait_for(service.run(), timeout=SCENARIO_DEADLINE_S)
        exit_us = node.now_us
        while not node.model.truth().safe_state:  # the chair's own timeout, once quiet
            await asyncio.sleep(0.01)
        stop.set()
        summary = await resp
        await stopper
        await watcher
    finally:
        daemon_bus.shutdown()
        chair_bus.shutdown()
    return _SigtermRun(rc, summary, service, (exit_us - start_us) / 1e6, stalls)


def test_service_drives_then_sigterm_stops_and_exits_zero() -> None:
    run = asyncio.run(asyncio.wait_for(_drive_then_sigterm(), SCENARIO_DEADLINE_S + 10.0))
    summary, service = run.summary, run.service
    assert run.rc == 0
    assert summary.distance_m > 0.5, "the chair drove under the service's commands"
    assert service.stats.commands_sent >= 300 and service.stats.commands_failed == 0
    received = summary.commands_accepted + sum(summary.commands_rejected.values())
    assert received == service.stats.commands_sent, "the chair heard every command"
    # The controlled stop brought it to rest before the process ended: the responder's own
    # command timeout, which fires once the daemon is gone, found the chair standing.
    after_exit = [e for e in summary.timeouts if e.at_s >= run.exit_s]
    during = [e for e in summary.timeouts if e.at_s < run.exit_s]
    assert after_exit or during, "the responder saw the daemon go quiet"
    for event in after_exit:
        assert event.stop_time_s is not None and event.stop_time_s <= 0.011, event
    # A timeout while the daemon ran: only a stalled loop explains it, and the chair braked.
    deadline_s = brake_deadline_s(summary.max_speed_mps, 1.5, 0.1)
    for event in during:
        assert run.explains(event), (event, [st for st in run.stalls if st[1] >= 0.02])
        assert event.last_command_at_s is not None and event.standstill_at_s is not None
        assert event.standstill_at_s - event.last_command_at_s <= deadline_s, event
    assert summary.max_speed_mps < 1.7
    assert service.core.state.limit_violations == 0


def test_service_starts_with_deflected_stick_and_nothing_moves() -> None:
    script = [(0.0, 0.8, 0.0), (10.0, 0.8, 0.0)]
    rc, summary, _service = asyncio.run(_drive(script, stop_after_s=2.0, duration_s=6.0))
    assert rc == 0
    assert summary.distance_m == 0.0
    assert summary.max_speed_mps == 0.0


@pytest.mark.parametrize("dummy", [0])
def test_service_reports_bus_open_failure(dummy: int) -> None:
    cfg = load_config(
        None,
        ["bus.interface=socketcan", "bus.channel=nonexistent0", "recording.enabled=false"],
    )
    service = Service(cfg, notifier=Notifier(""))
    assert asyncio.run(service.run()) == 3


def test_the_live_recording_replays_to_the_same_bits(tmp_path: Path) -> None:
    """Frames are taken in at each tick (early, then at the deadline) and recorded in the order
    they were decided on, stamped with their arrival time (on this virtual bus: the wall-clock
    stamp of the send, mapped onto the monotonic clock): replaying the recording through the
    same tick gives every WheelCommand and status frame the service sent, bit for bit.

    The replay is judged on every run, however the machine treated it. That the drive also
    moved is a precondition of a meaningful recording, not the service's doing: a process kept
    from the CPU starves the simulated chair of its slots (it then stops on its own), so such a
    run is driven once more with a warning, and only a second starved run fails."""
    script = [(0.0, 0.0, 0.0), (0.8, 0.0, 0.0), (1.0, 0.6, 0.2), (3.0, 0.6, -0.3), (9.0, 0.6, 0.0)]
    for attempt in (1, 2):
        path = tmp_path / f"live-{attempt}.blf"
        rc, summary, service = asyncio.run(
            _drive(script, stop_after_s=2.5, duration_s=6.0, recorder=SyncRecorder(path))
        )
        assert rc == 0
        messages = list(can.LogReader(str(path)))
        # The whole recording is in time order: frames by arrival (never before the previous
        # tick), each tick's records at its time, after the frames it took in.
        stamps = [m.timestamp for m in messages]
        assert stamps == sorted(stamps)
        cfg = load_config(None, ["bus.interface=virtual", "recording.enabled=false"])
        result = replay(path, cfg)
        assert result.identical, result.first_difference
        assert result.ticks == service.stats.ticks
        rx = sum(1 for m in messages if m.is_rx)
        drove = summary.distance_m > 0.3 and rx > 500 and service.stats.commands_sent > 200
        if drove:
            return
        starved = (
            f"missed {summary.missed_slots} slots, up to {summary.max_send_late_ms:.0f} ms late"
        )
        if attempt == 1 and summary.missed_slots > 0:
            warnings.warn(
                f"the simulated chair was starved ({starved}): driving again", stacklevel=1
            )
            continue
        pytest.fail(f"the drive did not move ({summary.distance_m:.2f} m, {rx} frames, {starved})")


def test_a_failed_reopen_is_tried_again_with_the_next_backoff(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The bus closes under the service: it reopens with backoff, and keeps trying for as long
    as opening fails (here twice), then resumes reading. Counts only, no timing asserted."""
    import daemon.runtime.service as service_module
    from drivers.can.bus import open_bus
    from drivers.can.buserror import BusOpenError

    channel = f"svc-{uuid.uuid4().hex[:8]}"
    cfg = load_config(
        None, ["bus.interface=virtual", f"bus.channel={channel}", "recording.enabled=false"]
    )
    opened: list[can.BusABC] = []
    failures = [2]

    def flaky_open(config: object, **kw: object) -> can.BusABC:
        if opened and failures[0] > 0:
            failures[0] -= 1
            raise BusOpenError("not yet")
        bus = open_bus(cfg.bus, **kw)  # type: ignore[arg-type]
        opened.append(bus)
        return bus

    monkeypatch.setattr(service_module, "open_bus", flaky_open)
    monkeypatch.setattr(service_module, "REOPEN_BACKOFF_S", (0.05, 0.05, 0.05))
    service = Service(cfg, notifier=Notifier(""))
    chair = can.Bus(interface="virtual", channel=channel)

    async def scenario() -> int:
        async def break_then_stop() -> None:
            await asyncio.sleep(0.3)
            opened[0].shutdown()  # the interface goes away under the reader
            for _ in range(200):
                await asyncio.sleep(0.02)
                if len(opened) == 2 and service._source is not None:
                    break
            chair.send(can.Message(arbitration_id=0x100, data=bytes(8), is_extended_id=False))
            await asyncio.sleep(0.1)
            service.request_shutdown()

        task = asyncio.create_task(break_then_stop())
        rc = await asyncio.wait_for(service.run(), timeout=20.0)
        await task
        return rc

    try:
        assert asyncio.run(scenario()) == 0
    finally:
        chair.shutdown()
    assert failures[0] == 0, "both failing opens were tried"
    assert len(opened) == 2 and service.stats.reopens == 1
    assert service.core.receiver.stats.frames >= 1, "frames are read again after the reopen"


class _FakeSource:
    def __init__(self, items: list[Any]) -> None:
        self.items = items

    def poll(self) -> list[Any]:
        items, self.items = self.items, []
        return items


class _ListRecorder(Recorder):
    def __init__(self) -> None:
        self.messages: list[can.Message] = []

    def record(self, msg: can.Message) -> None:
        self.messages.append(msg)

    def close(self) -> None:
        pass


def test_a_frame_is_never_stamped_before_the_previous_tick() -> None:
    """A frame that arrived before the last tick but reached the loop after it (a late reader)
    is taken in at that tick's time: new to this tick (an implausible encoder step among such
    frames is judged), and the recording stays in time order. Later arrivals keep theirs."""
    from drivers.can.buserror import BusError, BusErrorKind
    from drivers.can.source import Frame

    cfg = load_config(None, ["bus.interface=virtual", "recording.enabled=false"])
    recorder = _ListRecorder()
    daemon_bus, other_bus = _buses()
    other_bus.shutdown()
    service = Service(cfg, bus=daemon_bus, notifier=Notifier(""), recorder=recorder)
    service._stamp_floor_us = 1_000_000  # the previous tick
    service._source = _FakeSource(  # type: ignore[assignment]
        [
            BusError(BusErrorKind.IO_ERROR, "first", 999_000),
            Frame(0x110, bytes(8), 995_000),  # arrived before the tick
            Frame(0x120, bytes(8), 1_000_000),
            Frame(0x100, bytes(8), 1_004_000),  # after it: its own arrival time
        ]
    )
    service._ingest()
    pending = service.core._pending
    # Strictly increasing: two frames stamped alike, the estimator would drop the second.
    assert [v.t_us for v in pending] == [1_000_000, 1_000_001, 1_004_000]
    assert [round(m.timestamp * 1e6) for m in recorder.messages] == [
        1_000_000,
        1_000_001,
        1_004_000,
    ]
    assert service.stats.bus_errors == 1 and service._bus_fault
    daemon_bus.shutdown()


def test_encoder_frames_bunched_behind_a_late_tick_are_no_implausible_jump() -> None:
    """A stalled loop takes in several encoder frames that all arrived before the previous
    tick: each keeps a stamp of its own (the floor, then 1 us apart), so none is dropped as a
    duplicate sample and the step after them is one frame's, not an encoder jump."""
    from daemon.core.faults import Fault
    from drivers.can.codec import Codec
    from drivers.can.source import Frame

    codec = Codec.from_dbc()
    cfg = load_config(None, ["bus.interface=virtual", "recording.enabled=false"])
    daemon_bus, other_bus = _buses()
    other_bus.shutdown()
    service = Service(cfg, bus=daemon_bus, notifier=Notifier(""))
    step_rad = 0.12  # 12 rad/s at 100 Hz: the chair near its top speed

    def encoders(k: int, t_us: int) -> Frame:
        angle = (k * step_rad + math.pi) % (2 * math.pi) - math.pi
        data = codec.encode("WheelEncoders", {"LeftAngle": angle, "RightAngle": angle}, k % 16)
        return Frame(0x110, bytes(data), t_us)

    t0 = 1_000_000
    frames = [encoders(0, t0), encoders(1, t0 + 10_000)]
    service._source = _FakeSource(frames)  # type: ignore[assignment]
    service._ingest()
    service.core.run_tick(t0 + 15_000, bus_ok=True, shutdown=False)
    # The loop stalls 45 ms: three frames arrived before the tick at 60 ms, read after it.
    service._stamp_floor_us = t0 + 60_000
    late = [encoders(k, t0 + 10_000 * k) for k in (2, 3, 4)] + [encoders(5, t0 + 62_000)]
    service._source = _FakeSource(late)  # type: ignore[assignment]
    service._ingest()
    out = service.core.run_tick(t0 + 65_000, bus_ok=True, shutdown=False).output
    assert Fault.ENCODER_IMPLAUSIBLE not in out.raised, out.raised
    assert not out.fault_bits & Fault.ENCODER_IMPLAUSIBLE.mask
    daemon_bus.shutdown()


class _PingLog(Notifier):
    """Keeps the monotonic time of every WATCHDOG=1 the service sends."""

    def __init__(self) -> None:
        super().__init__("")
        self.pings_us: list[int] = []

    def watchdog(self) -> bool:
        self.pings_us.append(time.monotonic_ns() // 1000)
        return True


def test_a_stalled_loop_stops_feeding_the_watchdog_and_is_counted(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A stall longer than ``timing.watchdog_late_ms`` withholds WATCHDOG=1 although the ticker
    skips the missed deadlines (after a skip a tick is under one period late against its own
    deadline: judged on that, a loop stalling for seconds kept feeding the watchdog), and
    ServiceStats show the stall in full. The stall is injected, so the bounds hold on a busy
    machine too: load only lengthens it."""
    monkeypatch.setenv("WATCHDOG_USEC", "100000")
    monkeypatch.delenv("WATCHDOG_PID", raising=False)
    cfg = load_config(
        None, ["bus.interface=virtual", "recording.enabled=false", "timing.watchdog_late_ms=250"]
    )
    daemon_bus, chair_bus = _buses()
    pings = _PingLog()
    service = Service(cfg, bus=daemon_bus, notifier=pings)
    stall_s = 0.4
    stalled_at_us: list[int] = []
    run_tick = service.core.run_tick

    def stalling_run_tick(now: int, **kw: Any) -> Any:
        if service.stats.ticks == 50:
            stalled_at_us.append(time.monotonic_ns() // 1000)
            time.sleep(stall_s)  # the loop thread blocked, as by a page-in or a stuck syscall
        return run_tick(now, **kw)

    monkeypatch.setattr(service.core, "run_tick", stalling_run_tick)

    async def go() -> int:
        async def stop_later() -> None:
            while service.stats.ticks < 150:
                await asyncio.sleep(0.05)
            service.request_shutdown()

        stopper = asyncio.create_task(stop_later())
        rc = await asyncio.wait_for(service.run(), timeout=30)
        await stopper
        return rc

    try:
        assert asyncio.run(go()) == 0
    finally:
        daemon_bus.shutdown()
        chair_bus.shutdown()
    assert len(stalled_at_us) == 1
    stats = service.stats
    period_us = 10_000
    assert stats.max_late_us >= stall_s * 1e6 - period_us, stats
    assert stats.skipped_ticks >= round(stall_s * 1e6 / period_us) - 2, stats
    end_us = stalled_at_us[0] + round(stall_s * 1e6)
    before = [t for t in pings.pings_us if t < stalled_at_us[0]]
    after = [t for t in pings.pings_us if t > end_us]
    assert before, "the watchdog was fed while the loop was on time"
    assert not after, "fed again within 5 s of a 400 ms stall"
