"""The whole decision of one control tick: ``tick(state, inputs, now_us) -> TickOutput``.

The service's asyncio loop, the one-process simulator and log replay all call this one
function; the loop only feeds it the frames that arrived since the last tick (already checked
and decoded by ``drivers.can.codec.Receiver``) and sends what it returns. It does no I/O and reads
no clock: ``now_us`` comes in, and only differences of timestamps are ever used, so a log
shifted in time replays to the same bits.

``DaemonState`` is owned by the caller and updated in place (a deliberate exception to the
frozen-state style of the pure layers: it is touched 100 times a second and holds a dozen
timers); ``tick`` is deterministic: the same state and inputs give the same output.

Pipeline per tick:
  1. ingest the frames in arrival order: joystick (buttons on rising edges), encoders and gyro
     into the estimator, accelerometer (tilt), measured wheel speeds, chair status, rejections;
  2. judge every fault condition of ``daemon.core.faults.TABLE``; latch the latching ones (they
     clear only once their cause is gone *and* the stick has been seen neutral afterwards);
  3. limits of the active profile, reduced on low battery and tilt (``safety.scale_limits``);
  4. the command: a controlled stop (``safety.controlled_stop_step``) while any latching fault,
     start-up, a shutdown or a centred stick calls for one, or the brake (``safety.brake_step``:
     Enable = 0 at once) while a fault of the BRAKE kind is latched (``_stop_step``), else the
     controller's target (``controller.controller_step``) through the gate (``safety.gate``);
     Enable = 0 (brake and hold) once a stop has reached zero;
  5. the independent envelope check (``safety.monitor_step``) on the command actually sent;
  6. the 10 Hz ``AssistStatus``/``AssistState`` values when due.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

from daemon.core import estimator as est
from daemon.core.command import STOP, Command
from daemon.core.controller import (
    ControllerConfig,
    ControllerParams,
    ControllerState,
    controller_step,
    with_reliance,
    without_heading_hold,
)
from daemon.core.faults import BRAKING, LATCHING, Fault, bits
from daemon.core.frames import (
    BUTTON_ASSIST_TOGGLE,
    BUTTON_PROFILE_STEP,
    Decoded,
    Rejected,
    RejectReason,
)
from daemon.core.safety import (
    EnvelopeLimit,
    GateResult,
    GateState,
    Limits,
    MonitorState,
    Violation,
    brake_monitor,
    brake_step,
    controlled_stop_step,
    gate,
    monitor_step,
    scale_limits,
)
from daemon.core.sections import Monitor, Profiles, Timing
from daemon.core.units import GRAVITY_MPS2, wrap_angle_rad
from daemon.core.vehicle import Vehicle, wheel_speeds_radps

# A rejection counts towards FRAMES_REJECTED (degrading) for this long after it happened.
REJECT_WINDOW_US = 1_000_000
# The accelerometer is low-passed before tilt is judged, so a bump is not a slope; the chair's
# own acceleration (braking, bends) is subtracted through the same filter (_own_specific_force).
TILT_FILTER_TAU_S = 0.5
# Faults under which the speed is scaled by monitor.tilt_reduce_scale: a tilt, or no way to
# judge one (ACCEL_STALE: no reading; ACCEL_STUCK: a reading that no longer follows the chair;
# ACCEL_IMPLAUSIBLE: a reading that cannot be gravity).
_TILT_REDUCED = frozenset(
    {Fault.TILT, Fault.ACCEL_STALE, Fault.ACCEL_STUCK, Fault.ACCEL_IMPLAUSIBLE}
)
# The inputs whose rejection runs are told apart from silence (the two E2E-burst faults).
_BURST_MESSAGES = ("Joystick", "WheelEncoders")
# Latching faults are judged on the stick being neutral, but a stick seen neutral only for a
# single frame by chance in a noisy hand is still neutral: the rule is the user's intent to stop.


class Mode(enum.IntEnum):
    """``AssistStatus.Mode``."""

    WAITING_NEUTRAL = 0
    ASSIST = 1
    USER_ONLY = 2
    STOPPING = 3
    FAULT = 4


@dataclass(frozen=True, slots=True)
class Settings:
    """Everything ``tick`` needs from the configuration, validated before it gets here."""

    vehicle: Vehicle
    controller_params: ControllerParams
    controller_config: ControllerConfig
    limits: Limits
    timing: Timing
    monitor: Monitor
    profiles: Profiles
    estimator: est.EstimatorParams
    assist_at_start: bool = True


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
            "FaultBits": self.fault_bits,
        }

    def assist_state(self) -> dict[str, float]:
        e = self.estimate
        return {
            "Speed": _clamp(e.speed_mps, -32.767, 32.767),
            "Heading": wrap_angle_rad(e.yaw_rad),
            "YawRate": _clamp(e.yaw_rate_radps, -32.767, 32.767),
        }


@dataclass(slots=True)
class _Joystick:
    forward: float
    side: float
    buttons: int
    t_us: int


@dataclass(slots=True)
class DaemonState:
    """Mutable state carried between ticks (see the module docstring)."""

    settings: Settings
    estimator: est.EstimatorState
    controller: ControllerState = field(default_factory=lambda: ControllerState(None, STOP))
    gate: GateState = field(default_factory=GateState)
    monitor: MonitorState = field(default_factory=MonitorState)
    n: float = 1.0
    profile: int = 0
    assist_on: bool = True
    last_tick_us: int | None = None
    joystick: _Joystick | None = None
    buttons_prev: int = 0
    chair_t_us: int | None = None
    chair_safe_state: bool = False
    battery_percent: float = 100.0
    measured_left_radps: float = 0.0
    measured_right_radps: float = 0.0
    measured_t_us: int | None = None
    expected_left_radps: float = 0.0
    expected_right_radps: float = 0.0
    last_enable: bool = False
    mismatch_since_us: int | None = None
    # YAW_RATE_MISMATCH: its motor model (the expected wheel speeds, torque limit included), the
    # same through the estimator's velocity filter (to compare with the encoders' filtered
    # speeds), and since when the yaw rates disagree.
    yaw_model_radps: tuple[float, float] = (0.0, 0.0)
    yaw_model_filtered_radps: tuple[float, float] = (0.0, 0.0)
    yaw_model_t_us: int | None = None
    yaw_mismatch_since_us: int | None = None
    accel_filtered: tuple[float, float, float] | None = None
    accel_t_us: int | None = None
    # ACCEL_STUCK: the last raw reading and the time of the first frame that carried it.
    accel_last_xyz: tuple[float, float, float] | None = None
    accel_same_since_us: int | None = None
    # ACCEL_IMPLAUSIBLE: the last frame with an axis at full scale, and since when the filtered,
    # compensated specific force has been off g.
    accel_saturated_t_us: int | None = None
    accel_off_g_since_us: int | None = None
    # The chair's own specific force through the tilt filter: the slew-limited speed and its
    # low-pass (its derivative is (v - LP(v)) / tau), the low-passed v * omega; and the compensated
    # filtered accelerometer of the last tick at which it was fresh (judged while stale or stuck).
    motion_speed_mps: float = 0.0
    motion_speed_filtered_mps: float | None = None
    motion_lateral_filtered_mps2: float = 0.0
    motion_t_us: int | None = None
    # False after a tick at which tilt could not be judged: the next judged tick restarts the
    # motion filter in step with the accelerometer's (_restart_motion_filter).
    motion_in_step: bool = False
    accel_compensated: tuple[float, float, float] | None = None
    gyro_last_xyz: tuple[float, float, float] | None = None
    gyro_same_since_us: int | None = None
    gyro_saturated_t_us: int | None = None
    disagree_since_us: int | None = None
    last_reject_us: dict[str, int] = field(default_factory=dict)
    # First rejection of the stick and the encoders since their data was last fresh
    # (_rejections_made_stale).
    reject_run_us: dict[str, int] = field(default_factory=dict)
    last_any_reject_us: int | None = None
    joystick_mismatch_us: int | None = None
    encoder_jump_us: int | None = None
    latched: dict[Fault, int | None] = field(default_factory=dict)
    degraded: frozenset[Fault] = frozenset()
    started_us: int | None = None
    next_status_us: int | None = None
    stopping: bool = False
    envelope_clips: int = 0
    limit_violations: int = 0
    ticks: int = 0
    _limits_key: tuple[int, bool, bool] | None = None
    _limits: Limits | None = None


def initial_state(settings: Settings) -> DaemonState:
    """A daemon at power-up: start-up latched (no motion before the stick is seen neutral)."""
    profiles = settings.profiles
    state = DaemonState(
        settings=settings,
        estimator=est.initial_state(settings.estimator),
        n=settings.controller_params.n,
        profile=min(profiles.active, len(profiles.levels) - 1),
        assist_on=settings.assist_at_start,
    )
    state.latched[Fault.STARTUP_NOT_NEUTRAL] = None
    return state


def _clamp(x: float, lo: float, hi: float) -> float:
    return min(max(x, lo), hi) if math.isfinite(x) else 0.0


def _age_us(now_us: int, t_us: int | None) -> int | None:
    return None if t_us is None else now_us - t_us


# --------------------------------------------------------------------------- 1. ingest


def _ingest(state: DaemonState, ev: Decoded | Rejected) -> None:
    if isinstance(ev, Rejected):
        _ingest_rejection(state, ev)
        return
    name, v, t = ev.name, ev.values, ev.t_us
    s = state.settings
    if name == "Joystick":
        # int() raises on NaN/inf (found by tests/integration/test_fuzz.py): a button value that is
        # not a
        # finite number is no press, so it can neither crash the tick nor toggle anything.
        raw_buttons = v["Buttons"]
        buttons = int(raw_buttons) if math.isfinite(raw_buttons) else 0
        state.joystick = _Joystick(v["Forward"], v["Side"], buttons, t)
    elif name == "WheelEncoders":
        up = est.on_encoders(
            state.estimator, v["LeftAngle"], v["RightAngle"], t, s.vehicle, s.estimator
        )
        state.estimator = up.state
        if up.status is est.SampleStatus.IMPLAUSIBLE_JUMP:
            state.encoder_jump_us = t
    elif name == "ImuGyro":
        _ingest_gyro(state, (v["GyroX"], v["GyroY"], v["GyroZ"]), t)
    elif name == "ImuAccel":
        _ingest_accel(state, (v["AccelX"], v["AccelY"], v["AccelZ"]), t)
    elif name == "WheelSpeeds":
        state.measured_left_radps = v["LeftSpeed"]
        state.measured_right_radps = v["RightSpeed"]
        state.measured_t_us = t
    elif name == "ChairStatus":
        state.chair_t_us = t
        state.chair_safe_state = bool(v["SafeState"])
        state.battery_percent = v["BatteryPercent"]


def _ingest_rejection(state: DaemonState, ev: Rejected) -> None:
    # Frames that are simply not for us (foreign IDs on a shared bus, our own echoes) are
    # counted by the receiver but are not a fault: only damaged frames of our messages are.
    if ev.reason in (RejectReason.UNKNOWN_ID, RejectReason.NOT_ACCEPTED):
        return
    state.last_any_reject_us = ev.t_us
    if ev.name is not None:
        state.last_reject_us[ev.name] = ev.t_us
        if ev.name in _BURST_MESSAGES:
            state.reject_run_us.setdefault(ev.name, ev.t_us)
    if ev.reason is RejectReason.CHANNEL_MISMATCH:
        state.joystick_mismatch_us = ev.t_us


def _at_full_scale(xyz: tuple[float, float, float], limit: float) -> bool:
    """Any axis at or beyond ``limit`` (the gyro's and the accelerometer's saturation checks;
    explicit comparisons: these run for every IMU frame)."""
    x, y, z = xyz
    return abs(x) >= limit or abs(y) >= limit or abs(z) >= limit


def _ingest_gyro(state: DaemonState, xyz: tuple[float, float, float], t_us: int) -> None:
    m = state.settings.monitor
    if _at_full_scale(xyz, m.imu_saturation_radps):
        state.gyro_saturated_t_us = t_us
    if xyz != state.gyro_last_xyz:
        state.gyro_last_xyz = xyz
        state.gyro_same_since_us = t_us
    use = not _imu_degraded(state.degraded)
    up = est.on_gyro(state.estimator, xyz[2], t_us, state.settings.estimator, use_gyro=use)
    state.estimator = up.state


def _ingest_accel(state: DaemonState, xyz: tuple[float, float, float], t_us: int) -> None:
    if xyz != state.accel_last_xyz:
        state.accel_last_xyz = xyz
        state.accel_same_since_us = t_us
    if _at_full_scale(xyz, state.settings.monitor.accel_saturation_mps2):
        # A clipped reading is known wrong: it is no sample of the specific force, so it stays
        # out of the tilt filter (which would carry it for seconds after the sensor recovered,
        # tilted 55 degrees if every axis clipped). The frame still counts as heard from:
        # ACCEL_IMPLAUSIBLE, not ACCEL_STALE, names this.
        state.accel_saturated_t_us = t_us
        state.accel_t_us = t_us
        return
    prev = state.accel_filtered
    gap_us = None if state.accel_t_us is None else t_us - state.accel_t_us
    if prev is None or gap_us is None or _accel_gap_too_long(state, gap_us):
        # The first reading, or the first after a silence past the IMU's timeout: the filter's
        # memory is then a specific force from before the gap, no estimate of the present one
        # (blended in, it would carry a braking or a bend the chair has long finished), so it
        # starts again from this reading, as at power-up.
        state.accel_filtered = xyz
    elif gap_us <= 0:
        state.accel_filtered = prev
    else:
        dt_s = gap_us / 1e6
        k = dt_s / (TILT_FILTER_TAU_S + dt_s)
        state.accel_filtered = (
            prev[0] + k * (xyz[0] - prev[0]),
            prev[1] + k * (xyz[1] - prev[1]),
            prev[2] + k * (xyz[2] - prev[2]),
        )
    state.accel_t_us = t_us


def _accel_gap_too_long(state: DaemonState, gap_us: int) -> bool:
    """A silence between two accelerometer frames after which the input was stale."""
    return gap_us > state.settings.timing.imu_timeout_ms * 1e3


def _imu_degraded(degraded: frozenset[Fault]) -> bool:
    return bool(
        degraded & {Fault.IMU_STALE, Fault.IMU_STUCK, Fault.IMU_SATURATED, Fault.IMU_DISAGREE}
    )


# ---------------------------------------------------------------------- 2. fault conditions


def tilt_deg(accel: tuple[float, float, float] | None) -> float:
    """Angle between the measured gravity vector and the chair's vertical axis, in degrees."""
    if accel is None:
        return 0.0
    ax, ay, az = accel
    return math.degrees(math.atan2(math.hypot(ax, ay), az))


