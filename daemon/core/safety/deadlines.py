"""The deadlines the service and the tests hold every stop to (controller-notes.md choice 5).

:func:`stop_deadline_s` bounds a controlled stop of the gate, detection to standstill, from any
speed and acceleration; :func:`brake_deadline_s` the motor controller's own brake on command
silence. Both return ``inf`` for inputs they cannot judge: an unknown deadline is never met
early.
"""

from __future__ import annotations

import math

from daemon.core.safety.limits import Limits


def _axis_stop_s(x: float, a: float, decel: float, jerk: float) -> float:
    """Upper bound on the time a jerk-limited stop of one axis takes from (x, a).

    From rest of acceleration: the trapezoid |x| / d + d / J (d / J for the two ramps; the
    triangle, when |x| < d^2 / J, is shorter). An outward a first costs |a| / J of cutting and
    raises the speed by a^2 / (2 J); an inward a beyond what |x| can absorb carries the axis
    through zero by a^2 / (2 J) - |x| before the stop proper.
    """
    mag = abs(x)
    outward = abs(a) if x == 0.0 else max(0.0, math.copysign(1.0, x) * a)
    inward = abs(a) - outward
    extra = outward * outward / (2.0 * jerk)
    extra += max(0.0, inward * inward / (2.0 * jerk) - mag)
    return abs(a) / jerk + (mag + extra) / decel + decel / jerk


def landing_allowance_s(decel: float, jerk: float, tick_s: float) -> float:
    """Extra time of a stop whose landing is held to a continuous-time curve.

    Two cases: zero is a hard bound (no reverse configured, stopping from forward), held with
    the continuous stopping point x >= a^2 / (2J) that is valid for any later dt; or the zero
    wall x >= (a^2 - A^2) / (2J) binds, which the discrete staircase of the stop meets only
    while |a| <= A^2 / (J dt). On either curve, with u = |a| / (J dt), each step gives
    u -> sqrt(1 + u^2) - 1 > u - 1 instead of the staircase's u - 1: at most (1 + ln u0) / 2
    steps lost, plus at most 4 steps from u = 1 to the exact landing. Checked by simulation in
    the tests.
    """
    if tick_s <= 0.0:
        return 0.0
    u0 = max(1.0, decel / (jerk * tick_s))
    return tick_s * (4.0 + 0.5 * (1.0 + math.log(u0)))


def stop_deadline_s(
    speed_mps: float,
    limits: Limits,
    motor_time_constant_s: float,
    tick_s: float,
    *,
    yaw_rate_radps: float = 0.0,
    accel_mps2: float = 0.0,
    alpha_radps2: float = 0.0,
) -> float:
    """Deadline of a controlled stop, detection to standstill (choice 5).

    |v| / stop_decel + stop_decel / jerk_max + 3 tau + tick for a stop from steady motion
    (the keyword defaults); the tick covers detection latency and the stop's own steps. A yaw
    rate adds the same bound for the yaw axis with ``max_angular_accel_radps2`` and
    ``max_angular_jerk_radps3`` (the slower axis counts); the accelerations at the start of the
    stop add the terms of :func:`_axis_stop_s`. Two configurations land more slowly and get
    :func:`landing_allowance_s` on top: a stop towards a speed limit of (nearly) zero across
    zero (no reverse configured); and stop_decel above max_linear_accel with J tick stop_decel
    above max_linear_accel^2 (with the other defaults: J above 64 m/s^3 at 100 Hz, above
    12.8 m/s^3 at 20 Hz). Non-finite or negative inputs: ``inf`` (an unknown deadline is never
    met early).
    """
    inputs = (speed_mps, motor_time_constant_s, tick_s, yaw_rate_radps, accel_mps2, alpha_radps2)
    if not all(math.isfinite(x) for x in inputs) or motor_time_constant_s < 0 or tick_s < 0:
        return math.inf
    decel, jerk = limits.stop_decel_mps2, limits.max_linear_jerk_mps3
    linear = _axis_stop_s(speed_mps, accel_mps2, decel, jerk)
    accel = limits.max_linear_accel_mps2
    # The bound across zero is "zero" when it is narrower than the gap between the discrete
    # and the continuous stopping point (at most decel * tick / 2).
    narrow = decel * tick_s
    on_zero_bound = (speed_mps > 0.0 and limits.max_reverse_mps < narrow) or (
        speed_mps < 0.0 and limits.max_forward_mps < narrow
    )
    # The zero wall (``daemon.core.safety.axis``) holds the discrete ramp back only when the stop
    # decelerates harder than the speeding-up limit and the ticks are coarse for the jerk.
    zero_wall_binds = accel < decel and jerk * tick_s * decel > accel * accel
    if on_zero_bound or zero_wall_binds:
        linear += landing_allowance_s(decel, jerk, tick_s)
    angular = 0.0
    if yaw_rate_radps != 0.0 or alpha_radps2 != 0.0:
        angular = _axis_stop_s(
            yaw_rate_radps,
            alpha_radps2,
            limits.max_angular_accel_radps2,
            limits.max_angular_jerk_radps3,
        )
    return max(linear, angular) + 3.0 * motor_time_constant_s + tick_s


def brake_deadline_s(
    speed_mps: float, brake_decel_mps2: float, motor_time_constant_s: float
) -> float:
    """The motor controller's own brake on command silence: 0.1 + |v| / brake_decel + 3 tau.

    100 ms of silence before it brakes, then its brake deceleration, then the motor's settling
    margin (three time constants of its first-order model). Non-finite or non-positive
    deceleration, negative tau: ``inf``.
    """
    inputs = (speed_mps, brake_decel_mps2, motor_time_constant_s)
    if not all(math.isfinite(x) for x in inputs) or brake_decel_mps2 <= 0.0:
        return math.inf
    if motor_time_constant_s < 0.0:
        return math.inf
    return 0.1 + abs(speed_mps) / brake_decel_mps2 + 3.0 * motor_time_constant_s
