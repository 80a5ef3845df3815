"""Chair state estimate: linear velocity v_v, heading psi and yaw rate psi' from encoders and gyro.

The controller needs v_v (its rolling rate, Eq:Thedeltafunction, uses v_v(t-1)) and psi (the
heading difference of Eq:FinalformulaguessSc, heading hold in controller-notes.md choice 1). The
vehicle model is the paper's unicycle (Eq:Kinematicofvehicle) read in rim speeds:
v_v = (v_r + v_l) / 2, psi'_odo = (v_r - v_l) / l, v_i = R_i * theta_i'.

Guarantees: pure (no I/O, no clock); every sample carries its own receive timestamp ``t_us``
(integer microseconds) and every update returns a new state plus a :class:`SampleStatus` saying
what was done with it; nothing raises on non-finite or out-of-range data, and every float of an
:class:`Estimate` is finite. ``on_encoders`` differences the wheel angles (a gap re-references,
an implausible jump is rejected), low-passes the wheel speeds; ``on_gyro`` fuses the gyro with
odometry in a complementary filter and learns its bias at standstill only; ``estimate`` reports
the state at a given time. ``use_gyro=False`` is the service's degraded, odometry-only mode.
The filters, their error bounds and the reasons for them are specified in docs/estimator.md.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from daemon.core.params import param
from daemon.core.units import wrap_angle_rad
from daemon.core.vehicle import Vehicle, geometry_usable

_US_PER_S = 1_000_000
# A wrapped angle off the bus lies in [-pi, pi]; allow a few counts of the 0.0001 rad resolution
# for the codec's rounding, reject anything further out as corrupt.
_ANGLE_SLACK_RAD = 1e-3
# The gap limit must keep the largest plausible increment below pi (unaliased wrap), with margin.
_ALIAS_MARGIN = 0.9


@dataclass(frozen=True, slots=True)
class EstimatorParams:
    """Tuning of the estimator. Geometry (track, radii, multipliers) comes from ``Vehicle``."""

    velocity_filter_tau_s: float = param(
        0.05,
        unit="s",
        doc="Time constant of the first-order low-pass on wheel speeds (lag = tau + half a frame). "
        "Also bounds timestamp-jitter error to 2 J |w| / tau. 0 means raw angle differences.",
        lo=0.0,
        hi=1.0,
    )
    max_wheel_speed_radps: float = param(
        25.0,
        unit="rad/s",
        doc="Largest plausible wheel speed (about 2x the 12.5 rad/s top speed); an increment "
        "implying more is an implausible encoder jump.",
        lo=1.0,
        hi=100.0,
    )
    jump_dt_floor_s: float = param(
        0.01,
        unit="s",
        doc="Smallest interval used when computing the implied wheel speed for jump detection, so "
        "frames bunched by receive-time jitter are not mistaken for jumps (nominal frame period).",
        lo=0.0,
        hi=0.1,
    )
    max_encoder_gap_s: float = param(
        0.1,
        unit="s",
        doc="Longest interval between encoder samples that is still integrated; after a longer gap "
        "the sample re-references. Capped at 0.9 pi / max_wheel_speed (unaliased wrap).",
        lo=0.015,
        hi=1.0,
    )
    max_gyro_gap_s: float = param(
        0.05,
        unit="s",
        doc="Longest interval between gyro samples that is still integrated; across a longer gap "
        "the heading is bridged with the odometry increment instead.",
        lo=0.015,
        hi=1.0,
    )
    heading_crossover_s: float = param(
        20.0,
        unit="s",
        doc="Complementary-filter crossover: the heading follows the gyro at shorter time scales "
        "and the odometry heading at longer ones. A residual gyro bias b costs at most tau * b.",
        lo=0.5,
        hi=3600.0,
    )
    standstill_wheel_radps: float = param(
        0.02,
        unit="rad/s",
        doc="Both filtered wheel speeds at or below this count as standing still.",
        lo=0.0,
        hi=0.5,
    )
    standstill_hold_s: float = param(
        0.5,
        unit="s",
        doc="How long the wheels must have been still before the chair counts as standing still "
        "(gyro bias learning and the zero-angular-rate heading update start then).",
        lo=0.0,
        hi=10.0,
    )
    gyro_bias_tau_s: float = param(
        10.0,
        unit="s",
        doc="Time constant of the standstill low-pass of the gyro reading into its bias (a running "
        "mean until that many seconds of standstill have been averaged).",
        lo=0.1,
        hi=3600.0,
    )
    max_gyro_bias_radps: float = param(
        0.1,
        unit="rad/s",
        doc="A standstill gyro reading larger than this is not taken as bias (the chair is being "
        "turned by something other than its wheels, or the gyro is faulty).",
        lo=0.0,
        hi=1.0,
    )
    initial_gyro_bias_radps: float = param(
        0.0,
        unit="rad/s",
        doc="Gyro bias assumed before the first standstill (e.g. from a calibration run).",
        lo=-1.0,
        hi=1.0,
    )
    gyro_max_abs_radps: float = param(
        40.0,
        unit="rad/s",
        doc="A gyro reading beyond this magnitude is rejected as invalid (above any real sensor "
        "range); saturation below it is the service's decision.",
        lo=1.0,
        hi=100.0,
    )

    @property
    def encoder_gap_limit_us(self) -> int:
        """Longest integrable encoder interval: the configured gap, capped so wraps cannot alias."""
        alias_safe_s = _ALIAS_MARGIN * math.pi / self.max_wheel_speed_radps
        return int(min(self.max_encoder_gap_s, alias_safe_s) * _US_PER_S)

    @property
    def gyro_gap_limit_us(self) -> int:
        return int(self.max_gyro_gap_s * _US_PER_S)


class SampleStatus(enum.Enum):
    """What an update did with its sample."""

    ACCEPTED = "accepted"  # integrated
    FIRST = "first"  # first sample: taken as reference, nothing to integrate yet
    GAP = "gap"  # too long since the last accepted sample: re-referenced, not integrated
    DUPLICATE = "duplicate"  # same timestamp as the last accepted sample: dropped
    OUT_OF_ORDER = "out_of_order"  # older than the last accepted sample: dropped
    # The implied wheel speed is above the plausible maximum: dropped, reference kept.
    IMPLAUSIBLE_JUMP = "implausible_jump"
    INVALID = "invalid"  # non-finite or out-of-range value, or unusable geometry: dropped

    @property
    def accepted(self) -> bool:
        """The sample was taken into the state (integrated or used as the new reference)."""
        return self in (SampleStatus.ACCEPTED, SampleStatus.FIRST, SampleStatus.GAP)


@dataclass(frozen=True, slots=True)
class EncoderTrack:
    """Encoder side of the state. ``t_us`` is the last accepted (reference) sample's time."""

    t_us: int | None = None
    left_rad: float = 0.0
    right_rad: float = 0.0
    primed: bool = False  # the filters hold a measurement taken since the last reference
    measured_t_us: int | None = None  # time of the last integrated increment (for ages)
    left_radps: float = 0.0  # filtered wheel speeds
    right_radps: float = 0.0
    speed_mps: float = 0.0
    yaw_rate_radps: float = 0.0
    yaw_rad: float = 0.0  # odometry heading, wrapped
    # The chair counts as standing still for t in [standstill_from_us, standstill_until_us]: from
    # the hold time after the wheels became still until the encoder data goes stale.
    standstill_from_us: int | None = None
    standstill_until_us: int | None = None