def _stale(now_us: int, t_us: int | None, timeout_ms: float) -> bool:
    # Stale both ways (tests/integration/test_fuzz.py): data stamped further ahead of ``now_us``
    # than the
    # timeout means the clock went backwards, and taking it as fresh would hide a dropout for
    # as long as the clock jumped (an hour back: an hour of driving on the last stick value).
    return t_us is not None and abs(now_us - t_us) > timeout_ms * 1000.0


def _never_heard(state: DaemonState, now_us: int, t_us: int | None, timeout_ms: float) -> bool:
    """No frame of an input since start-up for longer than its timeout: as stale as a silence.

    For the gyro and the accelerometer, whose staleness only degrades: without it one that never
    spoke would leave its judgement undone with no bit to say so. The other inputs hold the
    start-up latch until they are in (``_conditions``).
    """
    return (
        t_us is None
        and state.started_us is not None
        and now_us - state.started_us > timeout_ms * 1000.0
    )


def _recent(now_us: int, t_us: int | None, window_us: float) -> bool:
    return t_us is not None and now_us - t_us <= window_us


def _rejections_made_stale(
    state: DaemonState, name: str, now_us: int, last_valid_us: int | None, timeout_ms: float
) -> bool:
    """Rejected frames, not silence, made ``name`` stale: an E2E burst.

    True when a run of rejections began while the data was still fresh and is still going on.
    Judging by a recent rejection alone (the matrix in tests/integration/test_fault_matrix.py
    caught it)
    called every silence an E2E burst once it ended: after a bus-off, an interface down or a
    responder restart the first frame back is a wrong sequence, which is the silence showing,
    not corruption.
    """
    start = state.reject_run_us.get(name)
    if start is None or last_valid_us is None:
        return False
    timeout_us = timeout_ms * 1e3
    began_while_fresh = start - last_valid_us <= timeout_us
    return began_while_fresh and _recent(now_us, state.last_reject_us.get(name), timeout_us)


