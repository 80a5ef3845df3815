"""ACCEL_STALE: an accelerometer that is silent (or never spoke) leaves tilt unjudged.

Degrading: the chair drives on at the reduced speed a tilt would get (``monitor.tilt_reduce_scale``)
and the bit clears by itself once ImuAccel is back. An accelerometer never heard from since
start-up is as stale as one gone silent. While it is stale the last tilt it showed still counts,
so a latched TILT_SEVERE cannot clear for want of data. Closed loop on the simulated WHILL.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from daemon.core import TickFrames
from daemon.faults import Fault
from daemon.settings import load_config
from daemon.simulation import Simulation
from drivers.whill_sim import ScriptedJoystick
from drivers.whill_sim.node import FrameFault

STRAIGHT = ((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (1.5, 1.0, 0.0), (14.0, 1.0, 0.0), (14.1, 0, 0))
Hook = Callable[[Simulation, int], None]


@dataclass
class AccelDrive:
    rows: list[tuple[float, float, int, int]]
    """(t_s, true speed m/s, FaultBits, latched-fault bits) after every tick."""
    summary: dict[str, object]

    def span(self, fault: Fault) -> list[float]:
        return [t for t, _, bits, _ in self.rows if bits & fault.mask]


def accel_drive(
    trace: Sequence[Sequence[float]],
    hooks: Sequence[tuple[float, Hook]],
    duration_s: float = 16.0,
) -> AccelDrive:
    sim = Simulation(
        load_config(),
        ScriptedJoystick(trace),
        hooks=[(round(t * 1e6), h) for t, h in hooks],
        duration_s=duration_s,
    )
    rows: list[tuple[float, float, int, int]] = []
    run_tick = sim.core.run_tick

    def recording(t_us: int, **kwargs: bool) -> TickFrames:
        frames = run_tick(t_us, **kwargs)
        latched = sum(f.mask for f in sim.core.state.latched)
        rows.append((t_us / 1e6, sim.model.truth().v_mps, frames.output.fault_bits, latched))
        return frames

    sim.core.run_tick = recording  # type: ignore[method-assign]
    return AccelDrive(rows, sim.run().summary())


def _accel(silent: bool) -> Hook:
    def hook(sim: Simulation, t_us: int) -> None:
        sim.node.tamper.set("ImuAccel", FrameFault.DROPOUT, silent)

    return hook


def test_a_silent_accelerometer_slows_the_chair_and_clears_when_it_is_back() -> None:
    cfg = load_config()
    d = accel_drive(STRAIGHT, [(5.0, _accel(True)), (9.0, _accel(False))])
    stale = d.span(Fault.ACCEL_STALE)
    timeout_s = cfg.timing.imu_timeout_ms / 1e3
    assert stale, d.summary["faults_detected"]
    assert 5.0 + timeout_s - 0.01 <= stale[0] <= 5.0 + timeout_s + 0.03
    assert 8.98 <= stale[-1] <= 9.05, "clears with the first frame back"
    top = max(v for t, v, _, _ in d.rows if t < 5.0)
    reduced = cfg.monitor.tilt_reduce_scale * cfg.limits.max_forward_mps
    assert top > reduced + 0.3
    # Slowed to the reduced speed (1 s to get there), and back to full speed after.
    assert all(v <= reduced + 0.02 for t, v, _, _ in d.rows if 6.5 <= t <= 9.0)
    assert max(v for t, v, _, _ in d.rows if t > 11.0) > reduced + 0.3
    faults = d.summary["faults_detected"]
    assert isinstance(faults, list) and [f["code"] for f in faults] == ["ACCEL_STALE"], faults
    assert not any(latched for t, _, _, latched in d.rows if t > 2.0), "degrading: no stop"


def test_an_accelerometer_never_heard_from_is_stale() -> None:
    cfg = load_config()
    d = accel_drive(STRAIGHT, [(0.0, _accel(True))], duration_s=6.0)
    stale = d.span(Fault.ACCEL_STALE)
    timeout_s = cfg.timing.imu_timeout_ms / 1e3
    assert stale and stale[0] <= timeout_s + 0.02, stale[:1]
    assert stale[-1] == d.rows[-1][0], "stays raised while it never speaks"
    reduced = cfg.monitor.tilt_reduce_scale * cfg.limits.max_forward_mps
    top = max(v for _, v, _, _ in d.rows)
    assert 0.3 < top <= reduced + 0.02, "drives, at the reduced speed"


def test_a_latched_severe_tilt_does_not_clear_while_the_accelerometer_is_stale() -> None:
    def tilt(roll_deg: float) -> Hook:
        def hook(sim: Simulation, t_us: int) -> None:
            sim.model.set_tilt(math.radians(roll_deg), 0.0, t_us)

        return hook

    # Driving; 20 degrees at 3 s (a latching stop); the accelerometer falls silent at 6 s;
    # the chair is level again at 7 s and the stick neutral from 5 s; frames back at 10 s.
    trace = ((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (1.5, 0.6, 0.0), (5.0, 0.0, 0.0), (14.0, 0.0, 0.0))
    hooks = [(3.0, tilt(20.0)), (6.0, _accel(True)), (7.0, tilt(0.0)), (10.0, _accel(False))]
    d = accel_drive(trace, hooks, duration_s=14.0)
    severe = [t for t, _, _, latched in d.rows if latched & Fault.TILT_SEVERE.mask]
    assert severe and severe[0] < 4.0, d.summary["faults_detected"]
    assert severe[-1] >= 9.98, "held while stale, although level and neutral since 7 s"
    assert severe[-1] < 12.0, "cleared once the accelerometer showed the chair level again"