@dataclass(frozen=True, slots=True)
class GyroTrack:
    """Gyro and fused-heading side of the state."""

    t_us: int | None = None
    raw_radps: float = 0.0  # last accepted reading
    filtered_radps: float = 0.0  # low-passed reading (same tau as the wheels), bias not removed
    bias_radps: float = 0.0
    bias_samples: int = 0
    bias_observed_s: float = 0.0
    yaw_rad: float = 0.0  # fused heading at the last gyro sample, wrapped
    odo_yaw_at_update_rad: float = 0.0  # odometry heading at that moment


@dataclass(frozen=True, slots=True)
class EstimatorState:
    encoders: EncoderTrack = EncoderTrack()
    gyro: GyroTrack = GyroTrack()


@dataclass(frozen=True, slots=True)
class EncoderUpdate:
    state: EstimatorState
    status: SampleStatus
    # The larger |wheel speed| the increment implies, over max(dt, jump_dt_floor_s).
    implied_speed_radps: float | None = None
    gap_us: int | None = None  # interval that caused a GAP


@dataclass(frozen=True, slots=True)
class GyroUpdate:
    state: EstimatorState
    status: SampleStatus
    bias_updated: bool = False
    gap_us: int | None = None


@dataclass(frozen=True, slots=True)
class Estimate:
    """The estimate at ``now_us``. All floats are finite; ages are None before the first sample.

    ``yaw_rad`` is the heading at the last encoder sample while the encoders are fresh (the fused
    heading of the last gyro sample carried over by odometry), wrapped into (-pi, pi].
    ``gyro_used`` is ``use_gyro`` and a gyro sample exists.
    ``yaw_rate_radps`` is the low-passed bias-corrected gyro when ``gyro_used`` (same lag as
    ``speed_mps``), else the odometry yaw rate. ``gyro_odometry_disagreement_radps`` is gyro minus
    odometry yaw rate, both through the same filter, None until both exist. The values are those
    of the last accepted samples; ``now_us`` only ages them (and ends a standstill that has gone
    stale).
    """

    speed_mps: float
    yaw_rad: float
    yaw_rate_radps: float
    gyro_used: bool
    left_wheel_radps: float
    right_wheel_radps: float
    odometry_yaw_rad: float
    odometry_yaw_rate_radps: float
    gyro_yaw_rate_radps: float | None
    gyro_reading_radps: float | None  # last accepted raw reading (for stuck/saturation checks)
    gyro_odometry_disagreement_radps: float | None
    gyro_bias_radps: float
    gyro_bias_observed_s: float
    encoder_age_us: int | None
    gyro_age_us: int | None
    standstill: bool


