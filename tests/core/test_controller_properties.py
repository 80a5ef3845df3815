"""Properties of the control law and the controller step over the whole input space.

Bounds are the ones that follow from the paper (and erratum E5), written out here from the
parameters, not taken from the implementation: R_i >= R_v / mu_r gives R_v gamma_s <= mu_r,
zeta <= zeta(pi/2) with tan(zeta(pi/2)) = 8 sqrt(7) / 9 (u = 1/4 in the closed form
zeta = 2 atan(sqrt(u (2 - u))), u = |dpsi| / (2 pi)), and |delta| <= |u_vu| / lambda_t, times
exp(-(|v_prev| - v_c) / T) above v_c.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from typing import Any

from hypothesis import given, settings
from hypothesis import strategies as st

from daemon.core.command import STOP, Command
from daemon.core.controller import (
    DEFAULT,
    DEFAULT_CONFIG,
    ControllerConfig,
    ControllerParams,
    ControllerState,
    assistive_command,
    blend,
    controller_step,
    incircle_radius,
    projection_angle,
    rolling_rate,
    stability_bound_sq,
)
from daemon.core.params import spec_of

TAN_ZETA_MAX = 8.0 * math.sqrt(7.0) / 9.0
REL = 1e-12
TINY = 1e-300

NON_FINITE = st.sampled_from([math.nan, math.inf, -math.inf])
ANY_FINITE = st.floats(allow_nan=False, allow_infinity=False)
ANYTHING = st.floats(allow_nan=True, allow_infinity=True)
# Speeds up to 1e100 m/s: far past anything physical, and short of float overflow in
# delta^2 (the E5 bound) for every parameter set in the declared ranges.
SPEED = st.floats(min_value=-1e100, max_value=1e100, allow_nan=False)


def _declared(cls: type) -> st.SearchStrategy[Any]:
    """Instances of ``cls`` drawn from each field's declared range."""
    fields: dict[str, st.SearchStrategy[Any]] = {}
    for f in dataclasses.fields(cls):
        spec = spec_of(f)
        assert spec is not None
        if isinstance(f.default, bool):
            fields[f.name] = st.booleans()
        else:
            fields[f.name] = st.floats(spec.lo, spec.hi, allow_nan=False)
    return st.builds(cls, **fields)


PARAMS = _declared(ControllerParams)
CONFIGS = _declared(ControllerConfig)


def shrink(v_prev: float, p: ControllerParams) -> float:
    v_c = p.v_m * (1.0 - p.sigma)
    s = abs(v_prev)
    return 1.0 if s <= v_c else math.exp(-(s - v_c) / p.T)


def le(a: float, b: float) -> bool:
    return a <= b * (1.0 + REL) + TINY


@settings(max_examples=400)
@given(SPEED, ANY_FINITE, ANY_FINITE, ANY_FINITE, PARAMS)
def test_finite_in_finite_out(
    u_vu: float, phi: float, dpsi: float, v_prev: float, p: ControllerParams
) -> None:
    assert math.isfinite(incircle_radius(phi, p))
    assert math.isfinite(projection_angle(dpsi, p))
    assert math.isfinite(rolling_rate(u_vu, v_prev, p))
    assert math.isfinite(stability_bound_sq(u_vu, v_prev, p))
    v_c, w_c = assistive_command(u_vu, phi, dpsi, v_prev, p)
    assert math.isfinite(v_c) and math.isfinite(w_c)


@settings(max_examples=200)
@given(st.integers(0, 3), NON_FINITE, SPEED, ANY_FINITE, ANY_FINITE, ANY_FINITE, PARAMS)
def test_non_finite_in_nan_out_never_raises(
    which: int,
    bad: float,
    u_vu: float,
    phi: float,
    dpsi: float,
    v_prev: float,
    p: ControllerParams,
) -> None:
    args = [u_vu, phi, dpsi, v_prev]
    args[which] = bad
    v_c, w_c = assistive_command(args[0], args[1], args[2], args[3], p)
    assert math.isnan(v_c) and math.isnan(w_c)
    assert math.isnan(incircle_radius(bad, p)) and math.isnan(projection_angle(bad, p))
    assert math.isnan(rolling_rate(bad, v_prev, p)) and math.isnan(rolling_rate(u_vu, bad, p))


