"""Estimator tests on synthetic CAN streams generated from exact differential-drive kinematics.

The ground truth below is independent of the estimator: wheel angles are the closed-form
integrals of the rim speeds v -/+ omega * l / 2 over each wheel's true radius, wrapped with the
test's own modulo and quantised to the bus resolutions (0.0001 rad, 0.001 rad/s).

Error bounds used throughout (derivations in daemon/core/estimator.py's docstring and here):
- Angle quantisation q on the increment-driven low-pass (tau) bounds a wheel's speed error by
  q / tau once the start-up transient has decayed (it decays by tau / (tau + dt) per frame).
- The odometry heading telescopes: its error is at most 2 R q / l (both wheels, now and at start).
- A gyro reading quantised to q_g is off by at most q_g / 2, so the gyro heading by q_g / 2 * t.
- Regular sampling with receive jitter |j| <= J adds 2 J |w| / tau to the speed error.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import random
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from daemon.core.estimator import (
    Estimate,
    EstimatorParams,
    EstimatorState,
    SampleStatus,
    estimate,
    gyro_disagrees,
    initial_state,
    on_encoders,
    on_gyro,
    wrap_angle_rad,
)
from daemon.core.params import spec_of
from daemon.core.vehicle import Vehicle

R_M = 0.133
TRACK_M = 0.5
Q_ANGLE_RAD = 1e-4
Q_GYRO_RADPS = 1e-3
PERIOD_US = 10_000
PERIOD_S = PERIOD_US / 1e6
P = EstimatorParams()
TAU_S = P.velocity_filter_tau_s
TOP_WHEEL_RADPS = 12.5

WHEEL_QUANT_RADPS = Q_ANGLE_RAD / TAU_S  # per-wheel speed error from angle quantisation
SPEED_QUANT_MPS = R_M * WHEEL_QUANT_RADPS  # average of two wheels, each within the above
ODO_RATE_QUANT_RADPS = 2.0 * R_M * WHEEL_QUANT_RADPS / TRACK_M
ODO_YAW_QUANT_RAD = 2.0 * R_M * Q_ANGLE_RAD / TRACK_M
# The heading is reported at the last encoder sample; odometry is carried to the gyro's stamps
# (at most one frame apart) at the filtered odometry rate, once when stored and once when removed.
YAW_CARRY_RAD = 2.0 * ODO_RATE_QUANT_RADPS * PERIOD_S
SLACK = 1e-9
SETTLE_S = 0.5  # start-up transient decays by (tau/(tau+dt))^50 < 1e-3 relative, < 2e-7 m/s


# --------------------------------------------------------------------------- ground truth


@dataclass(frozen=True)
class Segment:
    """Constant linear acceleration and constant yaw acceleration for ``duration_s``."""

    duration_s: float
    v_mps: float
    omega_radps: float
    accel_mps2: float = 0.0
    alpha_radps2: float = 0.0


@dataclass(frozen=True)
class Truth:
    left_rad: float  # unwrapped wheel angles
    right_rad: float
    yaw_rad: float  # unwrapped heading
    v_mps: float
    omega_radps: float


class Route:
    """Exact unicycle + differential-drive kinematics, piecewise in closed form."""

    def __init__(
        self,
        segments: Sequence[Segment],
        *,
        left_radius_m: float = R_M,
        right_radius_m: float = R_M,
        track_m: float = TRACK_M,
        left0_rad: float = 0.3,
        right0_rad: float = -2.0,
    ) -> None:
        self.left_radius_m = left_radius_m
        self.right_radius_m = right_radius_m
        self.track_m = track_m
        self._starts: list[tuple[float, Truth, Segment]] = []
        t_s = 0.0
        here = Truth(left0_rad, right0_rad, 0.0, segments[0].v_mps, segments[0].omega_radps)
        for seg in segments:
            here = Truth(here.left_rad, here.right_rad, here.yaw_rad, seg.v_mps, seg.omega_radps)
            self._starts.append((t_s, here, seg))
            here = self._advance(here, seg, seg.duration_s)
            t_s += seg.duration_s

    def _advance(self, start: Truth, seg: Segment, tau_s: float) -> Truth:
        half_m = self.track_m / 2.0
        left_m = (seg.v_mps - seg.omega_radps * half_m) * tau_s + (
            seg.accel_mps2 - seg.alpha_radps2 * half_m
        ) * tau_s**2 / 2.0
        right_m = (seg.v_mps + seg.omega_radps * half_m) * tau_s + (
            seg.accel_mps2 + seg.alpha_radps2 * half_m
        ) * tau_s**2 / 2.0
        return Truth(
            left_rad=start.left_rad + left_m / self.left_radius_m,
            right_rad=start.right_rad + right_m / self.right_radius_m,
            yaw_rad=start.yaw_rad + seg.omega_radps * tau_s + seg.alpha_radps2 * tau_s**2 / 2.0,
            v_mps=seg.v_mps + seg.accel_mps2 * tau_s,
            omega_radps=seg.omega_radps + seg.alpha_radps2 * tau_s,
        )

    def at(self, t_s: float) -> Truth:
        chosen = self._starts[0]
        for entry in self._starts:
            if entry[0] <= t_s:
                chosen = entry
        t0_s, start, seg = chosen
        return self._advance(start, seg, t_s - t0_s)


def bus_wrap(angle_rad: float) -> float:
    """The bus's wrap of an absolute wheel angle, into [-pi, pi) (independent of the module)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


def bus_angle(angle_rad: float) -> float:
    return round(bus_wrap(angle_rad) / Q_ANGLE_RAD) * Q_ANGLE_RAD


def bus_gyro(rate_radps: float) -> float:
    return round(rate_radps / Q_GYRO_RADPS) * Q_GYRO_RADPS


def angle_error(a_rad: float, b_rad: float) -> float:
    return abs(bus_wrap(a_rad - b_rad))


