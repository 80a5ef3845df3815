"""The whole decision of one control tick: ``tick(state, inputs, now_us) -> TickOutput``.

The service's asyncio loop, the one-process simulator and log replay all call this one
function with the frames that arrived since the last tick (already checked and decoded by
``drivers.can.codec.Receiver``) and send what it returns. It does no I/O and reads no clock:
``now_us`` comes in and only differences of timestamps are used, so a log shifted in time
replays to the same bits. It is deterministic (the same state and inputs give the same output)
and never raises on bad data. ``DaemonState`` (``daemon.core.state``) is updated in place.

The pipeline, one function each:
  1. ingest     the frames in arrival order, then a live reload;
  2. estimate   speed, heading and yaw rate (``daemon.core.estimator``);
  3. monitor    every fault's cause (``daemon.core.monitors``);
  4. latch      latch, clear and degrade (``daemon.core.faults.latch``), then the limits of
                the active profile, reduced on low battery and tilt;
  5. command    a stop while a fault is latched or a shutdown runs (the brake for a fault of
                the BRAKE kind), else the controller's target through the gate;
  6. check      the independent envelope check on the command actually sent;
  7. status     whether ``AssistStatus``/``AssistState`` are due (``timing.status_hz``).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

from daemon.core import estimator as est
from daemon.core.command import Command
from daemon.core.controller import (
    ControllerParams,
    ControllerState,
    controller_step,
    with_reliance,
)
from daemon.core.faults import Fault, status_signals
from daemon.core.faults.latch import Mode, mode, update_latches
from daemon.core.frames import (
    BUTTON_ASSIST_TOGGLE,
    BUTTON_PROFILE_STEP,
    Decoded,
    Rejected,
    RejectReason,
)
from daemon.core.monitors import (
    BURST_MESSAGES,
    REJECT_WINDOW_US,
    STARTUP_STALE,
    TILT_FILTER_TAU_S,
    clamp,
    conditions,
    stale,
    tilt_deg,
)
from daemon.core.params import spec_of
from daemon.core.safety import (
    EnvelopeLimit,
    GateResult,
    Limits,
    Violation,
    brake_monitor,
    brake_step,
    controlled_stop_step,
    gate,
    monitor_step,
    scale_limits,
)
from daemon.core.state import DaemonState, Joystick, Settings, initial_state
from daemon.core.units import GRAVITY_MPS2, wrap_angle_rad

__all__ = [
    "GRAVITY_MPS2",
    "REJECT_WINDOW_US",
    "TILT_FILTER_TAU_S",
    "YAW_BOUNDING_LIMITS",
    "DaemonState",
    "Mode",
    "Reload",
    "Settings",
    "TickInputs",
    "TickOutput",
    "initial_state",
    "tick",
    "tilt_deg",
]


def _declared_range(cls: type, name: str) -> tuple[float, float]:
    """The range a field of ``cls`` declares with ``param(lo=..., hi=...)``."""
    spec = spec_of(next(f for f in dataclasses.fields(cls) if f.name == name))
    if spec is None or spec.lo is None or spec.hi is None:
        raise TypeError(f"{cls.__name__}.{name} declares no range")
    return spec.lo, spec.hi


N_RANGE: tuple[float, float] = _declared_range(ControllerParams, "n")
"""The reliance n a live reload may set: ``ControllerParams.n``'s declared range."""
# Faults under which the speed is scaled by monitor.tilt_reduce_scale: a tilt, or no way to
# judge one (no reading, a stuck one, one that cannot be gravity).
_TILT_REDUCED = frozenset(
    {Fault.TILT, Fault.ACCEL_STALE, Fault.ACCEL_STUCK, Fault.ACCEL_IMPLAUSIBLE}
)
# Faults under which the gyro is not trusted: odometry-only heading, heading hold off.
_GYRO_DISTRUSTED = frozenset(
    {Fault.IMU_STALE, Fault.IMU_STUCK, Fault.IMU_SATURATED, Fault.IMU_DISAGREE}
)
YAW_BOUNDING_LIMITS = frozenset(
    {
        EnvelopeLimit.YAW_RATE,
        EnvelopeLimit.SPIN_RIM,
        EnvelopeLimit.LATERAL_ACCEL,
        EnvelopeLimit.WHEEL_RIM,
        EnvelopeLimit.ANGULAR_ACCEL,
        EnvelopeLimit.ANGULAR_JERK,
    }
)
"""Clips after which heading hold's reference turns no faster than the gated yaw rate
(``controller.hold_rate_radps``): each can hold omega below its target (the yaw rate's own
bound, the spin rim, the lateral and wheel-rim bounds shared with v, the angular rate's
acceleration and jerk). The speed-only clips (speed, linear acceleration, jerk and
deceleration) are left out: they can fire alone at every start and stop, and freezing the
reference on them would take the stick's turn away. Where the lateral or rim bound clipped
only v, the bound on the reference's rate is the gated omega, which then is the target's, so
it costs nothing."""


