"""The envelope's declaration: the hard limits, the chair's maxima and the speed profiles.

:class:`Limits` declares every bound once with ``param(...)`` (default, range, chair maximum
``hi``, offline ceiling ``sim_hi``); :func:`check_consistency` holds the cross-field rules and
:func:`scale_limits` the profiles, which only ever tighten. :class:`EnvelopeLimit` names each
bound, for the gate's clips and the checker's violations alike. Both the gate and the checker
read the limits from here and nothing else of each other (docs/envelope.md).
"""

from __future__ import annotations

import dataclasses
import enum
import math
from dataclasses import dataclass

from daemon.core.params import param, range_of

MIN_STEP_S = 1e-6
"""Shorter steps (below the 1 us timestamp resolution) count as no progress."""


@dataclass(frozen=True, slots=True)
class Limits:
    """The hard envelope (choice 3). Defaults are WHILL Model C figures where WHILL gives one.

    The declared maxima (``hi``) are the chair's own: 6 km/h forward and at each rim, 2 km/h
    in reverse, 3.5 km/h at the rim on the spot, hence 2 x 0.9722 / 0.5 m = 3.89 rad/s of yaw on
    its 0.5 m track, and the motors' torque limit (15 rad/s^2 on the 0.133 m wheel, 2.0 m/s^2
    at the rim; twice that over the track for the yaw axis). No service configuration goes
    beyond them. ``sim_hi`` is how far the offline tools may lift a maximum with
    ``simulation.lift_limits`` (the evaluation's v_m up to 3.5 m/s); the gate's own sanity
    check of the limits it is handed uses these widest ranges (``daemon.core.safety.prepared``).
    The jerk and lateral bounds have no WHILL figure: their ranges only keep a value sane.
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
    stay: a profile only ever tightens. Scales outside (0, 1] or non-finite are taken as 1; an
    acceleration never scales below its declared ``lo``.
    """

    def clean(scale: float) -> float:
        return scale if math.isfinite(scale) and 0.0 < scale <= 1.0 else 1.0

    s, y, a = clean(speed), clean(yaw), clean(accel)
    floor = _ACCEL_FLOORS
    return dataclasses.replace(
        limits,
        max_forward_mps=limits.max_forward_mps * s,
        max_reverse_mps=limits.max_reverse_mps * s,
        max_wheel_rim_mps=limits.max_wheel_rim_mps * s,
        max_spin_rim_mps=limits.max_spin_rim_mps * s,
        max_yaw_rate_radps=limits.max_yaw_rate_radps * y,
        max_linear_accel_mps2=max(limits.max_linear_accel_mps2 * a, floor.linear_accel),
        max_linear_decel_mps2=max(limits.max_linear_decel_mps2 * a, floor.linear_decel),
        max_angular_accel_radps2=max(limits.max_angular_accel_radps2 * a, floor.angular_accel),
        stop_decel_mps2=max(limits.stop_decel_mps2 * a, floor.stop_decel),
    )


def _declared_lo(name: str) -> float:
    lo, _ = range_of(Limits, name)
    if lo is None:
        raise KeyError(f"Limits.{name} declares no lower bound")
    return lo


@dataclass(frozen=True, slots=True)
class _AccelFloors:
    """The lowest accelerations a profile may scale to: their declared ``lo``."""

    linear_accel: float
    linear_decel: float
    angular_accel: float
    stop_decel: float


_ACCEL_FLOORS = _AccelFloors(
    linear_accel=_declared_lo("max_linear_accel_mps2"),
    linear_decel=_declared_lo("max_linear_decel_mps2"),
    angular_accel=_declared_lo("max_angular_accel_radps2"),
    stop_decel=_declared_lo("stop_decel_mps2"),
)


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