# --------------------------------------------------------------------------- stream driver


@dataclass(frozen=True)
class Frame:
    stamp_us: int  # receive timestamp given to the estimator
    sample_s: float  # when the sensor sampled (== stamp unless the test says otherwise)


def regular_frames(duration_s: float, offset_us: int = 0) -> list[Frame]:
    n = round(duration_s / PERIOD_S)
    return [Frame(k * PERIOD_US + offset_us, (k * PERIOD_US + offset_us) / 1e6) for k in range(n)]


@dataclass(frozen=True)
class Record:
    frame: Frame
    truth: Truth
    status: SampleStatus
    est: Estimate


@dataclass
class Run:
    records: list[Record]
    state: EstimatorState
    gyro_statuses: list[SampleStatus]

    def after(self, t_s: float) -> list[Record]:
        return [r for r in self.records if r.frame.sample_s >= t_s]


GyroModel = Callable[[float, Truth], float]


def run(
    route: Route,
    duration_s: float,
    *,
    vehicle: Vehicle | None = None,
    params: EstimatorParams = P,
    enc_frames: list[Frame] | None = None,
    gyro_frames: list[Frame] | None = None,
    gyro_bias_radps: float = 0.0,
    gyro_noise_radps: float = 0.0,
    gyro_model: GyroModel | None = None,
    use_gyro: Callable[[float], bool] = lambda t_s: True,
    seed: int = 1,
) -> Run:
    """Feed the route's frames in receive order; record an estimate after each encoder frame."""
    vehicle = vehicle or Vehicle()
    rng = random.Random(seed)
    encs = enc_frames if enc_frames is not None else regular_frames(duration_s)
    gyros = gyro_frames if gyro_frames is not None else regular_frames(duration_s, 3_000)
    events = sorted(
        [(f.stamp_us, 0, f) for f in encs] + [(f.stamp_us, 1, f) for f in gyros],
        key=lambda e: (e[0], e[1]),
    )
    state = initial_state(params)
    records: list[Record] = []
    gyro_statuses: list[SampleStatus] = []
    for _, kind, frame in events:
        truth = route.at(frame.sample_s)
        mode = use_gyro(frame.stamp_us / 1e6)
        if kind == 0:
            upd = on_encoders(
                state,
                bus_angle(truth.left_rad),
                bus_angle(truth.right_rad),
                frame.stamp_us,
                vehicle,
                params,
            )
            state = upd.state
            records.append(Record(frame, truth, upd.status, estimate(state, frame.stamp_us, mode)))
        else:
            if gyro_model is not None:
                reading = gyro_model(frame.sample_s, truth)
            else:
                noise = rng.gauss(0.0, gyro_noise_radps) if gyro_noise_radps > 0.0 else 0.0
                reading = bus_gyro(truth.omega_radps + gyro_bias_radps + noise)
            gupd = on_gyro(state, reading, frame.stamp_us, params, use_gyro=mode)
            state = gupd.state
            gyro_statuses.append(gupd.status)
    return Run(records, state, gyro_statuses)


def max_speed_error(records: list[Record]) -> float:
    return max(abs(r.est.speed_mps - r.truth.v_mps) for r in records)


def max_yaw_error(records: list[Record]) -> float:
    return max(angle_error(r.est.yaw_rad, r.truth.yaw_rad) for r in records)


def straight(v_mps: float, duration_s: float) -> Route:
    return Route([Segment(duration_s, v_mps, 0.0)])


# --------------------------------------------------------------------------- basic manoeuvres


def test_straight_line_speed_exact_heading_constant() -> None:
    result = run(straight(1.0, 5.0), 5.0)
    assert [r.status for r in result.records[1:]] == [SampleStatus.ACCEPTED] * 499
    settled = result.after(SETTLE_S)
    assert max_speed_error(settled) <= SPEED_QUANT_MPS + 1e-6
    # The gyro reads exactly 0: the heading can only move within the odometry's quantisation.
    assert max(abs(r.est.yaw_rad) for r in result.records) <= ODO_YAW_QUANT_RAD + YAW_CARRY_RAD
    assert max(abs(r.est.odometry_yaw_rate_radps) for r in settled) <= ODO_RATE_QUANT_RADPS
    assert all(not r.est.standstill for r in settled)


@pytest.mark.parametrize("omega_sign", [1.0, -1.0])
def test_circle_of_known_radius(omega_sign: float) -> None:
    radius_m, v_mps, duration_s = 1.7, 0.75, 12.0
    omega_radps = omega_sign * v_mps / radius_m  # 0.4412 rad/s: not on the gyro's 0.001 grid
    result = run(Route([Segment(duration_s, v_mps, omega_radps)]), duration_s)
    settled = result.after(SETTLE_S)
    assert max_speed_error(settled) <= SPEED_QUANT_MPS + 1e-6
    # Gyro rate: the quantised reading is constant, off by at most q_g / 2.
    assert max(abs(r.est.yaw_rate_radps - omega_radps) for r in settled) <= Q_GYRO_RADPS / 2 + 1e-6
    assert (
        max(abs(r.est.odometry_yaw_rate_radps - omega_radps) for r in settled)
        <= ODO_RATE_QUANT_RADPS + 1e-6
    )
    # Heading after N seconds: gyro quantisation integrated over t, plus odometry's share.
    for r in result.records:
        bound = Q_GYRO_RADPS / 2 * r.frame.sample_s + ODO_YAW_QUANT_RAD + YAW_CARRY_RAD + SLACK
        assert angle_error(r.est.yaw_rad, r.truth.yaw_rad) <= bound
    last = result.records[-1]
    assert angle_error(last.est.odometry_yaw_rad, last.truth.yaw_rad) <= ODO_YAW_QUANT_RAD + SLACK
    # The heading really went round: 12 s at 0.44 rad/s is 5.3 rad (the test is not vacuous).
    assert abs(last.truth.yaw_rad) > 5.0
    assert not gyro_disagrees(last.est, tolerance_radps=0.005)