@dataclass(frozen=True, slots=True)
class Reload:
    """A live change (SIGHUP): only the reliance n and the profile change without a restart."""

    n: float | None = None
    profile: int | None = None


@dataclass(frozen=True, slots=True)
class TickInputs:
    events: Sequence[Decoded | Rejected] = ()
    bus_ok: bool = True
    reload: Reload | None = None
    shutdown: bool = False


@dataclass(frozen=True, slots=True)
class TickOutput:
    """What the loop sends and reports. Wheel speeds are rad/s of each wheel."""

    left_radps: float
    right_radps: float
    enable: bool
    command: Command
    mode: Mode
    fault_bits: int
    raised: tuple[Fault, ...]
    cleared: tuple[Fault, ...]
    clips: frozenset[EnvelopeLimit]
    violations: tuple[Violation, ...]
    status_due: bool
    stopping: bool
    shutdown_done: bool
    estimate: est.Estimate
    profile: int
    n: float

    def assist_status(self) -> dict[str, float]:
        return {
            "Mode": int(self.mode),
            "Profile": self.profile,
            "Reliance": round(self.n * 10.0) / 10.0,
            **status_signals(self.fault_bits),
        }

    def assist_state(self) -> dict[str, float]:
        e = self.estimate
        return {
            "Speed": clamp(e.speed_mps, -32.767, 32.767),
            "Heading": wrap_angle_rad(e.yaw_rad),
            "YawRate": clamp(e.yaw_rate_radps, -32.767, 32.767),
        }


# ------------------------------------------------------------------------------ the tick


def tick(state: DaemonState, inputs: TickInputs, now_us: int) -> TickOutput:
    """One control tick at ``now_us`` (integer microseconds). Never raises on bad data."""
    _ingest(state, inputs, now_us)  # 1
    dt_s = _dt_s(state, now_us)
    use_gyro = _gyro_trusted(state)
    e = est.estimate(state.estimator, now_us, use_gyro=use_gyro)  # 2
    active = conditions(state, now_us, e, inputs.bus_ok)  # 3
    neutral = _neutral(state, now_us)  # 4
    raised, cleared = update_latches(
        state.faults, active, neutral=neutral, now_us=now_us, released_in_startup=STARTUP_STALE
    )
    limits = _effective_limits(state)
    commanded = _command(state, inputs, e, dt_s, limits, now_us, use_gyro=use_gyro)  # 5
    if commanded.non_finite:
        raised.append(Fault.NON_FINITE)
    violations = _check(state, commanded.result, dt_s, limits)  # 6
    status_due = _status_due(state, now_us)  # 7
    return _finish(state, inputs, now_us, e, commanded, (raised, cleared), violations, status_due)


@dataclass(frozen=True, slots=True)
class _Commanded:
    """Step 5's result: the gated command, whether it is the stop of a centred stick, and
    whether it latched NON_FINITE."""

    result: GateResult
    neutral_stop: bool = False
    non_finite: bool = False


def _dt_s(state: DaemonState, now_us: int) -> float:
    last = state.schedule.last_tick_us
    return 1.0 / state.settings.timing.tick_hz if last is None else (now_us - last) / 1e6


def _finish(
    state: DaemonState,
    inputs: TickInputs,
    now_us: int,
    e: est.Estimate,
    commanded: _Commanded,
    changes: tuple[list[Fault], list[Fault]],
    violations: list[Violation],
    status_due: bool,
) -> TickOutput:
    """The tick's bookkeeping and its output."""
    result, drive, faults = commanded.result, state.drive, state.faults
    drive.stopping = bool(faults.latched) or inputs.shutdown or commanded.neutral_stop
    shown = mode(
        faults.latched,
        stopped=result.stopped,
        shutdown=inputs.shutdown,
        assisting=drive.assist_on and drive.n > 1.0,
    )
    state.schedule.last_tick_us = now_us
    state.schedule.ticks += 1
    return TickOutput(
        left_radps=result.left_radps,
        right_radps=result.right_radps,
        enable=not result.stopped,
        command=result.command,
        mode=shown,
        fault_bits=faults.fault_bits,
        raised=tuple(changes[0]),
        cleared=tuple(changes[1]),
        clips=result.clips,
        violations=tuple(violations),
        status_due=status_due,
        stopping=drive.stopping,
        shutdown_done=inputs.shutdown and result.stopped,
        estimate=e,
        profile=drive.profile,
        n=drive.n if drive.assist_on else 1.0,
    )