@settings(max_examples=400)
@given(SPEED, ANY_FINITE, ANY_FINITE, ANY_FINITE, PARAMS)
def test_paper_bounds(
    u_vu: float, phi: float, dpsi: float, v_prev: float, p: ControllerParams
) -> None:
    v_c, w_c = assistive_command(u_vu, phi, dpsi, v_prev, p)
    k = shrink(v_prev, p)
    assert le(abs(v_c), abs(u_vu) * (1.0 + p.mu_r) / p.lambda_t * k)
    assert le(abs(w_c), abs(u_vu) * TAN_ZETA_MAX * p.mu_r / (p.R_v * p.lambda_t) * k)
    # E5, with delta written out independently.
    delta = u_vu * k / p.lambda_t
    e5 = delta * delta * ((1.0 + p.mu_r) ** 2 + (p.mu_r * TAN_ZETA_MAX / p.R_v) ** 2)
    assert le(v_c * v_c + w_c * w_c, e5)
    assert math.isclose(stability_bound_sq(u_vu, v_prev, p), e5, rel_tol=1e-12, abs_tol=TINY)


@settings(max_examples=300)
@given(ANY_FINITE, ANY_FINITE, PARAMS)
def test_named_functions_stay_in_their_ranges(phi: float, dpsi: float, p: ControllerParams) -> None:
    R_i = incircle_radius(phi, p)
    assert le(p.R_v / p.mu_r, R_i) and le(R_i, p.R_v / p.mu_r + p.R_v / 2.0)
    zeta = projection_angle(dpsi, p)
    assert zeta >= 0.0 and le(math.tan(zeta), TAN_ZETA_MAX)


@settings(max_examples=300)
@given(SPEED, ANY_FINITE, ANY_FINITE, ANY_FINITE, PARAMS)
def test_mirror_symmetry(
    u_vu: float, phi: float, dpsi: float, v_prev: float, p: ControllerParams
) -> None:
    v_a, w_a = assistive_command(u_vu, phi, dpsi, v_prev, p)
    v_b, w_b = assistive_command(u_vu, -phi, -dpsi, v_prev, p)
    assert v_a == v_b and w_a == -w_b


BIG = st.floats(min_value=-1e300, max_value=1e300, allow_nan=False)


@settings(max_examples=400)
@given(BIG, BIG, BIG, BIG, st.floats(1.0, 25.5), st.booleans())
def test_blend_lies_between(
    uv: float, uw: float, cv: float, cw: float, n: float, as_command: bool
) -> None:
    user: Command | tuple[float, float] = Command(uv, uw) if as_command else (uv, uw)
    got = blend(user, (cv, cw), n)
    v, w = (got.v_mps, got.omega_radps) if isinstance(got, Command) else got
    assert isinstance(got, Command) == as_command
    assert min(uv, cv) <= v <= max(uv, cv)
    assert min(uw, cw) <= w <= max(uw, cw)
    assert math.isclose(v, uv / n + (n - 1) / n * cv, rel_tol=1e-9, abs_tol=1e-290)
    one = blend(user, (cv, cw), 1.0)
    assert one == user


# ------------------------------------------------------------------- the controller step


def _step(
    f: float,
    s: float,
    speed: float,
    yaw: float,
    psi_ref: float | None,
    p: ControllerParams,
    cfg: ControllerConfig,
    assist: bool,
) -> Any:
    state = ControllerState(psi_ref_rad=psi_ref, last_valid=Command(0.3, 0.1))
    return controller_step(f, s, speed, yaw, state, p, cfg, assist, dt_s=0.01)