def test_spin_on_the_spot() -> None:
    omega_radps, duration_s = 1.2, 5.0
    result = run(Route([Segment(duration_s, 0.0, omega_radps)]), duration_s)
    settled = result.after(SETTLE_S)
    assert max(abs(r.est.speed_mps) for r in settled) <= SPEED_QUANT_MPS + 1e-6
    assert max(abs(r.est.yaw_rate_radps - omega_radps) for r in settled) <= Q_GYRO_RADPS / 2 + 1e-6
    assert max_yaw_error(result.records) <= (
        Q_GYRO_RADPS / 2 * duration_s + ODO_YAW_QUANT_RAD + YAW_CARRY_RAD
    )
    last = result.records[-1]
    assert angle_error(last.est.yaw_rad, omega_radps * last.frame.sample_s) <= 3e-3


@pytest.mark.parametrize("gyro_period_us", [9_950, 10_050])
def test_heading_is_reported_at_the_encoder_sample_whatever_the_gyro_phase(
    gyro_period_us: int,
) -> None:
    """Gyro and encoders run on different clocks: the gyro's phase sweeps the whole frame.

    1.5 rad/s is on the gyro's grid, so the gyro is exact; what is left is odometry's share.
    Headings compared across the changing phase without carrying odometry to the gyro's stamp
    would be off by omega * (phase change), up to 15 mrad."""
    omega_radps, duration_s = 1.5, 4.0
    route = Route([Segment(duration_s, 0.3, omega_radps)])
    n = round(duration_s * 1e6 / gyro_period_us)
    gyros = [
        Frame(1_000 + k * gyro_period_us, (1_000 + k * gyro_period_us) / 1e6) for k in range(n)
    ]
    result = run(route, duration_s, gyro_frames=gyros)
    assert max_yaw_error(result.records) <= ODO_YAW_QUANT_RAD + YAW_CARRY_RAD


@pytest.mark.parametrize(
    ("left_radps", "right_radps"),
    [
        (TOP_WHEEL_RADPS, TOP_WHEEL_RADPS),
        (-TOP_WHEEL_RADPS, -TOP_WHEEL_RADPS),
        (-TOP_WHEEL_RADPS, TOP_WHEEL_RADPS),
    ],
)
def test_wheel_angle_wraps_at_top_speed(left_radps: float, right_radps: float) -> None:
    v_mps = R_M * (left_radps + right_radps) / 2.0
    omega_radps = R_M * (right_radps - left_radps) / TRACK_M
    duration_s = 3.0
    result = run(Route([Segment(duration_s, v_mps, omega_radps)]), duration_s)
    raw = [bus_angle(r.truth.left_rad) for r in result.records]
    wraps = sum(1 for a, b in itertools.pairwise(raw) if abs(b - a) > math.pi)
    assert wraps >= 5  # 37.5 rad in 3 s: the left angle crossed +-pi at least five times
    assert all(r.status is SampleStatus.ACCEPTED for r in result.records[1:])
    settled = result.after(SETTLE_S)
    assert max_speed_error(settled) <= SPEED_QUANT_MPS + 1e-6
    assert max(abs(r.est.left_wheel_radps - left_radps) for r in settled) <= WHEEL_QUANT_RADPS
    assert max(abs(r.est.right_wheel_radps - right_radps) for r in settled) <= WHEEL_QUANT_RADPS


@settings(max_examples=200, deadline=None)
@given(
    start_rad=st.floats(-math.pi, math.pi),
    left_radps=st.floats(-24.9, 24.9),
    right_radps=st.floats(-24.9, 24.9),
    dt_us=st.integers(1_000, P.encoder_gap_limit_us),
)
def test_one_increment_unwraps_exactly(
    start_rad: float, left_radps: float, right_radps: float, dt_us: int
) -> None:
    """Any increment below the plausible speed, over any interval up to the gap limit, unwraps."""
    dt_s = dt_us / 1e6
    state = on_encoders(
        initial_state(P), bus_wrap(start_rad), bus_wrap(-start_rad), 0, Vehicle(), P
    ).state
    upd = on_encoders(
        state,
        bus_wrap(start_rad + left_radps * dt_s),
        bus_wrap(-start_rad + right_radps * dt_s),
        dt_us,
        Vehicle(),
        P,
    )
    implied = max(abs(left_radps), abs(right_radps)) * dt_s / max(dt_s, P.jump_dt_floor_s)
    if implied > P.max_wheel_speed_radps:
        assert upd.status is SampleStatus.IMPLAUSIBLE_JUMP
        return
    assert upd.status is SampleStatus.ACCEPTED
    est = estimate(upd.state, dt_us)
    # The first increment after a reference is the raw difference: exact up to float rounding.
    assert abs(est.left_wheel_radps - left_radps) <= 1e-8 / dt_s
    assert abs(est.right_wheel_radps - right_radps) <= 1e-8 / dt_s


def test_velocity_lag_is_tau_plus_half_a_frame() -> None:
    """On a speed ramp the filtered speed equals the true speed tau + T/2 earlier."""
    accel_mps2 = 1.0
    route = Route([Segment(0.5, 0.2, 0.0), Segment(2.0, 0.2, 0.0, accel_mps2=accel_mps2)])
    result = run(route, 2.5)
    lag_s = TAU_S + PERIOD_S / 2.0
    ramp = [r for r in result.records if 0.5 + 0.6 <= r.frame.sample_s <= 2.5]
    for r in ramp:
        delayed_mps = route.at(r.frame.sample_s - lag_s).v_mps
        # Transient of the ramp's start decays as (tau/(tau+T))^60 < 2e-5 of a*tau.
        assert abs(r.est.speed_mps - delayed_mps) <= SPEED_QUANT_MPS + 1e-5
    # ...and that lag is real: the undelayed truth is a * lag ahead.
    assert all(r.truth.v_mps - r.est.speed_mps > 0.9 * accel_mps2 * lag_s for r in ramp)