def initial_state(params: EstimatorParams) -> EstimatorState:
    return EstimatorState(gyro=GyroTrack(bias_radps=params.initial_gyro_bias_radps))


def _is_timestamp(t_us: object) -> bool:
    return isinstance(t_us, int) and not isinstance(t_us, bool)


def _is_bus_angle(angle_rad: float) -> bool:
    return math.isfinite(angle_rad) and abs(angle_rad) <= math.pi + _ANGLE_SLACK_RAD


def _low_pass_increment(filtered: float, increment: float, dt_s: float, tau_s: float) -> float:
    """Backward-Euler step of tau x' + x = increment / dt (see docs/estimator.md)."""
    return filtered + (increment - filtered * dt_s) / (tau_s + dt_s)


def _rereference(
    state: EstimatorState, left_rad: float, right_rad: float, t_us: int
) -> EstimatorState:
    """Restart integration from this sample (first sample, or after a gap).

    The odometry heading restarts from the heading being reported (and the gyro's copy of it
    shifts with it, so the reported heading does not move): across a gap odometry has lost the
    gap's rotation, and the complementary filter must not pull toward a heading known to be off.
    """
    enc, gyro = state.encoders, state.gyro
    reported_yaw_rad = _bridged_yaw_rad(gyro, enc.yaw_rad)
    shift_rad = wrap_angle_rad(reported_yaw_rad - enc.yaw_rad)
    # Built field by field rather than with dataclasses.replace (a tenth of the cost).
    new_enc = EncoderTrack(
        t_us=t_us,
        left_rad=left_rad,
        right_rad=right_rad,
        primed=False,
        measured_t_us=enc.measured_t_us,
        left_radps=enc.left_radps,
        right_radps=enc.right_radps,
        speed_mps=enc.speed_mps,
        yaw_rate_radps=enc.yaw_rate_radps,
        yaw_rad=reported_yaw_rad,
        standstill_from_us=None,
        standstill_until_us=None,
    )
    new_gyro = GyroTrack(
        t_us=gyro.t_us,
        raw_radps=gyro.raw_radps,
        filtered_radps=gyro.filtered_radps,
        bias_radps=gyro.bias_radps,
        bias_samples=gyro.bias_samples,
        bias_observed_s=gyro.bias_observed_s,
        yaw_rad=gyro.yaw_rad,
        odo_yaw_at_update_rad=wrap_angle_rad(gyro.odo_yaw_at_update_rad + shift_rad),
    )
    return EstimatorState(encoders=new_enc, gyro=new_gyro)


