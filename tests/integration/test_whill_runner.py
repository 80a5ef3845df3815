"""The responder in real time on python-can's ``virtual`` bus: a test-side task plays the
daemon (WheelCommands at 100 Hz, then silence); the chair drives, its own timeout brakes it and
SafeState goes out; the summary matches what the test sent and saw. And ``main`` (the
``wheelassist responder`` subcommand): JSON summary, exit codes, SIGTERM.

The machine may be loaded (other processes on the same cores). What the chair does is judged
on its own (simulated) time; the frame rates by accounting for every slot of the node's grid,
sent or counted missed (a late poll skips the slots it missed); the few wall-clock bounds get,
on top of what they allow an idle machine, the time this process was kept waiting for a CPU
(``_CpuWait``), so they still catch a responder that is late by itself.
"""

from __future__ import annotations

import asyncio
import itertools
import json
import os
import signal
import subprocess
import sys
import time
import uuid
from collections.abc import Coroutine
from pathlib import Path
from typing import Any, TypeVar

import can
import numpy as np
import pytest

from daemon.cli import build_parser
from daemon.config.loader import ConfigError
from daemon.core.frames import Decoded
from daemon.core.safety import brake_deadline_s
from daemon.tools.sim.responder import load_script_csv, main, run_responder
from drivers.can.codec import Codec
from drivers.can.receiver import Receiver
from drivers.can.transmitter import Transmitter
from drivers.whill_sim.model import WhillModel, WhillParams
from drivers.whill_sim.node import SENT_MESSAGES, WhillNode
from drivers.whill_sim.stick import NEUTRAL

T = TypeVar("T")
CODEC = Codec.from_dbc()
_channels = itertools.count()
REPO = Path(__file__).resolve().parents[2]


RATE_HZ = {name: 1000.0 / (CODEC.layouts[name].cycle_time_ms or 1) for name in SENT_MESSAGES}


def channel() -> str:
    return f"responder-test-{uuid.uuid4().hex[:8]}-{next(_channels)}"


class _CpuWait:
    """How long this process's threads have been runnable but waiting for a CPU since the
    object was made: the run-queue time of Linux's ``/proc/self/task/*/schedstat``, per thread
    (a thread that ended in between is not counted, which only makes the bounds tighter). Zero
    where the kernel does not say, so the bounds stay those of an idle machine."""

    def __init__(self) -> None:
        self._start = self._waits_ns()

    @staticmethod
    def _waits_ns() -> dict[str, int]:
        waits: dict[str, int] = {}
        try:
            tids = os.listdir("/proc/self/task")
        except OSError:
            return waits
        for tid in tids:
            try:
                with open(f"/proc/self/task/{tid}/schedstat", encoding="ascii") as f:
                    waits[tid] = int(f.read().split()[1])
            except (OSError, IndexError, ValueError):
                continue
        return waits

    def seconds(self) -> float:
        now = self._waits_ns()
        return sum(max(0, ns - self._start.get(tid, 0)) for tid, ns in now.items()) / 1e9


def assert_every_slot_accounted(
    frames_sent: dict[str, int], missed_slots: int, max_late_ms: float, heard: list[can.Message]
) -> None:
    """Every grid slot of every message up to the last burst went out or was counted missed:
    the stated rates (DBC cycle times), no drift, no catch-up bursts. ``heard`` carry the
    sender's monotonic poll times (virtual bus); slots missed before the first burst heard
    lie within the largest lateness of the run."""
    times = [m.timestamp for m in heard]
    span_s = max(times) - min(times)
    slots = {name: span_s * RATE_HZ[name] + 1.0 for name in SENT_MESSAGES}
    for name in SENT_MESSAGES:
        assert frames_sent[name] <= slots[name] + 1.0, name  # one frame a slot at most
        assert frames_sent[name] >= slots[name] - 1.0 - missed_slots, name
    accounted = sum(frames_sent.values()) + missed_slots
    before_first = sum(max_late_ms / 1000.0 * rate for rate in RATE_HZ.values())
    n = len(SENT_MESSAGES)
    low, high = sum(slots.values()) - n, sum(slots.values()) + before_first + n
    assert low <= accounted <= high, (frames_sent, missed_slots, max_late_ms, span_s)


