"""The limits and vehicle the gate works with: validated, with what it derives from them.

The gate trusts no limits it is handed: :func:`limits_usable` checks them against their widest
declared ranges (``simulation.lift_limits`` included) and their cross-field rules, and
:func:`vehicle_usable` the geometry. :func:`usable_prepared` remembers the last pair found
usable, by identity only, so the same frozen objects handed over tick after tick are validated
once; any other object is validated in full.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from daemon.core.params import spec_of, widest_hi
from daemon.core.safety.axis import AxisLimits
from daemon.core.safety.limits import Limits, check_consistency
from daemon.core.vehicle import Vehicle, geometry_usable

# The widest ranges any configuration can reach (simulation.lift_limits included): the gate
# cannot know whether it drives a chair; the chair's maxima are enforced at load.
_LIMIT_RANGES = tuple(
    (f.name, spec.lo, widest_hi(spec))
    for f in dataclasses.fields(Limits)
    if (spec := spec_of(f)) is not None
)


def limits_usable(limits: Limits) -> bool:
    for name, lo, hi in _LIMIT_RANGES:
        value = getattr(limits, name)
        if not isinstance(value, int | float) or not math.isfinite(value):
            return False
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            return False
    return not check_consistency(limits)


def vehicle_usable(vehicle: Vehicle) -> bool:
    """The geometry the gate can convert with (``daemon.core.vehicle.geometry_usable``)."""
    return geometry_usable(vehicle)


@dataclass(frozen=True, slots=True)
class Prepared:
    """Limits and vehicle found usable (``limits_usable``, ``vehicle_usable``), with what the
    gate derives from them every tick: computed once per pair by ``usable_prepared``."""

    limits: Limits
    vehicle: Vehicle
    half_track_m: float
    spin_radps: float
    """The yaw rate of the spin-rim bound, max_spin_rim_mps / (track / 2)."""
    angular: AxisLimits
    linear_drive: AxisLimits
    """The speed axis while driving: the motion's deceleration is the envelope's."""
    linear_stop: AxisLimits
    """The speed axis in a controlled stop: the stop's deceleration."""


def prepare(limits: Limits, vehicle: Vehicle) -> Prepared:
    half = vehicle.track_m / 2.0
    lim = limits

    def linear(decel_mps2: float) -> AxisLimits:
        return AxisLimits(
            jerk=lim.max_linear_jerk_mps3,
            accel_out=lim.max_linear_accel_mps2,
            accel_in=lim.max_linear_decel_mps2,
            profile_in=min(decel_mps2, lim.max_linear_decel_mps2),
            zero_wall=True,
        )

    return Prepared(
        limits=limits,
        vehicle=vehicle,
        half_track_m=half,
        spin_radps=lim.max_spin_rim_mps / half,
        angular=AxisLimits(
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
_last_checked: list[Prepared | None] = [None]


def usable_prepared(limits: Limits, vehicle: Vehicle) -> Prepared | None:
    """The prepared pair, or None when the limits or the vehicle are not usable."""
    known = _last_checked[0]
    if known is not None and known.limits is limits and known.vehicle is vehicle:
        return known
    if not (limits_usable(limits) and vehicle_usable(vehicle)):
        return None
    known = prepare(limits, vehicle)
    _last_checked[0] = known
    return known