def on_encoders(
    state: EstimatorState,
    left_angle_rad: float,
    right_angle_rad: float,
    t_us: int,
    vehicle: Vehicle,
    params: EstimatorParams,
) -> EncoderUpdate:
    """Take one ``WheelEncoders`` sample (wheel angles modulo 2 pi, received at ``t_us``)."""
    enc = state.encoders
    if not (
        _is_timestamp(t_us)
        and _is_bus_angle(left_angle_rad)
        and _is_bus_angle(right_angle_rad)
        and geometry_usable(vehicle)
    ):
        return EncoderUpdate(state, SampleStatus.INVALID)
    if enc.t_us is None:
        restarted = _rereference(state, left_angle_rad, right_angle_rad, t_us)
        return EncoderUpdate(restarted, SampleStatus.FIRST)
    dt_us = t_us - enc.t_us
    if dt_us < 0:
        return EncoderUpdate(state, SampleStatus.OUT_OF_ORDER)
    if dt_us == 0:
        return EncoderUpdate(state, SampleStatus.DUPLICATE)
    gap_limit_us = params.encoder_gap_limit_us
    if dt_us > gap_limit_us:
        restarted = _rereference(state, left_angle_rad, right_angle_rad, t_us)
        return EncoderUpdate(restarted, SampleStatus.GAP, gap_us=dt_us)

    dt_s = dt_us / _US_PER_S
    d_left_rad = wrap_angle_rad(left_angle_rad - enc.left_rad)
    d_right_rad = wrap_angle_rad(right_angle_rad - enc.right_rad)
    implied_radps = max(abs(d_left_rad), abs(d_right_rad)) / max(dt_s, params.jump_dt_floor_s)
    if implied_radps > params.max_wheel_speed_radps:
        return EncoderUpdate(
            state, SampleStatus.IMPLAUSIBLE_JUMP, implied_speed_radps=implied_radps
        )

    tau_s = params.velocity_filter_tau_s
    if enc.primed:
        left_radps = _low_pass_increment(enc.left_radps, d_left_rad, dt_s, tau_s)
        right_radps = _low_pass_increment(enc.right_radps, d_right_rad, dt_s, tau_s)
    else:
        left_radps, right_radps = d_left_rad / dt_s, d_right_rad / dt_s
    left_rim_mps = left_radps * vehicle.left_radius_m
    right_rim_mps = right_radps * vehicle.right_radius_m
    d_yaw_rad = (
        d_right_rad * vehicle.right_radius_m - d_left_rad * vehicle.left_radius_m
    ) / vehicle.track_m

    still = max(abs(left_radps), abs(right_radps)) <= params.standstill_wheel_radps
    standstill_from_us: int | None = None
    standstill_until_us: int | None = None
    if still:
        hold_us = round(params.standstill_hold_s * _US_PER_S)
        standstill_from_us = (
            t_us + hold_us if enc.standstill_from_us is None else enc.standstill_from_us
        )
        standstill_until_us = t_us + gap_limit_us

    new = EncoderTrack(
        t_us=t_us,
        left_rad=left_angle_rad,
        right_rad=right_angle_rad,
        primed=True,
        measured_t_us=t_us,
        left_radps=left_radps,
        right_radps=right_radps,
        speed_mps=(right_rim_mps + left_rim_mps) / 2.0,
        yaw_rate_radps=(right_rim_mps - left_rim_mps) / vehicle.track_m,
        yaw_rad=wrap_angle_rad(enc.yaw_rad + d_yaw_rad),
        standstill_from_us=standstill_from_us,
        standstill_until_us=standstill_until_us,
    )
    return EncoderUpdate(
        EstimatorState(encoders=new, gyro=state.gyro),
        SampleStatus.ACCEPTED,
        implied_speed_radps=implied_radps,
    )


def _wheels_still_at(enc: EncoderTrack, t_us: int) -> bool:
    """The last encoder sample saw both wheels still, and it is fresh at ``t_us``."""
    return enc.standstill_until_us is not None and t_us <= enc.standstill_until_us


def _standstill_at(enc: EncoderTrack, t_us: int) -> bool:
    """Wheels still for the hold time, judged from encoder data that is fresh at ``t_us``."""
    if enc.standstill_from_us is None or not _wheels_still_at(enc, t_us):
        return False
    return enc.standstill_from_us <= t_us


