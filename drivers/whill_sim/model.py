"""The simulated WHILL Model C's plant: motor controller, drive train and IMU; pure, deterministic.

``WhillModel`` takes physical commands (``on_command``, ``on_invalid_command``) and gives the
readings the chair's frames carry (``sensors``, ``status``) and the ground truth (``truth``),
with time passed in as integer microseconds and no I/O; the CAN framing is the node's
(``drivers.whill_sim.node``). It guarantees:

- Physics on a fixed internal substep (``substep_us``), so results do not depend on how often
  the caller steps: each wheel a first-order lag with a torque limit, the paper's unicycle
  (Eq:Kinematicofvehicle) on the wheels' rim speeds, an inclined ground that makes the chair
  veer, and an IMU with bias, noise, clipping and injectable faults; noise only from the
  ``rng`` given (seed 0 by default), so a seed reproduces a run.
- The motor controller's own safety: no valid command for ``command_timeout_s`` brakes to a
  stop and holds in SafeState; it re-arms only after an ``Enable = 0`` zero command, an
  unbroken run of zero commands and a standstill; ``Enable = 0`` always brakes both wheels
  together, never freewheels; the model starts in SafeState, as after power-up.
- Nothing raises on non-finite input: a non-finite command counts as invalid, non-finite
  fault-hook arguments are ignored.

The full specification (equations, ground and IMU model, re-arming) is docs/simulated-chair.md.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from daemon.core.params import param, spec_of
from daemon.core.units import GRAVITY_MPS2, wrap_angle_rad

_TWO_PI = 2.0 * math.pi
_KMH_TO_MPS = 1.0 / 3.6


@dataclass(frozen=True, slots=True)
class WhillParams:
    """The simulated chair's physical and firmware parameters (WHILL Model C figures)."""

    wheel_radius_m: float = param(
        0.133, unit="m", lo=0.05, hi=0.5, doc="nominal drive-wheel radius R (the paper's R_v)"
    )
    track_m: float = param(0.5, unit="m", lo=0.2, hi=1.5, doc="distance l between drive wheels")
    left_radius_scale: float = param(
        1.0,
        lo=0.8,
        hi=1.2,
        doc="left wheel's true rolling radius over the nominal (tyre wear, pressure)",
    )
    right_radius_scale: float = param(
        1.0,
        lo=0.8,
        hi=1.2,
        doc="right wheel's true rolling radius over the nominal (tyre wear, pressure)",
    )
    motor_tau_s: float = param(
        0.1, unit="s", lo=0.005, hi=2.0, doc="first-order time constant of each wheel's speed loop"
    )
    max_wheel_accel_radps2: float = param(
        15.0,
        unit="rad/s^2",
        lo=0.1,
        hi=200.0,
        doc="torque limit as a wheel angular acceleration (15 rad/s^2 = 2.0 m/s^2 at the rim)",
    )
    max_wheel_speed_radps: float = param(
        18.0,
        unit="rad/s",
        lo=0.1,
        hi=32.0,
        doc=(
            "commanded wheel speeds beyond this are scaled down together; 18 rad/s = 2.39 m/s "
            "at the rim, above the 6 km/h top speed so the daemon's envelope binds first"
        ),
    )
    brake_decel_mps2: float = param(
        1.5,
        unit="m/s^2",
        lo=0.2,
        hi=5.0,
        doc="rim deceleration of the controller's own brake (Enable = 0 and SafeState)",
    )
    command_timeout_s: float = param(
        0.1,
        unit="s",
        lo=0.02,
        hi=1.0,
        doc="silence without a valid WheelCommand after which the controller brakes on its own",
    )
    rearm_zero_commands: int = param(
        3,
        lo=2,
        hi=100,
        doc="valid zero-speed commands (the first with Enable = 0) needed to leave SafeState",
    )
    zero_command_tol_radps: float = param(
        0.0005,
        unit="rad/s",
        lo=0.0,
        hi=0.1,
        doc="a commanded wheel speed at most this is zero (half the bus resolution)",
    )
    standstill_speed_radps: float = param(
        0.01,
        unit="rad/s",
        lo=0.0,
        hi=0.5,
        doc="both wheels at most this fast: the chair stands still",
    )
    substep_us: int = param(
        1000, unit="us", lo=100, hi=10000, doc="fixed physics substep (determinism)"
    )
    encoder_noise_std_rad: float = param(
        0.0005,
        unit="rad",
        lo=0.0,
        hi=0.1,
        doc="std of the reported wheel angle while the wheel turns (a held encoder is steady)",
    )
    wheel_speed_noise_std_radps: float = param(
        0.01,
        unit="rad/s",
        lo=0.0,
        hi=1.0,
        doc="std of the reported wheel speed while the wheel turns (a held wheel reads 0)",
    )
    gyro_noise_std_radps: float = param(
        0.002, unit="rad/s", lo=0.0, hi=0.5, doc="white noise std on each gyro axis"
    )
    accel_noise_std_mps2: float = param(
        0.02, unit="m/s^2", lo=0.0, hi=2.0, doc="white noise std on each accelerometer axis"
    )
    gyro_bias_z_radps: float = param(
        0.003, unit="rad/s", lo=-0.1, hi=0.1, doc="constant bias of the yaw-rate gyro (z axis)"
    )
    gyro_range_radps: float = param(
        32.0,
        unit="rad/s",
        lo=0.5,
        hi=32.767,
        doc="gyro full scale; readings clip here (inside the bus's +-32.767 rad/s)",
    )
    accel_range_mps2: float = param(
        32.0,
        unit="m/s^2",
        lo=10.0,
        hi=32.767,
        doc="accelerometer full scale; readings clip here (inside the bus's +-32.767 m/s^2)",
    )
    left_slip_fraction: float = param(
        0.0, lo=0.0, hi=0.5, doc="share of the left rim speed lost to longitudinal slip"
    )
    right_slip_fraction: float = param(
        0.0, lo=0.0, hi=0.5, doc="share of the right rim speed lost to longitudinal slip"
    )
    ground_slope_rad: float = param(
        0.0, unit="rad", lo=0.0, hi=0.35, doc="inclination of the ground plane (0 = level)"
    )
    ground_downhill_azimuth_rad: float = param(
        -0.5 * math.pi,
        unit="rad",
        lo=-_TWO_PI,
        hi=_TWO_PI,
        doc="world direction of the fall line; -pi/2 is a cross-slope falling to the right of +x",
    )
    slope_veer_gain_per_m: float = param(
        0.5,
        unit="1/m",
        lo=-5.0,
        hi=5.0,
        doc="veer curvature per unit sin(slope) of cross-slope (positive: front turns downhill)",
    )
    battery_initial_percent: float = param(
        100.0, unit="%", lo=0.0, hi=100.0, doc="state of charge at start"
    )
    battery_drain_percent_per_km: float = param(
        5.5, unit="%/km", lo=0.0, hi=100.0, doc="charge used per km driven (18 km range)"
    )
    battery_idle_drain_percent_per_h: float = param(
        1.0, unit="%/h", lo=0.0, hi=100.0, doc="charge used per hour switched on"
    )
    battery_low_percent: float = param(
        5.0,
        unit="%",
        lo=0.0,
        hi=100.0,
        doc="below this the controller reports LOW_BATTERY and limits wheel speed",
    )
    low_battery_speed_scale: float = param(
        0.5, lo=0.05, hi=1.0, doc="wheel-speed limit factor while the battery is low"
    )
    speed_mode: int = param(
        2, lo=0, hi=5, doc="SpeedMode reported in ChairStatus (WHILL speed profiles 0-5)"
    )