def _conditions(state: DaemonState, now_us: int, e: est.Estimate, bus_ok: bool) -> set[Fault]:
    """Every fault whose cause is present at ``now_us``."""
    s = state.settings
    tm, mon = s.timing, s.monitor
    active: set[Fault] = set()
    joy_t = state.joystick.t_us if state.joystick is not None else None
    enc_t = None if e.encoder_age_us is None else now_us - e.encoder_age_us
    gyro_t = None if e.gyro_age_us is None else now_us - e.gyro_age_us

    # A rejection run ends only once the data is fresh again, not at the first frame decoded:
    # an encoder frame after a long gap only re-references the estimator and leaves it stale.
    if not _stale(now_us, joy_t, tm.joystick_timeout_ms):
        state.reject_run_us.pop("Joystick", None)
    if not _stale(now_us, enc_t, tm.encoder_timeout_ms):
        state.reject_run_us.pop("WheelEncoders", None)
    mismatch = _recent(now_us, state.joystick_mismatch_us, tm.joystick_timeout_ms * 1e3)
    if mismatch:
        active.add(Fault.JOYSTICK_MISMATCH)
    # A stick gone stale because its channels disagree is JOYSTICK_MISMATCH alone (the matrix
    # showed a second, E2E-burst bit for the same cause: the rejections are the mismatch).
    if _stale(now_us, joy_t, tm.joystick_timeout_ms) and not mismatch:
        burst = _rejections_made_stale(state, "Joystick", now_us, joy_t, tm.joystick_timeout_ms)
        active.add(Fault.JOYSTICK_E2E_BURST if burst else Fault.JOYSTICK_STALE)
    if _stale(now_us, enc_t, tm.encoder_timeout_ms):
        burst = _rejections_made_stale(state, "WheelEncoders", now_us, enc_t, tm.encoder_timeout_ms)
        active.add(Fault.ENCODER_E2E_BURST if burst else Fault.ENCODER_STALE)
    if state.encoder_jump_us is not None and state.encoder_jump_us >= (state.last_tick_us or 0):
        active.add(Fault.ENCODER_IMPLAUSIBLE)
    if _stale(now_us, state.chair_t_us, tm.chair_status_timeout_ms):
        active.add(Fault.CHAIR_STATUS_STALE)
    safe_state = state.chair_safe_state and not _stale(
        now_us, state.chair_t_us, tm.chair_status_timeout_ms
    )
    if safe_state and Fault.STARTUP_NOT_NEUTRAL not in state.latched:
        active.add(Fault.CHAIR_SAFE_STATE)
    if not bus_ok:
        active.add(Fault.BUS_LOSS)
    if _motor_mismatch(state, now_us, e):
        active.add(Fault.MOTOR_MISMATCH)
    if _yaw_rate_mismatch(state, now_us, e):
        active.add(Fault.YAW_RATE_MISMATCH)
    accel_stale = _never_heard(state, now_us, state.accel_t_us, tm.imu_timeout_ms) or _stale(
        now_us, state.accel_t_us, tm.imu_timeout_ms
    )
    if accel_stale:
        active.add(Fault.ACCEL_STALE)
    # Full scale on any axis, from the frame on and for the IMU's timeout after the last one
    # (as the gyro's IMU_SATURATED): a clipped reading repeats because it is clipped, so it is
    # this and not ACCEL_STUCK as well.
    accel_saturated = (
        not accel_stale
        and state.accel_saturated_t_us is not None
        and not _stale(now_us, state.accel_saturated_t_us, tm.imu_timeout_ms)
    )
    # Stuck: frames keep coming, all three axes bit-identical. A silent accelerometer is
    # ACCEL_STALE only. Judged parked as well as moving: it is the sensor's noise, not motion,
    # that changes a reading (the simulated one's, 20 LSB of the DBC's 0.001 m/s^2, never
    # repeated all three axes in 60,000 parked frames), and a chair parked on a slope is where
    # the tilt must be right before it sets off (docs/faults.md: measurements, premise).
    accel_stuck = (
        not accel_stale
        and not accel_saturated
        and state.accel_same_since_us is not None
        and now_us - state.accel_same_since_us > mon.accel_stuck_ms * 1e3
    )
    if accel_stuck:
        active.add(Fault.ACCEL_STUCK)
    # Judged only with both halves of the compensation at hand: a fresh accelerometer and a
    # measured speed (the encoders' first frame after a gap only re-references them).
    usable = not (accel_stale or accel_stuck) and _speed_measured(state, e)
    tilt, implausible = _tilt_compensated_deg(
        state, now_us, e, usable=usable, saturated=accel_saturated
    )
    if implausible:
        active.add(Fault.ACCEL_IMPLAUSIBLE)
    if tilt > mon.tilt_stop_deg:
        active.add(Fault.TILT_SEVERE)
    elif tilt > mon.tilt_reduce_deg:
        active.add(Fault.TILT)
    if state.chair_t_us is not None and state.battery_percent <= mon.low_battery_percent:
        active.add(Fault.LOW_BATTERY)
    if _recent(now_us, state.last_any_reject_us, REJECT_WINDOW_US):
        active.add(Fault.FRAMES_REJECTED)

    # IMU: degrading only. A gyro never heard from is as stale as one gone silent, as for the
    # accelerometer; the chair's first gyro frame comes with its first 10 ms burst.
    gyro_stale = _never_heard(state, now_us, gyro_t, tm.imu_timeout_ms) or _stale(
        now_us, gyro_t, tm.imu_timeout_ms
    )
    if gyro_stale:
        active.add(Fault.IMU_STALE)
    if _recent(now_us, state.gyro_saturated_t_us, tm.imu_timeout_ms * 1e3):
        active.add(Fault.IMU_SATURATED)
    moving = abs(e.left_wheel_radps) + abs(e.right_wheel_radps) > 0.5
    # Stuck means frames keep coming with one reading; a gyro that sends nothing is IMU_STALE
    # only (the matrix saw both bits for an IMU dropout, which misreports the cause).
    if (
        moving
        and not gyro_stale
        and state.gyro_same_since_us is not None
        and now_us - state.gyro_same_since_us > mon.imu_stuck_ms * 1e3
    ):
        active.add(Fault.IMU_STUCK)
    gap = e.gyro_odometry_disagreement_radps
    # Stale encoders leave the odometry's last yaw rate standing while the chair moves on: the
    # gap then says nothing about the gyro (the matrix saw IMU_DISAGREE beside ENCODER_STALE
    # for an encoder dropout, which misreports the cause).
    if _stale(now_us, enc_t, tm.encoder_timeout_ms):
        gap = None
    if gap is not None and abs(gap) > mon.imu_disagree_radps:
        if state.disagree_since_us is None:
            state.disagree_since_us = now_us
        if now_us - state.disagree_since_us >= mon.imu_disagree_ms * 1e3:
            active.add(Fault.IMU_DISAGREE)
    else:
        state.disagree_since_us = None

    # Start-up: nothing moves until joystick, encoders and chair status are all in and the
    # motor controller has armed (it boots in SafeState and arms on Enable = 0 and zero speed,
    # which is what the daemon sends while it waits).
    missing = joy_t is None or enc_t is None or state.chair_t_us is None
    if Fault.STARTUP_NOT_NEUTRAL in state.latched and (missing or safe_state):
        active.add(Fault.STARTUP_NOT_NEUTRAL)
    return active