def run(coro: Coroutine[Any, Any, T], limit_s: float = 10.0) -> T:
    async def guarded() -> T:
        return await asyncio.wait_for(coro, limit_s)

    return asyncio.run(guarded())


class Neutral:
    def sample(self, t_us: int, truth: object) -> Any:
        return NEUTRAL


WHEEL_RADPS = 5.0


def _drive_then_go_silent() -> tuple[Any, list[float], list[can.Message], float]:
    """One run: the summary, when the test sent its commands, the frames the test heard, and
    how long the process waited for a CPU meanwhile."""
    name = channel()
    chair_bus = can.Bus(interface="virtual", channel=name, preserve_timestamps=True)
    daemon_bus = can.Bus(interface="virtual", channel=name, preserve_timestamps=True)
    node = WhillNode(WhillModel(WhillParams(), rng=np.random.default_rng(3)), Neutral(), CODEC)

    async def play_daemon(t_start: float) -> list[float]:
        """3 arming commands (Enable 0, zeros) then 47 driving ones, every 10 ms."""
        tx = Transmitter(CODEC)
        sent: list[float] = []
        await asyncio.sleep(0.05)
        due = time.monotonic()
        for i in range(50):
            enable = int(i >= 3)
            speed = WHEEL_RADPS if enable else 0.0
            arbitration_id, data = tx.next_frame(
                "WheelCommand",
                {"LeftWheelSpeed": speed, "RightWheelSpeed": speed, "Enable": enable},
            )
            daemon_bus.send(
                can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=False)
            )
            sent.append(time.monotonic() - t_start)
            due += 0.01
            await asyncio.sleep(max(0.0, due - time.monotonic()))
        return sent

    async def scenario() -> tuple[Any, list[float]]:
        t_start = time.monotonic()
        responder = asyncio.create_task(run_responder(chair_bus, node, duration_s=1.3))
        sent = await play_daemon(t_start)
        return await responder, sent

    cpu_wait = _CpuWait()
    try:
        summary, sent = run(scenario())
        waited_s = cpu_wait.seconds()
        heard: list[can.Message] = []
        while (msg := daemon_bus.recv(0.0)) is not None:
            heard.append(msg)
    finally:
        chair_bus.shutdown()
        daemon_bus.shutdown()
    return summary, sent, heard, waited_s


