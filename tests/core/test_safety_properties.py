"""Property tests of the safety envelope over the whole input space (hypothesis).

Every gated command is checked by the independent checker (``monitor_step``), so these are
stateful properties: sequences of targets (NaN, infinities, huge values included) and of
``dt_s`` (zero, negative, sub-microsecond, huge, non-finite included), with random limits and
vehicles.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import os

from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from daemon.core.command import STOP, Command
from daemon.core.safety import (
    EPS,
    GateState,
    Limits,
    MonitorState,
    SafetyFault,
    check_consistency,
    controlled_stop_step,
    envelope_target,
    gate,
    monitor_step,
    stop_deadline_s,
    violations,
)
from daemon.core.vehicle import Vehicle

# SAFETY_EXAMPLES=5000 for a long soak; the default keeps the suite fast.
EXAMPLES = int(os.environ.get("SAFETY_EXAMPLES", "60"))
SETTINGS = settings(
    max_examples=EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)


def _span(lo: float, hi: float) -> st.SearchStrategy[float]:
    return st.one_of(st.floats(lo, hi), st.sampled_from([lo, hi]))


@st.composite
def limits_st(draw: st.DrawFn) -> Limits:
    forward = draw(_span(0.0, 3.5))
    reverse = draw(_span(0.0, 2.0))
    rim = max(forward, reverse, draw(_span(0.0, 3.5)))
    decel = draw(_span(0.1, 4.0))
    limits = Limits(
        max_forward_mps=forward,
        max_reverse_mps=reverse,
        max_yaw_rate_radps=draw(_span(0.0, 6.0)),
        max_linear_accel_mps2=draw(_span(0.05, 3.0)),
        max_linear_decel_mps2=decel,
        max_angular_accel_radps2=draw(_span(0.1, 12.0)),
        max_linear_jerk_mps3=draw(_span(0.1, 50.0)),
        max_angular_jerk_radps3=draw(_span(0.5, 200.0)),
        max_lateral_accel_mps2=draw(_span(0.0, 4.0)),
        max_wheel_rim_mps=rim,
        max_spin_rim_mps=min(draw(_span(0.0, 0.9722)), rim),
        stop_decel_mps2=min(draw(_span(0.1, 4.0)), decel),
        max_step_s=draw(_span(0.05, 1.0)),
    )
    assert check_consistency(limits) == []
    return limits


vehicles = st.builds(
    Vehicle,
    track_m=st.floats(0.3, 0.8),
    wheel_radius_m=st.floats(0.1, 0.2),
    left_radius_multiplier=st.floats(0.9, 1.1),
    right_radius_multiplier=st.floats(0.9, 1.1),
)
_special = st.sampled_from([math.nan, math.inf, -math.inf, 1e300, -1e300, 1e-300, 0.0])
_value = st.one_of(st.floats(-8.0, 8.0), _special)
targets = st.one_of(
    st.builds(Command, st.floats(-5.0, 5.0), st.floats(-8.0, 8.0)),
    st.builds(Command, _value, _value),
    st.just(STOP),
)
dts = st.one_of(
    st.floats(0.001, 0.06),
    st.sampled_from([0.01, 0.01, 0.0, -0.01, 1e-9, 1e-6, 0.3, 5.0, math.nan, math.inf, -math.inf]),
)
segments = st.lists(
    st.tuples(targets, dts, st.integers(1, 60), st.booleans()), min_size=1, max_size=10
)


def _run(
    segs: list[tuple[Command, float, int, bool]],
    limits_per_segment: list[Limits],
    vehicle: Vehicle,
) -> None:
    state, monitor = GateState(), MonitorState()
    caps = _caps(state.command, vehicle)
    previous_limits = limits_per_segment[0]
    for (target, dt_s, repeat, stop_path), limits in zip(segs, limits_per_segment, strict=True):
        if limits != previous_limits:
            caps, previous_limits = _caps(state.command, vehicle), limits
        for _ in range(repeat):
            if stop_path:
                result = controlled_stop_step(state, dt_s, limits, vehicle)
            else:
                result = gate(target, state, dt_s, limits, vehicle)
            assert result.command.is_finite()
            assert math.isfinite(result.left_radps) and math.isfinite(result.right_radps)
            assert result.stopped == (result.command == STOP)
            found, monitor = monitor_step(monitor, result.command, dt_s, limits, vehicle)
            assert found == [], (result, found)
            # The checker's own history agrees with the gate's, bit for bit.
            assert monitor.accel_mps2 == result.state.accel_mps2
            assert monitor.alpha_radps2 == result.state.alpha_radps2
            # After a change of limits, never further outside any bound than at the change.
            now = _caps(result.command, vehicle)
            bounds = (
                limits.max_forward_mps if result.command.v_mps >= 0 else limits.max_reverse_mps,
                min(limits.max_yaw_rate_radps, limits.max_spin_rim_mps / (vehicle.track_m / 2)),
                limits.max_lateral_accel_mps2,
                limits.max_wheel_rim_mps,
            )
            for value, cap, bound in zip(now, caps, bounds, strict=True):
                assert value <= max(cap, bound) + EPS
            state = result.state


def _caps(command: Command, vehicle: Vehicle) -> tuple[float, float, float, float]:
    """|v|, |omega|, |v omega| and the outer rim speed of ``command``."""
    v, w = abs(command.v_mps), abs(command.omega_radps)
    return v, w, v * w, v + w * vehicle.track_m / 2.0


@SETTINGS
@given(limits_st(), vehicles, segments)
def test_gated_sequences_never_leave_the_envelope(
    limits: Limits, vehicle: Vehicle, segs: list[tuple[Command, float, int, bool]]
) -> None:
    _run(segs, [limits] * len(segs), vehicle)


@SETTINGS
@given(st.lists(limits_st(), min_size=10, max_size=10), vehicles, segments)
def test_changing_limits_mid_drive_only_uses_the_tightened_limits_rule(
    many: list[Limits], vehicle: Vehicle, segs: list[tuple[Command, float, int, bool]]
) -> None:
    # Each segment may bring other limits (tighter or looser, any field): the checker, told
    # only the current limits, grants the recovery window and nothing else.
    _run(segs, many[: len(segs)], vehicle)


@settings(max_examples=5 * EXAMPLES, deadline=None)
@given(limits_st(), vehicles, st.builds(Command, _value, _value))
def test_envelope_target_is_inside_and_keeps_the_path(
    limits: Limits, vehicle: Vehicle, target: Command
) -> None:
    if not target.is_finite():
        return
    shaped, clips = envelope_target(target, limits, vehicle)
    assert shaped.is_finite()
    assert violations(shaped, shaped, 0.01, limits, vehicle) == []
    # Same direction in the (v, omega) plane: the curvature is kept, only scaled down.
    assert abs(shaped.v_mps) <= abs(target.v_mps) + EPS
    assert abs(shaped.omega_radps) <= abs(target.omega_radps) + EPS
    cross = shaped.v_mps * target.omega_radps - shaped.omega_radps * target.v_mps
    assert abs(cross) <= 1e-9 * max(1.0, abs(target.v_mps), abs(target.omega_radps))
    assert (clips == frozenset()) == (shaped == target)


def _omega_room(v_mps: float, limits: Limits, vehicle: Vehicle) -> float:
    """|omega| allowed with |v|, from the envelope's definition (independent of the gate)."""
    half = vehicle.track_m / 2.0
    room = min(limits.max_yaw_rate_radps, limits.max_spin_rim_mps / half)
    room = min(room, max(0.0, limits.max_wheel_rim_mps - abs(v_mps)) / half)
    if v_mps != 0.0:
        room = min(room, limits.max_lateral_accel_mps2 / abs(v_mps))
    return room