def _odometry_yaw_at(
    enc: EncoderTrack, t_us: int, params: EstimatorParams, gyro_rate_radps: float | None
) -> tuple[float, bool]:
    """Odometry heading carried from the last encoder sample to ``t_us``; and whether it is fresh.

    Encoder and gyro frames are not simultaneous; comparing headings taken up to a frame apart
    would bias the complementary filter by |psi'| * (one frame) and make the reported heading
    saw-tooth by as much. The carry (at most a frame) uses the trusted gyro's own rate, which has
    no filter lag, else the filtered odometry rate. Stale odometry is neither carried nor trusted.
    """
    if enc.t_us is None or abs(t_us - enc.t_us) > params.encoder_gap_limit_us:
        return enc.yaw_rad, False
    if gyro_rate_radps is not None:
        rate_radps = gyro_rate_radps
    else:
        rate_radps = enc.yaw_rate_radps if enc.primed else 0.0
    carried_rad = wrap_angle_rad(enc.yaw_rad + rate_radps * (t_us - enc.t_us) / _US_PER_S)
    return carried_rad, enc.primed


def _bridged_yaw_rad(gyro: GyroTrack, odo_yaw_rad: float) -> float:
    """The fused heading advanced by the odometry increment since the last gyro sample."""
    return wrap_angle_rad(gyro.yaw_rad + wrap_angle_rad(odo_yaw_rad - gyro.odo_yaw_at_update_rad))


def on_gyro(
    state: EstimatorState,
    gyro_z_radps: float,
    t_us: int,
    params: EstimatorParams,
    use_gyro: bool = True,
) -> GyroUpdate:
    """Take one ``ImuGyro`` yaw-rate sample (CCW positive, with bias) received at ``t_us``.

    ``use_gyro=False`` (the service's degraded mode) records the sample's time and rate but
    advances the heading by odometry and learns no bias; pass the same decision to ``estimate``.
    """
    gyro = state.gyro
    enc = state.encoders
    if not (
        _is_timestamp(t_us)
        and math.isfinite(gyro_z_radps)
        and abs(gyro_z_radps) <= params.gyro_max_abs_radps
    ):
        return GyroUpdate(state, SampleStatus.INVALID)
    if gyro.t_us is not None:
        dt_us = t_us - gyro.t_us
        if dt_us < 0:
            return GyroUpdate(state, SampleStatus.OUT_OF_ORDER)
        if dt_us == 0:
            return GyroUpdate(state, SampleStatus.DUPLICATE)
    own_rate_radps = gyro_z_radps - gyro.bias_radps if use_gyro else None
    odo_yaw_rad, odo_fresh = _odometry_yaw_at(enc, t_us, params, own_rate_radps)
    if gyro.t_us is None or t_us - gyro.t_us > params.gyro_gap_limit_us:
        # Nothing to integrate against: carry the heading over by odometry and restart the filter.
        status = SampleStatus.FIRST if gyro.t_us is None else SampleStatus.GAP
        new = GyroTrack(
            t_us=t_us,
            raw_radps=gyro_z_radps,
            filtered_radps=gyro_z_radps,
            bias_radps=gyro.bias_radps,
            bias_samples=gyro.bias_samples,
            bias_observed_s=gyro.bias_observed_s,
            yaw_rad=_bridged_yaw_rad(gyro, odo_yaw_rad),
            odo_yaw_at_update_rad=odo_yaw_rad,
        )
        gap_us = None if gyro.t_us is None else t_us - gyro.t_us
        return GyroUpdate(EstimatorState(encoders=enc, gyro=new), status, gap_us=gap_us)

    dt_s = (t_us - gyro.t_us) / _US_PER_S
    filtered_radps = gyro.filtered_radps + (gyro_z_radps - gyro.filtered_radps) * dt_s / (
        params.velocity_filter_tau_s + dt_s
    )
    standstill = _standstill_at(enc, t_us)

    bias_radps = gyro.bias_radps
    bias_samples = gyro.bias_samples
    bias_observed_s = gyro.bias_observed_s
    learn_bias = use_gyro and standstill and abs(gyro_z_radps) <= params.max_gyro_bias_radps
    if learn_bias:
        bias_samples += 1
        # Running mean first (fast convergence at power-up), then the slow low-pass.
        gain = max(dt_s / (params.gyro_bias_tau_s + dt_s), 1.0 / bias_samples)
        bias_radps += gain * (gyro_z_radps - bias_radps)
        bias_observed_s += dt_s

    if use_gyro and not _wheels_still_at(enc, t_us):
        rate_radps = 0.5 * (gyro_z_radps + gyro.raw_radps) - bias_radps
        yaw_rad = wrap_angle_rad(gyro.yaw_rad + rate_radps * dt_s)
        if odo_fresh:
            pull = dt_s / (params.heading_crossover_s + dt_s)
            yaw_rad = wrap_angle_rad(yaw_rad + pull * wrap_angle_rad(odo_yaw_rad - yaw_rad))
    else:
        # Degraded mode, or wheels still (zero-angular-rate update): odometry turns the heading.
        yaw_rad = _bridged_yaw_rad(gyro, odo_yaw_rad)

    new = GyroTrack(
        t_us=t_us,
        raw_radps=gyro_z_radps,
        filtered_radps=filtered_radps,
        bias_radps=bias_radps,
        bias_samples=bias_samples,
        bias_observed_s=bias_observed_s,
        yaw_rad=yaw_rad,
        odo_yaw_at_update_rad=odo_yaw_rad,
    )
    return GyroUpdate(
        EstimatorState(encoders=enc, gyro=new), SampleStatus.ACCEPTED, bias_updated=learn_bias
    )