@settings(max_examples=500)
@given(
    ANYTHING,
    ANYTHING,
    ANYTHING,
    ANYTHING,
    st.none() | ANYTHING,
    PARAMS,
    CONFIGS,
    st.booleans(),
)
def test_step_never_raises_and_never_emits_non_finite(
    f: float,
    s: float,
    speed: float,
    yaw: float,
    psi_ref: float | None,
    p: ControllerParams,
    cfg: ControllerConfig,
    assist: bool,
) -> None:
    o = _step(f, s, speed, yaw, psi_ref, p, cfg, assist)
    assert o.command.is_finite() and o.user.is_finite() and o.assist.is_finite()
    inputs_ok = all(math.isfinite(x) for x in (f, s, speed, yaw)) and (
        psi_ref is None or math.isfinite(psi_ref)
    )
    assert o.fault == (not inputs_ok)
    if o.fault:
        assert o.command == STOP and o.fault_reason and not o.neutral
        assert o.state.psi_ref_rad is None and o.state.last_valid == Command(0.3, 0.1)
        return
    if o.neutral:
        assert o.command == STOP
        return
    ref = o.state.psi_ref_rad
    assert ref is None or (math.isfinite(ref) and -math.pi < ref <= math.pi)
    assert abs(o.phi_rad) <= math.pi / 2 and abs(o.dpsi_rad) <= math.pi / 2
    assert 1.0 <= o.n_eff <= p.n
    c, u, a = o.command, o.user, o.assist
    assert min(u.v_mps, a.v_mps) <= c.v_mps <= max(u.v_mps, a.v_mps) or not assist
    assert min(u.omega_radps, a.omega_radps) <= c.omega_radps <= max(u.omega_radps, a.omega_radps)
    assert abs(u.v_mps) <= max(cfg.v_max_mps, cfg.v_rev_max_mps)
    assert abs(u.omega_radps) <= cfg.omega_max_radps
    k = shrink(speed, p)
    assert le(abs(a.v_mps), abs(u.v_mps) * (1.0 + p.mu_r) / p.lambda_t * k)
    assert le(abs(a.omega_radps), abs(u.v_mps) * TAN_ZETA_MAX * p.mu_r / (p.R_v * p.lambda_t) * k)
    if not assist or p.n == 1.0:
        assert c == u
    assert o.state.last_valid == c


UNIT = st.floats(-1.0, 1.0, allow_nan=False)
SMALL_ANGLE = st.floats(-1.0, 1.0, allow_nan=False)


@settings(max_examples=300)
@given(UNIT, UNIT, st.floats(-3.0, 3.0), SMALL_ANGLE, SMALL_ANGLE, PARAMS, CONFIGS)
def test_step_mirror_symmetry(
    f: float,
    s: float,
    speed: float,
    yaw: float,
    psi_ref: float,
    p: ControllerParams,
    cfg: ControllerConfig,
) -> None:
    """Steering left vs right (and drifting left vs right of a held heading) mirror omega."""
    a = _step(f, s, speed, yaw, psi_ref, p, cfg, True)
    b = _step(f, -s, speed, -yaw, -psi_ref, p, cfg, True)
    assert a.neutral == b.neutral and a.holding == b.holding
    assert math.isclose(a.command.v_mps, b.command.v_mps, rel_tol=1e-12, abs_tol=1e-12)
    assert math.isclose(a.command.omega_radps, -b.command.omega_radps, rel_tol=1e-9, abs_tol=1e-12)


@settings(max_examples=300)
@given(UNIT, UNIT, st.floats(-3.0, 3.0), SMALL_ANGLE, PARAMS, CONFIGS)
def test_step_off_or_n_one_is_the_user(
    f: float, s: float, speed: float, yaw: float, p: ControllerParams, cfg: ControllerConfig
) -> None:
    a = _step(f, s, speed, yaw, 0.0, p, cfg, False)
    b = _step(f, s, speed, yaw, 0.0, dataclasses.replace(p, n=1.0), cfg, True)
    assert a.command == a.user == b.command == b.user


# ------------------------------------------------ heading hold: no step in the stick angle


