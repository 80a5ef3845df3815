"""The independent checker: every command sent, judged against the envelope once more.

:func:`violations` lists every way a command leaves the envelope given the previous one, and
:func:`monitor_step` carries its history (:class:`MonitorState`) from command to command; the
service and the simulator run it on every command sent. It is independent of the gate on
purpose: it imports the limits' declaration and the command and vehicle types, never the gate
or its helpers (an import contract enforces it), and implements the rules of docs/envelope.md
on its own, so that a mistake in the gate's shaping is not repeated in its judge.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from daemon.core.command import STOP, Command
from daemon.core.safety.limits import MIN_STEP_S, EnvelopeLimit, Limits
from daemon.core.vehicle import Vehicle, wheel_speeds_radps

EPS = 1e-9
"""Absolute tolerance of the checker, in the SI unit of each quantity compared."""

EPS_REL = 1e-12
"""Relative tolerance of the checker's accelerations: rounding of (x' - x) / dt is about
ulp(x) / dt, so a' carries EPS + EPS_REL (|x| + |x'|) / dt of slack."""


@dataclass(frozen=True, slots=True)
class Violation:
    """One way a command leaves the envelope: the measured ``value`` and the ``limit``."""

    kind: EnvelopeLimit
    value: float
    limit: float


def violations(
    command: Command,
    previous: Command,
    dt_s: float,
    limits: Limits,
    vehicle: Vehicle,
    *,
    previous_accel_mps2: float = 0.0,
    previous_alpha_radps2: float = 0.0,
    recovering: bool = False,
) -> list[Violation]:
    """Every way ``command`` leaves the envelope, following ``previous`` after ``dt_s``.

    ``previous_accel_mps2``/``previous_alpha_radps2``: the accelerations of the step that led
    to ``previous`` (for jerk). ``recovering``: the limits changed and the envelope has not yet
    held with its look-ahead since; only then does the tightened-limits rule excuse a command
    outside a bound. :func:`monitor_step` carries all three. The time rule, the acceleration
    classes and the tightened-limits rule are those of docs/envelope.md. Tolerance: ``EPS`` on
    every bound, plus ``EPS_REL (|x| + |x'|) / dt`` on accelerations.
    """
    v, w = command.v_mps, command.omega_radps
    if not (math.isfinite(v) and math.isfinite(w)):
        bad = v if not math.isfinite(v) else w
        return [Violation(kind=EnvelopeLimit.NON_FINITE, value=bad, limit=0.0)]
    pv, pw = previous.v_mps, previous.omega_radps
    pa, palpha = previous_accel_mps2, previous_alpha_radps2
    history = all(math.isfinite(x) for x in (pv, pw, pa, palpha))
    dt = _step_s(dt_s, limits)
    moving = history and dt > 0.0
    a = (v - pv) / dt if moving else 0.0
    alpha = (w - pw) / dt if moving else 0.0
    step = _Step(
        history=history,
        dt=dt,
        moving=moving,
        held=history and dt == 0.0 and v == pv and w == pw,
        excuse=recovering and history,
        a=a,
        alpha=alpha,
        eps_a=EPS + EPS_REL * (abs(v) + abs(pv)) / dt if moving else EPS,
        eps_al=EPS + EPS_REL * (abs(w) + abs(pw)) / dt if moving else EPS,
    )
    found = _bound_violations(command, previous, step, pa, palpha, limits, vehicle)
    if history and dt == 0.0 and not step.held:
        if v != pv:
            found.append(Violation(kind=EnvelopeLimit.LINEAR_ACCEL, value=math.inf, limit=0.0))
        if w != pw:
            found.append(Violation(kind=EnvelopeLimit.ANGULAR_ACCEL, value=math.inf, limit=0.0))
    if moving:
        found.extend(_rate_violations(command, previous, step, pa, palpha, limits))
    return found


def _step_s(dt_s: float, limits: Limits) -> float:
    """The elapsed time the checker judges by (the time rule of docs/envelope.md)."""
    dt = dt_s if math.isfinite(dt_s) and dt_s >= MIN_STEP_S else 0.0
    return min(dt, limits.max_step_s)


@dataclass(frozen=True, slots=True)
class _Step:
    """What :func:`violations` derives once from a pair of commands and the elapsed time.

    ``a``/``alpha`` are the step's accelerations (0 unless ``moving``), ``eps_a``/``eps_al``
    their tolerances; ``held``: no progress and the command unchanged; ``excuse``: the limits
    changed and the history is usable, so the tightened-limits rule applies.
    """

    history: bool
    dt: float
    moving: bool
    held: bool
    excuse: bool
    a: float
    alpha: float
    eps_a: float
    eps_al: float


def _eased(step: _Step, x: float, acc: float, prev_acc: float, eps: float) -> bool:
    """An outward acceleration (along x') stopped this step."""
    s = math.copysign(1.0, x) if x != 0.0 else 0.0
    return step.moving and s * prev_acc > 0.0 and s * acc <= eps


def _rim_mps(cmd: Command, vehicle: Vehicle) -> float:
    left_radps, right_radps = wheel_speeds_radps(cmd, vehicle)
    return max(abs(left_radps * vehicle.left_radius_m), abs(right_radps * vehicle.right_radius_m))


def _bound_violations(
    command: Command,
    previous: Command,
    step: _Step,
    pa: float,
    palpha: float,
    limits: Limits,
    vehicle: Vehicle,
) -> list[Violation]:
    """The violated bounds on speed, yaw rate and rim speeds (single, then coupled)."""
    lim = limits
    v, w = command.v_mps, command.omega_radps
    pv, pw = previous.v_mps, previous.omega_radps
    held, moving, excuse = step.held, step.moving, step.excuse
    ease_v = _eased(step, v, step.a, pa, step.eps_a)
    ease_w = _eased(step, w, step.alpha, palpha, step.eps_al)
    v_ok = excuse and (held or (moving and abs(v) < abs(pv)) or ease_v)
    w_ok = excuse and (held or (moving and abs(w) < abs(pw)) or ease_w)

    found: list[Violation] = []
    half = vehicle.track_m / 2.0
    single = (
        (EnvelopeLimit.SPEED_FORWARD, v, lim.max_forward_mps, v_ok),
        (EnvelopeLimit.SPEED_REVERSE, -v, lim.max_reverse_mps, v_ok),
        (EnvelopeLimit.YAW_RATE, abs(w), lim.max_yaw_rate_radps, w_ok),
        (EnvelopeLimit.SPIN_RIM, abs(w) * half, lim.max_spin_rim_mps, w_ok),
    )
    for kind, value, bound, excused in single:
        if value > bound + EPS and not excused:
            found.append(Violation(kind=kind, value=value, limit=bound))

    axes_in = (abs(v) <= abs(pv) or ease_v) and (abs(w) <= abs(pw) or ease_w)
    coupled = (
        (EnvelopeLimit.LATERAL_ACCEL, abs(v * w), abs(pv * pw), lim.max_lateral_accel_mps2),
        (
            EnvelopeLimit.WHEEL_RIM,
            _rim_mps(command, vehicle),
            _rim_mps(previous, vehicle) if step.history else 0.0,
            lim.max_wheel_rim_mps,
        ),
    )
    for kind, value, before, bound in coupled:
        excused = excuse and (held or (moving and axes_in and (value < before or ease_v or ease_w)))
        if value > bound + EPS and not excused:
            found.append(Violation(kind=kind, value=value, limit=bound))
    return found


def _rate_violations(
    command: Command,
    previous: Command,
    step: _Step,
    pa: float,
    palpha: float,
    limits: Limits,
) -> list[Violation]:
    """The violated acceleration and jerk bounds of a step that progressed (``step.moving``)."""
    lim = limits
    a, alpha, dt, eps_a, eps_al = step.a, step.alpha, step.dt, step.eps_a, step.eps_al
    found: list[Violation] = []
    speeding = abs(command.v_mps) > abs(previous.v_mps)
    a_bound = lim.max_linear_accel_mps2 if speeding else lim.max_linear_decel_mps2
    if abs(a) > a_bound + eps_a:
        kind = EnvelopeLimit.LINEAR_ACCEL if speeding else EnvelopeLimit.LINEAR_DECEL
        found.append(Violation(kind=kind, value=a, limit=a_bound))
    if abs(alpha) > lim.max_angular_accel_radps2 + eps_al:
        found.append(
            Violation(
                kind=EnvelopeLimit.ANGULAR_ACCEL, value=alpha, limit=lim.max_angular_accel_radps2
            )
        )
    # Easing off (|a| falling, no sign change) faster than the jerk limit: only in recovery.
    ease_a = step.excuse and a * pa >= 0.0 and abs(a) <= abs(pa)
    ease_al = step.excuse and alpha * palpha >= 0.0 and abs(alpha) <= abs(palpha)
    if abs(a - pa) > lim.max_linear_jerk_mps3 * dt + eps_a and not ease_a:
        found.append(
            Violation(
                kind=EnvelopeLimit.LINEAR_JERK, value=(a - pa) / dt, limit=lim.max_linear_jerk_mps3
            )
        )
    if abs(alpha - palpha) > lim.max_angular_jerk_radps3 * dt + eps_al and not ease_al:
        found.append(
            Violation(
                kind=EnvelopeLimit.ANGULAR_JERK,
                value=(alpha - palpha) / dt,
                limit=lim.max_angular_jerk_radps3,
            )
        )
    return found


def holds_ahead(
    command: Command, accel_mps2: float, alpha_radps2: float, limits: Limits, vehicle: Vehicle
) -> bool:
    """Whether the envelope still holds if both accelerations are ramped to zero right away.

    Each axis then ends at its stopping point x + a|a|/(2J) and passes every value between,
    so the bounds are checked at the largest magnitudes on the way; a deceleration above the
    speeding-up limit must also fall to it before v goes through zero. This is the condition
    under which no limit needs excusing any more after the limits changed (``monitor_step``).
    """
    lim = limits
    v, w, a, al = command.v_mps, command.omega_radps, accel_mps2, alpha_radps2
    if not all(math.isfinite(x) for x in (v, w, a, al)):
        return False
    v_end = v + a * abs(a) / (2.0 * lim.max_linear_jerk_mps3)
    w_end = w + al * abs(al) / (2.0 * lim.max_angular_jerk_radps3)
    v_mag, w_mag = max(abs(v), abs(v_end)), max(abs(w), abs(w_end))
    half = vehicle.track_m / 2.0
    accel = lim.max_linear_accel_mps2
    through_zero_ok = (
        abs(a) <= accel + EPS
        or a * v >= 0.0
        or abs(v) + EPS >= (a * a - accel * accel) / (2.0 * lim.max_linear_jerk_mps3)
    )
    return (
        max(v, v_end) <= lim.max_forward_mps + EPS
        and -min(v, v_end) <= lim.max_reverse_mps + EPS
        and w_mag <= lim.max_yaw_rate_radps + EPS
        and w_mag * half <= lim.max_spin_rim_mps + EPS
        and v_mag * w_mag <= lim.max_lateral_accel_mps2 + EPS
        and v_mag + w_mag * half <= lim.max_wheel_rim_mps + EPS
        and abs(a) <= (lim.max_linear_decel_mps2 if a * v < 0.0 else accel) + EPS
        and abs(al) <= lim.max_angular_accel_radps2 + EPS
        and through_zero_ok
    )


@dataclass(frozen=True, slots=True)
class MonitorState:
    """The checker's history.

    ``previous`` is the last command checked and ``accel_mps2``/``alpha_radps2`` the step that
    led to it; ``limits`` those it was checked against; ``recovering`` is set when the limits
    change and cleared once :func:`holds_ahead` is true under the new ones.
    """

    previous: Command = STOP
    accel_mps2: float = 0.0
    alpha_radps2: float = 0.0
    limits: Limits | None = None
    recovering: bool = False


def monitor_step(
    monitor: MonitorState, command: Command, dt_s: float, limits: Limits, vehicle: Vehicle
) -> tuple[list[Violation], MonitorState]:
    """:func:`violations` of ``command`` against the carried history, and the next history.

    A non-finite command is reported and not carried (the history keeps the last finite one).
    """
    # The same object is equal to itself (the tick hands over its cached Limits each tick):
    # the identity test only spares comparing thirteen fields.
    changed = (
        monitor.limits is not None and monitor.limits is not limits and monitor.limits != limits
    )
    recovering = monitor.recovering or changed
    found = violations(
        command,
        monitor.previous,
        dt_s,
        limits,
        vehicle,
        previous_accel_mps2=monitor.accel_mps2,
        previous_alpha_radps2=monitor.alpha_radps2,
        recovering=recovering,
    )
    if not command.is_finite():
        return found, dataclasses.replace(monitor, limits=limits, recovering=recovering)
    dt = _step_s(dt_s, limits)
    prev = monitor.previous
    a, alpha = monitor.accel_mps2, monitor.alpha_radps2
    if dt > 0.0:
        a = (command.v_mps - prev.v_mps) / dt
        alpha = (command.omega_radps - prev.omega_radps) / dt
    if recovering and holds_ahead(command, a, alpha, limits, vehicle):
        recovering = False
    return found, MonitorState(
        previous=command, accel_mps2=a, alpha_radps2=alpha, limits=limits, recovering=recovering
    )


def brake_monitor(monitor: MonitorState, limits: Limits) -> MonitorState:
    """The checker's history once :func:`brake_step` has sent its zero with ``Enable = 0``.

    A brake is no shaped command following the previous one, so there is no step for
    :func:`violations` to judge between them (its rates would read the motor controller's brake
    as an infinite deceleration); the history restarts from rest, which is what the brake
    leaves, and the next command is judged from there. The zero itself still goes through
    :func:`monitor_step` (zero after zero: inside every bound).
    """
    return MonitorState(previous=STOP, limits=limits, recovering=monitor.recovering)