def test_run_responder_drives_then_brakes_on_silence() -> None:
    v_cmd_mps = WHEEL_RADPS * 0.133
    # The test's own daemon must keep its 100 Hz: a gap near the chair's 100 ms command
    # timeout (a starved machine) would make the chair time out mid-drive, rightly, and the
    # run would test something else; such a run is done again.
    for _attempt in range(3):
        summary, sent, heard, waited_s = _drive_then_go_silent()
        if max(b - a for a, b in itertools.pairwise(sent)) < 0.09:
            break
    else:
        pytest.fail("the machine starved the test's daemon near the command timeout 3 times")

    assert summary.ended_by == "duration" and 1.3 <= summary.duration_s < 1.4 + waited_s
    assert summary.commands_accepted == len(sent) == 50 and summary.commands_rejected == {}
    # Moving: about the commanded speed (the motors settle within 0.47 s of driving).
    assert 0.9 * v_cmd_mps <= summary.max_speed_mps <= 1.01 * v_cmd_mps
    assert summary.final_y_m == 0.0 and summary.final_psi_rad == 0.0  # equal wheels: straight
    assert summary.distance_m == pytest.approx(summary.final_x_m, rel=1e-9)
    assert 0.2 < summary.distance_m < v_cmd_mps * (sent[-1] - sent[3] + 0.1 + 0.5)
    # Silence: the responder's own timeout, 100 ms after the last command, then standstill.
    (timeout,) = summary.safe_state_events
    assert timeout.reason == "command-timeout" and summary.final_safe_state
    assert timeout.last_command_at_s is not None and timeout.standstill_at_s is not None
    # Both are whole microseconds in seconds: compare them as such (0.646 - 0.546 < 0.1).
    assert 100_000 <= round((timeout.at_s - timeout.last_command_at_s) * 1e6) < 101_000
    assert abs(timeout.last_command_at_s - sent[-1]) < 0.03 + waited_s  # read vs send time
    deadline_s = brake_deadline_s(summary.max_speed_mps, 1.5, 0.1)
    assert timeout.standstill_at_s - timeout.last_command_at_s <= deadline_s
    assert timeout.stop_time_s is not None and timeout.stop_time_s >= v_cmd_mps / 1.5 * 0.9
    # What the daemon's side heard: every frame good, as many as the summary says were sent.
    rx = Receiver(CODEC, accept=CODEC.names(sender="Chair"))
    decoded = [rx.receive(m.arbitration_id, bytes(m.data), i) for i, m in enumerate(heard)]
    assert all(isinstance(d, Decoded) for d in decoded)
    good = [d for d in decoded if isinstance(d, Decoded)]
    counts = {n: sum(1 for d in good if d.name == n) for n in SENT_MESSAGES}
    assert counts == summary.frames_sent
    assert_every_slot_accounted(counts, summary.missed_slots, summary.max_send_late_ms, heard)
    # ... and the grid was served to the end of the 1.3 s (130 and 13 slots on an idle machine).
    assert max(m.timestamp for m in heard) - min(m.timestamp for m in heard) >= 1.28 - waited_s
    safe = [int(d.values["SafeState"]) for d in good if d.name == "ChairStatus"]
    # Power-up SafeState, armed while driving, SafeState again after the timeout.
    assert [k for k, _ in itertools.groupby(safe)] == [1, 0, 1]
    last_status = [d for d in good if d.name == "ChairStatus"][-1].values
    assert last_status["ErrorCode"] == 1  # COMMAND_TIMEOUT
    last_speeds = [d for d in good if d.name == "WheelSpeeds"][-1].values
    assert last_speeds == {"LeftSpeed": 0.0, "RightSpeed": 0.0}
    assert summary.send_failures == 0 and summary.bus_errors == {}
    assert summary.max_send_late_ms < 20.0 + 1000.0 * waited_s


def test_run_responder_ends_when_the_bus_closes() -> None:
    bus = can.Bus(interface="virtual", channel=channel(), preserve_timestamps=True)
    node = WhillNode(WhillModel(), Neutral(), CODEC)

    async def scenario() -> Any:
        task = asyncio.create_task(run_responder(bus, node, duration_s=None))
        # Running (ten Joystick frames out), however long a loaded machine takes to get there.
        while node.stats.frames_sent["Joystick"] < 10 and not task.done():
            await asyncio.sleep(0.01)
        bus.shutdown()
        return await task

    summary = run(scenario(), limit_s=5.0)
    assert summary.ended_by == "bus-closed" and summary.bus_errors.get("closed", 0) >= 1
    assert summary.frames_sent["Joystick"] >= 10


def test_run_responder_stops_on_the_event_and_refuses_a_bad_duration() -> None:
    bus = can.Bus(interface="virtual", channel=channel(), preserve_timestamps=True)
    node = WhillNode(WhillModel(), Neutral(), CODEC)

    async def scenario() -> Any:
        stop = asyncio.Event()
        task = asyncio.create_task(run_responder(bus, node, duration_s=None, stop=stop))
        await asyncio.sleep(0.1)
        stop.set()
        return await task

    cpu_wait = _CpuWait()
    try:
        summary = run(scenario(), limit_s=5.0)
        waited_s = cpu_wait.seconds()
        with pytest.raises(ValueError):
            run(run_responder(bus, node, duration_s=float("nan")))
    finally:
        bus.shutdown()
    # Noticed within MAX_WAIT_S (50 ms) of the 0.1 s, on an idle machine.
    assert summary.ended_by == "stop" and summary.duration_s < 0.2 + waited_s


# ------------------------------------------------------------------------------ main


def parse(*argv: str) -> Any:
    return build_parser().parse_args(["responder", *argv])


