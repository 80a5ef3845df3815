"""YAW_RATE_MISMATCH: a wheel that does not follow its command, braked before the chair pivots.

The scenarios drive the simulated WHILL (closed loop, real frames, simulated time) and judge the
chair's true motion: a wheel stalled at top speed must be braked at once (Enable = 0) and the
pivot kept inside the envelope's yaw-rate and lateral-acceleration bounds, which the slowest
configuration allowed does not manage (so the check is what keeps it inside); a failing gyro must
never brake the chair; hard driving must not raise the fault, and the motor model's torque limit
is what keeps the evaluation's hardest drive clear of it; without WheelSpeeds the encoders still
catch a stall; and the latch holds until both wheels stand still.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from daemon.config.settings import Config, load_config
from daemon.core.command import STOP, Command
from daemon.core.faults import BRAKING, Fault
from daemon.core.safety import (
    GateState,
    Limits,
    MonitorState,
    SafetyFault,
    brake_monitor,
    brake_step,
    monitor_step,
)
from daemon.core.tick import TickOutput
from daemon.core.vehicle import Vehicle
from daemon.tools.sim.routes import ScriptedJoystick
from daemon.tools.sim.simulation import Simulation
from drivers.whill_sim.model import MotorFault, Wheel, WhillParams
from drivers.whill_sim.tamper import FrameFault

STALL_S = 6.0
# Full stick forward from 1.5 s: top speed (about 1.5 m/s) well before the stall.
STRAIGHT = ((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (1.5, 1.0, 0.0), (12.0, 1.0, 0.0))
# A bend at speed, then a reversal of the turn: the yaw rate changes while driving.
CURVES = (
    (0.0, 0.0, 0.0),
    (1.0, 0.0, 0.0),
    (1.5, 0.8, 0.4),
    (5.0, 0.8, 0.4),
    (5.5, 0.8, -0.4),
    (9.0, 0.8, -0.4),
    (9.5, 0.0, 0.0),
    (12.0, 0.0, 0.0),
)

Hook = Callable[[Simulation, int], None]


@dataclass
class Drive:
    sim: Simulation
    summary: dict[str, Any]
    outputs: list[tuple[int, TickOutput]] = field(default_factory=list)

    def raised(self, fault: Fault) -> list[float]:
        return [t / 1e6 for t, out in self.outputs if fault in out.raised]

    def cleared(self, fault: Fault) -> list[float]:
        return [t / 1e6 for t, out in self.outputs if fault in out.cleared]

    def truth(self, t0_s: float = 0.0) -> list[tuple[float, ...]]:
        return [r for r in self.sim.result.trace if r[0] >= t0_s]


def drive(
    trace: Sequence[Sequence[float]],
    hooks: Sequence[tuple[float, Hook]] = (),
    overrides: Sequence[str] = (),
    duration_s: float = 12.0,
) -> Drive:
    cfg = load_config(None, list(overrides))
    sim = Simulation(
        cfg,
        ScriptedJoystick(trace),
        hooks=[(round(t * 1e6), h) for t, h in hooks],
        keep_trace=True,
        duration_s=duration_s,
    )
    outputs: list[tuple[int, TickOutput]] = []
    run_tick = sim.core.run_tick

    def recording(t_us: int, **kwargs: Any) -> Any:
        frames = run_tick(t_us, **kwargs)
        outputs.append((t_us, frames.output))
        return frames

    sim.core.run_tick = recording  # type: ignore[method-assign]
    result = sim.run()
    return Drive(sim, result.summary(), outputs)


def stall_left(sim: Simulation, t_us: int) -> None:
    sim.model.set_motor_fault(Wheel.LEFT, MotorFault.STALL, t_us)


def detection_bound_s(cfg: Config) -> float:
    """Stalled at the brake rate, the chair's yaw accelerates at brake_decel / track; the gap
    must pass the threshold and hold for the window, seen with the next frame and tick."""
    yaw_accel = WhillParams().brake_decel_mps2 / cfg.vehicle.track_m
    mon = cfg.monitor
    return mon.yaw_mismatch_radps / yaw_accel + mon.yaw_mismatch_ms / 1e3 + 0.03


def test_a_stalled_wheel_at_top_speed_is_braked_inside_the_envelope() -> None:
    cfg = load_config()
    d = drive(STRAIGHT, [(STALL_S, stall_left)])
    before = [r for r in d.truth() if r[0] <= STALL_S]
    assert before[-1][4] > 1.4, "at top speed when the wheel stalls"

    raised = d.raised(Fault.YAW_RATE_MISMATCH)
    assert raised, d.summary["faults_detected"]
    assert STALL_S < raised[0] <= STALL_S + detection_bound_s(cfg)
    # The tick that raises it brakes: zero on both wheels and Enable = 0, no ramp.
    first = next(out for t, out in d.outputs if Fault.YAW_RATE_MISMATCH in out.raised)
    assert (first.enable, first.left_radps, first.right_radps) == (False, 0.0, 0.0)
    after = [out for t, out in d.outputs if t / 1e6 >= raised[0]]
    assert all(not out.enable for out in after), "the stick stays forward: braked throughout"
    assert Fault.YAW_RATE_MISMATCH not in {f for out in after for f in out.cleared}

    lim = cfg.limits
    yaw = max(abs(r[5]) for r in d.truth())
    lateral = max(abs(r[4] * r[5]) for r in d.truth())
    assert yaw <= lim.max_yaw_rate_radps and lateral <= lim.max_lateral_accel_mps2, (yaw, lateral)
    assert yaw < 0.6, "braked within about 0.1 s of the stall"
    # At rest within the brake's deadline: |v| / brake_decel + 3 tau + one tick.
    p = d.sim.model.params
    v0 = max(abs(r[4]) for r in d.truth(raised[0]))
    rest = [r[0] for r in d.truth(raised[0]) if abs(r[4]) < 0.01 and abs(r[5]) < 0.01]
    assert rest and rest[0] - raised[0] <= v0 / p.brake_decel_mps2 + 3 * p.motor_tau_s + 0.01
    assert d.summary["limit_violations"] == 0


def test_the_slowest_allowed_configuration_lets_the_stall_pivot_past_the_envelope() -> None:
    """The same stall with the check at its most lenient (the declared upper bounds): the
    common-mode MOTOR_MISMATCH comes first, after the chair pivoted past the yaw-rate bound.
    So the bound held above because of the yaw-rate check, not by chance."""
    lenient = ("monitor.yaw_mismatch_radps=1.5", "monitor.yaw_mismatch_ms=500")
    d = drive(STRAIGHT, [(STALL_S, stall_left)], lenient)
    assert d.raised(Fault.MOTOR_MISMATCH)
    yaw = max(abs(r[5]) for r in d.truth())
    assert yaw > load_config().limits.max_yaw_rate_radps


def test_a_gyro_fault_alone_never_brakes_the_chair() -> None:
    for step_radps in (2.0, -2.0):

        def bias(sim: Simulation, t_us: int, step: float = step_radps) -> None:
            sim.model.inject_gyro_bias_step(step, t_us)

        d = drive(CURVES, [(3.0, bias)])
        assert d.raised(Fault.IMU_DISAGREE), "the gyro is distrusted instead"
        assert not d.raised(Fault.YAW_RATE_MISMATCH)
        assert not any(s["t_s"] > 3.0 and s["cause"] != "stick-neutral-or-shutdown"
                       for s in d.summary["stops"])  # fmt: skip


def test_hard_curves_and_reversals_raise_no_yaw_mismatch() -> None:
    spin = ((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (1.5, 0.0, 1.0), (3.0, 0.0, 1.0), (3.01, 0.0, -1.0),
            (5.0, 0.0, -1.0), (5.1, 1.0, 0.0), (8.0, 1.0, 0.0), (8.01, -1.0, -1.0),
            (10.0, -1.0, -1.0), (10.1, 0.0, 0.0))  # fmt: skip
    for trace in (CURVES, spin):
        d = drive(trace)
        assert d.summary["faults_detected"] == [], d.summary["faults_detected"]


# A spin on the spot reversed at once, with the envelope's angular limits lifted as the
# evaluation lifts them (12 rad/s^2, 3 m/s^2 at the rims): the command asks the wheels for more
# than the motors' torque gives (2 m/s^2 at the rim). A spin is the user's own command (the
# controller's share is zero there), so the check is this hard whatever the controller does.
SPIN_REVERSAL = ((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (1.5, 0.0, 1.0), (3.0, 0.0, 1.0),
                 (3.01, 0.0, -1.0), (5.0, 0.0, -1.0), (5.1, 0.0, 0.0))  # fmt: skip
LIFTED_ANGULAR = (
    "simulation.lift_limits=true",
    "limits.max_angular_accel_radps2=12",
    "limits.max_angular_jerk_radps3=200",
)


def _spin_reversal_faults(overrides: tuple[str, ...]) -> list[str]:
    cfg = load_config(None, [*LIFTED_ANGULAR, *overrides], simulation=True)
    result = Simulation(cfg, ScriptedJoystick(SPIN_REVERSAL), duration_s=7.0).run()
    assert not result.limit_violations
    return [f["code"] for f in result.faults_detected]


def test_the_torque_limit_keeps_a_hard_spin_reversal_clear() -> None:
    assert "YAW_RATE_MISMATCH" not in _spin_reversal_faults(())
    unlimited = ("monitor.motor_max_wheel_accel_radps2=200",)
    assert "YAW_RATE_MISMATCH" in _spin_reversal_faults(unlimited), "a torque-limited wheel lags"


def _wheel_speeds_silent(sim: Simulation, t_us: int) -> None:
    sim.node.tamper.set("WheelSpeeds", FrameFault.DROPOUT, True)


def test_without_wheel_speeds_the_encoders_catch_a_stall_and_nothing_else() -> None:
    cfg = load_config()
    quiet = drive(CURVES, [(2.0, _wheel_speeds_silent)])
    assert "YAW_RATE_MISMATCH" not in {f["code"] for f in quiet.summary["faults_detected"]}
    stalled = drive(CURVES, [(2.0, _wheel_speeds_silent), (STALL_S, stall_left)])
    raised = stalled.raised(Fault.YAW_RATE_MISMATCH)
    # The encoders' speeds lag by the velocity filter (tau + half a frame, 55 ms).
    lag_s = cfg.estimator.velocity_filter_tau_s + 0.005
    assert raised and raised[0] - STALL_S <= detection_bound_s(cfg) + lag_s, raised


def test_the_latch_holds_until_both_wheels_stand_still() -> None:
    # The stick is let go right after the stall: neutral long before the chair is at rest.
    trace = (*STRAIGHT[:3], (STALL_S, 1.0, 0.0), (STALL_S + 0.12, 0.0, 0.0), (12.0, 0.0, 0.0))
    d = drive(trace, [(STALL_S, stall_left)])
    raised = d.raised(Fault.YAW_RATE_MISMATCH)
    cleared = d.cleared(Fault.YAW_RATE_MISMATCH)
    assert raised and cleared, d.summary["faults_detected"]
    rest = [r[0] for r in d.truth(raised[0]) if abs(r[4]) < 0.01 and abs(r[5]) < 0.01]
    assert rest[0] > STALL_S + 0.5, "the brake takes a while from top speed"
    assert cleared[0] >= rest[0] - 0.02, (cleared, rest[0])


def test_brake_step_stops_at_once_and_the_checker_restarts_from_rest() -> None:
    vehicle, limits = Vehicle(), Limits()
    moving = GateState(Command(1.4, 0.3), -0.5, 0.2, SafetyFault.INVALID_LIMITS)
    result = brake_step(moving)
    assert result.stopped and result.command == STOP
    assert (result.left_radps, result.right_radps) == (0.0, 0.0)
    assert result.state == GateState(fault=SafetyFault.INVALID_LIMITS), "its latch is kept"
    # The checker's history was a moving command: zero next would be an infinite deceleration.
    history = MonitorState(Command(1.4, 0.3), -0.5, 0.2, limits)
    found, _ = monitor_step(history, STOP, 0.01, limits, vehicle)
    assert found
    found, after = monitor_step(brake_monitor(history, limits), STOP, 0.01, limits, vehicle)
    assert found == [] and after.previous == STOP
    assert math.isclose(after.accel_mps2, 0.0)


def test_only_the_yaw_rate_mismatch_brakes() -> None:
    assert {Fault.YAW_RATE_MISMATCH} == BRAKING
    assert Fault.YAW_RATE_MISMATCH.latching
