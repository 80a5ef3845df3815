"""The simulated WHILL: kinematics against closed forms, motor dynamics, the controller's own
safety (timeout, brake and hold, re-arm), noise, fault hooks, routes and the route follower.

Expected values come from closed forms written out here (circle radius and period, first-order
step response, brake distance, gravity components), never from the model's own output.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from daemon.core.command import Command
from daemon.core.params import spec_of
from daemon.core.units import GRAVITY_MPS2, wrap_angle_rad
from daemon.core.vehicle import Vehicle, wheel_speeds_radps
from daemon.tools.sim.routes import (
    RouteFollower,
    RouteFollowerParams,
    ScriptedJoystick,
    distance_to_route_m,
    load_route_csv,
    route_length_m,
    spiral_route,
    viviani_route,
)
from drivers.whill_sim.model import (
    ErrorCode,
    ImuFault,
    MotorFault,
    Wheel,
    WhillModel,
    WhillParams,
)
from drivers.whill_sim.stick import NEUTRAL, JoystickSample

TICK_US = 10_000
QUIET = WhillParams(
    encoder_noise_std_rad=0.0,
    wheel_speed_noise_std_radps=0.0,
    gyro_noise_std_radps=0.0,
    accel_noise_std_mps2=0.0,
    gyro_bias_z_radps=0.0,
)
R_M = 0.133
L_M = 0.5


def arm(model: WhillModel, t_us: int) -> int:
    """The re-arm handshake: Enable = 0 with zero speeds, then zero-speed commands."""
    for _ in range(model.params.rearm_zero_commands):
        t_us += TICK_US
        model.on_command(0.0, 0.0, False, t_us)
    assert not model.truth().safe_state
    return t_us


def drive(
    model: WhillModel, left: float, right: float, enable: bool, t_us: int, duration_s: float
) -> int:
    """Send the same WheelCommand at 100 Hz for ``duration_s``; returns the last send time."""
    end_us = t_us + round(duration_s * 1e6)
    while t_us + TICK_US <= end_us:
        t_us += TICK_US
        model.on_command(left, right, enable, t_us)
    return t_us


def armed_model(params: WhillParams = QUIET) -> tuple[WhillModel, int]:
    model = WhillModel(params)
    return model, arm(model, 0)


# ------------------------------------------------------------------ params


def test_every_param_is_declared_with_its_range() -> None:
    for cls in (WhillParams, RouteFollowerParams):
        for field in dataclasses.fields(cls):
            spec = spec_of(field)
            assert spec is not None and spec.doc, f"{cls.__name__}.{field.name}"
            default = field.default
            assert isinstance(default, int | float), field.name
            assert spec.lo is None or default >= spec.lo, field.name
            assert spec.hi is None or default <= spec.hi, field.name


def test_out_of_range_params_are_refused_at_construction() -> None:
    with pytest.raises(ValueError, match="substep_us"):
        WhillModel(WhillParams(substep_us=0))
    with pytest.raises(ValueError, match="motor_tau_s"):
        WhillModel(WhillParams(motor_tau_s=float("nan")))


# -------------------------------------------------------------- kinematics


@pytest.mark.parametrize(("wl", "wr"), [(4.0, 6.0), (6.0, 3.0), (-3.0, -1.0)])
def test_constant_wheel_speeds_drive_the_closed_form_circle(wl: float, wr: float) -> None:
    model, t_us = armed_model()
    t_us = drive(model, wl, wr, True, t_us, 2.0)  # settle: e^(-2 s / tau) is negligible
    # Closed form (Eq:Kinematicofvehicle with rim speeds): signed radius and yaw rate.
    radius_m = L_M / 2.0 * (wr + wl) / (wr - wl)
    omega_radps = R_M * (wr - wl) / L_M
    period_s = 2.0 * math.pi / abs(omega_radps)
    start = model.truth()
    assert start.omega_radps == pytest.approx(omega_radps, rel=1e-6)
    assert start.v_mps == pytest.approx(R_M * (wr + wl) / 2.0, rel=1e-6)
    cx = start.x_m - radius_m * math.sin(start.psi_rad)
    cy = start.y_m + radius_m * math.cos(start.psi_rad)
    end_us = start.t_us + round(period_s * 1e6)
    while t_us < end_us:
        t_us = min(t_us + TICK_US, end_us)
        model.on_command(wl, wr, True, t_us)
        now = model.truth()
        assert math.hypot(now.x_m - cx, now.y_m - cy) == pytest.approx(abs(radius_m), abs=1e-6)
    end = model.truth()
    # One period brings the chair back to where it was (within half a substep of travel).
    assert math.hypot(end.x_m - start.x_m, end.y_m - start.y_m) < abs(start.v_mps) * 1e-3
    assert end.psi_rad - start.psi_rad == pytest.approx(
        math.copysign(2.0 * math.pi, omega_radps), abs=abs(omega_radps) * 1e-3
    )


def test_equal_wheel_speeds_drive_a_straight_line() -> None:
    model, t_us = armed_model()
    t_us = drive(model, 10.0, 10.0, True, t_us, 1.5)
    a = model.truth()
    t_us = drive(model, 10.0, 10.0, True, t_us, 2.0)
    b = model.truth()
    assert b.psi_rad == 0.0 and a.y_m == 0.0 and b.y_m == 0.0
    assert b.x_m - a.x_m == pytest.approx(10.0 * R_M * (b.t_us - a.t_us) * 1e-6, rel=1e-6)


def test_opposite_wheel_speeds_spin_on_the_spot() -> None:
    model, t_us = armed_model()
    drive(model, -5.0, 5.0, True, t_us, 3.0)
    truth = model.truth()
    assert math.hypot(truth.x_m, truth.y_m) < 1e-12
    assert truth.omega_radps == pytest.approx(R_M * 10.0 / L_M, rel=1e-6)
    assert truth.psi_rad > 2.0 * math.pi  # more than a full turn in 3 s at 2.66 rad/s


# ---------------------------------------------------------- motor dynamics


def test_step_response_is_first_order_reaching_95_percent_in_three_tau() -> None:
    model, t_us = armed_model()
    tau_s = QUIET.motor_tau_s
    ref = 1.0  # 10 rad/s^2 initial acceleration: below the 15 rad/s^2 torque limit
    seen: dict[int, float] = {}
    t0_us = t_us
    for k in range(1, 61):
        model.on_command(ref, ref, True, t0_us + (k - 1) * 10_000)
        model.step(t0_us + k * 10_000)
        seen[k * 10] = model.truth().left_wheel_radps
    for ms, speed in seen.items():
        assert speed == pytest.approx(ref * (1.0 - math.exp(-ms * 1e-3 / tau_s)), abs=1e-9)
    assert seen[290] < 0.95 * ref < seen[310]


def test_acceleration_limit_is_respected_and_reached() -> None:
    model, t_us = armed_model()
    limit = QUIET.max_wheel_accel_radps2
    previous = 0.0
    rates: list[float] = []
    for _ in range(2500):
        t_us += 1000
        if t_us % TICK_US == 0:
            model.on_command(15.0, -15.0, True, t_us)
        model.step(t_us)
        speed = model.truth().left_wheel_radps
        rates.append((speed - previous) / 1e-3)
        previous = speed
    assert max(abs(r) for r in rates) <= limit * (1 + 1e-9)
    assert max(rates) == pytest.approx(limit, rel=1e-9)  # the limit binds at first
    assert model.truth().left_wheel_radps == pytest.approx(15.0, abs=1e-3)


def test_commands_beyond_the_speed_cap_are_scaled_together() -> None:
    model, t_us = armed_model()
    cap = QUIET.max_wheel_speed_radps
    drive(model, 30.0, 15.0, True, t_us, 4.0)
    truth = model.truth()
    assert truth.left_wheel_radps == pytest.approx(cap, rel=1e-6)
    assert truth.right_wheel_radps == pytest.approx(cap / 2.0, rel=1e-6)


_SCHEDULE_END_US = 850_000


@settings(max_examples=25, deadline=None)
@given(
    st.lists(st.integers(min_value=0, max_value=_SCHEDULE_END_US), max_size=80),
    st.integers(min_value=0, max_value=999),
)
def test_results_do_not_depend_on_how_often_step_is_called(
    step_times_us: list[int], jitter_us: int
) -> None:
    """Extra step() calls at arbitrary times between the same commands change nothing."""

    def run(extra_steps_us: list[int]) -> tuple[float, ...]:
        model = WhillModel(QUIET)
        t0_us = arm(model, 0)
        # Commands off the substep grid (jitter) with changing speeds.
        commands = [
            (t0_us + k * TICK_US + jitter_us, 0, 6.0 + (k % 7), 4.0 - (k % 3)) for k in range(1, 80)
        ]
        steps = [(t0_us + t, 1, 0.0, 0.0) for t in extra_steps_us]
        for t_us, kind, left, right in sorted(commands + steps):
            if kind == 0:
                model.on_command(left, right, True, t_us)
            else:
                model.step(t_us)
        model.step(t0_us + _SCHEDULE_END_US)
        tr = model.truth()
        return (tr.t_us, tr.x_m, tr.y_m, tr.psi_rad, tr.left_wheel_radps, tr.right_wheel_angle_rad)

    assert run(step_times_us) == run([])


# ------------------------------------------------------ the controller's own safety


def test_starts_in_safe_state_until_armed() -> None:
    model = WhillModel(QUIET)
    assert model.status().safe_state
    assert model.status().error_code == ErrorCode.NOT_ARMED_AFTER_BOOT
    t_us = drive(model, 5.0, 5.0, True, 0, 0.5)
    assert model.truth().x_m == 0.0 and model.truth().ignored_commands == 50
    arm(model, t_us)
    assert model.status().error_code == ErrorCode.NONE


def test_command_silence_brakes_to_a_stop_within_the_deadline() -> None:
    params = QUIET
    model, t_us = armed_model(params)
    t_last_us = drive(model, 10.0, 10.0, True, t_us, 2.0)
    v_mps = model.truth().v_mps
    timeout_us = round(params.command_timeout_s * 1e6)
    model.step(t_last_us + timeout_us - 1000)
    assert not model.truth().safe_state  # 99 ms of silence is still fine
    model.step(t_last_us + timeout_us)
    assert model.truth().safe_state and model.status().safe_state
    assert model.status().error_code == ErrorCode.COMMAND_TIMEOUT
    model.step(t_last_us + 3_000_000)
    stopped_us = model.truth().standstill_since_us
    assert stopped_us is not None
    brake_s = v_mps / params.brake_decel_mps2
    deadline_us = t_last_us + timeout_us + (brake_s + 3 * params.motor_tau_s) * 1e6
    assert stopped_us <= deadline_us + params.substep_us
    # It brakes at its brake deceleration, not harder: not earlier than the pure brake time.
    assert stopped_us >= t_last_us + timeout_us + brake_s * 1e6 - 2 * params.substep_us
    assert model.truth().timeouts == 1


def test_after_a_timeout_only_the_full_handshake_rearms() -> None:
    model, t_us = armed_model()
    t_us = drive(model, 8.0, 8.0, True, t_us, 1.0)
    t_us += 2_000_000
    model.step(t_us)
    assert model.truth().safe_state and model.truth().standstill_since_us is not None
    parked = model.truth()
    # Nonzero commands are ignored while in SafeState.
    t_us = drive(model, 5.0, 5.0, True, t_us, 0.5)
    assert model.truth().x_m == parked.x_m and model.truth().left_wheel_radps == 0.0
    assert model.truth().ignored_commands == 50
    # Zero commands with Enable = 1 alone do not re-arm.
    t_us = drive(model, 0.0, 0.0, True, t_us, 0.3)
    assert model.truth().safe_state
    # Enable = 0, then a nonzero command breaks the sequence, then zeros: still not armed.
    t_us += TICK_US
    model.on_command(0.0, 0.0, False, t_us)
    t_us += TICK_US
    model.on_command(1.0, 1.0, True, t_us)
    t_us = drive(model, 0.0, 0.0, True, t_us, 0.1)
    assert model.truth().safe_state
    # A gap reaching the timeout also breaks it.
    t_us += TICK_US
    model.on_command(0.0, 0.0, False, t_us)
    t_us += 100_000
    model.on_command(0.0, 0.0, False, t_us)
    t_us += TICK_US
    model.on_command(0.0, 0.0, False, t_us)
    assert model.truth().safe_state
    t_us += TICK_US
    model.on_command(0.0, 0.0, True, t_us)
    assert not model.truth().safe_state  # Enable = 0 + zeros, three in an unbroken run
    t_us = drive(model, 5.0, 5.0, True, t_us, 1.0)
    assert model.truth().x_m > parked.x_m + 0.3


def test_rearm_waits_for_standstill() -> None:
    model, t_us = armed_model()
    t_last_us = drive(model, 10.0, 10.0, True, t_us, 1.5)
    t_us = t_last_us + 150_000
    model.step(t_us)
    assert model.truth().safe_state and model.truth().standstill_since_us is None
    t_us = drive(model, 0.0, 0.0, False, t_us, 0.1)
    assert model.truth().safe_state  # handshake done but still braking
    while model.truth().standstill_since_us is None:
        t_us += TICK_US
        model.on_command(0.0, 0.0, False, t_us)
        assert model.truth().safe_state or model.truth().standstill_since_us is not None
    assert not model.truth().safe_state


def test_a_run_of_invalid_commands_is_silence() -> None:
    model, t_us = armed_model()
    t_last_us = drive(model, 6.0, 6.0, True, t_us, 1.0)
    for k in range(1, 11):
        model.on_invalid_command(t_last_us + k * TICK_US)
    assert model.truth().safe_state and model.truth().invalid_commands == 10
    assert model.status().error_code == ErrorCode.COMMAND_TIMEOUT


def test_non_finite_command_is_counted_invalid_and_never_raises() -> None:
    model, t_us = armed_model()
    t_us = drive(model, 6.0, 6.0, True, t_us, 3.0)
    speed = model.truth().left_wheel_radps
    model.on_command(float("nan"), 1.0, True, t_us + TICK_US)
    model.on_command(float("inf"), 1.0, True, t_us + 2 * TICK_US)
    assert model.truth().invalid_commands == 2 and model.truth().valid_commands == 303
    assert model.truth().left_wheel_radps == pytest.approx(speed, abs=1e-6)
    model.step(t_us + 100_000)
    assert model.truth().safe_state  # they did not refresh the timeout


def test_a_command_exactly_one_timeout_late_counts_as_silence() -> None:
    model, t_us = armed_model()
    t_us = drive(model, 3.0, 3.0, True, t_us, 0.3)
    model.on_command(3.0, 3.0, True, t_us + 100_000)
    assert model.truth().safe_state


def test_a_stale_timestamp_neither_raises_nor_rewinds() -> None:
    model, t_us = armed_model()
    t_us = drive(model, 3.0, 3.0, True, t_us, 0.3)
    before = model.truth()
    model.on_command(3.0, 3.0, True, t_us - 50_000)
    assert model.truth().t_us == before.t_us and not model.truth().safe_state


def test_enable_zero_brakes_together_and_holds_never_coasting() -> None:
    params = QUIET
    model, t_us = armed_model(params)
    t_us = drive(model, 4.0, 6.0, True, t_us, 2.0)
    t_us += TICK_US
    model.on_command(4.0, 6.0, False, t_us)  # speeds are ignored: Enable = 0 brakes
    start = model.truth()  # the state when the brake command arrived
    radius_m = L_M / 2.0 * (6.0 + 4.0) / (6.0 - 4.0)
    cx = start.x_m - radius_m * math.sin(start.psi_rad)
    cy = start.y_m + radius_m * math.cos(start.psi_rad)
    rim_mps = 6.0 * R_M  # the faster wheel sets the stopping time
    while model.truth().standstill_since_us is None:
        t_us += TICK_US
        model.on_command(4.0, 6.0, False, t_us)
        now = model.truth()
        # Braking both wheels in proportion keeps the chair on its circle (no swerve).
        assert math.hypot(now.x_m - cx, now.y_m - cy) == pytest.approx(radius_m, abs=1e-6)
    stopped = model.truth()
    assert stopped.standstill_since_us is not None
    stop_s = (stopped.standstill_since_us - start.t_us) * 1e-6
    assert stop_s == pytest.approx(rim_mps / params.brake_decel_mps2, abs=2e-3)
    # Constant deceleration: the centre travels v^2 / (2 b) (a coast would go further).
    v0 = start.v_mps
    brake_centre = params.brake_decel_mps2 * v0 / rim_mps
    assert stopped.distance_m - start.distance_m == pytest.approx(
        v0 * v0 / (2.0 * brake_centre), rel=5e-3
    )
    readings = model.sensors(t_us)
    t_us = drive(model, 4.0, 6.0, False, t_us, 2.0)
    held = model.truth()
    later = model.sensors(t_us)
    assert (held.x_m, held.y_m, held.psi_rad) == (stopped.x_m, stopped.y_m, stopped.psi_rad)
    assert held.left_wheel_angle_rad == stopped.left_wheel_angle_rad
    assert (later.left_angle_rad, later.right_angle_rad) == (
        readings.left_angle_rad,
        readings.right_angle_rad,
    )
    assert not model.status().safe_state  # a commanded brake is not the fallback


def test_hold_keeps_position_on_a_slope() -> None:
    params = dataclasses.replace(QUIET, ground_slope_rad=0.15, ground_downhill_azimuth_rad=0.0)
    model, t_us = armed_model(params)
    t_us = drive(model, 0.0, 0.0, False, t_us, 3.0)
    assert (model.truth().x_m, model.truth().y_m) == (0.0, 0.0)


# ------------------------------------------------------------- noise and bias


def test_gyro_mean_at_standstill_is_the_bias_and_noise_has_its_std() -> None:
    params = WhillParams()
    model = WhillModel(params, rng=np.random.default_rng(7))
    n = 4000
    gz = np.array([model.sensors(k * TICK_US).gyro_z_radps for k in range(1, n + 1)])
    # Mean within 4 standard errors of the bias; std within 10 %.
    bound = 4.0 * params.gyro_noise_std_radps / math.sqrt(n)
    assert abs(gz.mean() - params.gyro_bias_z_radps) < bound
    assert gz.std() == pytest.approx(params.gyro_noise_std_radps, rel=0.1)
    az = np.array([model.sensors((n + k) * TICK_US).accel_z_mps2 for k in range(1, 500)])
    assert abs(az.mean() - GRAVITY_MPS2) < 4.0 * params.accel_noise_std_mps2 / math.sqrt(499)


def test_seeded_runs_are_reproducible_and_seeds_differ() -> None:
    def readings(seed: int) -> list[tuple[float, ...]]:
        model = WhillModel(WhillParams(), rng=np.random.default_rng(seed))
        t_us = arm(model, 0)
        out = []
        for _ in range(100):
            t_us += TICK_US
            model.on_command(5.0, 6.0, True, t_us)
            out.append(dataclasses.astuple(model.sensors(t_us)))
        return out

    assert readings(3) == readings(3)
    assert readings(3) != readings(4)


def test_moving_encoders_are_noisy_held_encoders_are_not() -> None:
    model = WhillModel(WhillParams(), rng=np.random.default_rng(1))
    t_us = arm(model, 0)
    held = {model.sensors(t_us + k * 1000).left_speed_radps for k in range(1, 50)}
    assert held == {0.0}
    t_us = drive(model, 5.0, 5.0, True, t_us, 1.5)
    speeds = [model.sensors(t_us + k * 1000).left_speed_radps for k in range(1, 9)]
    assert len(set(speeds)) == len(speeds) and all(abs(s - 5.0) < 0.1 for s in speeds)


# ---------------------------------------------------------------- IMU physics


def test_centripetal_acceleration_and_yaw_rate_on_a_circle() -> None:
    model, t_us = armed_model()
    t_us = drive(model, 4.0, 6.0, True, t_us, 2.0)
    s = model.sensors(t_us)
    v = R_M * 5.0
    omega = R_M * 2.0 / L_M
    assert s.gyro_z_radps == pytest.approx(omega, rel=1e-6)
    assert s.accel_y_mps2 == pytest.approx(v * omega, rel=1e-6)  # v^2 / R towards the centre
    assert s.accel_x_mps2 == pytest.approx(0.0, abs=1e-6)
    assert s.accel_z_mps2 == pytest.approx(GRAVITY_MPS2)


def test_forward_acceleration_is_seen_on_x() -> None:
    model, t_us = armed_model()
    model.on_command(10.0, 10.0, True, t_us + TICK_US)
    s = model.sensors(t_us + TICK_US + 100_000)
    # 0.1 s after the step the acceleration limit (15 rad/s^2) still binds.
    assert s.accel_x_mps2 == pytest.approx(QUIET.max_wheel_accel_radps2 * R_M, rel=1e-6)


def test_cross_slope_tilts_gravity_like_an_equal_roll() -> None:
    slope = 0.1
    on_slope = WhillModel(dataclasses.replace(QUIET, ground_slope_rad=slope))
    level = WhillModel(QUIET)
    level.set_tilt(slope, 0.0, 0)  # falling to the right = left side up = roll +slope
    a, b = on_slope.sensors(TICK_US), level.sensors(TICK_US)
    assert a.accel_y_mps2 == pytest.approx(GRAVITY_MPS2 * math.sin(slope))
    assert a.accel_z_mps2 == pytest.approx(GRAVITY_MPS2 * math.cos(slope))
    for name in ("accel_x_mps2", "accel_y_mps2", "accel_z_mps2"):
        assert getattr(a, name) == pytest.approx(getattr(b, name), abs=1e-12)


def test_cross_slope_makes_the_chair_veer_downhill_unseen_by_the_wheels() -> None:
    slope = 0.05
    params = dataclasses.replace(QUIET, ground_slope_rad=slope)
    model, t_us = armed_model(params)
    t_us = drive(model, 10.0, 10.0, True, t_us, 1.0)
    truth = model.truth()
    s = model.sensors(t_us)
    expected = (
        params.slope_veer_gain_per_m
        * math.sin(slope)
        * math.sin(params.ground_downhill_azimuth_rad - truth.psi_rad)
        * truth.v_mps
    )
    assert truth.omega_radps == pytest.approx(expected, rel=1e-9)
    assert truth.omega_radps < 0.0 and truth.y_m < 0.0  # it turns to the right, downhill
    assert s.left_speed_radps == s.right_speed_radps  # odometry says straight
    assert s.gyro_z_radps == pytest.approx(expected, rel=1e-6)  # the gyro sees the veer


def test_slip_and_radius_scale_change_the_path_not_the_encoders() -> None:
    slip = dataclasses.replace(QUIET, left_slip_fraction=0.1)
    model, t_us = armed_model(slip)
    drive(model, 10.0, 10.0, True, t_us, 3.0)
    truth = model.truth()
    assert truth.omega_radps == pytest.approx(10.0 * R_M * (1.0 - 0.9) / L_M, rel=1e-9)
    assert truth.v_mps == pytest.approx(10.0 * R_M * (1.0 + 0.9) / 2.0, rel=1e-9)
    big_left = dataclasses.replace(QUIET, left_radius_scale=1.05)
    model, t_us = armed_model(big_left)
    drive(model, 10.0, 10.0, True, t_us, 3.0)
    assert model.truth().omega_radps == pytest.approx(10.0 * R_M * (1.0 - 1.05) / L_M)


# -------------------------------------------------------------- fault hooks


def test_tilt_fault_rotates_gravity() -> None:
    model = WhillModel(QUIET)
    model.set_tilt(0.0, 0.2, 0)  # nose up
    s = model.sensors(TICK_US)
    assert s.accel_x_mps2 == pytest.approx(GRAVITY_MPS2 * math.sin(0.2))
    assert s.accel_y_mps2 == pytest.approx(0.0, abs=1e-12)
    assert s.accel_z_mps2 == pytest.approx(GRAVITY_MPS2 * math.cos(0.2))
    model.set_tilt(0.3, 0.2, 2 * TICK_US)
    s = model.sensors(3 * TICK_US)
    norm = math.sqrt(s.accel_x_mps2**2 + s.accel_y_mps2**2 + s.accel_z_mps2**2)
    assert norm == pytest.approx(GRAVITY_MPS2)
    assert math.acos(s.accel_z_mps2 / norm) == pytest.approx(
        math.acos(math.cos(0.3) * math.cos(0.2))  # total tilt of two perpendicular tilts
    )
    model.set_tilt(float("nan"), 0.0, 4 * TICK_US)  # ignored, no raise
    assert model.sensors(5 * TICK_US).accel_z_mps2 == s.accel_z_mps2


def test_stalled_wheel_stops_and_the_chair_pivots() -> None:
    model, t_us = armed_model()
    t_us = drive(model, 8.0, 8.0, True, t_us, 1.0)
    model.set_motor_fault(Wheel.LEFT, MotorFault.STALL, t_us)
    t_us = drive(model, 8.0, 8.0, True, t_us, 1.5)
    s = model.sensors(t_us)
    assert s.left_speed_radps == 0.0 and s.right_speed_radps == pytest.approx(8.0)
    assert model.truth().omega_radps == pytest.approx(8.0 * R_M / L_M)
    model.set_motor_fault(Wheel.LEFT, MotorFault.NONE, t_us)
    drive(model, 8.0, 8.0, True, t_us, 3.0)
    assert model.truth().left_wheel_radps == pytest.approx(8.0, rel=1e-6)


def test_frozen_wheel_ignores_even_the_brake() -> None:
    model, t_us = armed_model()
    t_us = drive(model, 6.0, 6.0, True, t_us, 1.5)
    frozen_at = model.truth().right_wheel_radps
    assert frozen_at > 5.9
    model.set_motor_fault(Wheel.RIGHT, MotorFault.FROZEN, t_us)
    t_us = drive(model, 0.0, 0.0, False, t_us, 2.0)
    truth = model.truth()
    assert truth.left_wheel_radps == 0.0
    assert truth.right_wheel_radps == frozen_at


def test_low_and_empty_battery() -> None:
    model, t_us = armed_model()
    model.set_battery_percent(3.0, t_us)
    t_us = drive(model, 16.0, 16.0, True, t_us, 3.0)
    status = model.status()
    assert status.battery_percent == 2  # 3 % minus the drain of 40 m, floored
    assert status.error_code == ErrorCode.LOW_BATTERY and not status.safe_state
    cap = QUIET.max_wheel_speed_radps * QUIET.low_battery_speed_scale
    assert model.truth().left_wheel_radps == pytest.approx(cap, rel=1e-6)
    model.set_battery_percent(0.0, t_us)
    t_us = drive(model, 5.0, 5.0, True, t_us, 3.0)
    status = model.status()
    assert not status.power_on and status.safe_state
    assert status.error_code == ErrorCode.BATTERY_EMPTY
    assert model.truth().left_wheel_radps == 0.0
    model.set_battery_percent(50.0, t_us)  # charged again: powers up, as after a reboot
    assert model.status().power_on and model.status().error_code == ErrorCode.NOT_ARMED_AFTER_BOOT


def test_battery_drains_with_distance_and_time() -> None:
    params = dataclasses.replace(
        QUIET, battery_drain_percent_per_km=100.0, battery_idle_drain_percent_per_h=36.0
    )
    model, t_us = armed_model(params)
    t_us = drive(model, 10.0, 10.0, True, t_us, 20.0)
    truth = model.truth()
    # 100 %/km over the distance (a straight line: x_m), plus 36 %/h over the run.
    assert truth.distance_m == pytest.approx(truth.x_m, rel=1e-12) and truth.x_m > 25.0
    expected = 100.0 - 100.0 * truth.x_m / 1000.0 - 36.0 * truth.t_us * 1e-6 / 3600.0
    assert truth.battery_percent == pytest.approx(expected, abs=1e-9)


def test_encoder_jump_moves_only_the_reported_angle() -> None:
    model = WhillModel(QUIET)
    before = model.sensors(TICK_US)
    model.inject_encoder_jump(Wheel.LEFT, 4.0, TICK_US)
    after = model.sensors(2 * TICK_US)
    assert after.left_angle_rad == pytest.approx(wrap_angle_rad(before.left_angle_rad + 4.0))
    assert after.right_angle_rad == before.right_angle_rad
    assert model.truth().left_wheel_angle_rad == 0.0


def test_wheel_angles_are_wrapped() -> None:
    model, t_us = armed_model()
    t_us = drive(model, 10.0, -10.0, True, t_us, 3.0)
    s = model.sensors(t_us)
    truth = model.truth()
    assert truth.left_wheel_angle_rad > 20.0
    for reported, true in (
        (s.left_angle_rad, truth.left_wheel_angle_rad),
        (s.right_angle_rad, truth.right_wheel_angle_rad),
    ):
        assert -math.pi < reported <= math.pi
        assert math.remainder(reported - true, 2.0 * math.pi) == pytest.approx(0.0, abs=1e-9)


def test_imu_stuck_repeats_bit_for_bit_and_saturated_reads_full_scale() -> None:
    model = WhillModel(WhillParams(), rng=np.random.default_rng(5))
    t_us = arm(model, 0)
    t_us = drive(model, 4.0, 6.0, True, t_us, 0.5)
    last = model.sensors(t_us)
    model.set_imu_fault(ImuFault.STUCK, t_us)
    t_us = drive(model, 8.0, 2.0, True, t_us, 1.0)
    stuck = model.sensors(t_us)
    for name in ("gyro_x_radps", "gyro_z_radps", "accel_y_mps2", "accel_z_mps2"):
        assert getattr(stuck, name) == getattr(last, name)
    assert stuck.left_speed_radps != last.left_speed_radps  # encoders still live
    model.set_imu_fault(ImuFault.SATURATED, t_us)
    sat = model.sensors(t_us + TICK_US)
    full_g, full_a = WhillParams().gyro_range_radps, WhillParams().accel_range_mps2
    assert sat.gyro_z_radps == -full_g  # turning right: omega < 0
    assert sat.accel_z_mps2 == full_a
    assert {abs(sat.gyro_x_radps), abs(sat.gyro_y_radps)} == {full_g}
    model.set_imu_fault(ImuFault.NONE, t_us + TICK_US)
    assert abs(model.sensors(t_us + 2 * TICK_US).gyro_z_radps) < 5.0


def test_gyro_bias_step_shifts_the_yaw_rate() -> None:
    model = WhillModel(QUIET)
    model.inject_gyro_bias_step(0.05, 0)
    assert model.sensors(TICK_US).gyro_z_radps == pytest.approx(0.05)
    model.inject_gyro_bias_step(-0.02, TICK_US)
    assert model.sensors(2 * TICK_US).gyro_z_radps == pytest.approx(0.03)


def test_reboot_brakes_restarts_the_encoders_and_needs_rearming() -> None:
    model, t_us = armed_model()
    t_us = drive(model, 8.0, 8.0, True, t_us, 1.5)
    angle_before = model.truth().left_wheel_angle_rad
    model.reboot(t_us)
    assert model.sensors(t_us).left_angle_rad == pytest.approx(0.0, abs=1e-12)
    status = model.status()
    assert status.safe_state and status.error_code == ErrorCode.NOT_ARMED_AFTER_BOOT
    t_us = drive(model, 8.0, 8.0, True, t_us, 1.5)  # ignored until re-armed
    truth = model.truth()
    assert truth.standstill_since_us is not None and truth.reboots == 1
    travelled = truth.left_wheel_angle_rad - angle_before
    assert model.sensors(t_us).left_angle_rad == pytest.approx(wrap_angle_rad(travelled))
    t_us = arm(model, t_us)
    drive(model, 8.0, 8.0, True, t_us, 0.5)
    assert model.truth().left_wheel_radps > 4.0


# -------------------------------------------------------------- joysticks


def test_scripted_joystick_interpolates_and_steps() -> None:
    trace = [(1.0, 0.0, 0.0), (2.0, 1.0, -0.5, 1), (3.0, 1.0, 0.5), (4.0, 0.0, 0.0)]
    linear = ScriptedJoystick(trace)
    step = ScriptedJoystick(trace, linear=False)
    pose = WhillModel().truth()
    assert linear.sample(500_000, pose) == NEUTRAL
    s = linear.sample(1_500_000, pose)
    assert (s.forward, s.side, s.buttons) == pytest.approx((0.5, -0.25, 0))
    s = linear.sample(2_250_000, pose)
    assert (s.forward, s.side, s.buttons) == pytest.approx((1.0, -0.25, 1))
    s = step.sample(2_999_999, pose)
    assert (s.forward, s.side, s.buttons) == (1.0, -0.5, 1)
    assert linear.sample(9_000_000, pose) == NEUTRAL  # holds the last row
    with pytest.raises(ValueError):
        ScriptedJoystick([(2.0, 0.0, 0.0), (1.0, 0.0, 0.0)])
    with pytest.raises(ValueError):
        ScriptedJoystick([(0.0, float("nan"), 0.0)])
    with pytest.raises(ValueError):
        ScriptedJoystick([(0.0, 0.0, 0.0, 4)])  # reserved button bit


def test_wrap_angle_is_half_open_at_minus_pi() -> None:
    assert wrap_angle_rad(-math.pi) == math.pi
    assert wrap_angle_rad(math.pi) == math.pi
    assert wrap_angle_rad(3.0 * math.pi / 2.0) == pytest.approx(-math.pi / 2.0)
    assert wrap_angle_rad(-7.0) == pytest.approx(-7.0 + 2.0 * math.pi)


# ------------------------------------------------------------------ routes


def test_viviani_route_is_a_figure_eight_crossing_itself_at_its_start() -> None:
    a_m, n = 4.0, 1200
    route = viviani_route(a_m, n)
    assert route.shape == (n, 2)
    assert tuple(route[0]) == (0.0, 0.0)
    heading = math.atan2(route[1, 1] - route[0, 1], route[1, 0] - route[0, 0])
    assert abs(heading) < 0.02  # starts facing +x along the curve's tangent
    # Closed-ish: the last point is one chord short of the start.
    chord = float(np.hypot(*(route[1] - route[0])))
    assert float(np.hypot(*(route[-1] - route[0]))) == pytest.approx(chord, rel=0.05)
    # Crossing: halfway (t = 2 pi) it passes the start again, at right angles.
    mid = n // 2
    assert float(np.hypot(*route[mid])) < 1e-9
    through = route[mid + 1] - route[mid - 1]
    assert abs(abs(math.atan2(through[1], through[0])) - math.pi / 2) < 0.02
    # Shape: farthest from the start is 2a (t = pi, 3 pi), on opposite sides.
    dist = np.hypot(route[:, 0], route[:, 1])
    assert dist.max() == pytest.approx(2.0 * a_m, rel=1e-9)
    far = route[[n // 4, 3 * n // 4]]
    assert float(np.hypot(*(far[0] - far[1]))) == pytest.approx(4.0 * a_m, rel=1e-9)
    # Length against the arc-length integral of |d/dt (a sin t, 2a sin(t/2))|.
    t = np.linspace(0.0, 4.0 * math.pi, 400_001)
    speed = a_m * np.sqrt(np.cos(t) ** 2 + np.cos(t / 2) ** 2)
    length = float(np.sum(0.5 * (speed[1:] + speed[:-1]) * np.diff(t)))
    assert route_length_m(route) + chord == pytest.approx(length, rel=1e-4)


def test_viviani_route_starts_at_a_given_pose() -> None:
    route = viviani_route(3.0, 800, x_m=2.0, y_m=-1.0, psi_rad=1.0)
    assert tuple(route[0]) == pytest.approx((2.0, -1.0))
    d = route[1] - route[0]
    assert math.atan2(d[1], d[0]) == pytest.approx(1.0, abs=0.02)


def _segments_cross(p: np.ndarray, q: np.ndarray, r: np.ndarray, s: np.ndarray) -> bool:
    def orient(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> float:
        return float((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]))

    return orient(p, q, r) * orient(p, q, s) <= 0 and orient(r, s, p) * orient(r, s, q) <= 0


def test_spiral_route_has_square_corners_and_winds_in_without_crossing() -> None:
    route = spiral_route(12.0, 2.0, 9, point_spacing_m=0.5)
    assert tuple(route[0]) == (0.0, 0.0)
    seg = np.diff(route, axis=0)
    heading = np.arctan2(seg[:, 1], seg[:, 0])
    turns = np.diff(np.unwrap(heading))
    corners = np.flatnonzero(np.abs(turns) > 1e-9)
    assert np.allclose(turns[corners], math.pi / 2)  # every corner a square left turn
    assert len(corners) == 8
    legs = [12.0, 12.0, 10.0, 10.0, 8.0, 8.0, 6.0, 6.0, 4.0]
    assert route_length_m(route) == pytest.approx(sum(legs))
    vertices = np.vstack([route[0], route[corners + 1], route[-1]])
    for i in range(len(vertices) - 1):
        for j in range(i + 2, len(vertices) - 1):
            assert not _segments_cross(vertices[i], vertices[i + 1], vertices[j], vertices[j + 1])


def test_load_route_csv(tmp_path: Path) -> None:
    good = tmp_path / "route.csv"
    good.write_text("x_m,y_m\n0,0\n1.5,0\n1.5,2\n", encoding="utf-8")
    assert load_route_csv(good).tolist() == [[0.0, 0.0], [1.5, 0.0], [1.5, 2.0]]
    bad = tmp_path / "bad.csv"
    bad.write_text("x,y\n0,0\n1,1\n", encoding="utf-8")
    with pytest.raises(ValueError, match="header"):
        load_route_csv(bad)
    bad.write_text("x_m,y_m\n0,0\nnan,1\n", encoding="utf-8")
    with pytest.raises(ValueError, match="non-finite"):
        load_route_csv(bad)


def _follow(
    route: np.ndarray, params: WhillParams
) -> tuple[RouteFollower, list[float], list[JoystickSample]]:
    """Drive the model with the follower through a plain user-only stick mapping."""
    v_max_mps, omega_max_radps = 6.0 / 3.6, 1.5
    vehicle = Vehicle()
    model = WhillModel(params)
    t_us = arm(model, 0)
    follower = RouteFollower(route)
    errors: list[float] = []
    sticks: list[JoystickSample] = []
    while t_us < 120_000_000:
        t_us += TICK_US
        truth = model.truth()
        stick = follower.sample(t_us, truth)
        sticks.append(stick)
        command = Command(v_max_mps * stick.forward, omega_max_radps * -stick.side)
        model.on_command(*wheel_speeds_radps(command, vehicle), True, t_us)
        errors.append(distance_to_route_m(route, truth.x_m, truth.y_m))
        if follower.finished and model.truth().standstill_since_us is not None:
            break
    end = model.truth()
    errors.append(math.hypot(end.x_m - route[-1, 0], end.y_m - route[-1, 1]))
    return follower, errors, sticks


def test_route_follower_finishes_the_viviani_route_close_to_it() -> None:
    route = viviani_route()
    follower, errors, sticks = _follow(route, WhillParams())
    assert follower.finished
    assert max(errors[:-1]) < 0.2  # path error over the whole figure-eight
    assert errors[-1] < 0.5  # stopped near the route's end
    assert sticks[0] == NEUTRAL and sticks[-1].forward == 0.0 and sticks[-1].side == 0.0
    rate = RouteFollowerParams().stick_rate_per_s * TICK_US * 1e-6
    for a, b in itertools.pairwise(sticks):
        assert abs(b.forward - a.forward) <= rate + 1e-12
        assert abs(b.side - a.side) <= rate + 1e-12
    assert follower.progress_m == pytest.approx(follower.length_m, abs=0.5)


def test_route_follower_turns_the_sharp_spiral_corners() -> None:
    route = spiral_route()
    follower, errors, _ = _follow(route, WhillParams())
    assert follower.finished
    assert max(errors[:-1]) < 0.5  # pure pursuit cuts each square corner a little
    assert errors[-1] < 0.5
