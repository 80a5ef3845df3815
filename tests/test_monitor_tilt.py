"""The tilt monitor judges gravity, not the chair's own acceleration.

The accelerometer reads specific force: on level ground a hard bend while braking reads as about
10 degrees from vertical. The tick removes the chair's own specific force (dv/dt forward, v omega
lateral, through the tilt filter) before judging tilt. Both ways are tested on the simulated WHILL
(closed loop, simulated time): hard braking in a bend on level ground, which the uncompensated
reading takes past ``monitor.tilt_reduce_deg``, raises nothing; a real slope (the model's inclined
ground plane) is a tilt at standstill and stays one while driving hard on it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from drives import BRAKING_BEND

from daemon import evaluate
from daemon.core import TickFrames
from daemon.faults import Fault
from daemon.settings import load_config
from daemon.simulation import Simulation
from daemon.tick import tilt_deg
from drivers.whill_sim import ScriptedJoystick
from drivers.whill_sim.model import WhillParams


@dataclass
class TiltDrive:
    summary: dict[str, object]
    rows: list[tuple[float, float, int]]
    """(t_s, uncompensated tilt of the filtered accelerometer in degrees, FaultBits)."""

    def codes(self) -> list[str]:
        faults = self.summary["faults_detected"]
        assert isinstance(faults, list)
        return [f["code"] for f in faults]


def tilt_drive(
    trace: Sequence[Sequence[float]],
    overrides: Sequence[str] = (),
    whill: WhillParams | None = None,
    duration_s: float = 14.0,
) -> TiltDrive:
    cfg = load_config(None, list(overrides), simulation=True)
    sim = Simulation(
        cfg, ScriptedJoystick(trace), whill=whill, keep_trace=True, duration_s=duration_s
    )
    rows: list[tuple[float, float, int]] = []
    run_tick = sim.core.run_tick

    def recording(t_us: int, **kwargs: bool) -> TickFrames:
        frames = run_tick(t_us, **kwargs)
        raw = tilt_deg(sim.core.state.accel_filtered)
        rows.append((t_us / 1e6, raw, frames.output.fault_bits))
        return frames

    sim.core.run_tick = recording  # type: ignore[method-assign]
    return TiltDrive(sim.run().summary(), rows)


def _lifted(v_m_mps: float) -> tuple[list[str], WhillParams]:
    """The evaluation's lifted envelope (docs/evaluation.md), where the TILT false positives
    were seen: v_m up to 3.5 m/s, every acceleration limit as by default."""
    overrides = evaluate.lifted_overrides(v_m_mps, load_config())
    return overrides, evaluate.lifted_whill(v_m_mps, load_config(None, overrides, simulation=True))


def test_hard_braking_in_a_bend_on_level_ground_is_not_a_tilt() -> None:
    overrides, whill = _lifted(3.0)
    d = tilt_drive(BRAKING_BEND, overrides, whill)
    threshold = load_config().monitor.tilt_reduce_deg
    over = [t for t, raw, _ in d.rows if raw > threshold]
    # Judged on the raw reading this drive would have been a tilt for the better part of the
    # braking (so the test can fail): 1.0 m/s^2 lateral and 1.5 m/s^2 braking.
    assert len(over) * 0.01 >= 0.5, max(raw for _, raw, _ in d.rows)
    assert d.summary["max_lateral_accel_mps2"] >= 0.95  # type: ignore[operator]
    assert d.codes() == [], d.codes()


def test_a_slope_is_a_tilt_at_standstill_and_on_the_move() -> None:
    mon = load_config().monitor
    slope = WhillParams(ground_slope_rad=math.radians(mon.tilt_reduce_deg + 3.0))
    at_rest = tilt_drive(((0.0, 0.0, 0.0), (5.0, 0.0, 0.0)), whill=slope, duration_s=5.0)
    assert at_rest.codes() == ["TILT"], at_rest.codes()

    moving = tilt_drive(BRAKING_BEND, whill=slope)
    assert moving.codes() == ["TILT"], "raised once and held through the whole drive"
    assert moving.summary["max_speed_mps"] > 0.5  # type: ignore[operator]
    first = next(t for t, _, bits in moving.rows if bits & Fault.TILT.mask)
    assert all(bits & Fault.TILT.mask for t, _, bits in moving.rows if t >= first)
    # The speed is scaled while tilted: at most tilt_reduce_scale of the top speed.
    top = load_config().limits.max_forward_mps
    assert moving.summary["max_speed_mps"] <= mon.tilt_reduce_scale * top + 0.02  # type: ignore[operator]

    steep = WhillParams(ground_slope_rad=math.radians(mon.tilt_stop_deg + 2.0))
    severe = tilt_drive(((0.0, 0.0, 0.0), (3.0, 0.0, 0.0)), whill=steep, duration_s=3.0)
    assert "TILT_SEVERE" in severe.codes(), severe.codes()