# --------------------------------------------------------------------------- timestamps


def jittered(duration_s: float, jitter_us: int, seed: int, sampled_at_stamp: bool) -> list[Frame]:
    rng = random.Random(seed)
    frames = []
    for frame in regular_frames(duration_s):
        stamp_us = frame.stamp_us + rng.randint(-jitter_us, jitter_us)
        frames.append(Frame(stamp_us, stamp_us / 1e6 if sampled_at_stamp else frame.sample_s))
    return frames


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_jittered_sampling_uses_each_frames_own_dt(seed: int) -> None:
    """Sampled at irregular instants (+-2 ms), stamped exactly: speed as exact as without jitter."""
    v_mps = 1.2
    encs = jittered(4.0, 2_000, seed, sampled_at_stamp=True)
    result = run(straight(v_mps, 4.0), 4.0, enc_frames=encs)
    assert all(r.status is SampleStatus.ACCEPTED for r in result.records[1:])
    assert max_speed_error(result.after(SETTLE_S)) <= SPEED_QUANT_MPS + 1e-6
    # A nominal-rate estimator would be off by v * 4 ms / 10 ms somewhere on this stream.
    intervals = [b.stamp_us - a.stamp_us for a, b in itertools.pairwise(encs)]
    assert max(abs(dt - PERIOD_US) for dt in intervals) > 2_000


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_jittered_receive_stamps_bound_the_speed_error(seed: int) -> None:
    """Sampled on a regular clock, stamped on receipt with +-2 ms jitter: error <= (q+2J|w|)/tau."""
    v_mps = 1.2
    jitter_s = 2_000.5e-6  # the integer-microsecond stamp adds half a microsecond
    wheel_radps = v_mps / R_M
    bound_mps = R_M * (Q_ANGLE_RAD + 2.0 * jitter_s * wheel_radps) / TAU_S
    encs = jittered(4.0, 2_000, seed, sampled_at_stamp=False)
    result = run(straight(v_mps, 4.0), 4.0, enc_frames=encs)
    assert all(r.status is SampleStatus.ACCEPTED for r in result.records[1:])
    errors = [abs(r.est.speed_mps - v_mps) for r in result.after(SETTLE_S)]
    assert max(errors) <= bound_mps
    # Per-frame differences would be off by up to 40 %. The filter's error follows the latest
    # stamp's jitter (-w j / tau), so for uniform jitter its mean is about a quarter of the bound.
    assert sum(errors) / len(errors) <= 0.3 * bound_mps


def test_bunched_receive_stamps_are_not_jumps() -> None:
    """Two frames received 0.3 ms apart (OS batching) carry a full frame's increment."""
    encs = regular_frames(2.0)
    encs[100] = Frame(encs[99].stamp_us + 300, encs[100].sample_s)
    result = run(straight(TOP_WHEEL_RADPS * R_M, 2.0), 2.0, enc_frames=encs)
    assert all(r.status is SampleStatus.ACCEPTED for r in result.records[1:])


# --------------------------------------------------------------------------- gyro bias


STANDSTILL_S = 3.0
RAMP_S = 0.5


def bias_route(drive_s: float) -> Route:
    """Stand still, pull away over 0.5 s (1.8 m/s^2, 0.7 rad/s^2), then drive an arc."""
    return Route(
        [
            Segment(STANDSTILL_S, 0.0, 0.0),
            Segment(RAMP_S, 0.0, 0.0, accel_mps2=1.8, alpha_radps2=0.7),
            Segment(drive_s - RAMP_S, 0.9, 0.35),
        ]
    )


def test_gyro_bias_learnt_at_standstill_bounds_heading_drift() -> None:
    bias_radps, noise_radps, drive_s = 0.0173, 0.002, 20.0
    params = dataclasses.replace(P, heading_crossover_s=3600.0)  # isolate the gyro path
    route = bias_route(drive_s)
    result = run(
        route,
        STANDSTILL_S + drive_s,
        params=params,
        gyro_bias_radps=bias_radps,
        gyro_noise_radps=noise_radps,
    )
    at_rest = [r for r in result.records if r.frame.sample_s < STANDSTILL_S]
    # Standstill is reported once the wheels have been still for the hold time, not before.
    assert not any(r.est.standstill for r in at_rest if r.frame.sample_s < P.standstill_hold_s)
    assert all(r.est.standstill for r in at_rest if r.frame.sample_s > P.standstill_hold_s + 0.02)
    # The wheels stood still throughout, so the heading did not move (zero-angular-rate update).
    assert max(abs(r.est.yaw_rad) for r in at_rest) <= SLACK
    # Moving: the bias is frozen (one value over the whole drive)...
    driving = result.after(STANDSTILL_S + 0.1)
    learnt = driving[0].est
    assert {r.est.gyro_bias_radps for r in driving} == {learnt.gyro_bias_radps}
    assert {r.est.gyro_bias_observed_s for r in driving} == {learnt.gyro_bias_observed_s}
    # ...and is a running mean of n noisy samples: within 5 sigma / sqrt(n) (dither removes the
    # grid). Learning started after the hold time, so n is about (3 - 0.5) / 0.01.
    n = learnt.gyro_bias_observed_s / PERIOD_S
    assert 240 <= n <= 252
    bias_error = abs(learnt.gyro_bias_radps - bias_radps)
    assert bias_error <= 5.0 * noise_radps / math.sqrt(n) + 1e-5
    # The heading drifts by at most the residual bias (plus the gyro grid) times the time driven.
    for r in driving:
        t_drive_s = r.frame.sample_s - STANDSTILL_S
        # The noise integrates to a random walk of sigma * T * sqrt(t / T); allow four of them.
        walk_rad = 4.0 * noise_radps * PERIOD_S * math.sqrt(t_drive_s / PERIOD_S)
        # Pulling away, the filtered wheel speeds pass the standstill threshold two frames late
        # (then odometry, not the gyro, turns the heading): alpha * (2 T)^2 / 2 is missed.
        start_rad = 0.7 * (2 * PERIOD_S) ** 2 / 2
        bound = (
            (bias_error + Q_GYRO_RADPS / 2) * t_drive_s + walk_rad + start_rad + ODO_YAW_QUANT_RAD
        )
        assert angle_error(r.est.yaw_rad, r.truth.yaw_rad) <= bound
    # Without the standstill estimate the same gyro would have drifted by bias * t (0.35 rad).
    unlearnt = run(
        route,
        STANDSTILL_S + drive_s,
        params=dataclasses.replace(params, max_gyro_bias_radps=0.0),
        gyro_bias_radps=bias_radps,
        gyro_noise_radps=noise_radps,
    )
    last = unlearnt.records[-1]
    assert last.est.gyro_bias_radps == 0.0
    assert angle_error(last.est.yaw_rad, last.truth.yaw_rad) > 0.8 * bias_radps * drive_s


