"""The asyncio service against the simulated WHILL in real time, in one process.

Both run in one event loop on a python-can ``virtual`` channel (two Bus objects), so this
exercises the real service code path (guarded reader thread, drift-free ticker, FrameSender,
signals-as-methods) without SocketCAN; the separate-process tier over vcan0 is
``tests/test_hil_vcan.py``. Deadlines are generous safety bounds, not benchmarks.
"""

from __future__ import annotations

import asyncio
import uuid

import can
import numpy as np
import pytest

from daemon.notify import Notifier
from daemon.service import Service
from daemon.settings import load_config
from drivers.whill_sim import ScriptedJoystick, WhillModel
from drivers.whill_sim.node import WhillNode
from drivers.whill_sim.runner import ResponderSummary, run_responder


def _buses() -> tuple[can.BusABC, can.BusABC]:
    ch = f"svc-{uuid.uuid4().hex[:8]}"
    return (
        can.Bus(interface="virtual", channel=ch),
        can.Bus(interface="virtual", channel=ch),
    )


async def _drive(
    script: list[tuple[float, float, float]], *, stop_after_s: float, duration_s: float
) -> tuple[int, ResponderSummary, Service]:
    cfg = load_config(None, ["bus.interface=virtual", "recording.enabled=false"])
    daemon_bus, chair_bus = _buses()
    service = Service(cfg, bus=daemon_bus, notifier=Notifier(""))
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


def test_service_drives_then_sigterm_stops_and_exits_zero() -> None:
    script = [(0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (1.3, 0.7, 0.0), (10.0, 0.7, 0.0)]
    rc, summary, service = asyncio.run(_drive(script, stop_after_s=3.0, duration_s=8.0))
    assert rc == 0
    assert summary.distance_m > 0.5, "the chair drove under the service's commands"
    assert service.stats.commands_sent >= 250, "about 100 Hz for 3 s"
    # The controlled stop brought it to rest before the process ended: the responder's
    # own command timeout (which fires once the daemon is gone) found the chair standing.
    assert summary.timeouts, "the responder saw the daemon go quiet after its exit"
    for event in summary.timeouts:
        assert event.stop_time_s is not None and event.stop_time_s <= 0.011, event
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
