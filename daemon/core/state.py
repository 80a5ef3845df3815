"""What the tick carries between ticks (``DaemonState``) and what it is given (``Settings``).

``DaemonState`` is owned by the caller and updated in place by ``daemon.core.tick.tick`` (a
deliberate exception to the frozen-state style of the pure layers: it is touched 100 times a
second and holds a dozen timers). It is made of named sub-states, one per stage of the tick:
the latest inputs, the rejections, the IMU's memory, the tilt compensation, the monitors'
timers, the drive (controller, gate, envelope checker, mode switches), the faults, the
schedule, and one cache. A few read-only views (``joystick``, ``latched``, ``n``, ...) are what
the service, the tools and the tests read; nothing outside the core writes the state except
``profile``/``assist_on`` (replay re-establishing a mid-drive log) and the status schedule
(``daemon.protocol.framed.DaemonCore.schedule_status``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from daemon.core import estimator as est
from daemon.core.command import STOP
from daemon.core.controller import ControllerConfig, ControllerParams, ControllerState
from daemon.core.faults import Fault
from daemon.core.faults.latch import FaultState
from daemon.core.safety import GateState, Limits, MonitorState
from daemon.core.sections import Monitor, Profiles, Timing
from daemon.core.vehicle import Vehicle

Xyz = tuple[float, float, float]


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


@dataclass(slots=True)
class Joystick:
    """The last Joystick frame: stick position, button bits, its time."""

    forward: float
    side: float
    buttons: int
    t_us: int


@dataclass(slots=True)
class Inputs:
    """The latest reading of each input the estimator does not keep, as ingested."""

    joystick: Joystick | None = None
    chair_t_us: int | None = None
    chair_safe_state: bool = False
    battery_percent: float = 100.0
    measured_left_radps: float = 0.0
    measured_right_radps: float = 0.0
    measured_t_us: int | None = None
    encoder_jump_us: int | None = None


@dataclass(slots=True)
class Rejections:
    """Damaged frames of our messages: the last of each message and of any, the first of the
    current run of each E2E-burst input (since its data was last fresh), the last channel
    mismatch of the stick."""

    last_us: dict[str, int] = field(default_factory=dict)
    run_us: dict[str, int] = field(default_factory=dict)
    last_any_us: int | None = None
    joystick_mismatch_us: int | None = None


@dataclass(slots=True)
class Imu:
    """The IMU as the monitors see it: the accelerometer's tilt filter, and for each sensor
    its last raw reading, since when it repeats, and its last frame at full scale."""

    accel_filtered: Xyz | None = None
    accel_t_us: int | None = None
    accel_last_xyz: Xyz | None = None
    accel_same_since_us: int | None = None
    accel_saturated_t_us: int | None = None
    gyro_last_xyz: Xyz | None = None
    gyro_same_since_us: int | None = None
    gyro_saturated_t_us: int | None = None


@dataclass(slots=True)
class TiltCompensation:
    """The chair's own specific force through the tilt filter: the slew-limited speed and its
    low-pass, the low-passed v * omega; whether the last tick judged tilt (``in_step``), the
    compensated accelerometer of the last judged tick, since when it has been off g."""

    speed_mps: float = 0.0
    speed_filtered_mps: float | None = None
    lateral_filtered_mps2: float = 0.0
    t_us: int | None = None
    in_step: bool = False
    accel_compensated: Xyz | None = None
    off_g_since_us: int | None = None


@dataclass(slots=True)
class Watches:
    """The monitors' own memory: the motor models (MOTOR_MISMATCH's first-order model of the
    command sent, YAW_RATE_MISMATCH's raw and velocity-filtered one), whether the last command
    was enabled, and since when each windowed condition has held."""

    expected_left_radps: float = 0.0
    expected_right_radps: float = 0.0
    last_enable: bool = False
    motor_mismatch_since_us: int | None = None
    yaw_model_radps: tuple[float, float] = (0.0, 0.0)
    yaw_model_filtered_radps: tuple[float, float] = (0.0, 0.0)
    yaw_model_t_us: int | None = None
    yaw_mismatch_since_us: int | None = None
    disagree_since_us: int | None = None


@dataclass(slots=True)
class Drive:
    """The command path: controller, gate and envelope checker states, the user's switches
    (reliance n, profile, assist on), the buttons last seen, and what the path counted."""

    n: float
    profile: int
    assist_on: bool
    controller: ControllerState = field(
        default_factory=lambda: ControllerState(psi_ref_rad=None, last_valid=STOP)
    )
    gate: GateState = field(default_factory=GateState)
    hold_heading_rad: float = 0.0
    """The heading heading hold measures: the gyro's yaw rate integrated tick by tick, wrapped,
    with no pull toward odometry (the estimator's fused heading forgets, over its crossover, a
    turn the wheels did not make: the veer of a cross-slope is one). Only its changes matter."""
    yaw_limited: bool = False
    """The gate's last command was clipped by a limit that bounds the yaw rate (the tick's
    ``YAW_BOUNDING_LIMITS``): heading hold's anti-windup."""
    envelope: MonitorState = field(default_factory=MonitorState)
    buttons_prev: int = 0
    stopping: bool = False
    envelope_clips: int = 0
    limit_violations: int = 0