def test_complementary_filter_bounds_drift_of_an_unlearnt_bias() -> None:
    """A residual bias b costs at most tau_c * b of heading, where a bare gyro drifts b * t."""
    bias_radps, drive_s = 0.01, 120.0
    route = Route([Segment(drive_s, 0.8, 0.2)])
    result = run(route, drive_s, gyro_bias_radps=bias_radps)
    tau_c = P.heading_crossover_s
    bound = tau_c * (bias_radps + Q_GYRO_RADPS / 2) + ODO_YAW_QUANT_RAD + YAW_CARRY_RAD
    assert max_yaw_error(result.records) <= bound
    last = result.records[-1]
    # First-order: the error settles at tau_c * b (0.2 rad), far from b * t (1.2 rad).
    assert (
        angle_error(last.est.yaw_rad, last.truth.yaw_rad)
        >= 0.9 * tau_c * bias_radps * (1.0 - math.exp(-drive_s / tau_c)) - Q_GYRO_RADPS / 2 * tau_c
    )


def test_bias_not_learnt_while_moving_or_from_implausible_readings() -> None:
    # Driving the whole time: nothing is learnt even though the gyro reads a constant offset.
    moving = run(Route([Segment(5.0, 0.5, 0.0)]), 5.0, gyro_bias_radps=0.02)
    assert moving.records[-1].est.gyro_bias_radps == 0.0
    assert moving.records[-1].est.gyro_bias_observed_s == 0.0
    # Standing still while something turns the chair at 0.3 rad/s: not a bias.
    turned = run(
        Route([Segment(3.0, 0.0, 0.0)]),
        3.0,
        gyro_model=lambda t_s, truth: bus_gyro(0.3),
    )
    assert turned.records[-1].est.standstill
    assert turned.records[-1].est.gyro_bias_radps == 0.0


# --------------------------------------------------------------------------- quantisation


def test_creeping_wheel_below_one_count_per_frame() -> None:
    """0.005 rad/s is half a count per frame: the speed is still right within q / tau."""
    wheel_radps = 0.005
    route = straight(wheel_radps * R_M, 6.0)
    result = run(route, 6.0)
    settled = result.after(1.0)
    assert max_speed_error(settled) <= SPEED_QUANT_MPS + 1e-6
    mean_mps = sum(r.est.speed_mps for r in settled) / len(settled)
    assert abs(mean_mps - wheel_radps * R_M) <= 0.1 * wheel_radps * R_M
    # 0.005 rad/s is below the standstill threshold: a creep this slow counts as still.
    assert settled[-1].est.standstill


# --------------------------------------------------------------------------- frame handling


def test_duplicate_and_out_of_order_encoder_frames_are_dropped() -> None:
    route = straight(1.0, 2.0)
    vehicle = Vehicle()
    state = initial_state(P)
    reference = initial_state(P)
    for k in range(200):
        t_us = k * PERIOD_US
        truth = route.at(t_us / 1e6)
        left, right = bus_angle(truth.left_rad), bus_angle(truth.right_rad)
        state = on_encoders(state, left, right, t_us, vehicle, P).state
        reference = on_encoders(reference, left, right, t_us, vehicle, P).state
        if k > 0 and k % 17 == 0:
            dup = on_encoders(state, left + 0.01, right, t_us, vehicle, P)
            assert dup.status is SampleStatus.DUPLICATE and dup.state == state
            old = on_encoders(state, left, right, t_us - 5_000, vehicle, P)
            assert old.status is SampleStatus.OUT_OF_ORDER and old.state == state
    assert state == reference


def test_duplicate_and_out_of_order_gyro_frames_are_dropped() -> None:
    state = initial_state(P)
    state = on_gyro(state, 0.1, 10_000, P).state
    state = on_gyro(state, 0.1, 20_000, P).state
    dup = on_gyro(state, 0.5, 20_000, P)
    assert dup.status is SampleStatus.DUPLICATE and dup.state == state
    old = on_gyro(state, 0.5, 15_000, P)
    assert old.status is SampleStatus.OUT_OF_ORDER and old.state == state


def test_standstill_repeats_angles_and_is_not_a_duplicate() -> None:
    state = initial_state(P)
    statuses = []
    for k in range(100):
        upd = on_encoders(state, 1.2345, -0.5, k * PERIOD_US, Vehicle(), P)
        state = upd.state
        statuses.append(upd.status)
    assert statuses == [SampleStatus.FIRST] + [SampleStatus.ACCEPTED] * 99
    est = estimate(state, 99 * PERIOD_US)
    assert est.speed_mps == 0.0 and est.encoder_age_us == 0 and est.standstill