class ErrorCode(enum.IntEnum):
    """ChairStatus.ErrorCode values. SafeState reasons take precedence over warnings."""

    NONE = 0
    COMMAND_TIMEOUT = 1
    NOT_ARMED_AFTER_BOOT = 2
    BATTERY_EMPTY = 3
    LOW_BATTERY = 4


class Wheel(enum.Enum):
    LEFT = "left"
    RIGHT = "right"


class MotorFault(enum.Enum):
    """How a faulty wheel stops following its command (fault injection)."""

    NONE = "none"
    STALL = "stall"
    """The wheel brakes to zero and stays locked whatever is commanded."""
    FROZEN = "frozen"
    """The wheel keeps the speed it had when the fault struck, brake commands included."""


class ImuFault(enum.Enum):
    NONE = "none"
    STUCK = "stuck"
    """Gyro and accelerometer repeat their last reading bit for bit."""
    ACCEL_STUCK = "accel-stuck"
    """The accelerometer alone repeats its last reading bit for bit; the gyro reads on."""
    SATURATED = "saturated"
    """Every axis reads its full scale, with the sign of the true value."""


@dataclass(frozen=True, slots=True)
class SensorReadings:
    """What WheelEncoders, WheelSpeeds, ImuGyro and ImuAccel will carry (before encoding)."""

    t_us: int
    left_angle_rad: float
    right_angle_rad: float
    left_speed_radps: float
    right_speed_radps: float
    gyro_x_radps: float
    gyro_y_radps: float
    gyro_z_radps: float
    accel_x_mps2: float
    accel_y_mps2: float
    accel_z_mps2: float