# --------------------------------------------------------------------------- 1. ingest


def _ingest(state: DaemonState, inputs: TickInputs, now_us: int) -> None:
    """The frames in arrival order, then a live reload; the first tick's time."""
    for ev in inputs.events:
        if isinstance(ev, Rejected):
            _ingest_rejection(state, ev)
        else:
            _ingest_frame(state, ev)
    if inputs.reload is not None:
        _apply_reload(state, inputs.reload)
    if state.schedule.started_us is None:
        state.schedule.started_us = now_us


def _ingest_frame(state: DaemonState, ev: Decoded) -> None:
    name, v, t = ev.name, ev.values, ev.t_us
    s, inputs = state.settings, state.inputs
    if name == "Joystick":
        # A button value that is not a finite number is no press (int() would raise).
        raw_buttons = v["Buttons"]
        buttons = int(raw_buttons) if math.isfinite(raw_buttons) else 0
        inputs.joystick = Joystick(forward=v["Forward"], side=v["Side"], buttons=buttons, t_us=t)
    elif name == "WheelEncoders":
        up = est.on_encoders(
            state.estimator, v["LeftAngle"], v["RightAngle"], t, s.vehicle, s.estimator
        )
        state.estimator = up.state
        if up.status is est.SampleStatus.IMPLAUSIBLE_JUMP:
            inputs.encoder_jump_us = t
    elif name == "ImuGyro":
        _ingest_gyro(state, (v["GyroX"], v["GyroY"], v["GyroZ"]), t)
    elif name == "ImuAccel":
        _ingest_accel(state, (v["AccelX"], v["AccelY"], v["AccelZ"]), t)
    elif name == "WheelSpeeds":
        inputs.measured_left_radps = v["LeftSpeed"]
        inputs.measured_right_radps = v["RightSpeed"]
        inputs.measured_t_us = t
    elif name == "ChairStatus":
        inputs.chair_t_us = t
        inputs.chair_safe_state = bool(v["SafeState"])
        inputs.battery_percent = v["BatteryPercent"]


def _ingest_rejection(state: DaemonState, ev: Rejected) -> None:
    # Frames that are simply not for us (foreign IDs on a shared bus, our own echoes) are
    # counted by the receiver but are not a fault: only damaged frames of our messages are.
    if ev.reason in (RejectReason.UNKNOWN_ID, RejectReason.NOT_ACCEPTED):
        return
    rej = state.rejections
    rej.last_any_us = ev.t_us
    if ev.name is not None:
        rej.last_us[ev.name] = ev.t_us
        if ev.name in BURST_MESSAGES:
            rej.run_us.setdefault(ev.name, ev.t_us)
    if ev.reason is RejectReason.CHANNEL_MISMATCH:
        rej.joystick_mismatch_us = ev.t_us


def _at_full_scale(xyz: tuple[float, float, float], limit: float) -> bool:
    """Any axis at or beyond ``limit`` (explicit comparisons: this runs for every IMU frame)."""
    x, y, z = xyz
    return abs(x) >= limit or abs(y) >= limit or abs(z) >= limit


def _gyro_trusted(state: DaemonState) -> bool:
    return _GYRO_DISTRUSTED.isdisjoint(state.faults.degraded)


def _ingest_gyro(state: DaemonState, xyz: tuple[float, float, float], t_us: int) -> None:
    imu = state.imu
    if _at_full_scale(xyz, state.settings.monitor.imu_saturation_radps):
        imu.gyro_saturated_t_us = t_us
    if xyz != imu.gyro_last_xyz:
        imu.gyro_last_xyz = xyz
        imu.gyro_same_since_us = t_us
    use = _gyro_trusted(state)
    up = est.on_gyro(state.estimator, xyz[2], t_us, state.settings.estimator, use_gyro=use)
    state.estimator = up.state