def test_implausible_jump_is_flagged_and_not_integrated() -> None:
    route = straight(1.0, 3.0)
    vehicle = Vehicle()
    state = initial_state(P)
    glitch_k = 150
    statuses = {}
    for k in range(300):
        t_us = k * PERIOD_US
        truth = route.at(t_us / 1e6)
        left = bus_angle(truth.left_rad + (1.0 if k == glitch_k else 0.0))
        upd = on_encoders(state, left, bus_angle(truth.right_rad), t_us, vehicle, P)
        statuses[k] = upd.status
        if k == glitch_k:
            prev_left = bus_angle(route.at((k - 1) * PERIOD_S).left_rad)
            implied = abs(bus_wrap(left - prev_left)) / PERIOD_S
            assert upd.status is SampleStatus.IMPLAUSIBLE_JUMP
            assert upd.implied_speed_radps is not None
            assert upd.implied_speed_radps == pytest.approx(implied, rel=1e-9)
            assert upd.implied_speed_radps > P.max_wheel_speed_radps
            assert upd.state == state
        state = upd.state
        if k > glitch_k:
            assert abs(estimate(state, t_us).speed_mps - 1.0) <= SPEED_QUANT_MPS + 1e-6
    assert [k for k, s in statuses.items() if s is not SampleStatus.ACCEPTED] == [0, glitch_k]
    assert abs(estimate(state, 300 * PERIOD_US).odometry_yaw_rad) <= ODO_YAW_QUANT_RAD + SLACK


def test_persistent_encoder_offset_rereferences_after_the_gap_limit() -> None:
    route = straight(1.0, 3.0)
    state = initial_state(P)
    statuses = []
    for k in range(300):
        truth = route.at(k * PERIOD_S)
        left = bus_angle(truth.left_rad + (2.0 if k >= 100 else 0.0))
        upd = on_encoders(state, left, bus_angle(truth.right_rad), k * PERIOD_US, Vehicle(), P)
        state = upd.state
        statuses.append(upd.status)
    rejected = [k for k, s in enumerate(statuses) if s is SampleStatus.IMPLAUSIBLE_JUMP]
    # Every frame up to the gap limit after the last accepted one (k = 99) is compared and rejected.
    frames_in_gap = P.encoder_gap_limit_us // PERIOD_US
    assert rejected == list(range(100, 100 + frames_in_gap))
    assert statuses[100 + frames_in_gap] is SampleStatus.GAP
    assert all(s is SampleStatus.ACCEPTED for s in statuses[101 + frames_in_gap :])
    assert abs(estimate(state, 300 * PERIOD_US).speed_mps - 1.0) <= SPEED_QUANT_MPS + 1e-6


def test_gap_at_top_speed_rereferences_instead_of_aliasing() -> None:
    """A 310 ms gap at 12.5 rad/s is 3.9 rad of wheel: a wrapped difference would alias."""
    v_mps = TOP_WHEEL_RADPS * R_M
    encs = [f for f in regular_frames(3.0) if not (1.0 < f.sample_s < 1.305)]
    result = run(straight(v_mps, 3.0), 3.0, enc_frames=encs)
    gap = [r for r in result.records if r.status is SampleStatus.GAP]
    assert len(gap) == 1 and gap[0].frame.stamp_us == 1_310_000
    assert gap[0].est.encoder_age_us == 1_310_000 - 1_000_000  # nothing measured across the gap
    after = result.after(1.31)
    assert all(r.status is SampleStatus.ACCEPTED for r in after[1:])
    # The first increment after the reference is a raw one-frame difference (error q / T).
    assert max_speed_error(after) <= R_M * Q_ANGLE_RAD / PERIOD_S + 1e-6
    assert max(abs(r.est.odometry_yaw_rad) for r in result.records) <= ODO_YAW_QUANT_RAD + SLACK
    # The age keeps growing while the encoders are silent, for the service's staleness fault.
    state_in_gap = [r for r in result.records if r.frame.sample_s <= 1.0][-1]
    assert state_in_gap.est.encoder_age_us == 0


def test_encoder_gap_in_a_turn_does_not_drag_the_heading() -> None:
    """Odometry loses a 0.5 s gap's rotation (0.3 rad); the gyro carries the heading across it,
    and the complementary filter must not then pull toward the odometry heading that lost it."""
    omega_radps, duration_s = 0.6, 12.0
    route = Route([Segment(duration_s, 0.5, omega_radps)])
    encs = [f for f in regular_frames(duration_s) if not 2.0 < f.sample_s < 2.5]
    result = run(route, duration_s, enc_frames=encs)
    assert [r.status for r in result.records].count(SampleStatus.GAP) == 1
    bound = Q_GYRO_RADPS / 2 * duration_s + 2 * (ODO_YAW_QUANT_RAD + YAW_CARRY_RAD)
    assert max_yaw_error(result.records) <= bound
    # The odometry heading restarted from the fused one at the gap, so it is right again too.
    end = result.records[-1]
    assert angle_error(end.est.odometry_yaw_rad, end.truth.yaw_rad) <= bound


def test_standstill_ends_when_the_encoders_go_silent() -> None:
    state = initial_state(P)
    for k in range(100):
        state = on_encoders(state, 0.5, 0.5, k * PERIOD_US, Vehicle(), P).state
    last_us = 99 * PERIOD_US
    assert estimate(state, last_us + P.encoder_gap_limit_us).standstill
    assert not estimate(state, last_us + P.encoder_gap_limit_us + 1).standstill