@dataclass(slots=True)
class Schedule:
    """Time: the first and the last tick, when the next status is due, ticks run."""

    started_us: int | None = None
    last_tick_us: int | None = None
    next_status_us: int | None = None
    ticks: int = 0


@dataclass(slots=True)
class Caches:
    """Values rebuilt only when their key changes: the limits of (profile, low battery,
    tilt-reduced). ``limits`` is the limits of the last tick (None before the first)."""

    limits_key: tuple[int, bool, bool] | None = None
    limits: Limits | None = None


@dataclass(slots=True)
class DaemonState:
    """Mutable state carried between ticks (see the module docstring)."""

    settings: Settings
    estimator: est.EstimatorState
    drive: Drive
    inputs: Inputs = field(default_factory=Inputs)
    rejections: Rejections = field(default_factory=Rejections)
    imu: Imu = field(default_factory=Imu)
    tilt: TiltCompensation = field(default_factory=TiltCompensation)
    watches: Watches = field(default_factory=Watches)
    faults: FaultState = field(default_factory=FaultState)
    schedule: Schedule = field(default_factory=Schedule)
    cache: Caches = field(default_factory=Caches)

    @property
    def joystick(self) -> Joystick | None:
        return self.inputs.joystick

    @property
    def chair_t_us(self) -> int | None:
        return self.inputs.chair_t_us

    @property
    def latched(self) -> dict[Fault, int | None]:
        return self.faults.latched

    @property
    def controller(self) -> ControllerState:
        return self.drive.controller

    @property
    def gate(self) -> GateState:
        return self.drive.gate

    @property
    def envelope_clips(self) -> int:
        return self.drive.envelope_clips

    @property
    def limit_violations(self) -> int:
        return self.drive.limit_violations

    @property
    def accel_filtered(self) -> Xyz | None:
        return self.imu.accel_filtered

    @property
    def accel_compensated(self) -> Xyz | None:
        return self.tilt.accel_compensated

    @property
    def n(self) -> float:
        return self.drive.n

    @property
    def profile(self) -> int:
        return self.drive.profile

    @profile.setter
    def profile(self, value: int) -> None:
        self.drive.profile = value

    @property
    def assist_on(self) -> bool:
        return self.drive.assist_on

    @assist_on.setter
    def assist_on(self, value: bool) -> None:
        self.drive.assist_on = value


def initial_state(settings: Settings) -> DaemonState:
    """A daemon at power-up: start-up latched (no motion before the stick is seen neutral)."""
    profiles = settings.profiles
    state = DaemonState(
        settings=settings,
        estimator=est.initial_state(settings.estimator),
        drive=Drive(
            n=settings.controller_params.n,
            profile=min(profiles.active, len(profiles.levels) - 1),
            assist_on=settings.assist_at_start,
        ),
    )
    state.faults.latched[Fault.STARTUP_NOT_NEUTRAL] = None
    return state