def _ingest_accel(state: DaemonState, xyz: tuple[float, float, float], t_us: int) -> None:
    """The accelerometer's tilt filter (``TILT_FILTER_TAU_S``).

    A clipped reading is no sample of the specific force: it stays out of the filter but
    counts as heard from (ACCEL_IMPLAUSIBLE, not ACCEL_STALE, names it). After a silence past
    the IMU's timeout the filter starts again from the reading, as at power-up.
    """
    imu = state.imu
    if xyz != imu.accel_last_xyz:
        imu.accel_last_xyz = xyz
        imu.accel_same_since_us = t_us
    if _at_full_scale(xyz, state.settings.monitor.accel_saturation_mps2):
        imu.accel_saturated_t_us = t_us
        imu.accel_t_us = t_us
        return
    prev = imu.accel_filtered
    gap_us = None if imu.accel_t_us is None else t_us - imu.accel_t_us
    if prev is None or gap_us is None or gap_us > state.settings.timing.imu_timeout_ms * 1e3:
        imu.accel_filtered = xyz
    elif gap_us <= 0:
        imu.accel_filtered = prev
    else:
        dt_s = gap_us / 1e6
        k = dt_s / (TILT_FILTER_TAU_S + dt_s)
        imu.accel_filtered = (
            prev[0] + k * (xyz[0] - prev[0]),
            prev[1] + k * (xyz[1] - prev[1]),
            prev[2] + k * (xyz[2] - prev[2]),
        )
    imu.accel_t_us = t_us


def _apply_reload(state: DaemonState, reload: Reload) -> None:
    drive = state.drive
    lo, hi = N_RANGE
    if reload.n is not None and math.isfinite(reload.n) and lo <= reload.n <= hi:
        drive.n = reload.n
    levels = len(state.settings.profiles.levels)
    if reload.profile is not None and 0 <= reload.profile < levels:
        drive.profile = reload.profile


# ------------------------------------------------------------------ 4. latch: neutral, limits


def _neutral(state: DaemonState, now_us: int) -> bool:
    """The stick fresh and within the controller's deadband: what clears a latched fault."""
    j = state.inputs.joystick
    if j is None or stale(now_us, j.t_us, state.settings.timing.joystick_timeout_ms):
        return False
    return math.hypot(j.forward, j.side) <= state.settings.controller_config.stick_deadband


def _effective_limits(state: DaemonState) -> Limits:
    """The limits of the active profile, the low-battery profile if slower, scaled by
    ``monitor.tilt_reduce_scale`` under a tilt fault; rebuilt only when that choice changes."""
    s, cache, degraded = state.settings, state.cache, state.faults.degraded
    low = Fault.LOW_BATTERY in degraded
    tilted = not _TILT_REDUCED.isdisjoint(degraded)
    key = (state.drive.profile, low, tilted)
    if cache.limits is not None and cache.limits_key == key:
        return cache.limits
    levels = s.profiles.levels
    profile = levels[state.drive.profile]
    if low:
        forced = levels[min(s.profiles.low_battery, len(levels) - 1)]
        if forced.speed_scale < profile.speed_scale:
            profile = forced
    speed = profile.speed_scale * (s.monitor.tilt_reduce_scale if tilted else 1.0)
    limits = scale_limits(s.limits, speed=speed, yaw=profile.yaw_scale, accel=profile.accel_scale)
    cache.limits_key, cache.limits = key, limits
    return limits


# -------------------------------------------------------------------------- 5. command


def _command(
    state: DaemonState,
    inputs: TickInputs,
    e: est.Estimate,
    dt_s: float,
    limits: Limits,
    now_us: int,
    *,
    use_gyro: bool,
) -> _Commanded:
    """The stop while a fault is latched or a shutdown runs, else the drive; the buttons act
    only while nothing is latched (a press during a fault must not act when it clears)."""
    drive = state.drive
    latched = bool(state.faults.latched)
    if not latched:
        _buttons(state)
    else:
        joystick = state.inputs.joystick
        drive.buttons_prev = joystick.buttons if joystick is not None else 0
    if latched or inputs.shutdown:
        commanded = _Commanded(result=_stop_step(state, dt_s, limits))
        drive.controller = ControllerState(psi_ref_rad=None, last_valid=drive.controller.last_valid)
    else:
        commanded = _drive(state, e, dt_s, limits, now_us, use_gyro=use_gyro)
    drive.gate = commanded.result.state
    drive.yaw_limited = not YAW_BOUNDING_LIMITS.isdisjoint(commanded.result.clips)
    if commanded.result.clips:
        drive.envelope_clips += 1
    return commanded


def _buttons(state: DaemonState) -> None:
    """Rising edges of the buttons: toggle assist, step the profile."""
    j, drive = state.inputs.joystick, state.drive
    if j is None:
        return
    rising = j.buttons & ~drive.buttons_prev
    drive.buttons_prev = j.buttons
    if rising & BUTTON_ASSIST_TOGGLE:
        drive.assist_on = not drive.assist_on
    if rising & BUTTON_PROFILE_STEP:
        drive.profile = (drive.profile + 1) % len(state.settings.profiles.levels)