def _stop(
    state: GateState, limits: Limits, vehicle: Vehicle, tick_s: float
) -> tuple[float, list[Command]]:
    monitor = MonitorState(state.command, state.accel_mps2, state.alpha_radps2, limits)
    t, commands = 0.0, [state.command]
    while True:
        result = controlled_stop_step(state, tick_s, limits, vehicle)
        found, monitor = monitor_step(monitor, result.command, tick_s, limits, vehicle)
        assert found == [], (t, result, found)
        commands.append(result.command)
        state, t = result.state, t + tick_s
        if result.stopped:
            return t, commands
        assert t < 200.0


ticks = st.sampled_from([0.001, 0.005, 0.01, 0.02, 0.05])


@SETTINGS
@given(limits_st(), st.floats(-1.0, 1.0), st.floats(-1.0, 1.0), ticks)
def test_stop_from_any_steady_motion_meets_the_deadline(
    limits: Limits, v_frac: float, w_frac: float, tick_s: float
) -> None:
    vehicle = Vehicle()
    v = v_frac * (limits.max_forward_mps if v_frac >= 0.0 else limits.max_reverse_mps)
    v = min(v, limits.max_wheel_rim_mps) if v >= 0.0 else max(v, -limits.max_wheel_rim_mps)
    w = w_frac * _omega_room(v, limits, vehicle)
    deadline = stop_deadline_s(v, limits, 0.0, tick_s, yaw_rate_radps=w)
    assume(deadline / tick_s < 3000)  # keep the run short; the range of speeds is all there
    t, commands = _stop(GateState(Command(v, w)), limits, vehicle, tick_s)
    assert t <= deadline + 1e-9
    for before, after in itertools.pairwise(commands):
        assert abs(after.v_mps) <= abs(before.v_mps)
        assert abs(after.omega_radps) <= abs(before.omega_radps)
        # Never through zero (but for rounding: the last step of a long ramp may be 1e-11 off).
        assert math.copysign(1.0, v) * after.v_mps >= -EPS
        assert math.copysign(1.0, w) * after.omega_radps >= -EPS


