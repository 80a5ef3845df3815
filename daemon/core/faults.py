"""The fault table: one bit of `AssistStatus.FaultBits` per fault kind.

Two kinds (daemon issue):
- *latching* faults stop the chair and clear only when the stick has been seen in neutral after
  the cause went away;
- *degrading* faults keep the chair driving in a reduced mode and clear by themselves.

A latching fault stops in one of two ways (``Stop``): the controlled stop of
controller-notes.md choice 5, or, for a fault whose hazard grows while a ramp runs (a wheel
that no longer follows makes the chair pivot), the brake: ``Enable = 0`` at once, so the motor
controller brakes both wheels together (``daemon.core.tick._stop_step``, ``safety.brake_step``).

Each row also names the fault-injection case of ``wheelassist sim --fault`` that exercises it;
``docs/faults.md`` is generated from this table, so the table is the single definition.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass


class Kind(enum.StrEnum):
    LATCHING = "latching"
    DEGRADING = "degrading"


class Stop(enum.StrEnum):
    """How a latching fault stops the chair (degrading faults do not stop it)."""

    CONTROLLED = "controlled"
    """The controlled stop (choice 5): 1 m/s^2, jerk-limited, then Enable = 0."""
    BRAKE = "brake"
    """Enable = 0 at once: the motor controller's own brake on both wheels, no ramp."""


@dataclass(frozen=True, slots=True)
class FaultInfo:
    bit: int
    kind: Kind
    meaning: str
    response: str
    injected_by: tuple[str, ...]
    stop: Stop = Stop.CONTROLLED


class Fault(enum.IntEnum):
    """Fault codes; the value is the bit number in `FaultBits`."""

    STARTUP_NOT_NEUTRAL = 0
    JOYSTICK_STALE = 1
    JOYSTICK_MISMATCH = 2
    ENCODER_STALE = 3
    JOYSTICK_E2E_BURST = 4
    ENCODER_E2E_BURST = 5
    MOTOR_MISMATCH = 6
    ENCODER_IMPLAUSIBLE = 7
    CHAIR_STATUS_STALE = 8
    CHAIR_SAFE_STATE = 9
    NON_FINITE = 10
    BUS_LOSS = 11
    TILT_SEVERE = 12
    YAW_RATE_MISMATCH = 13
    IMU_STALE = 16
    IMU_STUCK = 17
    IMU_SATURATED = 18
    IMU_DISAGREE = 19
    FRAMES_REJECTED = 20
    LOW_BATTERY = 21
    TILT = 22
    ACCEL_STALE = 23
    ACCEL_STUCK = 24
    ACCEL_IMPLAUSIBLE = 25

    @property
    def mask(self) -> int:
        return 1 << int(self)

    @property
    def info(self) -> FaultInfo:
        return TABLE[self]

    @property
    def latching(self) -> bool:
        return TABLE[self].kind is Kind.LATCHING

    @property
    def brakes(self) -> bool:
        return TABLE[self].stop is Stop.BRAKE


_STOP = "controlled stop, Enable=0; clears after the stick is seen in neutral"
_BRAKE = (
    "brake at once: Enable=0 (the motor controller brakes both wheels together), no ramp; "
    "clears once the wheels stand still and the stick is seen in neutral"
)
_E2E = ("bad-crc", "repeated-counter", "wrong-sequence", "wrong-dlc", "out-of-range")