def _stop_step(state: DaemonState, dt_s: float, limits: Limits) -> GateResult:
    """The brake (``safety.brake_step``: Enable = 0 at once) while a fault of the BRAKE kind
    is latched, else the controlled stop. The brake leaves the gate, and the envelope checker's
    history with it, at rest (``safety.brake_monitor``)."""
    drive = state.drive
    if not state.faults.brakes:
        return controlled_stop_step(drive.gate, dt_s, limits, state.settings.vehicle)
    drive.envelope = brake_monitor(drive.envelope, limits)
    return brake_step(drive.gate)


def _drive(
    state: DaemonState, e: est.Estimate, dt_s: float, limits: Limits, now_us: int, *, use_gyro: bool
) -> _Commanded:
    """The controller's target through the gate; a centred stick is a controlled stop, and a
    value that is not finite (in the controller or the gate) latches NON_FINITE."""
    s, drive, latched = state.settings, state.drive, state.faults.latched
    j = state.inputs.joystick
    assert j is not None  # start-up stays latched until a joystick frame arrived
    params = with_reliance(s.controller_params, drive.n) if drive.assist_on else None
    step_s = min(max(dt_s, 0.0), limits.max_step_s)
    drive.hold_heading_rad = wrap_angle_rad(drive.hold_heading_rad + _hold_rate_radps(e) * step_s)
    out = controller_step(
        j.forward,
        j.side,
        e.speed_mps,
        drive.hold_heading_rad,
        drive.controller,
        params if params is not None else s.controller_params,
        s.controller_config,
        assist=params is not None and drive.n > 1.0,
        dt_s=step_s,
        heading_trusted=use_gyro,
        yaw_limited_radps=drive.gate.command.omega_radps if drive.yaw_limited else None,
    )
    drive.controller = out.state
    if out.fault:
        latched[Fault.NON_FINITE] = now_us
        stop = controlled_stop_step(drive.gate, dt_s, limits, s.vehicle)
        return _Commanded(result=stop, non_finite=True)
    if out.neutral:
        stop = controlled_stop_step(drive.gate, dt_s, limits, s.vehicle)
        return _Commanded(result=stop, neutral_stop=True)
    result = gate(out.command, drive.gate, dt_s, limits, s.vehicle)
    if result.fault.value != "none" and Fault.NON_FINITE not in latched:
        latched[Fault.NON_FINITE] = now_us
        return _Commanded(result=result, non_finite=True)
    return _Commanded(result=result)


def _hold_rate_radps(e: est.Estimate) -> float:
    """The yaw rate heading hold integrates (``Drive.hold_heading_rad``): the gyro's last
    reading less its learned bias, unfiltered (the heading loop gets no lag it does not need;
    integrating averages the noise), or the estimate's yaw rate without a usable gyro."""
    if e.gyro_used and e.gyro_reading_radps is not None:
        return e.gyro_reading_radps - e.gyro_bias_radps
    return e.yaw_rate_radps


# ---------------------------------------------------------------------------- 6. check


def _check(state: DaemonState, result: GateResult, dt_s: float, limits: Limits) -> list[Violation]:
    """The independent envelope check on the command sent, then the motor's first-order model
    of it (what MOTOR_MISMATCH expects at the next ticks)."""
    s, drive, w = state.settings, state.drive, state.watches
    found, drive.envelope = monitor_step(drive.envelope, result.command, dt_s, limits, s.vehicle)
    if found:
        drive.limit_violations += 1
    k = 1.0 - math.exp(-max(dt_s, 0.0) / s.vehicle.motor_time_constant_s)
    w.expected_left_radps += k * (result.left_radps - w.expected_left_radps)
    w.expected_right_radps += k * (result.right_radps - w.expected_right_radps)
    w.last_enable = not result.stopped
    return found


# --------------------------------------------------------------------------- 7. status


def _status_due(state: DaemonState, now_us: int) -> bool:
    """Whether the status frames are due, and the next due time: one period on, phase kept,
    never less than half a period away. A due time more than one period ahead means the clock
    went back: the schedule is re-based to this tick rather than paused until it catches up."""
    sched = state.schedule
    period_us = round(1e6 / state.settings.timing.status_hz)
    if sched.next_status_us is not None and sched.next_status_us - now_us > period_us:
        sched.next_status_us = None
    if sched.next_status_us is not None and now_us < sched.next_status_us:
        return False
    base = now_us if sched.next_status_us is None else sched.next_status_us
    sched.next_status_us = max(base + period_us, now_us + period_us // 2)
    return True