@SETTINGS
@given(
    limits_st(),
    st.lists(
        st.tuples(st.builds(Command, st.floats(-4, 4), st.floats(-6, 6)), st.integers(1, 80)),
        min_size=1,
        max_size=5,
    ),
    ticks,
)
def test_stop_from_any_reached_state_meets_the_extended_deadline(
    limits: Limits, drive: list[tuple[Command, int]], tick_s: float
) -> None:
    vehicle, state = Vehicle(), GateState()
    for target, repeat in drive:
        for _ in range(repeat):
            state = gate(target, state, tick_s, limits, vehicle).state
    deadline = stop_deadline_s(
        state.command.v_mps,
        limits,
        0.0,
        tick_s,
        yaw_rate_radps=state.command.omega_radps,
        accel_mps2=state.accel_mps2,
        alpha_radps2=state.alpha_radps2,
    )
    assume(deadline / tick_s < 3000)
    t, _ = _stop(state, limits, vehicle, tick_s)
    assert t <= deadline + 1e-9


@SETTINGS
@given(
    limits_st(),
    st.builds(Command, st.floats(-4, 4), st.floats(-6, 6)),
    st.integers(1, 200),
    st.sampled_from([math.nan, math.inf, -math.inf]),
    st.booleans(),
)
def test_non_finite_input_stops_from_the_last_valid_command(
    limits: Limits, target: Command, ticks_before: int, bad: float, bad_dt: bool
) -> None:
    vehicle, dt = Vehicle(), 0.01
    state = GateState()
    for _ in range(ticks_before):
        state = gate(target, state, dt, limits, vehicle).state
    last = state
    monitor = MonitorState(last.command, last.accel_mps2, last.alpha_radps2, limits)
    if bad_dt:
        result = gate(target, state, bad, limits, vehicle)
        assert result.command == last.command  # no clock: no progress, but latched
    else:
        result = gate(Command(bad, target.omega_radps), state, dt, limits, vehicle)
    assert result.fault is SafetyFault.NON_FINITE
    found, monitor = monitor_step(monitor, result.command, bad if bad_dt else dt, limits, vehicle)
    assert found == []
    # Valid, non-neutral targets from now on: the stop runs to the end anyway, inside the
    # envelope, and stays latched.
    state, drive = result.state, Command(1.0, 0.5)
    assume(stop_deadline_s(3.5, limits, 0.0, dt) / dt < 3000)
    for _ in range(100_000):
        result = gate(drive, state, dt, limits, vehicle)
        found, monitor = monitor_step(monitor, result.command, dt, limits, vehicle)
        assert found == [] and result.fault is SafetyFault.NON_FINITE
        state = result.state
        if result.stopped:
            break
    assert result.stopped
    assert gate(drive, state, dt, limits, vehicle).fault is SafetyFault.NON_FINITE
    assert gate(STOP, state, dt, limits, vehicle).fault is SafetyFault.NONE


@SETTINGS
@given(limits_st(), st.floats(0.0, 1.0), ticks)
def test_a_tightened_speed_limit_is_reached_promptly_from_above(
    limits: Limits, fraction: float, tick_s: float
) -> None:
    from daemon.core.safety.deadlines import landing_allowance_s as _landing_allowance_s

    vehicle = Vehicle()
    cruise = min(limits.max_forward_mps, limits.max_wheel_rim_mps)
    new = dataclasses.replace(limits, max_forward_mps=cruise * fraction)
    decel, jerk = limits.max_linear_decel_mps2, limits.max_linear_jerk_mps3
    # Trapezoid at full deceleration, plus the landing on a bound held with the continuous
    # stopping point, plus a tick.
    bound_s = (cruise - new.max_forward_mps) / decel + decel / jerk
    bound_s += _landing_allowance_s(decel, jerk, tick_s) + tick_s
    assume(bound_s / tick_s < 3000)
    state, t = GateState(Command(cruise, 0.0)), 0.0
    monitor = MonitorState(state.command, 0.0, 0.0, limits)
    previous = cruise
    while state.command.v_mps > new.max_forward_mps + EPS:
        result = gate(Command(5.0, 0.0), state, tick_s, new, vehicle)
        found, monitor = monitor_step(monitor, result.command, tick_s, new, vehicle)
        assert found == []
        assert result.command.v_mps <= previous  # never further out, never a dip below
        previous, state, t = result.command.v_mps, result.state, t + tick_s
        assert t <= bound_s + 1e-9
    assert state.command.v_mps >= new.max_forward_mps - 1e-6