def _motor_mismatch(state: DaemonState, now_us: int, e: est.Estimate) -> bool:
    """A wheel not following its command (beyond the tolerance, for longer than allowed).

    The expectation is the commanded speed through the motor's first-order model; it is only
    judged while the chair is commanded to drive and the motor controller is not braking on its
    own (SafeState), so a brake-and-hold is never mistaken for a motor fault.
    """
    mon = state.settings.monitor
    timeout_ms = state.settings.timing.encoder_timeout_ms
    # Stale WheelSpeeds say nothing about the wheels now: judged on them, every bus-off and
    # every responder reboot while driving also raised MOTOR_MISMATCH (the matrix caught it),
    # as the frozen speeds stay far from a command ramping down. While they are stale the
    # encoders' wheel speeds (the same wheels, measured apart) stand in, so losing WheelSpeeds
    # alone does not switch this monitor off; with both stale ENCODER_STALE holds the stop.
    if state.measured_t_us is not None and not _stale(now_us, state.measured_t_us, timeout_ms):
        left, right = state.measured_left_radps, state.measured_right_radps
    elif e.encoder_age_us is not None and abs(e.encoder_age_us) <= timeout_ms * 1e3:
        left, right = e.left_wheel_radps, e.right_wheel_radps
    else:
        state.mismatch_since_us = None
        return False
    if not state.last_enable or state.chair_safe_state:
        state.mismatch_since_us = None
        return False
    tol = mon.motor_mismatch_radps
    off = (
        abs(left - state.expected_left_radps) > tol or abs(right - state.expected_right_radps) > tol
    )
    if not off:
        state.mismatch_since_us = None
        return False
    if state.mismatch_since_us is None:
        state.mismatch_since_us = now_us
    return now_us - state.mismatch_since_us >= mon.motor_mismatch_ms * 1e3