def test_ages_are_none_before_the_first_sample_and_grow() -> None:
    state = initial_state(P)
    est = estimate(state, 5_000)
    assert est.encoder_age_us is None and est.gyro_age_us is None
    assert est.gyro_odometry_disagreement_radps is None and not est.gyro_used
    assert est.gyro_reading_radps is None and est.gyro_yaw_rate_radps is None
    state = on_gyro(state, 0.0, 1_000, P).state
    assert estimate(state, 1_000).gyro_reading_radps == 0.0
    state = on_encoders(state, 0.0, 0.0, 2_000, Vehicle(), P).state
    est = estimate(state, 50_000)
    assert est.gyro_age_us == 49_000
    assert est.encoder_age_us is None  # a reference alone measures nothing yet
    state = on_encoders(state, 0.001, 0.001, 12_000, Vehicle(), P).state
    assert estimate(state, 50_000).encoder_age_us == 38_000


# --------------------------------------------------------------------------- degraded mode


def test_odometry_only_mode_ignores_a_stuck_gyro() -> None:
    radius_m, v_mps, duration_s = 2.0, 0.8, 8.0
    omega_radps = v_mps / radius_m
    route = Route([Segment(duration_s, v_mps, omega_radps)])

    def stuck(t_s: float, truth: Truth) -> float:
        return bus_gyro(-0.3)

    result = run(route, duration_s, gyro_model=stuck, use_gyro=lambda t_s: False)
    settled = result.after(SETTLE_S)
    assert all(not r.est.gyro_used for r in settled)
    assert max(abs(r.est.yaw_rate_radps - omega_radps) for r in settled) <= ODO_RATE_QUANT_RADPS
    assert max_yaw_error(result.records) <= ODO_YAW_QUANT_RAD + YAW_CARRY_RAD
    assert all(gyro_disagrees(r.est, tolerance_radps=0.05) for r in settled)
    assert all(r.est.gyro_age_us is not None and r.est.gyro_age_us <= PERIOD_US for r in settled)
    # The same stream with the gyro trusted would have turned the heading the wrong way.
    trusted = run(route, duration_s, gyro_model=stuck)
    assert max_yaw_error(trusted.records) > 1.0


def test_switch_to_odometry_mid_run_has_no_heading_step() -> None:
    """Gyro good for 3 s, then stuck; the service switches at 3.2 s (its detection latency)."""
    omega_radps, duration_s, fail_s, switch_s = 0.5, 8.0, 3.0, 3.2
    route = Route([Segment(duration_s, 0.6, omega_radps)])

    def failing(t_s: float, truth: Truth) -> float:
        return bus_gyro(truth.omega_radps if t_s < fail_s else 0.0)

    result = run(route, duration_s, gyro_model=failing, use_gyro=lambda t_s: t_s < switch_s)
    steps = [
        angle_error(b.est.yaw_rad, a.est.yaw_rad) for a, b in itertools.pairwise(result.records)
    ]
    # Consecutive headings differ by one frame of rotation plus quantisation, never a jump.
    assert max(steps) <= abs(omega_radps) * 0.0105 + 2 * ODO_YAW_QUANT_RAD
    # What was lost is the bad gyro's 0.2 s before detection, no more: omega * 0.2 s = 0.1 rad,
    # less what the complementary filter pulled back, plus the gyro grid before the failure.
    lost = omega_radps * (switch_s - fail_s)
    end = result.records[-1]
    assert angle_error(end.est.yaw_rad, end.truth.yaw_rad) <= lost + 3.2 * Q_GYRO_RADPS / 2 + 1e-3
    assert (
        angle_error(end.est.yaw_rad, end.truth.yaw_rad)
        >= 0.9 * lost * math.exp(-(duration_s - fail_s) / P.heading_crossover_s)
        - 3.2 * Q_GYRO_RADPS / 2
        - 1e-3
    )


def test_silent_gyro_heading_continues_by_odometry() -> None:
    """The gyro stops after 2 s; the heading keeps turning with the wheels, not frozen."""
    omega_radps, duration_s = 0.6, 6.0
    route = Route([Segment(duration_s, 0.5, omega_radps)])
    gyros = [f for f in regular_frames(duration_s, 3_000) if f.sample_s < 2.0]
    result = run(route, duration_s, gyro_frames=gyros)
    end = result.records[-1]
    assert end.est.gyro_age_us is not None and end.est.gyro_age_us > 3_900_000
    bound = Q_GYRO_RADPS / 2 * 2.0 + ODO_YAW_QUANT_RAD + YAW_CARRY_RAD + 2 * ODO_YAW_QUANT_RAD
    assert angle_error(end.est.yaw_rad, end.truth.yaw_rad) <= bound


def test_gyro_gap_is_bridged_by_odometry() -> None:
    omega_radps, duration_s = 0.6, 6.0
    route = Route([Segment(duration_s, 0.5, omega_radps)])
    gyros = [f for f in regular_frames(duration_s, 3_000) if not 2.0 < f.sample_s < 2.5]
    result = run(route, duration_s, gyro_frames=gyros)
    assert result.gyro_statuses.count(SampleStatus.GAP) == 1
    bound = Q_GYRO_RADPS / 2 * duration_s + 2 * (ODO_YAW_QUANT_RAD + YAW_CARRY_RAD)
    assert max_yaw_error(result.records) <= bound


def test_gyro_disagrees_predicate() -> None:
    base = estimate(initial_state(P), 0)
    assert not gyro_disagrees(base, 0.05)  # no data: staleness is judged from the ages
    est = dataclasses.replace(
        base, gyro_odometry_disagreement_radps=0.08, odometry_yaw_rate_radps=1.0
    )
    assert gyro_disagrees(est, 0.05)
    assert not gyro_disagrees(est, 0.05, relative_tolerance=0.05)  # 0.05 + 0.05 * 1.0 = 0.1
    assert gyro_disagrees(dataclasses.replace(est, gyro_odometry_disagreement_radps=-0.08), 0.05)
    assert gyro_disagrees(est, math.nan)


# --------------------------------------------------------------------------- calibration