def _age_us(now_us: int, t_us: int | None) -> int | None:
    if t_us is None or not _is_timestamp(now_us):
        return None
    # A sample stamped after `now_us` (clock skew between receive stamps and the tick) is fresh.
    return max(0, now_us - t_us)


def estimate(state: EstimatorState, now_us: int, use_gyro: bool = True) -> Estimate:
    """The estimate at ``now_us`` (for ages and standstill; values are those of the last samples).

    ``use_gyro=False`` takes the yaw rate from odometry; the heading's source is decided per gyro
    frame by ``on_gyro``'s ``use_gyro``, so pass both the same decision.
    """
    enc = state.encoders
    gyro = state.gyro
    gyro_rate_radps = None if gyro.t_us is None else gyro.filtered_radps - gyro.bias_radps
    have_odometry = enc.measured_t_us is not None
    disagreement_radps = (
        None
        if gyro_rate_radps is None or not have_odometry
        else gyro_rate_radps - enc.yaw_rate_radps
    )
    gyro_used = use_gyro and gyro_rate_radps is not None
    yaw_rate_radps = (
        gyro_rate_radps if gyro_used and gyro_rate_radps is not None else enc.yaw_rate_radps
    )
    standstill = _is_timestamp(now_us) and _standstill_at(enc, now_us)
    return Estimate(
        speed_mps=enc.speed_mps,
        yaw_rad=_bridged_yaw_rad(gyro, enc.yaw_rad),
        yaw_rate_radps=yaw_rate_radps,
        gyro_used=gyro_used,
        left_wheel_radps=enc.left_radps,
        right_wheel_radps=enc.right_radps,
        odometry_yaw_rad=enc.yaw_rad,
        odometry_yaw_rate_radps=enc.yaw_rate_radps,
        gyro_yaw_rate_radps=gyro_rate_radps,
        gyro_reading_radps=None if gyro.t_us is None else gyro.raw_radps,
        gyro_odometry_disagreement_radps=disagreement_radps,
        gyro_bias_radps=gyro.bias_radps,
        gyro_bias_observed_s=gyro.bias_observed_s,
        encoder_age_us=_age_us(now_us, enc.measured_t_us),
        gyro_age_us=_age_us(now_us, gyro.t_us),
        standstill=standstill,
    )


def gyro_disagrees(est: Estimate, tolerance_radps: float, relative_tolerance: float = 0.0) -> bool:
    """Gyro and odometry yaw rates differ by more than ``tolerance + relative * |odometry rate|``.

    The relative part absorbs odometry's scale errors (effective track width, radii) in fast
    turns. False while either rate is missing: staleness is judged from the ages. A non-finite
    tolerance counts as disagreement (fail safe). How long the disagreement must last before the
    gyro is dropped is the service's decision.
    """
    if est.gyro_odometry_disagreement_radps is None:
        return False
    limit_radps = tolerance_radps + relative_tolerance * abs(est.odometry_yaw_rate_radps)
    return not abs(est.gyro_odometry_disagreement_radps) <= limit_radps