def _yaw_rate_mismatch(state: DaemonState, now_us: int, e: est.Estimate) -> bool:
    """The chair yawing otherwise than commanded: one wheel not following (stalled, running away).

    The yaw rate of the measured wheel speeds against the yaw rate of the expected ones, both
    from rim speeds, psi' = (v_r - v_l) / l (Eq:Kinematicofvehicle). Only the difference of the
    two wheels enters, so nothing common to both wheels (a lag, a speed cap, both wheels braking)
    counts, and the window can be ten times shorter than MOTOR_MISMATCH's: a wheel stalled at
    the brake rate pivots the chair at 1.5 m/s^2 / l = 3 rad/s^2 of yaw acceleration, so every
    10 ms of detection is 0.03 rad/s of peak yaw rate (docs/faults.md).

    Expected: the last command sent through the motor model (``_yaw_motor_model``: the first
    order lag of MOTOR_MISMATCH's model plus the motors' torque limit, which the envelope's
    combined limits can ask for when braking into a bend). Measured: WheelSpeeds while fresh,
    else the encoders' filtered wheel speeds against the expectation through the same velocity
    filter (their 55 ms lag alone would read as a gap in every change of curvature). The gyro
    is deliberately not a source: a gyro fault (bias step, saturation) must not brake the
    chair, and a gyro that agrees with odometry adds nothing the wheels do not show
    (docs/faults.md).

    Judged while Enable = 1 and the motor controller is not braking on its own (SafeState),
    as MOTOR_MISMATCH. Once latched, the cause holds until both wheels stand still: the latch
    cannot clear, and the chair cannot be driven off, while the brake is still at work.
    """
    s = state.settings
    mon, veh = s.monitor, s.vehicle
    timeout_ms = s.timing.encoder_timeout_ms
    encoders_fresh = e.encoder_age_us is not None and abs(e.encoder_age_us) <= timeout_ms * 1e3
    ws_fresh = state.measured_t_us is not None and not _stale(
        now_us, state.measured_t_us, timeout_ms
    )
    if ws_fresh:
        measured = (state.measured_left_radps, state.measured_right_radps)
    elif encoders_fresh:
        measured = (e.left_wheel_radps, e.right_wheel_radps)
    else:
        measured = None
    model, model_filtered = _yaw_motor_model(state, now_us, measured)

    if Fault.YAW_RATE_MISMATCH in state.latched:
        still = s.estimator.standstill_wheel_radps
        at_rest = encoders_fresh and max(abs(e.left_wheel_radps), abs(e.right_wheel_radps)) <= still
        if not at_rest:
            return True
    if measured is None or not state.last_enable or state.chair_safe_state:
        state.yaw_mismatch_since_us = None
        return False
    exp_left, exp_right = model if ws_fresh else model_filtered
    gap_radps = (
        (measured[1] - exp_right) * veh.right_radius_m
        - (measured[0] - exp_left) * veh.left_radius_m
    ) / veh.track_m
    if abs(gap_radps) <= mon.yaw_mismatch_radps:  # a NaN gap is not within: a gap (fail safe)
        state.yaw_mismatch_since_us = None
        return False
    if state.yaw_mismatch_since_us is None:
        state.yaw_mismatch_since_us = now_us
    return now_us - state.yaw_mismatch_since_us >= mon.yaw_mismatch_ms * 1e3