def _omega_lipschitz_bound(p: ControllerParams, cfg: ControllerConfig, dt_s: float) -> float:
    """An upper bound on |d omega / d a| [rad/s per rad] of the blended yaw rate, a the stick
    angle at a fixed stick magnitude <= 1 and a fixed controller state, written out from the
    law (DEFAULT's heading hold; v_prev <= v_c so delta is not shrunk):

    omega = omega_u / n_e + (1 - 1/n_e) omega_c. |d omega_u/da| <= omega_max; the spin wedge's
    smoothstep has slope <= 1.5 / (pi/2 - start), so |d(1/n_e)/da| <= (n - 1) that;
    omega_c = delta tan(zeta(g e)) / R_i(a) with |omega_c| <= W = (v_max / lambda_t) tan(z) mu_r
    / R_v, z the largest zeta the leashed error can give; d delta / da <= v_max / lambda_t
    (<= W in the product), d(1/R_i)/da <= mu_r^2 / R_v (<= W mu_r), and the error moves only
    by omega_u dt: d e / da <= omega_max dt, through zeta's chord slope and sec^2.
    """
    d0 = cfg.zeta_linear_zone_rad
    dpsi_max = cfg.hold_gain * cfg.hold_max_error_rad
    chord = projection_angle(d0, p) / d0
    z = chord * dpsi_max if dpsi_max < d0 else projection_angle(dpsi_max, p)
    delta_max = cfg.v_max_mps / p.lambda_t
    w_c = delta_max * math.tan(z) * p.mu_r / p.R_v
    w_u = cfg.omega_max_radps
    wedge = (p.n - 1.0) * 1.5 / (math.pi / 2 - cfg.spin_blend_start_rad)
    through_error = delta_max * p.mu_r / p.R_v / math.cos(z) ** 2 * chord * cfg.hold_gain
    return w_u + wedge * (w_u + w_c) + w_c * (1.0 + p.mu_r) + through_error * w_u * dt_s


def _omega_at(angle: float, mag: float, speed: float, yaw: float, psi_ref: float) -> float:
    state = ControllerState(psi_ref_rad=psi_ref, last_valid=STOP)
    o = controller_step(
        mag * math.cos(angle),
        -mag * math.sin(angle),
        speed,
        yaw,
        state,
        DEFAULT,
        DEFAULT_CONFIG,
        True,
        dt_s=0.01,
    )
    assert not o.neutral and not o.fault
    return o.command.omega_radps


@settings(max_examples=300)
@given(
    st.floats(-math.pi / 2, math.pi / 2 - 1e-4),
    st.floats(0.1, 1.0),
    st.floats(0.0, 1.0),
    st.floats(-0.5, 0.5),
    st.floats(-0.5, 0.5),
)
def test_hold_yaw_rate_is_continuous_in_the_stick_angle(
    angle: float, mag: float, speed: float, yaw: float, psi_ref: float
) -> None:
    """No step as the stick angle grows: |d omega| / |d a| over small steps stays under the
    law's own Lipschitz bound anywhere on the forward half, for a fixed controller state."""
    h = 1e-5
    bound = _omega_lipschitz_bound(DEFAULT, DEFAULT_CONFIG, 0.01)
    slope = (
        abs(
            _omega_at(angle + h, mag, speed, yaw, psi_ref)
            - _omega_at(angle, mag, speed, yaw, psi_ref)
        )
        / h
    )
    assert slope <= bound


def test_hold_yaw_rate_has_no_step_where_the_old_deadband_ended() -> None:
    """A fine sweep through 0-10 degrees (the old 5-degree latch edge): the largest slope
    stays under the bound, and the yaw rate changes sign only at a = 0 (held on heading)."""
    bound = _omega_lipschitz_bound(DEFAULT, DEFAULT_CONFIG, 0.01)
    h = 1e-4
    angles = [i * h for i in range(-1745, 1746)]
    omegas = [_omega_at(a, 1.0, 1.0, 0.0, 0.0) for a in angles]
    slopes = [abs(b - a) / h for a, b in itertools.pairwise(omegas)]
    assert max(slopes) <= bound
    assert all((w > 0) == (a > 0) for a, w in zip(angles, omegas, strict=True) if a != 0.0)