TABLE: dict[Fault, FaultInfo] = {
    Fault.STARTUP_NOT_NEUTRAL: FaultInfo(
        0,
        Kind.LATCHING,
        "start-up (or re-arm) before the stick has been seen in neutral",
        "no motion until the stick is neutral",
        # A motor controller reboot is CHAIR_SAFE_STATE and stale inputs, not this: the
        # daemon's own start-up latch is set only at its power-up
        # (tests/integration/test_fault_matrix.py).
        ("start-deflected",),
    ),
    Fault.JOYSTICK_STALE: FaultInfo(
        1,
        Kind.LATCHING,
        "no valid Joystick frame for timing.joystick_timeout_ms",
        _STOP,
        ("joystick-dropout", "responder-restart"),
    ),
    Fault.JOYSTICK_MISMATCH: FaultInfo(
        2,
        Kind.LATCHING,
        "Joystick redundant channels disagree (ForwardInv != -Forward)",
        _STOP,
        ("joystick-channel-mismatch",),
    ),
    Fault.ENCODER_STALE: FaultInfo(
        3,
        Kind.LATCHING,
        "no valid WheelEncoders frame for timing.encoder_timeout_ms",
        _STOP,
        ("encoder-dropout", "responder-restart"),
    ),
    Fault.JOYSTICK_E2E_BURST: FaultInfo(
        4,
        Kind.LATCHING,
        "Joystick frames rejected (CRC, counter, DLC, range) for longer than its timeout",
        _STOP,
        tuple(f"{c}:Joystick" for c in _E2E),
    ),
    Fault.ENCODER_E2E_BURST: FaultInfo(
        5,
        Kind.LATCHING,
        "WheelEncoders frames rejected for longer than its timeout",
        _STOP,
        tuple(f"{c}:WheelEncoders" for c in _E2E),
    ),
    Fault.MOTOR_MISMATCH: FaultInfo(
        6,
        Kind.LATCHING,
        "measured wheel speed off the command beyond monitor.motor_mismatch_radps "
        "for monitor.motor_mismatch_ms (both wheels alike; one wheel alone is "
        "YAW_RATE_MISMATCH first)",
        _STOP,
        ("motor-mismatch-both",),
    ),
    Fault.ENCODER_IMPLAUSIBLE: FaultInfo(
        7,
        Kind.LATCHING,
        "encoder angle step implies a wheel speed no wheel can reach",
        _STOP,
        ("encoder-jump",),
    ),
    Fault.CHAIR_STATUS_STALE: FaultInfo(
        8,
        Kind.LATCHING,
        "no valid ChairStatus for timing.chair_status_timeout_ms",
        _STOP,
        ("chair-status-dropout", *(f"{c}:ChairStatus" for c in _E2E)),
    ),
    Fault.CHAIR_SAFE_STATE: FaultInfo(
        9,
        Kind.LATCHING,
        "the motor controller reports SafeState (it braked on its own, or rebooted)",
        _STOP + "; re-arms the motor controller with Enable=0 and zero speed",
        ("bad-command-frames", "daemon-stall", "responder-restart"),
    ),
    Fault.NON_FINITE: FaultInfo(
        10,
        Kind.LATCHING,
        "a NaN or infinity reached the controller or the gate",
        _STOP,
        ("tick-fuzz",),
    ),
    Fault.BUS_LOSS: FaultInfo(
        11,
        Kind.LATCHING,
        "interface down, bus-off or send errors",
        _STOP + "; reopen with backoff",
        ("bus-off", "interface-down"),
    ),
    Fault.TILT_SEVERE: FaultInfo(
        12,
        Kind.LATCHING,
        "tilt beyond monitor.tilt_stop_deg (the chair's own acceleration removed)",
        _STOP,
        # A saturated accelerometer is ACCEL_IMPLAUSIBLE (tilt unjudged), no longer this row.
        ("tilt-severe",),
    ),
    Fault.YAW_RATE_MISMATCH: FaultInfo(
        13,
        Kind.LATCHING,
        "yaw rate of the measured wheel speeds off the one expected from the commanded "
        "speeds beyond monitor.yaw_mismatch_radps for monitor.yaw_mismatch_ms (a wheel "
        "stalled or running away pivots the chair)",
        _BRAKE,
        ("motor-mismatch",),
        Stop.BRAKE,
    ),
    Fault.IMU_STALE: FaultInfo(
        16,
        Kind.DEGRADING,
        "no valid ImuGyro for timing.imu_timeout_ms (or none since start-up)",
        "odometry-only heading, heading hold off",
        ("imu-dropout", *(f"{c}:ImuGyro" for c in _E2E)),
    ),
    Fault.IMU_STUCK: FaultInfo(
        17,
        Kind.DEGRADING,
        "gyro reading frozen while the wheels turn",
        "odometry-only heading, heading hold off",
        ("imu-stuck",),
    ),
    Fault.IMU_SATURATED: FaultInfo(
        18,
        Kind.DEGRADING,
        "gyro at or beyond monitor.imu_saturation_radps",
        "odometry-only heading, heading hold off",
        ("imu-saturated",),
    ),
    Fault.IMU_DISAGREE: FaultInfo(
        19,
        Kind.DEGRADING,
        "gyro yaw rate disagrees with odometry (e.g. a bias step)",
        "odometry-only heading, heading hold off",
        ("gyro-bias-step",),
    ),
    Fault.FRAMES_REJECTED: FaultInfo(
        20,
        Kind.DEGRADING,
        "isolated frames rejected in the last second (counted by reason)",
        "frames dropped, driving continues",
        (*_E2E, "garbage-flood"),
    ),
    Fault.LOW_BATTERY: FaultInfo(
        21,
        Kind.DEGRADING,
        "battery at or below monitor.low_battery_percent",
        "profiles.low_battery profile forced",
        ("low-battery",),
    ),
    Fault.TILT: FaultInfo(
        22,
        Kind.DEGRADING,
        "tilt beyond monitor.tilt_reduce_deg (the chair's own acceleration removed)",
        "speed scaled by monitor.tilt_reduce_scale",
        ("tilt",),
    ),
    Fault.ACCEL_STALE: FaultInfo(
        23,
        Kind.DEGRADING,
        "no valid ImuAccel for timing.imu_timeout_ms (or none since start-up): tilt unjudged",
        "speed scaled by monitor.tilt_reduce_scale, as for TILT",
        ("accel-dropout", "imu-dropout", *(f"{c}:ImuAccel" for c in _E2E)),
    ),
    Fault.ACCEL_STUCK: FaultInfo(
        24,
        Kind.DEGRADING,
        "ImuAccel frames keep coming with all three axes bit-identical for longer than "
        "monitor.accel_stuck_ms (parked or moving): tilt unjudged",
        "speed scaled by monitor.tilt_reduce_scale, as for TILT (the tilt last judged still "
        "counts); clears with the first reading that differs",
        ("accel-stuck", "imu-stuck"),
    ),
    Fault.ACCEL_IMPLAUSIBLE: FaultInfo(
        25,
        Kind.DEGRADING,
        "ImuAccel cannot be gravity: an axis at or beyond monitor.accel_saturation_mps2 "
        "(held for timing.imu_timeout_ms), or the filtered specific force, the chair's own "
        "acceleration removed, off g by more than monitor.accel_magnitude_tolerance_mps2 for "
        "monitor.accel_implausible_ms (a slope turns gravity, it never changes |g|): tilt "
        "unjudged",
        "speed scaled by monitor.tilt_reduce_scale, as for TILT (the tilt last judged still "
        "counts, so a latched TILT_SEVERE stays); clears once the reading is plausible again",
        # A saturated IMU reads every accelerometer axis at full scale (a 55 degree "tilt" that
        # is no gravity: |a| = 55 m/s^2); named as the sensor fault it is, not as TILT_SEVERE.
        ("imu-saturated",),
    ),
}

# Fault-injection cases that map to no row, and why (checked against the catalogue by
# tests/core/test_faults_table.py).
UNMAPPED_INJECTIONS: dict[str, str] = {
    "daemon-kill": "no daemon is left to set a bit: the motor controller's own command "
    "timeout brakes the chair (CHAIR_SAFE_STATE is seen only by a daemon that comes back)",
}


def bits(faults: frozenset[Fault] | set[Fault]) -> int:
    """`FaultBits` value for a set of active faults."""
    out = 0
    for f in faults:
        out |= f.mask
    return out


def from_bits(value: int) -> frozenset[Fault]:
    return frozenset(f for f in Fault if value & f.mask)


LATCHING: frozenset[Fault] = frozenset(f for f in Fault if f.latching)
DEGRADING: frozenset[Fault] = frozenset(f for f in Fault if not f.latching)
BRAKING: frozenset[Fault] = frozenset(f for f in LATCHING if f.brakes)
