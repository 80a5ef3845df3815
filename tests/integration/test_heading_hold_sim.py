"""Heading hold on the simulated WHILL: the whole daemon over frames, a scripted stick.

What a user and a reviewer of issue 15 expect, each measured on the chair's true heading:

- a steady gentle stick gives a gentle curve: the heading change over 10 s at full forward
  with DEFAULT is within [0.75, 1.33] x the user-alone change (n = 1), at 2, 4.6, 8 and
  15 degrees of stick angle (Forward = 1, Side = tan(angle): Side > 0 is right, so the
  chair turns clockwise, a negative heading change);
- on a 5-degree cross-slope, a straight stick with seeded tremor (|Side| <= 0.02) drifts at
  most 3 degrees over 20 m with DEFAULT and at least twice that for the user alone;
- a 0.2 rad yaw push (``WhillModel.inject_yaw_push``: 0.25 s, seen by the gyro, not by the
  wheels) is taken out at 0.3 and 1.67 m/s for motor time constants 0.05-0.3 s. Let e(t) be
  the true heading minus its value just before the push, t from the push. Overshoot:
  max(-e) < 10 % of 0.2 rad. No oscillation after 3 s: from t = 3 s on, e never goes below
  -2 % of 0.2 rad (no swing through the held heading beyond the noise band) and |e| never
  grows by more than that band above its value at 3 s. Convergence: |e| <= 2 % of 0.2 rad
  for good from ``SETTLE_S`` of the speed on (the paper's delta is proportional to the
  speed, so at 0.3 m/s the loop is about five times slower).

The daemon's motor model is set to the simulated motor's time constant, as an integrator
configures a chair. The simulated gyro's bias is zero in the push test (its residual after
start-up learning turns a held heading slowly, which is the estimator's story, not the
loop's) and at its default in the others; every drive starts with 3 s at rest, as a chair
does at power-up, so the estimator learns the bias.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from daemon.config.settings import load_config
from daemon.tools.sim.routes import ScriptedJoystick
from daemon.tools.sim.simulation import Simulation
from drivers.whill_sim.model import WhillParams

REST_S = 3.0
FULL = 6.0 / 3.6  # DEFAULT's v_max_mps
USER_ALONE = ("controller.n=1",)
PUSH_RAD = 0.2
PUSH_AT_S = 8.0
BAND_RAD = 0.02 * PUSH_RAD
SETTLE_S = {0.3: 15.0, FULL: 4.0}


def _drive(
    rows: list[tuple[float, float, float]],
    duration_s: float,
    overrides: tuple[str, ...] = (),
    *,
    whill: WhillParams,
    hooks: list[tuple[int, object]] | None = None,
) -> list[tuple[float, float, float]]:
    """(t_s, distance_m, true heading psi_rad) after every event of the run."""
    motor = f"vehicle.motor_time_constant_s={whill.motor_tau_s}"
    cfg = load_config(None, [motor, *overrides], simulation=True)
    sim = Simulation(
        cfg,
        ScriptedJoystick(rows),
        whill=whill,
        duration_s=duration_s,
        seed=1,
        hooks=hooks or [],  # type: ignore[arg-type]
    )
    trace: list[tuple[float, float, float]] = []

    def record(t_us: int) -> None:
        truth = sim.model.truth()
        trace.append((t_us / 1e6, truth.distance_m, truth.psi_rad))

    sim.step_hooks["trace"] = record
    result = sim.run()
    assert not result.faults_detected and not result.limit_violations
    return trace


def _heading_at(trace: list[tuple[float, float, float]], t_s: float) -> float:
    return next(psi for t, _, psi in trace if t >= t_s)


@pytest.mark.parametrize("angle_deg", [2.0, 4.6, 8.0, 15.0])
def test_a_gentle_stick_gives_a_gentle_curve(angle_deg: float) -> None:
    side = math.tan(math.radians(angle_deg))
    rows = [(0.0, 0.0, 0.0), (REST_S, 0.0, 0.0), (REST_S, 1.0, side), (30.0, 1.0, side)]
    start, end = REST_S + 2.0, REST_S + 12.0  # 10 s at full forward, after the start
    whill = WhillParams(motor_tau_s=0.1)
    changes = []
    for overrides in ((), USER_ALONE):
        trace = _drive(rows, end, overrides, whill=whill)
        changes.append(_heading_at(trace, end) - _heading_at(trace, start))
    assisted, alone = changes
    assert alone < -math.radians(10.0)  # clockwise: the stick is to the right
    assert 0.75 <= assisted / alone <= 1.33


def _tremor_rows(seed: int) -> list[tuple[float, float, float]]:
    rng = np.random.default_rng(seed)
    rows = [(0.0, 0.0, 0.0), (REST_S, 0.0, 0.0)]
    for k in range(600):  # 30 s of stick at 20 Hz, linear between samples
        side = float(np.clip(rng.normal(0.0, 0.01), -0.02, 0.02))
        rows.append((REST_S + 0.05 * k, 1.0, side))
    return rows


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_a_straight_stick_holds_straight_on_a_cross_slope(seed: int) -> None:
    rows = _tremor_rows(seed)
    assert max(abs(side) for _, _, side in rows) <= 0.02
    whill = WhillParams(motor_tau_s=0.1, ground_slope_rad=math.radians(5.0))
    drifts = []
    for overrides in ((), USER_ALONE):
        trace = _drive(rows, REST_S + 16.0, overrides, whill=whill)
        at_20_m = next(psi for _, dist, psi in trace if dist >= 20.0)
        drifts.append(abs(math.degrees(at_20_m)))
    assisted, alone = drifts
    assert assisted <= 3.0
    assert alone >= 2.0 * assisted and alone >= 6.0


def _push_error(speed_mps: float, tau_s: float) -> list[tuple[float, float]]:
    """(t since the push, e) of one push drive, e the true heading off its pre-push value."""
    forward = speed_mps / FULL
    rows = [(0.0, 0.0, 0.0), (REST_S, 0.0, 0.0), (REST_S, forward, 0.0), (60.0, forward, 0.0)]
    whill = WhillParams(motor_tau_s=tau_s, gyro_bias_z_radps=0.0)

    def push(sim: Simulation, t_us: int) -> None:
        sim.model.inject_yaw_push(PUSH_RAD, 0.25, t_us)

    hooks: list[tuple[int, object]] = [(round(PUSH_AT_S * 1e6), push)]
    end_s = PUSH_AT_S + SETTLE_S[speed_mps] + 3.0
    trace = _drive(rows, end_s, whill=whill, hooks=hooks)
    before = [psi for t, _, psi in trace if t < PUSH_AT_S][-1]
    return [(t - PUSH_AT_S, psi - before) for t, _, psi in trace if t >= PUSH_AT_S]


@pytest.mark.parametrize("tau_s", [0.05, 0.1, 0.2, 0.3])
@pytest.mark.parametrize("speed_mps", [0.3, FULL], ids=["0.3mps", "full"])
def test_a_yaw_push_is_taken_out_without_overshoot_or_oscillation(
    speed_mps: float, tau_s: float
) -> None:
    err = _push_error(speed_mps, tau_s)
    assert max(e for _, e in err) > 0.8 * PUSH_RAD  # the push really turned the chair
    assert -min(e for _, e in err) < 0.1 * PUSH_RAD  # overshoot
    late = [e for t, e in err if t >= 3.0]
    assert min(late) >= -BAND_RAD  # no swing through the held heading after 3 s
    assert max(abs(e) for e in late) <= abs(late[0]) + BAND_RAD  # and none that grows
    settled = [e for t, e in err if t >= SETTLE_S[speed_mps]]
    assert max(abs(e) for e in settled) <= BAND_RAD  # converged, and stays