def test_radius_multiplier_makes_a_larger_left_wheel_drive_straight() -> None:
    """True left radius 1 % larger: to go straight its wheel turns 1 % slower."""
    v_mps, duration_s = 1.0, 10.0
    route = Route([Segment(duration_s, v_mps, 0.0)], left_radius_m=1.01 * R_M)
    calibrated = Vehicle(left_radius_multiplier=1.01)
    result = run(route, duration_s, vehicle=calibrated)
    settled = result.after(SETTLE_S)
    assert max_speed_error(settled) <= 1.01 * SPEED_QUANT_MPS + 1e-6
    bound = 2.01 * R_M * Q_ANGLE_RAD / TRACK_M + SLACK
    assert max(abs(r.est.odometry_yaw_rad) for r in result.records) <= bound
    assert max(abs(r.est.yaw_rad) for r in result.records) <= bound + 1.01 * YAW_CARRY_RAD
    # Uncalibrated, odometry sees a turn of v (1 - 1/1.01) / l = 0.0198 rad/s (0.198 rad in 10 s).
    uncalibrated = run(route, duration_s, vehicle=Vehicle())
    drift = abs(uncalibrated.records[-1].est.odometry_yaw_rad)
    assert drift == pytest.approx(v_mps * (1 - 1 / 1.01) / TRACK_M * 9.99, rel=0.01)


# --------------------------------------------------------------------------- robustness


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, 3.5, -4.0])
def test_invalid_encoder_values_are_rejected(bad: float) -> None:
    state = on_encoders(initial_state(P), 0.0, 0.0, 0, Vehicle(), P).state
    for left, right in ((bad, 0.0), (0.0, bad)):
        upd = on_encoders(state, left, right, 10_000, Vehicle(), P)
        assert upd.status is SampleStatus.INVALID and upd.state == state


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, 1e300, -41.0])
def test_invalid_gyro_values_are_rejected(bad: float) -> None:
    state = on_gyro(initial_state(P), 0.0, 0, P).state
    upd = on_gyro(state, bad, 10_000, P)
    assert upd.status is SampleStatus.INVALID and upd.state == state


@pytest.mark.parametrize(
    "vehicle",
    [Vehicle(track_m=0.0), Vehicle(wheel_radius_m=math.nan), Vehicle(left_radius_multiplier=-1.0)],
)
def test_unusable_geometry_is_rejected(vehicle: Vehicle) -> None:
    state = on_encoders(initial_state(P), 0.0, 0.0, 0, Vehicle(), P).state
    upd = on_encoders(state, 0.01, 0.01, 10_000, vehicle, P)
    assert upd.status is SampleStatus.INVALID and upd.state == state


any_float = st.floats(allow_nan=True, allow_infinity=True)
angleish = st.one_of(any_float, st.floats(-math.pi, math.pi))
timestamps = st.one_of(st.integers(-(2**62), 2**62), st.integers(-100_000, 10_000_000))
operation = st.one_of(
    st.tuples(st.just("enc"), angleish, angleish, timestamps),
    st.tuples(st.just("gyro"), st.one_of(any_float, st.floats(-40, 40)), timestamps, st.booleans()),
    st.tuples(st.just("est"), timestamps, st.booleans()),
)


def _all_finite(est: Estimate) -> bool:
    for f in dataclasses.fields(est):
        value = getattr(est, f.name)
        if isinstance(value, float) and not math.isfinite(value):
            return False
    return -math.pi < est.yaw_rad <= math.pi


@settings(max_examples=300, deadline=None)
@given(ops=st.lists(operation, max_size=60))
def test_arbitrary_inputs_never_raise_and_stay_finite(ops: list[tuple[object, ...]]) -> None:
    state = initial_state(P)
    for op in ops:
        if op[0] == "enc":
            _, left, right, t_us = op
            assert isinstance(left, float) and isinstance(right, float) and isinstance(t_us, int)
            upd = on_encoders(state, left, right, t_us, Vehicle(), P)
            if not (math.isfinite(left) and math.isfinite(right)):
                assert upd.status is SampleStatus.INVALID
            state = upd.state
        elif op[0] == "gyro":
            _, value, t_us, use = op
            assert isinstance(value, float) and isinstance(t_us, int) and isinstance(use, bool)
            gupd = on_gyro(state, value, t_us, P, use_gyro=use)
            if not math.isfinite(value):
                assert gupd.status is SampleStatus.INVALID
            state = gupd.state
        else:
            _, now_us, use = op
            assert isinstance(now_us, int) and isinstance(use, bool)
            assert _all_finite(estimate(state, now_us, use))
        assert _all_finite(estimate(state, 0))


@settings(max_examples=300, deadline=None)
@given(st.floats(-1e6, 1e6))
def test_wrap_angle_into_half_open_interval(angle_rad: float) -> None:
    wrapped = wrap_angle_rad(angle_rad)
    assert -math.pi < wrapped <= math.pi
    turns = (angle_rad - wrapped) / (2 * math.pi)
    assert abs(turns - round(turns)) <= 1e-9


def test_wrap_angle_edges() -> None:
    assert all(math.isnan(wrap_angle_rad(x)) for x in (math.nan, math.inf, -math.inf))
    assert wrap_angle_rad(-math.pi) == math.pi
    assert wrap_angle_rad(math.pi) == math.pi
    assert wrap_angle_rad(3 * math.pi) == pytest.approx(math.pi)


def test_every_parameter_is_declared_with_a_range_holding_its_default() -> None:
    for f in dataclasses.fields(EstimatorParams):
        spec = spec_of(f)
        assert spec is not None, f.name
        assert spec.doc and spec.lo is not None and spec.hi is not None
        assert spec.lo <= f.default <= spec.hi, f.name  # type: ignore[operator]


def test_gap_limit_never_allows_an_aliased_wrap() -> None:
    for max_speed in (1.0, 12.5, 25.0, 50.0, 100.0):
        params = dataclasses.replace(P, max_wheel_speed_radps=max_speed, max_encoder_gap_s=1.0)
        assert max_speed * params.encoder_gap_limit_us / 1e6 < math.pi
