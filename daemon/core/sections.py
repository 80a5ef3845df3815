"""The tick's own parameter sections: timing, fault monitor thresholds and speed profiles.

The controller's, the envelope's and the estimator's parameters are declared in their own
modules; these belong to the tick itself. Each is declared once with ``daemon.core.params.param``;
``daemon.config.loader`` validates YAML against these declarations.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from daemon.core.params import param


@dataclass(frozen=True, slots=True)
class Timing:
    """Rates and staleness timeouts (choice of the daemon issue: 100 ms inputs, 300 ms status)."""

    tick_hz: float = param(100.0, unit="Hz", lo=20.0, hi=1000.0, doc="control tick rate")
    status_hz: float = param(
        10.0, unit="Hz", lo=1.0, hi=50.0, doc="AssistStatus/AssistState heartbeat rate"
    )
    joystick_timeout_ms: float = param(
        100.0, unit="ms", lo=20.0, hi=500.0, doc="joystick older than this: latching stop"
    )
    encoder_timeout_ms: float = param(
        100.0, unit="ms", lo=20.0, hi=500.0, doc="encoders older than this: latching stop"
    )
    imu_timeout_ms: float = param(
        100.0, unit="ms", lo=20.0, hi=1000.0, doc="IMU older than this: odometry-only heading"
    )
    chair_status_timeout_ms: float = param(
        300.0, unit="ms", lo=100.0, hi=2000.0, doc="ChairStatus older than this: latching stop"
    )
    watchdog_late_ms: float = param(
        250.0,
        unit="ms",
        lo=20.0,
        hi=5000.0,
        doc="no systemd WATCHDOG=1 ping while any tick has been later than this",
    )
    max_counter_gap: int = param(
        3, lo=1, hi=14, doc="largest E2E counter step accepted (step-1 frames counted as lost)"
    )
    counter_sync_steps: int = param(
        1,
        unit="steps",
        lo=1,
        hi=4,
        doc=(
            "after an E2E wrong sequence the next good frame becomes the reference, rejected, and "
            "frames are accepted again only once this many consecutive counter steps of "
            "1..max_counter_gap follow it (a jumping counter gets no frame through); each step "
            "costs one frame period of recovery, and at most 4 keep the shortest such burst "
            "(max_counter_gap lost frames) under the 100 ms input timeouts at 100 Hz"
        ),
    )


@dataclass(frozen=True, slots=True)
class Monitor:
    """Thresholds of the fault monitor (see the fault table in docs/faults.md)."""

    motor_mismatch_radps: float = param(
        2.0,
        unit="rad/s",
        lo=0.2,
        hi=20.0,
        doc="measured wheel speed further than this from the command counts as not following",
    )
    motor_mismatch_ms: float = param(
        500.0, unit="ms", lo=50.0, hi=5000.0, doc="how long a wheel may not follow before a fault"
    )
    yaw_mismatch_radps: float = param(
        0.2,
        unit="rad/s",
        lo=0.05,
        hi=1.5,
        doc=(
            "chair yaw rate from the measured wheel speeds further than this from the yaw rate "
            "of the expected wheel speeds (command through the motor model): uncommanded yaw"
        ),
    )
    motor_max_wheel_accel_radps2: float = param(
        15.0,
        unit="rad/s^2",
        lo=1.0,
        hi=200.0,
        doc=(
            "the motors' torque limit as a wheel angular acceleration (WHILL Model C: 15, "
            "2.0 m/s^2 at the rim): the yaw-rate check's motor model follows no faster, and "
            "the tilt compensation takes the estimated speed to change no faster"
        ),
    )
    yaw_mismatch_ms: float = param(
        50.0,
        unit="ms",
        lo=0.0,
        hi=500.0,
        doc="how long the yaw-rate gap must last before YAW_RATE_MISMATCH brakes the chair",
    )
    low_battery_percent: float = param(
        15.0, unit="%", lo=0.0, hi=100.0, doc="battery at or below this: low-battery profile"
    )
    tilt_reduce_deg: float = param(
        8.0, unit="deg", lo=1.0, hi=45.0, doc="tilt beyond this: reduced speed (degrading)"
    )
    tilt_stop_deg: float = param(
        15.0, unit="deg", lo=2.0, hi=60.0, doc="tilt beyond this: latching stop"
    )
    tilt_reduce_scale: float = param(
        0.5, lo=0.1, hi=1.0, doc="speed scale applied while tilted beyond tilt_reduce_deg"
    )
    imu_stuck_ms: float = param(
        1000.0,
        unit="ms",
        lo=100.0,
        hi=10000.0,
        doc="gyro bit-identical this long while the wheels turn: IMU stuck",
    )
    accel_stuck_ms: float = param(
        500.0,
        unit="ms",
        lo=100.0,
        hi=10000.0,
        doc=(
            "accelerometer bit-identical on all three axes this long while its frames keep "
            "coming, parked or moving: ACCEL_STUCK (tilt unjudged, reduced speed)"
        ),
    )
    accel_saturation_mps2: float = param(
        30.0,
        unit="m/s^2",
        lo=12.0,
        hi=32.767,
        doc=(
            "|any accelerometer axis| at or above this is the sensor's full scale: "
            "ACCEL_IMPLAUSIBLE at once (set it just below the real sensor's range)"
        ),
    )
    accel_magnitude_tolerance_mps2: float = param(
        2.0,
        unit="m/s^2",
        lo=0.5,
        hi=9.0,
        doc=(
            "filtered specific force, the chair's own acceleration removed, further than this "
            "from g is no gravity (a slope keeps |g|): ACCEL_IMPLAUSIBLE after "
            "accel_implausible_ms; keep it above hypot(max(limits.max_linear_accel_mps2, "
            "max_linear_decel_mps2), max_lateral_accel_mps2), the most the compensation can "
            "be off (docs/faults.md)"
        ),
    )
    accel_implausible_ms: float = param(
        500.0,
        unit="ms",
        lo=0.0,
        hi=10000.0,
        doc="how long |filtered specific force| must stay off g before ACCEL_IMPLAUSIBLE",
    )
    imu_saturation_radps: float = param(
        30.0, unit="rad/s", lo=1.0, hi=32.767, doc="|gyro| at or above this: saturated"
    )
    imu_disagree_radps: float = param(
        0.35, unit="rad/s", lo=0.05, hi=5.0, doc="gyro vs odometry yaw rate gap for disagreement"
    )
    imu_disagree_ms: float = param(
        500.0, unit="ms", lo=50.0, hi=10000.0, doc="how long the gap must last"
    )
    fault_log_interval_s: float = param(
        5.0, unit="s", lo=0.1, hi=600.0, doc="a repeated fault is logged at most once per interval"
    )


@dataclass(frozen=True, slots=True)
class Profile:
    """A speed profile: scales applied to the envelope's limits (never above 1)."""

    name: str = param("normal", doc="shown in status lines")
    speed_scale: float = param(1.0, lo=0.05, hi=1.0, doc="fraction of the speed limits")
    yaw_scale: float = param(1.0, lo=0.05, hi=1.0, doc="fraction of the yaw-rate limit")
    accel_scale: float = param(1.0, lo=0.1, hi=1.0, doc="fraction of the acceleration limits")


def _default_levels() -> tuple[Profile, ...]:
    return (
        Profile("slow", 0.4, 0.6, 0.6),
        Profile("normal", 1.0, 1.0, 1.0),
    )


@dataclass(frozen=True, slots=True)
class Profiles:
    """The profile list; `Buttons` bit 1 steps through it, `AssistStatus.Profile` reports it."""

    levels: tuple[Profile, ...] = field(default_factory=_default_levels)
    active: int = param(1, lo=0, hi=15, doc="index of the profile at start (0-based)")
    low_battery: int = param(0, lo=0, hi=15, doc="index of the profile forced at low battery")