def _yaw_motor_model(
    state: DaemonState, now_us: int, measured: tuple[float, float] | None
) -> tuple[tuple[float, float], tuple[float, float]]:
    """YAW_RATE_MISMATCH's expected wheel speeds at ``now_us``, raw and velocity-filtered.

    Each wheel follows the last command sent (``state.gate.command``, what the previous tick
    put on the bus) as a first-order lag (``vehicle.motor_time_constant_s``) whose rate is
    clamped to ``monitor.motor_max_wheel_accel_radps2``: without the clamp, braking at
    1.5 m/s^2 into a bend at 3 rad/s^2 (both within the envelope) asks the inner wheel for
    17 rad/s^2, the WHILL delivers 15, and the lag read as 0.22 rad/s of uncommanded yaw
    (spiral route, v_m 3.5). While Enable = 0 the motor controller brakes on its own profile,
    which is not modelled: the model then takes the measured speeds, so it starts from where
    the wheels are when driving resumes.
    """
    s = state.settings
    veh, mon = s.vehicle, s.monitor
    prev_t = state.yaw_model_t_us
    state.yaw_model_t_us = now_us
    if prev_t is None or not state.last_enable:
        start = measured if measured is not None else (0.0, 0.0)
        if not all(math.isfinite(w) for w in start):
            start = (0.0, 0.0)
        state.yaw_model_radps = state.yaw_model_filtered_radps = start
        return start, start
    dt_s = min(max(now_us - prev_t, 0) / 1e6, 1.0)
    k_lag = 1.0 - math.exp(-dt_s / veh.motor_time_constant_s)
    step_max = mon.motor_max_wheel_accel_radps2 * dt_s
    k_vel = dt_s / (s.estimator.velocity_filter_tau_s + dt_s)
    ref_left, ref_right = wheel_speeds_radps(state.gate.command, veh)
    left, right = state.yaw_model_radps
    left += _clamp(k_lag * (ref_left - left), -step_max, step_max)
    right += _clamp(k_lag * (ref_right - right), -step_max, step_max)
    f_left, f_right = state.yaw_model_filtered_radps
    f_left += k_vel * (left - f_left)
    f_right += k_vel * (right - f_right)
    state.yaw_model_radps = (left, right)
    state.yaw_model_filtered_radps = (f_left, f_right)
    return state.yaw_model_radps, state.yaw_model_filtered_radps


def _own_specific_force(state: DaemonState, now_us: int, e: est.Estimate) -> tuple[float, float]:
    """The chair's own specific force (forward, lateral) in m/s^2, through the tilt filter.

    What the accelerometer (at the axle midpoint, x forward, y left: config/whill.dbc) reads on
    level ground from the chair's motion alone: dv/dt along x and the centripetal v * omega
    along y (+y for a left turn going forward). Both pass the tilt filter's first-order
    low-pass (TILT_FILTER_TAU_S, same step form as ``_ingest_accel``) so that they come off the
    filtered accelerometer with the same smoothing. dv/dt is never differenced: through that
    low-pass, LP(dv/dt) = (v - LP(v)) / tau exactly (the filter of the speed's increments), so
    the encoders' noise is not amplified. omega is the estimate's (the trusted gyro's, else
    odometry's); v is the estimate's, slew-limited to what the drive can do
    (``monitor.motor_max_wheel_accel_radps2`` at the rim), so that a jump of the estimate (the
    frame after an encoder re-reference read 1.86 m/s at 1.14, matrix ``encoder-jump``) is not
    taken for a 70 m/s^2 kick.

    After a gap the filter is restarted rather than slewed (``_restart_motion_filter``).

    Each component is then clamped to what the envelope lets the chair do (the larger linear
    acceleration limit, the lateral-acceleration limit): an estimate gone wrong (a wheel
    spinning on ice) can hide at most that much of a real slope, never more.
    """
    s = state.settings
    lim = s.limits
    v_est = e.speed_mps if math.isfinite(e.speed_mps) else 0.0
    omega = e.yaw_rate_radps if math.isfinite(e.yaw_rate_radps) else 0.0
    prev_t = state.motion_t_us
    v_prev, vf = state.motion_speed_mps, state.motion_speed_filtered_mps
    if vf is None or prev_t is None:
        v_mps = vf = v_est
        lateral_f = v_mps * omega
    else:
        dt_s = min(max(now_us - prev_t, 0) / 1e6, 1.0)
        rim_accel = s.monitor.motor_max_wheel_accel_radps2 * s.vehicle.wheel_radius_m
        v_mps = v_prev + _clamp(v_est - v_prev, -rim_accel * dt_s, rim_accel * dt_s)
        k = dt_s / (TILT_FILTER_TAU_S + dt_s)
        vf += k * (v_mps - vf)
        lateral_f = state.motion_lateral_filtered_mps2
        lateral_f += k * (v_mps * omega - lateral_f)
    state.motion_t_us = now_us
    state.motion_speed_mps = v_mps
    state.motion_speed_filtered_mps = vf
    state.motion_lateral_filtered_mps2 = lateral_f
    forward_max, lateral_max = _own_force_bounds_mps2(lim)
    return (
        _clamp((v_mps - vf) / TILT_FILTER_TAU_S, -forward_max, forward_max),
        _clamp(lateral_f, -lateral_max, lateral_max),
    )


def _own_force_bounds_mps2(lim: Limits) -> tuple[float, float]:
    """The most of the chair's own specific force (forward, lateral) the envelope allows."""
    return max(lim.max_linear_accel_mps2, lim.max_linear_decel_mps2), lim.max_lateral_accel_mps2


def _restart_motion_filter(state: DaemonState, now_us: int, e: est.Estimate) -> None:
    """Start the chair's own specific force afresh, in step with the filtered accelerometer,
    at the first tick tilt can be judged after one at which it could not (a gap in either
    input, a stuck accelerometer, power-up).

    Across a gap neither filter saw what the chair did. Slewing the speed held over the gap
    to the fresh one would invent an acceleration the accelerometer never felt (a chair that
    stopped during a bus-off would read as braking hard, at rest), and starting with none
    would take a brake still acting as the bus returns for a slope. So the restart assumes the
    slope is the one last judged: the forward specific force the accelerometer's filter holds
    beyond that slope's is taken for the chair's own (within what the envelope allows), the
    lateral is v * omega, measured. A slope reached during the gap then shows as a step at the
    restart through the same filter: a cross-slope at once, a change of pitch within the
    filter's response, as one begun at the restart. With no tilt judged yet (power-up) the
    chair is taken to have no acceleration of its own.
    """
    forward_max, _ = _own_force_bounds_mps2(state.settings.limits)
    v_mps = e.speed_mps if math.isfinite(e.speed_mps) else 0.0
    omega = e.yaw_rate_radps if math.isfinite(e.yaw_rate_radps) else 0.0
    a, last = state.accel_filtered, state.accel_compensated
    own_forward = 0.0 if a is None or last is None else a[0] - last[0]
    own_forward = _clamp(own_forward, -forward_max, forward_max)
    state.motion_t_us = now_us
    state.motion_speed_mps = v_mps
    # (v - LP(v)) / tau is the filtered dv/dt (_own_specific_force): this one at the start.
    state.motion_speed_filtered_mps = v_mps - own_forward * TILT_FILTER_TAU_S
    state.motion_lateral_filtered_mps2 = v_mps * omega