def test_main_writes_the_summary_and_exits_zero(tmp_path: Path) -> None:
    out = tmp_path / "summary.json"
    name = channel()
    args = parse(
        "--interface", "virtual", "--channel", name, "--duration", "0.5",
        "--summary-json", str(out), "--route", "none",
    )  # fmt: skip
    listener = can.Bus(interface="virtual", channel=name, preserve_timestamps=True)
    cpu_wait = _CpuWait()
    try:
        assert main(args) == 0
        waited_s = cpu_wait.seconds()
        heard: list[can.Message] = []
        while (msg := listener.recv(0.0)) is not None:
            heard.append(msg)
    finally:
        listener.shutdown()
    summary = json.loads(out.read_text(encoding="utf-8"))
    assert summary["ended_by"] == "duration" and 0.5 <= summary["duration_s"] < 0.6 + waited_s
    heard_counts = {
        n: sum(1 for m in heard if m.arbitration_id == CODEC.arbitration_id(n))
        for n in SENT_MESSAGES
    }
    assert summary["frames_sent"] == heard_counts
    assert_every_slot_accounted(
        heard_counts, summary["missed_slots"], summary["max_send_late_ms"], heard
    )
    # 50 and 5 slots in 0.5 s on an idle machine.
    assert max(m.timestamp for m in heard) - min(m.timestamp for m in heard) >= 0.48 - waited_s
    assert summary["commands_accepted"] == 0 and summary["safe_state_events"] == []
    assert summary["final_safe_state"] is True and summary["distance_m"] == 0.0


def test_main_exit_codes(tmp_path: Path) -> None:
    bad_script = tmp_path / "bad.csv"
    bad_script.write_text("time,forward,side\n0,0,0\n", encoding="utf-8")
    assert main(parse("--interface", "virtual", "--script", str(bad_script))) == 2
    with pytest.raises(SystemExit) as refused:  # the parser refuses it (daemon.cliargs)
        parse("--interface", "virtual", "--duration", "-1")
    assert refused.value.code == 2
    built = parse("--interface", "virtual")
    built.duration = -1.0  # and main, for a namespace built by hand
    assert main(built) == 2
    assert main(parse("--set", "bus.bitrate=5")) == 2  # validated by the config loader
    assert main(parse("--interface", "no-such-interface", "--duration", "0.1")) == 3


def test_script_csv(tmp_path: Path) -> None:
    path = tmp_path / "stick.csv"
    path.write_text("t_s,forward,side\n0,0,0\n1,0.5,-0.5\n\n2,0.5,-0.5\n", encoding="utf-8")
    stick = load_script_csv(path)
    half = stick.sample(500_000, NEUTRAL_POSE)
    assert (half.forward, half.side) == pytest.approx((0.25, -0.25))
    assert stick.sample(3_000_000, NEUTRAL_POSE).forward == 0.5
    path.write_text("t_s,forward,side\n0,zero,0\n", encoding="utf-8")
    with pytest.raises(ConfigError, match="not a number"):
        load_script_csv(path)
    path.write_text("t_s,forward,side\n1,0,0\n0,0,0\n", encoding="utf-8")
    with pytest.raises(ConfigError, match="decrease"):
        load_script_csv(path)
    with pytest.raises(ConfigError, match="cannot read"):
        load_script_csv(tmp_path / "missing.csv")


class _Pose:
    x_m = 0.0
    y_m = 0.0
    psi_rad = 0.0


NEUTRAL_POSE = _Pose()


def test_sigterm_ends_the_responder_cleanly(tmp_path: Path) -> None:
    out = tmp_path / "summary.json"
    proc = subprocess.Popen(
        [sys.executable, "-m", "daemon.cli", "responder", "--interface", "virtual",
         "--channel", channel(), "--summary-json", str(out), "--route", "none"],
        cwd=REPO, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert proc.stderr is not None
        line = proc.stderr.readline()  # printed once the signal handlers are in place
        assert "running on virtual" in line
        time.sleep(0.2)
        os.kill(proc.pid, signal.SIGTERM)
        assert proc.wait(timeout=10) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    summary = json.loads(out.read_text(encoding="utf-8"))
    assert summary["ended_by"] == "stop" and summary["frames_sent"]["Joystick"] >= 10