@dataclass(frozen=True, slots=True)
class ChairStatusValues:
    """What ChairStatus will carry (before encoding)."""

    battery_percent: int
    power_on: bool
    speed_mode: int
    error_code: int
    safe_state: bool


@dataclass(frozen=True, slots=True)
class ChairTruth:
    """Ground truth for tests and the simulator's summary (never sent on the bus).

    ``psi_rad`` is continuous (not wrapped); wheel angles are the true unwrapped rotations.
    ``standstill_since_us`` is when the current standstill began, None while moving.
    """

    t_us: int
    x_m: float
    y_m: float
    psi_rad: float
    v_mps: float
    omega_radps: float
    accel_long_mps2: float
    left_wheel_radps: float
    right_wheel_radps: float
    left_wheel_angle_rad: float
    right_wheel_angle_rad: float
    distance_m: float
    safe_state: bool
    safe_reason: ErrorCode
    enabled: bool
    power_on: bool
    battery_percent: float
    standstill_since_us: int | None
    valid_commands: int
    invalid_commands: int
    ignored_commands: int
    timeouts: int
    reboots: int


def check_params(params: WhillParams) -> list[str]:
    """Problems with ``params`` against their declared ranges (empty when valid)."""
    problems: list[str] = []
    for field in dataclasses.fields(params):
        spec = spec_of(field)
        value = getattr(params, field.name)
        if spec is None or isinstance(value, bool) or not isinstance(value, int | float):
            continue
        if not math.isfinite(value):
            problems.append(f"{field.name}: {value!r} is not finite")
        elif (spec.lo is not None and value < spec.lo) or (spec.hi is not None and value > spec.hi):
            problems.append(f"{field.name}: {value!r} outside [{spec.lo}, {spec.hi}]")
    return problems


def _declared_int_range(name: str) -> tuple[int, int]:
    """The [lo, hi] a ``WhillParams`` integer field is declared with (``param``)."""
    field = next(f for f in dataclasses.fields(WhillParams) if f.name == name)
    spec = spec_of(field)
    if spec is None or spec.lo is None or spec.hi is None:
        raise TypeError(f"WhillParams.{name} declares no range")
    return int(spec.lo), int(spec.hi)


_SPEED_MODE_LO, _SPEED_MODE_HI = _declared_int_range("speed_mode")


def _rotation_sensor_from_body(roll_rad: float, pitch_rad: float) -> NDArray[np.float64]:
    """Sensor axes in body coordinates: pitch (nose up positive) then roll (left side up)."""
    cp, sp = math.cos(-pitch_rad), math.sin(-pitch_rad)
    cr, sr = math.cos(roll_rad), math.sin(roll_rad)
    r_y = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    r_x = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    rotation: NDArray[np.float64] = r_y @ r_x
    return rotation


def _sign(value: float) -> float:
    return -1.0 if value < 0.0 else 1.0


