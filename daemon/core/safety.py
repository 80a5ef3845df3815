"""The safety envelope: the last gate before a command becomes a CAN ``WheelCommand``.

The paper's safety constraints (iii) and (iv) bound the blended command u = (1/n)[u_u +
(n - 1) u_c] (Eq:theControllerMainDefi). On top of them (controller-notes.md choice 3) the
daemon enforces hard limits that no controller parameter set can exceed: forward and reverse
speed, yaw rate, lateral acceleration |v omega| against tipping, each wheel's rim speed, the rim
speed of a turn on the spot, linear and angular acceleration and jerk. Choice 5: every stop is a
controlled stop that ends with ``Enable = 0`` (brake and hold). Choice 6: a NaN or an infinity
is a fault that starts such a stop from the last valid command.

Three parts, kept apart on purpose:

* :func:`gate` shapes every target into the envelope, tick by tick.
* :func:`controlled_stop_step` is the one stop used by every stop path; :func:`stop_deadline_s`
  and :func:`brake_deadline_s` are the deadlines the service monitors.
* :func:`violations` (with :func:`monitor_step` to carry its history) is an independent checker,
  written without any of the gate's helpers, that the service and the simulator run on every
  command sent.

Units are SI (m/s, rad/s, m/s^2, rad/s^2, m/s^3, rad/s^3). The vehicle is the paper's unicycle
(Eq:Kinematicofvehicle): the rims run at v -/+ omega l / 2.

Rules shared by the gate and the checker (each implements them on its own):

Elapsed time.
    ``dt_s`` is non-finite, below 1 us (the resolution of the ``t_us`` timestamps it is
    computed from) or not positive (time going backwards): no progress, the previous command is
    held unchanged. A non-finite ``dt_s`` is also a fault (NON_FINITE) and latches a controlled
    stop, which progresses on the next tick with a usable ``dt_s``. ``dt_s`` above
    ``Limits.max_step_s`` (a long gap) counts as ``max_step_s``: after a gap the chair resumes
    with one ordinary-sized step instead of a jump that the rate limits would otherwise allow.
    Holding is the only safe move without a clock; a clock that stops advancing for good is for
    the service's watchdog to catch.

Acceleration classes.
    The acceleration of a step is a = (v' - v) / dt. The step speeds up when |v'| > |v| (bound
    ``max_linear_accel_mps2``) and slows down otherwise (bound ``max_linear_decel_mps2``). The
    yaw axis has the single bound ``max_angular_accel_radps2``. Jerk is (a' - a) / dt.

Tightened limits.
    Limits can tighten under a moving chair (a reduced speed profile, a new configuration),
    and then the motion already committed under the old ones may not fit. From a change of the
    limits until the envelope holds again with its look-ahead (both axes could ramp their
    accelerations to zero without crossing a bound: :func:`holds_ahead`), and only then:

    * a command may lie outside a bound on v (forward, reverse) or on omega (yaw rate, spin
      rim) while that axis moves inward (|x'| < |x|) or stops an outward acceleration this
      step (sign(x') a <= 0 < sign(x') a_prev); outside a coupled bound (lateral, wheel rim)
      while no axis moves outward except by stopping its acceleration, and the bounded
      quantity shrinks or an axis stops accelerating outward;
    * the jerk limit may be exceeded by easing off: |a'| < |a| without a change of sign.

    Accelerations never exceed their bounds, not even then. The gate meets this by easing off
    an acceleration the new limits cannot carry (at once, if the jerk limit is too small to do
    it in time: a jolt is the lesser evil than a yaw or speed runaway), so a command is never
    further outside a bound than at the change, then braking as hard as the limits allow and
    landing jerk-limited on the bound from above (no dip below it, no overshoot through zero).
    The checker accepts exactly this and, outside such a window, no excess at all.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from dataclasses import dataclass

from daemon.core.command import STOP, Command
from daemon.core.params import param, spec_of, widest_hi
from daemon.core.vehicle import Vehicle, wheel_speeds_radps

MIN_STEP_S = 1e-6
"""Shorter steps (below the 1 us timestamp resolution) count as no progress."""

REARM_NEUTRAL = 1e-3
"""A latched fault clears only at standstill and with a target within this of zero (m/s, rad/s)."""

EPS = 1e-9
"""Absolute tolerance of the checker, in the SI unit of each quantity compared."""

EPS_REL = 1e-12
"""Relative tolerance of the checker's accelerations: rounding of (x' - x) / dt is about
ulp(x) / dt, so a' carries EPS + EPS_REL (|x| + |x'|) / dt of slack."""


# --------------------------------------------------------------------------------- limits


@dataclass(frozen=True, slots=True)
class Limits:
    """The hard envelope (choice 3). Defaults are WHILL Model C figures where WHILL gives one.

    The declared maxima (``hi``) are the chair's own: 6 km/h forward and at each rim, 2 km/h
    in reverse, 3.5 km/h at the rim on the spot, hence 2 x 0.9722 / 0.5 m = 3.89 rad/s of yaw on
    its 0.5 m track, and the motors' torque limit (15 rad/s^2 on the 0.133 m wheel, 2.0 m/s^2
    at the rim; twice that over the track for the yaw axis). No service configuration goes
    beyond them. ``sim_hi`` is how far the offline tools may lift a maximum with
    ``simulation.lift_limits`` (the evaluation's v_m up to 3.5 m/s); the gate's own sanity
    check of the limits it is handed uses these widest ranges (``_LIMIT_RANGES``). The jerk
    and lateral bounds have no WHILL figure: their ranges only keep a value sane.
    """

    max_forward_mps: float = param(
        1.6667,
        unit="m/s",
        lo=0.0,
        hi=1.6667,
        sim_hi=3.5,
        doc="forward speed limit (WHILL: 6 km/h)",
    )
    max_reverse_mps: float = param(
        0.5556,
        unit="m/s",
        lo=0.0,
        hi=0.5556,
        sim_hi=2.0,
        doc="reverse speed limit, as a magnitude (2 km/h)",
    )
    max_yaw_rate_radps: float = param(
        1.5, unit="rad/s", lo=0.0, hi=3.8888, sim_hi=6.0, doc="yaw rate limit"
    )
    max_linear_accel_mps2: float = param(
        0.8,
        unit="m/s^2",
        lo=0.05,
        hi=2.0,
        sim_hi=3.0,
        doc="acceleration limit while speeding up (|v| grows)",
    )
    max_linear_decel_mps2: float = param(
        1.5,
        unit="m/s^2",
        lo=0.1,
        hi=2.0,
        sim_hi=4.0,
        doc="deceleration limit while slowing down (|v| falls); at least stop_decel_mps2",
    )
    max_angular_accel_radps2: float = param(
        3.0,
        unit="rad/s^2",
        lo=0.1,
        hi=8.0,
        sim_hi=12.0,
        doc="angular acceleration limit, both directions",
    )
    max_linear_jerk_mps3: float = param(
        5.0, unit="m/s^3", lo=0.1, hi=50.0, doc="limit on the rate of change of acceleration"
    )
    max_angular_jerk_radps3: float = param(
        20.0, unit="rad/s^3", lo=0.5, hi=200.0, doc="limit on the rate of change of yaw accel."
    )
    max_lateral_accel_mps2: float = param(
        1.0, unit="m/s^2", lo=0.0, hi=4.0, doc="bound on |v omega| (centripetal) against tipping"
    )
    max_wheel_rim_mps: float = param(
        1.6667,
        unit="m/s",
        lo=0.0,
        hi=1.6667,
        sim_hi=3.5,
        doc="each wheel's rim speed |v -/+ omega l/2|; at least the forward and reverse limits",
    )
    max_spin_rim_mps: float = param(
        0.9722,
        unit="m/s",
        lo=0.0,
        hi=0.9722,
        doc="rotational part of the rim speed, |omega| l/2 (a turn on the spot; WHILL 3.5 km/h)",
    )
    stop_decel_mps2: float = param(
        1.0,
        unit="m/s^2",
        lo=0.1,
        hi=2.0,
        sim_hi=4.0,
        doc="deceleration of every controlled stop (choice 5)",
    )
    max_step_s: float = param(
        0.1,
        unit="s",
        lo=0.05,
        hi=1.0,
        doc="longer gaps between ticks count as this long (at least the slowest tick period)",
    )


def check_consistency(limits: Limits) -> list[str]:
    """Cross-field rules of :class:`Limits` (ranges are checked from the declarations).

    One message per broken rule, naming the keys. NaN fails every rule it takes part in.
    """
    problems: list[str] = []
    lim = limits
    if not lim.stop_decel_mps2 <= lim.max_linear_decel_mps2:
        problems.append(
            f"stop_decel_mps2 ({lim.stop_decel_mps2:g}) must not exceed max_linear_decel_mps2 "
            f"({lim.max_linear_decel_mps2:g}): a controlled stop must stay inside the envelope"
        )
    if not lim.max_spin_rim_mps <= lim.max_wheel_rim_mps:
        problems.append(
            f"max_spin_rim_mps ({lim.max_spin_rim_mps:g}) must not exceed max_wheel_rim_mps "
            f"({lim.max_wheel_rim_mps:g}): a wheel turning on the spot is still a wheel"
        )
    for key in ("max_forward_mps", "max_reverse_mps"):
        value = getattr(lim, key)
        if not value <= lim.max_wheel_rim_mps:
            problems.append(
                f"{key} ({value:g}) must not exceed max_wheel_rim_mps "
                f"({lim.max_wheel_rim_mps:g}): driving straight puts each rim at that speed"
            )
    return problems


def scale_limits(limits: Limits, *, speed: float, yaw: float, accel: float) -> Limits:
    """Limits of a speed profile, scales in (0, 1] (``daemon.config.sections.Profile``).

    Speeds (forward, reverse, wheel and spin rim) scale with ``speed``, the yaw rate with
    ``yaw``, the accelerations with ``accel``, the stop deceleration included, so that
    stop_decel <= max_linear_decel still holds. Lateral acceleration (a tipping bound) and jerk
    stay: a profile only ever tightens. Scales outside (0, 1] or non-finite are taken as 1.
    """

    def clean(scale: float) -> float:
        return scale if math.isfinite(scale) and 0.0 < scale <= 1.0 else 1.0

    s, y, a = clean(speed), clean(yaw), clean(accel)
    return dataclasses.replace(
        limits,
        max_forward_mps=limits.max_forward_mps * s,
        max_reverse_mps=limits.max_reverse_mps * s,
        max_wheel_rim_mps=limits.max_wheel_rim_mps * s,
        max_spin_rim_mps=limits.max_spin_rim_mps * s,
        max_yaw_rate_radps=limits.max_yaw_rate_radps * y,
        max_linear_accel_mps2=max(limits.max_linear_accel_mps2 * a, 0.05),
        max_linear_decel_mps2=max(limits.max_linear_decel_mps2 * a, 0.1),
        max_angular_accel_radps2=max(limits.max_angular_accel_radps2 * a, 0.1),
        stop_decel_mps2=max(limits.stop_decel_mps2 * a, 0.1),
    )


# The widest ranges any configuration can reach (simulation.lift_limits included): the gate
# cannot know whether it drives a chair; the chair's maxima are enforced at load.
_LIMIT_RANGES = tuple(
    (f.name, spec.lo, widest_hi(spec))
    for f in dataclasses.fields(Limits)
    if (spec := spec_of(f)) is not None
)


def _limits_usable(limits: Limits) -> bool:
    for name, lo, hi in _LIMIT_RANGES:
        value = getattr(limits, name)
        if not isinstance(value, int | float) or not math.isfinite(value):
            return False
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            return False
    return not check_consistency(limits)


def _vehicle_usable(vehicle: Vehicle) -> bool:
    values = (vehicle.track_m, vehicle.left_radius_m, vehicle.right_radius_m)
    return all(math.isfinite(x) and x > 0.0 for x in values)


# ---------------------------------------------------------------------------- results


class EnvelopeLimit(enum.StrEnum):
    """One limit of the envelope: the code of a clip (gate) or of a violation (checker)."""

    SPEED_FORWARD = "speed_forward"
    SPEED_REVERSE = "speed_reverse"
    YAW_RATE = "yaw_rate"
    LATERAL_ACCEL = "lateral_accel"
    WHEEL_RIM = "wheel_rim"
    SPIN_RIM = "spin_rim"
    LINEAR_ACCEL = "linear_accel"
    LINEAR_DECEL = "linear_decel"
    ANGULAR_ACCEL = "angular_accel"
    LINEAR_JERK = "linear_jerk"
    ANGULAR_JERK = "angular_jerk"
    NON_FINITE = "non_finite"


class SafetyFault(enum.StrEnum):
    """Why the gate is running a latched controlled stop."""

    NONE = "none"
    NON_FINITE = "non_finite"
    """A NaN or infinity in the target, in dt_s or in the carried state."""
    INVALID_LIMITS = "invalid_limits"
    """Limits outside their widest declared ranges (``_LIMIT_RANGES``) or inconsistent, or an
    unusable Vehicle: the stop then runs on the built-in ``Limits()`` and ``Vehicle()``."""


@dataclass(frozen=True, slots=True)
class GateState:
    """What the gate carries between ticks: its last output and that step's accelerations.

    ``fault`` is latched: while it is not NONE every tick is a controlled-stop step. It clears
    when the chair is stopped and the target is neutral (within ``REARM_NEUTRAL`` of zero), so
    the chair never drives off by itself when a fault goes away: the user re-centres first.
    """

    command: Command = STOP
    accel_mps2: float = 0.0
    alpha_radps2: float = 0.0
    fault: SafetyFault = SafetyFault.NONE


@dataclass(frozen=True, slots=True)
class GateResult:
    """One gated tick.

    ``command`` goes on the bus as ``left_radps``/``right_radps`` (the wheels' angular speeds,
    ``daemon.core.vehicle.wheel_speeds_radps``). ``stopped``: the command is exactly zero, so the
    caller
    sends ``Enable = 0`` (brake and hold, never freewheel); otherwise ``Enable = 1``. ``clips``
    names the limits that changed the target this tick (the service counts ``envelope_clips``).
    ``fault`` is the latched fault (NONE when driving normally), ``dt_used_s`` the step that was
    actually applied (0 when held, see the module docstring).
    """

    command: Command
    left_radps: float
    right_radps: float
    state: GateState
    clips: frozenset[EnvelopeLimit]
    fault: SafetyFault
    stopped: bool
    dt_used_s: float


@dataclass(frozen=True, slots=True)
class Violation:
    """One way a command leaves the envelope: the measured ``value`` and the ``limit``."""

    kind: EnvelopeLimit
    value: float
    limit: float


# -------------------------------------------------------------- the gate: target shaping


def _step_s(dt_s: float, limits: Limits) -> float:
    if not math.isfinite(dt_s) or dt_s < MIN_STEP_S:
        return 0.0
    return min(dt_s, limits.max_step_s)


def envelope_target(
    target: Command, limits: Limits, vehicle: Vehicle
) -> tuple[Command, frozenset[EnvelopeLimit]]:
    """The target scaled into the static envelope, and the limits that scaled it.

    Every bound scales the whole vector (v, omega) by one factor, so the curvature omega / v,
    i.e. the path the user steers, is kept and only the speed along it falls. For the lateral
    bound this is the choice "slow down rather than widen the turn": cutting omega alone would
    keep the speed but carry the chair outside the turn the user asked for (towards the wall
    they are steering round); cutting v alone would tighten the turn. Scaling both honours the
    user's path and bounds |v omega| (which falls with the square of the factor). Speed, yaw
    rate and spin rim are applied first, then the rims (via ``wheel_speeds_radps``) and the
    lateral bound on the already bounded vector (no overflow for huge targets). Finite input.
    """
    v, w = target.v_mps, target.omega_radps
    half_track_m = vehicle.track_m / 2.0
    clips: set[EnvelopeLimit] = set()
    factor = 1.0
    candidates = (
        (v, limits.max_forward_mps, EnvelopeLimit.SPEED_FORWARD),
        (-v, limits.max_reverse_mps, EnvelopeLimit.SPEED_REVERSE),
        (abs(w), limits.max_yaw_rate_radps, EnvelopeLimit.YAW_RATE),
        (abs(w) * half_track_m, limits.max_spin_rim_mps, EnvelopeLimit.SPIN_RIM),
    )
    for value, bound, kind in candidates:
        if value > bound:
            factor = min(factor, bound / value)
            clips.add(kind)
    v, w = v * factor, w * factor
    left_radps, right_radps = wheel_speeds_radps(Command(v, w), vehicle)
    rim_mps = max(
        abs(left_radps * vehicle.left_radius_m), abs(right_radps * vehicle.right_radius_m)
    )
    second = 1.0
    if rim_mps > limits.max_wheel_rim_mps:
        second = limits.max_wheel_rim_mps / rim_mps
        clips.add(EnvelopeLimit.WHEEL_RIM)
    lateral = abs(v * w)
    if lateral > limits.max_lateral_accel_mps2:
        second = min(second, math.sqrt(limits.max_lateral_accel_mps2 / lateral))
        clips.add(EnvelopeLimit.LATERAL_ACCEL)
    v, w = v * second, w * second
    # Rounding of the products must not leave the box by an ulp.
    v = min(max(v, -limits.max_reverse_mps), limits.max_forward_mps)
    w_max = min(limits.max_yaw_rate_radps, limits.max_spin_rim_mps / half_track_m)
    w = min(max(w, -w_max), w_max)
    return Command(v, w), frozenset(clips)


# -------------------------------------------------------------- the gate: one axis step
#
# Each axis (v, then omega) is a double integrator driven by jerk. Its "stopping point" is
# where x ends if its acceleration a is ramped to zero at the jerk limit J right away:
# x + a |a| / (2 J). The gate keeps the stopping point (not only x) inside the bounds, which
# makes every tick feasible again on the next one: ramping a towards zero by J dt never moves
# the stopping point outwards (it moves by -J dt^2 / 2), whatever the later dt. Braking and
# landing both come from aiming the stopping point: the same formula aims at the target.


class _Bind(enum.Enum):
    NONE = 0
    UPPER = 1
    LOWER = 2
    ZERO_WALL = 3
    JERK = 4
    ACCEL_OUT = 5
    ACCEL_IN = 6


@dataclass(frozen=True, slots=True)
class _AxisLimits:
    jerk: float
    accel_out: float  # while |x| grows
    accel_in: float  # while |x| falls: the envelope's limit
    profile_in: float  # while |x| falls: what this motion prefers (the stop's decel), <= accel_in
    zero_wall: bool


def _aim(x: float, goal: float, h: float, jerk: float) -> float:
    """The a' with x + a' h + a'|a'|/(2J) = goal; with h = dt, the step whose stopping point
    x' + a'|a'|/(2J) is ``goal``.

    That continuous stopping point bounds how far the axis still goes for *any* later sequence
    of steps (a staircase ramp lies under the straight one), so the hard bounds use it. The
    left side grows strictly with a', so the root is unique; this is its cancellation-free form
    2 d / (h + sqrt(h^2 + 2 |d| / J)), d = goal - x.
    """
    d = goal - x
    mag = abs(d)
    return math.copysign(2.0 * mag / (h + math.sqrt(h * h + 2.0 * mag / jerk)), d)


def _track(x: float, target: float, dt: float, jerk: float) -> float:
    """The tracking aim: the a' whose discrete stopping point at this dt is ``target``.

    Ramping |a'| down by J dt per step, with u = |a'| / (J dt) = m + f (m whole, 0 <= f < 1),
    travels J dt^2 (m u - m (m+1)/2) beyond x'; with x' = x + a' dt the stopping point is
    x + sign(a') J dt^2 (u (m+1) - m (m+1)/2), continuous and increasing in a', linear between
    whole u. Solved exactly: q = |d| / (J dt^2), m the largest whole number with m (m+1)/2 <= q,
    u = (q + m (m+1)/2) / (m + 1). At a steady dt the axis lands on the target in the fewest
    steps and never overshoots it. Only the target uses it: the bounds need a stopping point
    that holds for any later dt (``_aim`` with h = dt).
    """
    d = target - x
    q = abs(d) / (jerk * dt * dt)
    if q > 1e12:
        return _aim(x, target, dt / 2.0, jerk)  # far away: the same to 1e-6, without overflow
    m = math.floor((math.sqrt(8.0 * q + 1.0) - 1.0) / 2.0)
    while m * (m + 1) / 2.0 > q:  # guard the square root's rounding
        m -= 1
    while (m + 1) * (m + 2) / 2.0 <= q:
        m += 1
    u = (q + m * (m + 1) / 2.0) / (m + 1)
    return math.copysign(u * jerk * dt, d)


def _zero_wall_lower(x: float, dt: float, jerk: float, accel_out: float) -> float:
    """Lowest a' for x > 0 such that the axis can reach zero with |a| <= accel_out.

    Slowing down may use accel_in > accel_out, but once through zero the same acceleration
    speeds the axis up the other way, where only accel_out is allowed. So a' < -accel_out is
    allowed only while x' >= (a'^2 - accel_out^2) / (2 J), the speed lost while the jerk limit
    brings |a| back to accel_out. Solved for a': the smaller root of that quadratic.
    """
    if x < accel_out * dt:
        return -accel_out
    jdt = jerk * dt
    return jdt - math.sqrt(jdt * jdt + 2.0 * jerk * x + accel_out * accel_out)


def _stopping_magnitude(x: float, a: float, jerk: float) -> float:
    """The largest |x| on the way to the stopping point (the path there is monotone)."""
    return max(abs(x), abs(x + a * abs(a) / (2.0 * jerk)))


def _accel_class(x: float, dt: float, accel_out: float, accel_in: float) -> tuple[float, float]:
    """The a' allowed by the acceleration class of the step (module docstring).

    |x'| > |x| speeds up (``accel_out``); otherwise it slows down (``accel_in``). a' beyond
    -accel_out (for x > 0) is a slowing step only if x' keeps its sign, hence the -x/dt guard.
    """
    if x > 0.0:
        return max(-accel_in, min(-accel_out, -x / dt)), accel_out
    if x < 0.0:
        return -accel_out, min(accel_in, max(accel_out, -x / dt))
    return -accel_out, accel_out


def _axis_step(
    x: float,
    a: float,
    target: float,
    upper: float,
    lower_mag: float,
    dt: float,
    lim: _AxisLimits,
) -> tuple[float, float, _Bind, _Bind]:
    """One step of one axis toward ``target`` within [-lower_mag, upper].

    Returns (x', a', positional bind, rate bind). The target is aimed at; the bounds on the
    stopping point override it (over a bound the stopping point is aimed at the bound: brake as
    hard as allowed, then land on it from above). The rate limits then pick a', in this order
    of preference, from the first range that can still meet the bounds on the stopping point:
    the jerk window within the motion's own acceleration profile, the jerk window within the
    envelope's acceleration limits, and last the envelope's acceleration limits with easing off
    towards zero acceleration allowed beyond the jerk limit. The last one is reached only when
    the limits tightened under a moving chair (the committed motion no longer fits): there a
    jolt of easing off is the lesser evil than letting a small jerk limit carry the chair far
    beyond a speed or yaw bound. If no range can meet the bounds, a' is the nearest point of the
    last one (maximum effort).
    """
    jerk = lim.jerk
    a_track = _track(x, target, dt, jerk)
    a_up = _aim(x, upper, dt, jerk)
    a_lo = _aim(x, -lower_mag, dt, jerk)
    up_bind, lo_bind = _Bind.UPPER, _Bind.LOWER
    if lim.zero_wall and lim.accel_in > lim.accel_out:
        if x > 0.0:
            wall = _zero_wall_lower(x, dt, jerk, lim.accel_out)
            if wall > a_lo:
                a_lo, lo_bind = wall, _Bind.ZERO_WALL
        elif x < 0.0:
            wall = -_zero_wall_lower(-x, dt, jerk, lim.accel_out)
            if wall < a_up:
                a_up, up_bind = wall, _Bind.ZERO_WALL
    if a_lo <= a_up:
        a_pos = min(max(a_track, a_lo), a_up)
        need_lo, need_hi = a_lo, a_up
    else:
        # Both sides cannot hold (only after limits tightened): the side the axis is on wins.
        side = x if x != 0.0 else a
        a_pos = a_up if side >= 0.0 else a_lo
        need_lo = need_hi = a_pos
    tol = 1e-9 * max(1.0, abs(a_track))
    # A clip of the target, not the look-ahead's margin on the way to a target inside bounds.
    pos_bind = _Bind.NONE
    if a_pos < a_track - tol and (target > upper or up_bind is _Bind.ZERO_WALL):
        pos_bind = up_bind
    elif a_pos > a_track + tol and (target < -lower_mag or lo_bind is _Bind.ZERO_WALL):
        pos_bind = lo_bind

    jdt = jerk * dt
    w_lo, w_hi = a - jdt, a + jdt
    ease_lo = min(w_lo, 0.0) if a > 0.0 else w_lo
    ease_hi = max(w_hi, 0.0) if a < 0.0 else w_hi
    p_lo, p_hi = _accel_class(x, dt, lim.accel_out, lim.profile_in)
    e_lo, e_hi = _accel_class(x, dt, lim.accel_out, lim.accel_in)
    ranges = (
        (max(w_lo, p_lo), min(w_hi, p_hi)),
        (max(w_lo, e_lo), min(w_hi, e_hi)),
        (max(ease_lo, e_lo), min(ease_hi, e_hi)),  # never empty: it holds a' = 0 or a itself
    )
    f_lo, f_hi = ranges[-1]
    for f_lo, f_hi in ranges:
        if f_lo <= f_hi and f_lo <= need_hi and f_hi >= need_lo:
            break
    if (f_lo, f_hi) == ranges[0]:
        a_land = (target - x) / dt
        inside = -lower_mag <= target <= upper
        slack = 1e-12 * max(1.0, abs(a))  # rounding of the aim; far inside the checker's EPS
        if (
            inside
            and f_lo - slack <= a_land <= f_hi + slack
            and (
                (a_lo - slack <= a_land <= a_up + slack and abs(a_land) <= jdt)
                or abs(a_land) <= jerk * MIN_STEP_S
            )
        ):
            # Land exactly: aiming alone only converges geometrically. On a bound the
            # continuous stopping point never allows a' != 0 at the bound, so there the last
            # step must be below J * MIN_STEP_S, which any later (progressing) step can undo.
            return target, (target - x) / dt, pos_bind, _Bind.NONE
    a_new = min(max(a_pos, f_lo), f_hi)
    rate_bind = _Bind.NONE
    if abs(a_new - a_pos) > tol:
        if a_new in (w_lo, w_hi):
            rate_bind = _Bind.JERK
        elif abs(a_new) in (lim.accel_in, lim.profile_in):
            rate_bind = _Bind.ACCEL_IN
        else:
            rate_bind = _Bind.ACCEL_OUT
    x_new = x + a_new * dt
    return x_new, (x_new - x) / dt, pos_bind, rate_bind


def _drive_step(
    target: Command,
    state: GateState,
    dt: float,
    checked: _Checked,
    linear: _AxisLimits,
) -> tuple[Command, float, float, set[EnvelopeLimit]]:
    """Yaw first, then speed: the envelope's coupled bounds (lateral, wheel rims) are shared.

    Omega may use what v's stopping magnitude leaves, then v what omega's stopping magnitude
    leaves. Both stay inside the coupled bounds at every instant of their own braking paths,
    and those bounds only ever get looser as |v| or |omega| falls, so the pair is feasible on
    the next tick too. Yaw goes first because it is the user's steering; speed yields.
    ``linear`` is the speed axis's limits with the motion's own deceleration profile
    (``checked.linear_drive`` or ``checked.linear_stop``). Each bound below is the first
    smallest of its candidates, in the order listed (ties go to the earlier one).
    """
    half = checked.half_track_m
    lim = checked.limits
    v, a = state.command.v_mps, state.accel_mps2
    w, alpha = state.command.omega_radps, state.alpha_radps2
    clips: set[EnvelopeLimit] = set()

    v_reach = _stopping_magnitude(v, a, lim.max_linear_jerk_mps3)
    # Candidates: yaw rate, spin rim, wheel rim, lateral acceleration (while v reaches > 0).
    w_max, w_kind = lim.max_yaw_rate_radps, EnvelopeLimit.YAW_RATE
    bound = checked.spin_radps
    if bound < w_max:
        w_max, w_kind = bound, EnvelopeLimit.SPIN_RIM
    bound = max(0.0, (lim.max_wheel_rim_mps - v_reach) / half)
    if bound < w_max:
        w_max, w_kind = bound, EnvelopeLimit.WHEEL_RIM
    if v_reach > 0.0:
        bound = lim.max_lateral_accel_mps2 / v_reach
        if bound < w_max:
            w_max, w_kind = bound, EnvelopeLimit.LATERAL_ACCEL
    w_new, alpha_new, w_pos, w_rate = _axis_step(
        w, alpha, target.omega_radps, w_max, w_max, dt, checked.angular
    )
    if w_pos is not _Bind.NONE:
        clips.add(w_kind)
    if w_rate is _Bind.JERK:
        clips.add(EnvelopeLimit.ANGULAR_JERK)
    elif w_rate is not _Bind.NONE:
        clips.add(EnvelopeLimit.ANGULAR_ACCEL)

    w_reach = _stopping_magnitude(w_new, alpha_new, lim.max_angular_jerk_radps3)
    # Candidates: the speed limit of the direction, then wheel rim and lateral acceleration,
    # which both directions share.
    rim = max(0.0, lim.max_wheel_rim_mps - w_reach * half)
    lateral = lim.max_lateral_accel_mps2 / w_reach if w_reach > 0.0 else math.inf
    up, up_kind = lim.max_forward_mps, EnvelopeLimit.SPEED_FORWARD
    lo, lo_kind = lim.max_reverse_mps, EnvelopeLimit.SPEED_REVERSE
    if rim < up:
        up, up_kind = rim, EnvelopeLimit.WHEEL_RIM
    if rim < lo:
        lo, lo_kind = rim, EnvelopeLimit.WHEEL_RIM
    if w_reach > 0.0:
        if lateral < up:
            up, up_kind = lateral, EnvelopeLimit.LATERAL_ACCEL
        if lateral < lo:
            lo, lo_kind = lateral, EnvelopeLimit.LATERAL_ACCEL
    v_new, a_new, v_pos, v_rate = _axis_step(v, a, target.v_mps, up, lo, dt, linear)
    if v_pos is _Bind.UPPER:
        clips.add(up_kind)
    elif v_pos is _Bind.LOWER:
        clips.add(lo_kind)
    elif v_pos is _Bind.ZERO_WALL:
        clips.add(EnvelopeLimit.LINEAR_ACCEL)
    if v_rate is _Bind.JERK:
        clips.add(EnvelopeLimit.LINEAR_JERK)
    elif v_rate is _Bind.ACCEL_IN:
        clips.add(EnvelopeLimit.LINEAR_DECEL)
    elif v_rate is _Bind.ACCEL_OUT:
        clips.add(EnvelopeLimit.LINEAR_ACCEL)
    return Command(v_new, w_new), a_new, alpha_new, clips


# ------------------------------------------------------------------ the gate: the tick


@dataclass(frozen=True, slots=True)
class _Checked:
    """Limits and vehicle found usable (``_limits_usable``, ``_vehicle_usable``), with what the
    gate derives from them every tick: computed once per pair by ``_checked``."""

    limits: Limits
    vehicle: Vehicle
    half_track_m: float
    spin_radps: float
    """The yaw rate of the spin-rim bound, max_spin_rim_mps / (track / 2)."""
    angular: _AxisLimits
    linear_drive: _AxisLimits
    """The speed axis while driving: the motion's deceleration is the envelope's."""
    linear_stop: _AxisLimits
    """The speed axis in a controlled stop: the stop's deceleration."""


def _prepare(limits: Limits, vehicle: Vehicle) -> _Checked:
    half = vehicle.track_m / 2.0
    lim = limits

    def linear(decel_mps2: float) -> _AxisLimits:
        return _AxisLimits(
            jerk=lim.max_linear_jerk_mps3,
            accel_out=lim.max_linear_accel_mps2,
            accel_in=lim.max_linear_decel_mps2,
            profile_in=min(decel_mps2, lim.max_linear_decel_mps2),
            zero_wall=True,
        )

    return _Checked(
        limits=limits,
        vehicle=vehicle,
        half_track_m=half,
        spin_radps=lim.max_spin_rim_mps / half,
        angular=_AxisLimits(
            jerk=lim.max_angular_jerk_radps3,
            accel_out=lim.max_angular_accel_radps2,
            accel_in=lim.max_angular_accel_radps2,
            profile_in=lim.max_angular_accel_radps2,
            zero_wall=False,
        ),
        linear_drive=linear(lim.max_linear_decel_mps2),
        linear_stop=linear(lim.stop_decel_mps2),
    )


# The last pair found usable. Validating the same limits and vehicle on every tick was a tenth
# of the gate: Limits and Vehicle are frozen, so the very same objects (the tick hands the gate
# the same cached Limits tick after tick) need no second look. A different object is validated
# in full, whatever its values; only a pair that passed is remembered. One slot, replaced
# whole, so a reader in another thread sees either pair, never a mix.
_last_checked: list[_Checked | None] = [None]


def _checked(limits: Limits, vehicle: Vehicle) -> _Checked | None:
    """The prepared pair, or None when the limits or the vehicle are not usable."""
    known = _last_checked[0]
    if known is not None and known.limits is limits and known.vehicle is vehicle:
        return known
    if not (_limits_usable(limits) and _vehicle_usable(vehicle)):
        return None
    known = _prepare(limits, vehicle)
    _last_checked[0] = known
    return known


def _state_finite(state: GateState) -> bool:
    return (
        state.command.is_finite()
        and math.isfinite(state.accel_mps2)
        and math.isfinite(state.alpha_radps2)
    )


def _at_rest(state: GateState) -> bool:
    return state.command == STOP


def _result(
    state: GateState,
    vehicle: Vehicle,
    clips: set[EnvelopeLimit] | frozenset[EnvelopeLimit],
    dt: float,
) -> GateResult:
    left_radps, right_radps = wheel_speeds_radps(state.command, vehicle)
    return GateResult(  # positional, in field order (tests/core/test_perf_fields.py)
        state.command,  # command
        left_radps,  # left_radps
        right_radps,  # right_radps
        state,  # state
        frozenset(clips),  # clips
        state.fault,  # fault
        _at_rest(state),  # stopped
        dt,  # dt_used_s
    )


def _tick(
    target: Command | None,
    state: GateState,
    dt_s: float,
    limits: Limits,
    vehicle: Vehicle,
) -> GateResult:
    """The gate (target given) or a controlled stop (target None), with fault handling."""
    fault = SafetyFault.NONE
    if not _state_finite(state):
        # A corrupt state has no "last valid command" to stop from: start from rest.
        state = GateState()
        fault = SafetyFault.NON_FINITE
    checked = _checked(limits, vehicle)
    if checked is None:
        limits_ok, vehicle_ok = _limits_usable(limits), _vehicle_usable(vehicle)
        limits = limits if limits_ok else Limits()
        vehicle = vehicle if vehicle_ok else Vehicle()
        checked = _prepare(limits, vehicle)
        fault = fault if fault is not SafetyFault.NONE else SafetyFault.INVALID_LIMITS
    finite_target = target is None or target.is_finite()
    if fault is SafetyFault.NONE and not (finite_target and math.isfinite(dt_s)):
        fault = SafetyFault.NON_FINITE
    latched = fault if fault is not SafetyFault.NONE else state.fault
    if (
        target is not None
        and fault is SafetyFault.NONE
        and latched is not SafetyFault.NONE
        and _at_rest(state)
        and abs(target.v_mps) <= REARM_NEUTRAL
        and abs(target.omega_radps) <= REARM_NEUTRAL
    ):
        latched = SafetyFault.NONE
    dt = _step_s(dt_s, limits)
    if dt == 0.0:
        return _result(dataclasses.replace(state, fault=latched), vehicle, frozenset(), 0.0)
    if target is None or latched is not SafetyFault.NONE:
        # A stop is its own profile: nothing of a target is clipped, so no clips are reported.
        command, a, alpha, _ = _drive_step(STOP, state, dt, checked, checked.linear_stop)
        clips: set[EnvelopeLimit] = set()
    else:
        shaped, clips_static = envelope_target(target, limits, vehicle)
        command, a, alpha, clips = _drive_step(shaped, state, dt, checked, checked.linear_drive)
        clips |= clips_static
    new_state = GateState(command, a, alpha, latched)  # positional, in field order
    return _result(new_state, vehicle, clips, dt)


def gate(
    target: Command, state: GateState, dt_s: float, limits: Limits, vehicle: Vehicle
) -> GateResult:
    """Shape ``target`` into the envelope for one tick of ``dt_s`` seconds. Never raises.

    1. The target is scaled into the static envelope (:func:`envelope_target`: speed, yaw
       rate, spin rim, wheel rims, lateral acceleration), one factor for the whole vector so
       the curvature, the user's path, is kept and only the speed along it falls.
    2. Each axis (yaw first, then speed) moves from the previous output toward it under its
       jerk and acceleration limits (rate limits relative to the previous output, with
       ``dt_s``), with the asymmetric linear limits (speeding up vs slowing down) and a look
       ahead that keeps the stopping point of each axis, and of the pair for the coupled
       bounds, inside the absolute bounds, so the rate-limited output still satisfies every
       absolute bound (see the module docstring for tightened limits). Braking harder than
       the speeding-up limit is eased off before v goes through zero (past zero the same
       acceleration speeds the chair up backwards), so a reversal never starts harder than
       ``max_linear_accel_mps2``.
    3. Non-finite target or ``dt_s``: fault NON_FINITE, latched controlled stop from the last
       output (:func:`controlled_stop_step`). Limits or vehicle unusable: INVALID_LIMITS,
       controlled stop on the defaults. The latch clears at standstill with a neutral target.

    ``dt_s`` <= 0, below 1 us or non-finite: the previous output is held (no progress);
    above ``limits.max_step_s``: counts as ``max_step_s``.
    """
    return _tick(target, state, dt_s, limits, vehicle)


def controlled_stop_step(
    state: GateState, dt_s: float, limits: Limits, vehicle: Vehicle
) -> GateResult:
    """One tick of the controlled stop (choice 5), the one every stop path uses. Never raises.

    v decelerates at ``stop_decel_mps2`` with the jerk limit ``max_linear_jerk_mps3`` and lands
    on zero jerk-limited; omega, independently, at ``max_angular_accel_radps2`` and
    ``max_angular_jerk_radps3``. Omega is not tied to v to keep the curvature: from an
    arbitrary state (say v decelerating, omega still rising) the jerk limits make an exact
    curvature-keeping stop impossible, and a spin on the spot has no curvature to keep. Once any
    outward acceleration is cut, |v| and |omega| only fall, so the lateral acceleration and the
    rim speeds only fall too. The stop keeps every envelope limit (stop_decel <= the
    deceleration limit). ``stopped`` is set once the command is exactly zero: the caller then sends
    ``Enable = 0``, brake and hold. The stop always starts from ``state.command``, the last
    command sent, and the time rule of the module docstring applies.
    """
    return _tick(None, state, dt_s, limits, vehicle)


def brake_step(state: GateState) -> GateResult:
    """The brake: zero at once and ``stopped``, so the caller sends ``Enable = 0``. Never raises.

    The stop of a fault whose hazard grows while a ramp runs (``daemon.core.faults.Stop.BRAKE``): a
    wheel that no longer follows its command pivots the chair for as long as the other wheel
    still turns, and the controlled stop (1 m/s^2) slows the good wheel more gently than a
    stalled one brakes, so the pivot would grow during it. ``Enable = 0`` is the motor
    controller's brake and hold (choice 5): both wheels decelerate together at its own brake
    rate. That deceleration is the motor controller's, not a command the envelope shapes, so
    the gate restarts from rest (zero command and accelerations, its latched ``fault`` kept):
    where the wheels will be when the daemon next commands them. Deadline, detection to
    standstill: |v| / the brake deceleration + 3 tau + one tick (the motor controller's own
    brake of :func:`brake_deadline_s` without its 100 ms of command silence).
    Both wheel speeds are exactly 0 whatever the geometry, so no ``Vehicle`` is needed.
    """
    rest = GateState(fault=state.fault)
    return GateResult(
        command=STOP,
        left_radps=0.0,
        right_radps=0.0,
        state=rest,
        clips=frozenset(),
        fault=state.fault,
        stopped=True,
        dt_used_s=0.0,
    )


# ---------------------------------------------------------------------------- deadlines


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


def _landing_allowance_s(decel: float, jerk: float, tick_s: float) -> float:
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
    :func:`_landing_allowance_s` on top: a stop towards a speed limit of (nearly) zero across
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
    # The zero wall (see _zero_wall_lower) holds the discrete ramp back only when the stop
    # decelerates harder than the speeding-up limit and the ticks are coarse for the jerk.
    zero_wall_binds = accel < decel and jerk * tick_s * decel > accel * accel
    if on_zero_bound or zero_wall_binds:
        linear += _landing_allowance_s(decel, jerk, tick_s)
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


# ---------------------------------------------------------------------------- the checker
#
# Written apart from the gate on purpose: it shares no helper with it and reads in one go.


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
    held with its look-ahead since; only then does the tightened-limits rule of the module
    docstring excuse a command outside a bound. :func:`monitor_step` carries all three. The time
    rule and the acceleration classes are those of the module docstring. Tolerance: ``EPS`` on
    every bound, plus ``EPS_REL (|x| + |x'|) / dt`` on accelerations.
    """
    lim = limits
    v, w = command.v_mps, command.omega_radps
    if not (math.isfinite(v) and math.isfinite(w)):
        return [Violation(EnvelopeLimit.NON_FINITE, v if not math.isfinite(v) else w, 0.0)]
    pv, pw = previous.v_mps, previous.omega_radps
    pa, palpha = previous_accel_mps2, previous_alpha_radps2
    history = all(math.isfinite(x) for x in (pv, pw, pa, palpha))
    dt = dt_s if math.isfinite(dt_s) and dt_s >= MIN_STEP_S else 0.0
    dt = min(dt, lim.max_step_s)
    moving = history and dt > 0.0
    held = history and dt == 0.0 and v == pv and w == pw
    a = (v - pv) / dt if moving else 0.0
    alpha = (w - pw) / dt if moving else 0.0
    eps_a = EPS + EPS_REL * (abs(v) + abs(pv)) / dt if moving else EPS
    eps_al = EPS + EPS_REL * (abs(w) + abs(pw)) / dt if moving else EPS

    def eased(x: float, acc: float, prev_acc: float, eps: float) -> bool:
        # An outward acceleration (along x') stopped this step.
        s = math.copysign(1.0, x) if x != 0.0 else 0.0
        return moving and s * prev_acc > 0.0 and s * acc <= eps

    ease_v = eased(v, a, pa, eps_a)
    ease_w = eased(w, alpha, palpha, eps_al)
    excuse = recovering and history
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
            found.append(Violation(kind, value, bound))

    def rim_mps(cmd: Command) -> float:
        left_radps, right_radps = wheel_speeds_radps(cmd, vehicle)
        return max(
            abs(left_radps * vehicle.left_radius_m), abs(right_radps * vehicle.right_radius_m)
        )

    axes_in = (abs(v) <= abs(pv) or ease_v) and (abs(w) <= abs(pw) or ease_w)
    coupled = (
        (EnvelopeLimit.LATERAL_ACCEL, abs(v * w), abs(pv * pw), lim.max_lateral_accel_mps2),
        (
            EnvelopeLimit.WHEEL_RIM,
            rim_mps(command),
            rim_mps(previous) if history else 0.0,
            lim.max_wheel_rim_mps,
        ),
    )
    for kind, value, before, bound in coupled:
        excused = excuse and (held or (moving and axes_in and (value < before or ease_v or ease_w)))
        if value > bound + EPS and not excused:
            found.append(Violation(kind, value, bound))

    if history and dt == 0.0 and not held:
        if v != pv:
            found.append(Violation(EnvelopeLimit.LINEAR_ACCEL, math.inf, 0.0))
        if w != pw:
            found.append(Violation(EnvelopeLimit.ANGULAR_ACCEL, math.inf, 0.0))
    if not moving:
        return found

    speeding = abs(v) > abs(pv)
    a_bound = lim.max_linear_accel_mps2 if speeding else lim.max_linear_decel_mps2
    if abs(a) > a_bound + eps_a:
        kind = EnvelopeLimit.LINEAR_ACCEL if speeding else EnvelopeLimit.LINEAR_DECEL
        found.append(Violation(kind, a, a_bound))
    if abs(alpha) > lim.max_angular_accel_radps2 + eps_al:
        found.append(Violation(EnvelopeLimit.ANGULAR_ACCEL, alpha, lim.max_angular_accel_radps2))
    # Easing off (|a| falling, no sign change) faster than the jerk limit: only in recovery.
    ease_a = excuse and a * pa >= 0.0 and abs(a) <= abs(pa)
    ease_al = excuse and alpha * palpha >= 0.0 and abs(alpha) <= abs(palpha)
    if abs(a - pa) > lim.max_linear_jerk_mps3 * dt + eps_a and not ease_a:
        found.append(Violation(EnvelopeLimit.LINEAR_JERK, (a - pa) / dt, lim.max_linear_jerk_mps3))
    if abs(alpha - palpha) > lim.max_angular_jerk_radps3 * dt + eps_al and not ease_al:
        found.append(
            Violation(
                EnvelopeLimit.ANGULAR_JERK, (alpha - palpha) / dt, lim.max_angular_jerk_radps3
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
    dt = dt_s if math.isfinite(dt_s) and dt_s >= MIN_STEP_S else 0.0
    dt = min(dt, limits.max_step_s)
    prev = monitor.previous
    a, alpha = monitor.accel_mps2, monitor.alpha_radps2
    if dt > 0.0:
        a = (command.v_mps - prev.v_mps) / dt
        alpha = (command.omega_radps - prev.omega_radps) / dt
    if recovering and holds_ahead(command, a, alpha, limits, vehicle):
        recovering = False
    return found, MonitorState(command, a, alpha, limits, recovering)


def brake_monitor(monitor: MonitorState, limits: Limits) -> MonitorState:
    """The checker's history once :func:`brake_step` has sent its zero with ``Enable = 0``.

    A brake is no shaped command following the previous one, so there is no step for
    :func:`violations` to judge between them (its rates would read the motor controller's brake
    as an infinite deceleration); the history restarts from rest, which is what the brake
    leaves, and the next command is judged from there. The zero itself still goes through
    :func:`monitor_step` (zero after zero: inside every bound).
    """
    return MonitorState(previous=STOP, limits=limits, recovering=monitor.recovering)