def _speed_measured(state: DaemonState, e: est.Estimate) -> bool:
    """The estimate's speed is from fresh encoders, not held over a gap."""
    timeout_us = state.settings.timing.encoder_timeout_ms * 1e3
    return e.encoder_age_us is not None and abs(e.encoder_age_us) <= timeout_us


def _tilt_compensated_deg(
    state: DaemonState, now_us: int, e: est.Estimate, *, usable: bool, saturated: bool
) -> tuple[float, bool]:
    """Tilt of the filtered accelerometer with the chair's own specific force removed, and
    whether that reading is implausible (ACCEL_IMPLAUSIBLE).

    A fast bend while braking (1 m/s^2 lateral, 1.5 m/s^2 braking) is 10.4 degrees off vertical
    in the raw specific force, beyond monitor.tilt_reduce_deg: judged uncompensated it halved the
    speed in hard driving on level ground (docs/evaluation.md). Gravity, which is what a slope
    changes, is left untouched. While the accelerometer is stale (ACCEL_STALE), stuck
    (ACCEL_STUCK) or implausible, or the speed is held over an encoder gap (the compensation
    then unknown), the value of its last judged tick is judged: such a reading says nothing
    new (and a stuck one, compensated by the chair's motion since, would drift into a tilt that
    is not there), but a tilt it showed must not clear for want of data (a latched TILT_SEVERE
    stays latched); the next judged tick restarts the compensation (``_restart_motion_filter``).

    Implausible: an axis at full scale (``saturated``, judged at ingest), or the compensated
    vector's magnitude off g by more than ``monitor.accel_magnitude_tolerance_mps2`` for
    ``monitor.accel_implausible_ms``. A slope only turns gravity, so on any slope |a| = g
    (measured off by at most 0.012 m/s^2 in simulated driving, docs/faults.md); the
    compensation can be wrong by at most its clamp (``_own_specific_force``), which the
    tolerance exceeds, so no reading of gravity is ever taken for a sensor fault. Until the
    window has run the reading is judged as it is: a deviation that does not last is a bump,
    and one that comes with a tilt still stops the chair (fail-safe); only a reading that has
    not been gravity for the whole window, or a clipped one, goes unjudged.
    """
    mon = state.settings.monitor
    if usable and not state.motion_in_step:
        _restart_motion_filter(state, now_us, e)
    state.motion_in_step = usable
    forward, lateral = _own_specific_force(state, now_us, e)
    a = state.accel_filtered
    off_g = False
    if usable and not saturated and a is not None:
        compensated = (a[0] - forward, a[1] - lateral, a[2])
        magnitude = math.hypot(*compensated)
        # A NaN magnitude is not within the tolerance: off g (fail safe).
        if abs(magnitude - GRAVITY_MPS2) <= mon.accel_magnitude_tolerance_mps2:
            state.accel_off_g_since_us = None
        else:
            if state.accel_off_g_since_us is None:
                state.accel_off_g_since_us = now_us
            # Both ways, as _stale: a clock gone back must not hold the window open.
            off_g = abs(now_us - state.accel_off_g_since_us) >= mon.accel_implausible_ms * 1e3
        if not off_g:
            state.accel_compensated = compensated
    else:
        state.accel_off_g_since_us = None
    return tilt_deg(state.accel_compensated), saturated or off_g


def _stop_step(state: DaemonState, dt_s: float, limits: Limits) -> GateResult:
    """The stop while a fault is latched or a shutdown runs (step 4 of the pipeline).

    The brake (``safety.brake_step``: zero at once, Enable = 0) while any fault of the BRAKE
    kind is latched, else the controlled stop (choice 5). The brake leaves the gate at rest, and
    the envelope checker's history with it (``safety.brake_monitor``): Enable = 0 is the motor
    controller's own brake, not a command the envelope shapes.
    """
    if BRAKING.isdisjoint(state.latched):
        return controlled_stop_step(state.gate, dt_s, limits, state.settings.vehicle)
    state.monitor = brake_monitor(state.monitor, limits)
    return brake_step(state.gate)


def _neutral(state: DaemonState, now_us: int) -> bool:
    j = state.joystick
    if j is None or _stale(now_us, j.t_us, state.settings.timing.joystick_timeout_ms):
        return False
    return math.hypot(j.forward, j.side) <= state.settings.controller_config.stick_deadband


def _update_latches(
    state: DaemonState, now_us: int, active: set[Fault]
) -> tuple[list[Fault], list[Fault]]:
    """Latch the latching faults; clear those whose cause went away before a neutral stick."""
    raised: list[Fault] = []
    cleared: list[Fault] = []
    # In bit order, as the degrading ones: the order of a tick's raises (its LogEvents) must
    # not depend on which other, unrelated bits happen to be in the set.
    for f in sorted(active & LATCHING):
        if f not in state.latched:
            raised.append(f)
        state.latched[f] = None
    neutral = _neutral(state, now_us)
    for f in list(state.latched):
        if f in active:
            continue
        if state.latched[f] is None:
            state.latched[f] = now_us
        if neutral:
            del state.latched[f]
            cleared.append(f)
    degraded = frozenset(active - LATCHING)
    raised.extend(sorted(degraded - state.degraded))
    cleared.extend(sorted(state.degraded - degraded))
    state.degraded = degraded
    return raised, cleared


# ------------------------------------------------------------------------ 3. limits, buttons


def _effective_limits(state: DaemonState) -> Limits:
    s = state.settings
    low = Fault.LOW_BATTERY in state.degraded
    tilted = not _TILT_REDUCED.isdisjoint(state.degraded)
    key = (state.profile, low, tilted)
    if state._limits is not None and state._limits_key == key:
        return state._limits
    levels = s.profiles.levels
    profile = levels[state.profile]
    if low:
        forced = levels[min(s.profiles.low_battery, len(levels) - 1)]
        if forced.speed_scale < profile.speed_scale:
            profile = forced
    speed = profile.speed_scale * (s.monitor.tilt_reduce_scale if tilted else 1.0)
    limits = scale_limits(s.limits, speed=speed, yaw=profile.yaw_scale, accel=profile.accel_scale)
    state._limits_key, state._limits = key, limits
    return limits


