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

import pytest
from drives import BRAKING_BEND

from daemon.config.settings import load_config
from daemon.core.faults import Fault
from daemon.core.tick import tilt_deg
from daemon.protocol.framed import TickFrames
from daemon.tools.evaluate import run as evaluate
from daemon.tools.sim.faultinject import hooks_from_specs, parse_spec
from daemon.tools.sim.routes import ScriptedJoystick
from daemon.tools.sim.simulation import Hook, Simulation
from drivers.whill_sim.model import WhillParams


@dataclass
class TiltDrive:
    summary: dict[str, object]
    rows: list[tuple[float, float, int]]
    """(t_s, uncompensated tilt of the filtered accelerometer in degrees, FaultBits)."""
    judged: list[tuple[float, float]]
    """(t_s, the tilt judged at that tick: compensated, in degrees)."""

    def codes(self) -> list[str]:
        faults = self.summary["faults_detected"]
        assert isinstance(faults, list)
        return [f["code"] for f in faults]


def tilt_drive(
    trace: Sequence[Sequence[float]],
    overrides: Sequence[str] = (),
    whill: WhillParams | None = None,
    duration_s: float = 14.0,
    faults: Sequence[str] = (),
    hooks: Sequence[tuple[int, Hook]] = (),
) -> TiltDrive:
    cfg = load_config(None, list(overrides), simulation=True)
    fault_hooks, _ = hooks_from_specs(list(faults))
    sim = Simulation(
        cfg,
        ScriptedJoystick(trace),
        whill=whill,
        keep_trace=True,
        duration_s=duration_s,
        hooks=[*fault_hooks, *hooks],
    )
    rows: list[tuple[float, float, int]] = []
    judged: list[tuple[float, float]] = []
    run_tick = sim.core.run_tick

    def recording(t_us: int, **kwargs: bool) -> TickFrames:
        frames = run_tick(t_us, **kwargs)
        state = sim.core.state
        rows.append((t_us / 1e6, tilt_deg(state.accel_filtered), frames.output.fault_bits))
        judged.append((t_us / 1e6, tilt_deg(state.accel_compensated)))
        return frames

    sim.core.run_tick = recording  # type: ignore[method-assign]
    return TiltDrive(sim.run().summary(), rows, judged)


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


@pytest.mark.parametrize("bus_off", ["bus-off@7:2", "bus-off@7:1"])
def test_a_bus_coming_back_after_a_bend_is_not_a_tilt(bus_off: str) -> None:
    # Bus-off at speed in the bend: the chair brakes on its own command timeout while the
    # daemon hears nothing, and is at rest (2 s) or still braking (1 s) when the bus is back.
    # Level ground throughout, so the judged tilt stays near 0; taking the jump from the held
    # speed to the true one for the chair's own braking read 8.7 degrees (TILT) and 7.0.
    t_back_s = parse_spec(bus_off).t_s + (parse_spec(bus_off).duration_s or 0.0)
    d = tilt_drive(BRAKING_BEND, faults=[bus_off], duration_s=t_back_s + 2.5)
    assert "BUS_LOSS" in d.codes(), d.codes()
    after = [deg for t, deg in d.judged if t >= t_back_s]
    assert max(after) < 2.0, max(after)
    assert "TILT" not in d.codes(), d.summary["faults_detected"]


@pytest.mark.parametrize(
    ("roll_deg", "pitch_deg", "code", "within_s"),
    [(10.0, 0.0, "TILT", 0.1), (0.0, 12.0, "TILT", 1.0), (0.0, 20.0, "TILT_SEVERE", 1.0)],
)
def test_a_slope_reached_during_a_bus_off_is_judged_once_the_bus_is_back(
    roll_deg: float, pitch_deg: float, code: str, within_s: float
) -> None:
    # The chair comes to rest on a slope while the bus is off (2 s from 7 s, slope at 7.5 s).
    # The restart of the compensation takes the last judged slope for the present one: a
    # cross-slope shows at once, a change of pitch through the tilt filter, as a slope met
    # while driving does (measured 0.03 s, 0.43 s, 0.30 s after the return).
    def slope(sim: Simulation, t_us: int) -> None:
        sim.model.set_tilt(math.radians(roll_deg), math.radians(pitch_deg), t_us)

    d = tilt_drive(
        BRAKING_BEND, faults=["bus-off@7:2"], hooks=[(7_500_000, slope)], duration_s=11.0
    )
    faults = d.summary["faults_detected"]
    assert isinstance(faults, list)
    at = [f["t_s"] for f in faults if f["code"] == code]
    assert at and 9.0 <= at[0] <= 9.0 + within_s, faults