class WhillModel:
    """The simulated motor controller and chair. Time only ever comes in as ``t_us``.

    Every method first advances the physics to its ``t_us`` on the fixed substep grid
    ``t0_us + k * substep_us``; a timestamp earlier than the model's time is taken as now.
    Nothing here raises on non-finite input: a non-finite command counts as invalid and
    non-finite fault-hook arguments are ignored.
    """

    def __init__(
        self,
        params: WhillParams | None = None,
        *,
        rng: np.random.Generator | None = None,
        t0_us: int = 0,
        x_m: float = 0.0,
        y_m: float = 0.0,
        psi_rad: float = 0.0,
    ) -> None:
        self._p = params if params is not None else WhillParams()
        problems = check_params(self._p)
        if problems:
            raise ValueError("invalid WhillParams: " + "; ".join(problems))
        p = self._p
        self._rng = rng if rng is not None else np.random.default_rng(0)
        self._dt_us = p.substep_us
        self._dt_s = p.substep_us * 1e-6
        self._timeout_us = round(p.command_timeout_s * 1e6)
        self._brake_radps2 = p.brake_decel_mps2 / p.wheel_radius_m
        self._r_left_m = p.wheel_radius_m * p.left_radius_scale
        self._r_right_m = p.wheel_radius_m * p.right_radius_scale
        self._motor_decay = math.exp(-self._dt_s / p.motor_tau_s)

        self._t_us = t0_us
        self._x_m = x_m
        self._y_m = y_m
        self._psi_rad = psi_rad
        self._wl_radps = 0.0
        self._wr_radps = 0.0
        self._angle_l_rad = 0.0
        self._angle_r_rad = 0.0
        self._v_mps = 0.0
        self._omega_radps = 0.0
        self._accel_long_mps2 = 0.0
        self._distance_m = 0.0
        self._standstill_since_us: int | None = t0_us

        self._battery_percent = p.battery_initial_percent
        self._power_on = self._battery_percent > 0.0
        self._speed_mode = p.speed_mode

        self._ref_l_radps = 0.0
        self._ref_r_radps = 0.0
        self._enable = False
        self._last_cmd_us: int | None = None
        self._safe = True
        self._safe_reason = (
            ErrorCode.NOT_ARMED_AFTER_BOOT if self._power_on else ErrorCode.BATTERY_EMPTY
        )
        self._rearm_seen_disable = False
        self._rearm_zero_count = 0

        self._valid_commands = 0
        self._invalid_commands = 0
        self._ignored_commands = 0
        self._timeouts = 0
        self._reboots = 0

        self._motor_fault = {Wheel.LEFT: MotorFault.NONE, Wheel.RIGHT: MotorFault.NONE}
        self._imu_fault = ImuFault.NONE
        self._tilt = _rotation_sensor_from_body(0.0, 0.0)
        self._tilted = False
        # The reported angle is the true rotation minus this zero: moved by a reboot (the
        # counter restarts) and by an injected encoder jump.
        self._encoder_zero_rad = {Wheel.LEFT: 0.0, Wheel.RIGHT: 0.0}
        self._gyro_bias_step_radps = 0.0
        self._yaw_push_radps = 0.0
        self._yaw_push_until_us = t0_us
        self._last_imu: tuple[float, float, float, float, float, float] = (0.0,) * 6
        # A noiseless first reading, so an IMU stuck before any read repeats a real value.
        self._imu_reading(np.zeros(6))

    @property
    def params(self) -> WhillParams:
        return self._p

    @property
    def t_us(self) -> int:
        """The model's time: the last substep grid point reached."""
        return self._t_us

    # ----------------------------------------------------------------- inputs

    def on_command(self, left_radps: float, right_radps: float, enable: bool, t_us: int) -> None:
        """A valid WheelCommand arrived at ``t_us`` (wheel rad/s; Enable 1 drive, 0 brake)."""
        self.step(t_us)
        if not (math.isfinite(left_radps) and math.isfinite(right_radps)):
            self.on_invalid_command(t_us)
            return
        t_eff_us = max(t_us, self._t_us)
        previous_us = self._last_cmd_us
        gap_ok = previous_us is not None and t_eff_us - previous_us < self._timeout_us
        self._last_cmd_us = t_eff_us
        self._valid_commands += 1
        if not self._safe and not gap_ok:
            self._enter_safe(ErrorCode.COMMAND_TIMEOUT)
            self._timeouts += 1
        if not self._power_on:
            self._ignored_commands += 1
            return
        if self._safe:
            self._rearm(left_radps, right_radps, enable, gap_ok)
            return
        self._enable = bool(enable)
        self._ref_l_radps = left_radps
        self._ref_r_radps = right_radps

    def on_invalid_command(self, t_us: int) -> None:
        """A WheelCommand was rejected by the framing layer: counted, and nothing else."""
        self.step(t_us)
        self._invalid_commands += 1

    def _rearm(self, left_radps: float, right_radps: float, enable: bool, gap_ok: bool) -> None:
        tol = self._p.zero_command_tol_radps
        zero = abs(left_radps) <= tol and abs(right_radps) <= tol
        if not gap_ok or not zero:
            self._rearm_seen_disable = False
            self._rearm_zero_count = 0
        if not zero:
            self._ignored_commands += 1
            return
        if not enable:
            self._rearm_seen_disable = True
        if self._rearm_seen_disable:
            self._rearm_zero_count += 1
        if self._rearm_zero_count >= self._p.rearm_zero_commands and self._at_standstill():
            self._safe = False
            self._safe_reason = ErrorCode.NONE
            self._rearm_seen_disable = False
            self._rearm_zero_count = 0
            self._enable = bool(enable)
            self._ref_l_radps = 0.0
            self._ref_r_radps = 0.0

    def _enter_safe(self, reason: ErrorCode) -> None:
        self._safe = True
        self._safe_reason = reason
        self._enable = False
        self._ref_l_radps = 0.0
        self._ref_r_radps = 0.0
        self._rearm_seen_disable = False
        self._rearm_zero_count = 0

    # ---------------------------------------------------------------- physics

    def step(self, t_us: int) -> None:
        """Advance the physics over every substep grid point up to ``t_us``."""
        while self._t_us + self._dt_us <= t_us:
            self._substep()

    def _at_standstill(self) -> bool:
        limit = self._p.standstill_speed_radps
        return abs(self._wl_radps) <= limit and abs(self._wr_radps) <= limit

    def _substep(self) -> None:
        p = self._p
        t_us = self._t_us
        dt_s = self._dt_s
        if self._power_on and self._battery_percent <= 0.0:
            self._power_on = False
            self._enter_safe(ErrorCode.BATTERY_EMPTY)

        wl0, wr0 = self._wl_radps, self._wr_radps
        wl1, wr1 = self._healthy_wheel_speeds(wl0, wr0)
        wl1 = self._faulty_wheel_speed(Wheel.LEFT, wl0, wl1)
        wr1 = self._faulty_wheel_speed(Wheel.RIGHT, wr0, wr1)

        wl_mean = 0.5 * (wl0 + wl1)
        wr_mean = 0.5 * (wr0 + wr1)
        v_mps, omega_radps = self._body_speeds(wl_mean, wr_mean, self._psi_rad)
        dpsi = omega_radps * dt_s
        half = 0.5 * dpsi
        chord = math.sin(half) / half if abs(half) > 1e-9 else 1.0 - half * half / 6.0
        ds_m = v_mps * dt_s * chord
        self._x_m += ds_m * math.cos(self._psi_rad + half)
        self._y_m += ds_m * math.sin(self._psi_rad + half)
        self._psi_rad += dpsi
        self._angle_l_rad += wl_mean * dt_s
        self._angle_r_rad += wr_mean * dt_s
        self._distance_m += abs(v_mps) * dt_s

        v_end_mps, omega_end_radps = self._body_speeds(wl1, wr1, self._psi_rad)
        self._accel_long_mps2 = (v_end_mps - self._v_mps) / dt_s
        self._v_mps = v_end_mps
        self._omega_radps = omega_end_radps
        self._wl_radps, self._wr_radps = wl1, wr1

        if self._power_on:
            self._battery_percent = max(
                0.0,
                self._battery_percent
                - p.battery_drain_percent_per_km * abs(v_mps) * dt_s * 1e-3
                - p.battery_idle_drain_percent_per_h * dt_s / 3600.0,
            )
        self._t_us = t_us + self._dt_us
        # Checked at the grid point just reached, so the state at time T already reflects
        # silence of a full timeout ending at T (as on_command does for a late arrival).
        if (
            not self._safe
            and self._last_cmd_us is not None
            and self._t_us - self._last_cmd_us >= self._timeout_us
        ):
            self._enter_safe(ErrorCode.COMMAND_TIMEOUT)
            self._timeouts += 1
        if self._at_standstill():
            if self._standstill_since_us is None:
                self._standstill_since_us = self._t_us
        else:
            self._standstill_since_us = None

    def _healthy_wheel_speeds(self, wl: float, wr: float) -> tuple[float, float]:
        """Both wheels' next speeds as the controller drives them (faults applied after)."""
        p = self._p
        dt_s = self._dt_s
        if self._safe or not self._enable or not self._power_on:
            return self._brake_together(wl, wr)
        cap = p.max_wheel_speed_radps
        if self._battery_percent < p.battery_low_percent:
            cap *= p.low_battery_speed_scale
        ref_l, ref_r = self._ref_l_radps, self._ref_r_radps
        largest = max(abs(ref_l), abs(ref_r))
        if largest > cap:
            ref_l *= cap / largest
            ref_r *= cap / largest
        step_max = p.max_wheel_accel_radps2 * dt_s
        out: list[float] = []
        for w, ref in ((wl, ref_l), (wr, ref_r)):
            target = ref + (w - ref) * self._motor_decay
            out.append(w + min(step_max, max(-step_max, target - w)))
        return out[0], out[1]

    def _brake_together(self, wl: float, wr: float) -> tuple[float, float]:
        """Scale both speeds toward zero so the faster wheel decelerates at the brake rate."""
        healthy = [
            abs(w)
            for w, side in ((wl, Wheel.LEFT), (wr, Wheel.RIGHT))
            if self._motor_fault[side] is MotorFault.NONE
        ]
        largest = max(healthy, default=0.0)
        if largest <= 0.0:
            return 0.0, 0.0
        factor = max(0.0, 1.0 - self._brake_radps2 * self._dt_s / largest)
        return wl * factor, wr * factor

    def _faulty_wheel_speed(self, side: Wheel, w_now: float, w_healthy: float) -> float:
        fault = self._motor_fault[side]
        if fault is MotorFault.FROZEN:
            return w_now
        if fault is MotorFault.STALL:
            drop = self._brake_radps2 * self._dt_s
            return 0.0 if abs(w_now) <= drop else w_now - math.copysign(drop, w_now)
        return w_healthy

    def _body_speeds(self, wl: float, wr: float, psi_rad: float) -> tuple[float, float]:
        """(u_v, u_omega) over the ground from wheel speeds (Eq:Kinematicofvehicle) + veer."""
        p = self._p
        v_l = wl * self._r_left_m * (1.0 - p.left_slip_fraction)
        v_r = wr * self._r_right_m * (1.0 - p.right_slip_fraction)
        v_mps = 0.5 * (v_r + v_l)
        omega_radps = (v_r - v_l) / p.track_m
        if p.ground_slope_rad > 0.0:
            lateral = math.sin(p.ground_downhill_azimuth_rad - psi_rad)
            omega_radps += (
                p.slope_veer_gain_per_m * math.sin(p.ground_slope_rad) * lateral * abs(v_mps)
            )
        if self._t_us < self._yaw_push_until_us:
            omega_radps += self._yaw_push_radps
        return v_mps, omega_radps

    # -------------------------------------------------------------- read-outs

    def sensors(self, t_us: int) -> SensorReadings:
        """Encoder, wheel-speed and IMU readings at ``t_us``, with noise and faults applied."""
        self.step(t_us)
        p = self._p
        noise = self._rng.standard_normal(10)
        turning_l = abs(self._wl_radps) > p.standstill_speed_radps
        turning_r = abs(self._wr_radps) > p.standstill_speed_radps
        angle_l = self._angle_l_rad - self._encoder_zero_rad[Wheel.LEFT]
        angle_r = self._angle_r_rad - self._encoder_zero_rad[Wheel.RIGHT]
        speed_l = self._wl_radps
        speed_r = self._wr_radps
        if turning_l:
            angle_l += p.encoder_noise_std_rad * float(noise[0])
            speed_l += p.wheel_speed_noise_std_radps * float(noise[2])
        if turning_r:
            angle_r += p.encoder_noise_std_rad * float(noise[1])
            speed_r += p.wheel_speed_noise_std_radps * float(noise[3])
        imu = self._imu_reading(noise[4:])
        return SensorReadings(
            t_us=self._t_us,
            left_angle_rad=wrap_angle_rad(angle_l),
            right_angle_rad=wrap_angle_rad(angle_r),
            left_speed_radps=speed_l,
            right_speed_radps=speed_r,
            gyro_x_radps=imu[0],
            gyro_y_radps=imu[1],
            gyro_z_radps=imu[2],
            accel_x_mps2=imu[3],
            accel_y_mps2=imu[4],
            accel_z_mps2=imu[5],
        )

    def _imu_reading(
        self, noise: NDArray[np.float64]
    ) -> tuple[float, float, float, float, float, float]:
        p = self._p
        if self._imu_fault is ImuFault.STUCK:
            return self._last_imu
        slope = p.ground_slope_rad
        fall = p.ground_downhill_azimuth_rad - self._psi_rad
        g_plane = GRAVITY_MPS2 * math.sin(slope)
        gyro = np.array([0.0, 0.0, self._omega_radps])
        accel = np.array(
            [
                self._accel_long_mps2 - g_plane * math.cos(fall),
                self._v_mps * self._omega_radps - g_plane * math.sin(fall),
                GRAVITY_MPS2 * math.cos(slope),
            ]
        )
        if self._tilted:
            gyro = self._tilt.T @ gyro
            accel = self._tilt.T @ accel
        gyro[2] += p.gyro_bias_z_radps + self._gyro_bias_step_radps
        gyro += p.gyro_noise_std_radps * noise[0:3]
        accel += p.accel_noise_std_mps2 * noise[3:6]
        g_full, a_full = p.gyro_range_radps, p.accel_range_mps2
        if self._imu_fault is ImuFault.SATURATED:
            values = [_sign(float(x)) * g_full for x in gyro] + [
                _sign(float(x)) * a_full for x in accel
            ]
        else:
            values = [min(g_full, max(-g_full, float(x))) for x in gyro] + [
                min(a_full, max(-a_full, float(x))) for x in accel
            ]
        if self._imu_fault is ImuFault.ACCEL_STUCK:
            last = self._last_imu
            reading = (values[0], values[1], values[2], last[3], last[4], last[5])
        else:
            reading = (values[0], values[1], values[2], values[3], values[4], values[5])
        self._last_imu = reading
        return reading

    def status(self) -> ChairStatusValues:
        """ChairStatus values at the model's current time."""
        if self._safe:
            code = self._safe_reason
        elif self._battery_percent < self._p.battery_low_percent:
            code = ErrorCode.LOW_BATTERY
        else:
            code = ErrorCode.NONE
        return ChairStatusValues(
            battery_percent=max(0, min(100, math.floor(self._battery_percent))),
            power_on=self._power_on,
            speed_mode=self._speed_mode,
            error_code=int(code),
            safe_state=self._safe,
        )

    def truth(self) -> ChairTruth:
        return ChairTruth(
            t_us=self._t_us,
            x_m=self._x_m,
            y_m=self._y_m,
            psi_rad=self._psi_rad,
            v_mps=self._v_mps,
            omega_radps=self._omega_radps,
            accel_long_mps2=self._accel_long_mps2,
            left_wheel_radps=self._wl_radps,
            right_wheel_radps=self._wr_radps,
            left_wheel_angle_rad=self._angle_l_rad,
            right_wheel_angle_rad=self._angle_r_rad,
            distance_m=self._distance_m,
            safe_state=self._safe,
            safe_reason=self._safe_reason,
            enabled=self._enable,
            power_on=self._power_on,
            battery_percent=self._battery_percent,
            standstill_since_us=self._standstill_since_us,
            valid_commands=self._valid_commands,
            invalid_commands=self._invalid_commands,
            ignored_commands=self._ignored_commands,
            timeouts=self._timeouts,
            reboots=self._reboots,
        )

    # ------------------------------------------------------------ fault hooks

    def set_motor_fault(self, side: Wheel, fault: MotorFault, t_us: int) -> None:
        """From ``t_us`` the wheel on ``side`` stops following its command (NONE heals it)."""
        self.step(t_us)
        self._motor_fault[side] = fault

    def set_battery_percent(self, percent: float, t_us: int) -> None:
        """Force the state of charge (low-battery and empty-battery scenarios).

        At 0 % the controller powers off (brake and hold, SafeState, commands ignored); a
        charge above 0 % afterwards powers it up again, which is a reboot.
        """
        self.step(t_us)
        if not math.isfinite(percent):
            return
        was_off = not self._power_on
        self._battery_percent = min(100.0, max(0.0, percent))
        if self._battery_percent <= 0.0 and self._power_on:
            self._power_on = False
            self._enter_safe(ErrorCode.BATTERY_EMPTY)
        elif was_off and self._battery_percent > 0.0:
            self._power_on = True
            self.reboot(t_us)

    def set_tilt(self, roll_rad: float, pitch_rad: float, t_us: int) -> None:
        """Tilt the IMU's view of the world: roll positive left side up, pitch nose up.

        The accelerometer then sees gravity (and the gyro the yaw rate) in the tilted axes,
        as on a kerb or with a loosened IMU mount; the chair's planar motion is unchanged.
        """
        self.step(t_us)
        if not (math.isfinite(roll_rad) and math.isfinite(pitch_rad)):
            return
        self._tilt = _rotation_sensor_from_body(roll_rad, pitch_rad)
        self._tilted = roll_rad != 0.0 or pitch_rad != 0.0

    def inject_encoder_jump(self, side: Wheel, delta_rad: float, t_us: int) -> None:
        """The reported angle of ``side`` jumps by ``delta_rad`` and keeps the offset."""
        self.step(t_us)
        if math.isfinite(delta_rad):
            self._encoder_zero_rad[side] -= delta_rad

    def set_imu_fault(self, fault: ImuFault, t_us: int) -> None:
        self.step(t_us)
        self._imu_fault = fault

    def inject_gyro_bias_step(self, delta_radps: float, t_us: int) -> None:
        """The gyro's z bias steps by ``delta_radps`` (and stays)."""
        self.step(t_us)
        if math.isfinite(delta_radps):
            self._gyro_bias_step_radps += delta_radps

    def inject_yaw_push(self, delta_rad: float, duration_s: float, t_us: int) -> None:
        """A yaw disturbance (a knock at a kerb, a push): for ``duration_s`` from ``t_us`` the
        chair turns over the ground by an extra ``delta_rad / duration_s`` rad/s that its
        wheels do not make (it skids), so the gyro sees it and odometry does not. A test
        hook for heading hold; non-finite or non-positive durations are ignored."""
        self.step(t_us)
        if math.isfinite(delta_rad) and math.isfinite(duration_s) and duration_s > 0.0:
            self._yaw_push_radps = delta_rad / duration_s
            self._yaw_push_until_us = self._t_us + round(duration_s * 1e6)

    def set_speed_mode(self, speed_mode: int, t_us: int) -> None:
        self.step(t_us)
        self._speed_mode = max(_SPEED_MODE_LO, min(_SPEED_MODE_HI, int(speed_mode)))

    def reboot(self, t_us: int) -> None:
        """The motor controller restarts: brake and hold in SafeState until re-armed.

        The encoder counters restart at zero (injected jumps with them) and no command has
        been seen since boot; the chair's physical state (and the true wheel rotations in
        ``truth``), injected motor/IMU faults and the gyro bias are untouched. Frame counters
        are the framing layer's to reset.
        """
        self.step(t_us)
        self._reboots += 1
        self._enter_safe(
            ErrorCode.NOT_ARMED_AFTER_BOOT if self._power_on else ErrorCode.BATTERY_EMPTY
        )
        self._last_cmd_us = None
        self._encoder_zero_rad = {Wheel.LEFT: self._angle_l_rad, Wheel.RIGHT: self._angle_r_rad}