def _buttons(state: DaemonState) -> None:
    j = state.joystick
    if j is None:
        return
    rising = j.buttons & ~state.buttons_prev
    state.buttons_prev = j.buttons
    if rising & BUTTON_ASSIST_TOGGLE:
        state.assist_on = not state.assist_on
    if rising & BUTTON_PROFILE_STEP:
        state.profile = (state.profile + 1) % len(state.settings.profiles.levels)


def _apply_reload(state: DaemonState, reload: Reload) -> None:
    if reload.n is not None and math.isfinite(reload.n) and 1.0 <= reload.n <= 25.5:
        state.n = reload.n
    levels = len(state.settings.profiles.levels)
    if reload.profile is not None and 0 <= reload.profile < levels:
        state.profile = reload.profile


# ------------------------------------------------------------------------------ the tick


def tick(state: DaemonState, inputs: TickInputs, now_us: int) -> TickOutput:
    """One control tick at ``now_us`` (integer microseconds). Never raises on bad data."""
    s = state.settings
    for ev in inputs.events:
        _ingest(state, ev)
    if inputs.reload is not None:
        _apply_reload(state, inputs.reload)
    if state.started_us is None:
        state.started_us = now_us
    period_s = 1.0 / s.timing.tick_hz
    dt_s = period_s if state.last_tick_us is None else (now_us - state.last_tick_us) / 1e6

    use_gyro = not _imu_degraded(state.degraded)
    e = est.estimate(state.estimator, now_us, use_gyro=use_gyro)
    active = _conditions(state, now_us, e, inputs.bus_ok)
    raised, cleared = _update_latches(state, now_us, active)
    limits = _effective_limits(state)

    latched = bool(state.latched)
    if not latched:
        _buttons(state)
    else:
        # Buttons pressed during a fault must not act when it clears.
        state.buttons_prev = state.joystick.buttons if state.joystick is not None else 0

    result: GateResult
    neutral_stop = False
    if latched or inputs.shutdown:
        result = _stop_step(state, dt_s, limits)
        state.controller = ControllerState(None, state.controller.last_valid)
    else:
        j = state.joystick
        assert j is not None  # start-up stays latched until a joystick frame arrived
        # Both built once and reused (validated as dataclasses.replace validates them).
        params = with_reliance(s.controller_params, state.n) if state.assist_on else None
        cfg = s.controller_config
        if not use_gyro and cfg.heading_hold:
            cfg = without_heading_hold(cfg)
        out = controller_step(
            j.forward,
            j.side,
            e.speed_mps,
            e.yaw_rad,
            state.controller,
            params if params is not None else s.controller_params,
            cfg,
            assist=params is not None and state.n > 1.0,
        )
        state.controller = out.state
        if out.fault:
            state.latched[Fault.NON_FINITE] = now_us
            raised.append(Fault.NON_FINITE)
            result = controlled_stop_step(state.gate, dt_s, limits, s.vehicle)
        elif out.neutral:
            neutral_stop = True
            result = controlled_stop_step(state.gate, dt_s, limits, s.vehicle)
        else:
            result = gate(out.command, state.gate, dt_s, limits, s.vehicle)
            if result.fault.value != "none" and Fault.NON_FINITE not in state.latched:
                state.latched[Fault.NON_FINITE] = now_us
                raised.append(Fault.NON_FINITE)
    state.gate = result.state
    enable = not result.stopped
    if result.clips:
        state.envelope_clips += 1

    found, state.monitor = monitor_step(state.monitor, result.command, dt_s, limits, s.vehicle)
    if found:
        state.limit_violations += 1

    # The motor's first-order model, for the motor-mismatch check of the next ticks.
    k = 1.0 - math.exp(-max(dt_s, 0.0) / s.vehicle.motor_time_constant_s)
    state.expected_left_radps += k * (result.left_radps - state.expected_left_radps)
    state.expected_right_radps += k * (result.right_radps - state.expected_right_radps)
    state.last_enable = enable

    status_due = False
    period_status_us = round(1e6 / s.timing.status_hz)
    if state.next_status_us is not None and state.next_status_us - now_us > period_status_us:
        # Never further ahead than one period unless the clock went back: left as it was, the
        # heartbeat paused until the clock caught up (an hour back: an hour without
        # AssistStatus; tests/core/test_status_heartbeat.py). Re-based: due at this tick.
        state.next_status_us = None
    if state.next_status_us is None or now_us >= state.next_status_us:
        status_due = True
        base = now_us if state.next_status_us is None else state.next_status_us
        state.next_status_us = max(base + period_status_us, now_us + period_status_us // 2)

    state.stopping = bool(state.latched) or inputs.shutdown or neutral_stop
    mode = _mode(state, result, inputs.shutdown)
    state.last_tick_us = now_us
    state.ticks += 1
    return TickOutput(
        left_radps=result.left_radps,
        right_radps=result.right_radps,
        enable=enable,
        command=result.command,
        mode=mode,
        fault_bits=bits(set(state.latched) | state.degraded),
        raised=tuple(raised),
        cleared=tuple(cleared),
        clips=result.clips,
        violations=tuple(found),
        status_due=status_due,
        stopping=state.stopping,
        shutdown_done=inputs.shutdown and result.stopped,
        estimate=e,
        profile=state.profile,
        n=state.n if state.assist_on else 1.0,
    )


def _mode(state: DaemonState, result: GateResult, shutdown: bool) -> Mode:
    latched = set(state.latched)
    if latched == {Fault.STARTUP_NOT_NEUTRAL}:
        return Mode.WAITING_NEUTRAL if result.stopped else Mode.STOPPING
    if latched or shutdown:
        return Mode.FAULT if result.stopped and latched else Mode.STOPPING
    return Mode.ASSIST if state.assist_on and state.n > 1.0 else Mode.USER_ONLY
