"""The paper's control law (hand values, the reference table) and the controller layer.

Expected values are computed here independently of ``daemon.core.controller``: by hand, from the
paper's literal triangle form of EQ:HeightQCO, or from the closed form of zeta derived in the
comments below, never by calling the function under test.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from typing import Any

import pytest

from daemon.core.command import STOP, Command
from daemon.core.controller import (
    CONFIGS,
    DEFAULT,
    DEFAULT_CONFIG,
    PAPER,
    PAPER_CONFIG,
    PRESETS,
    REMARK1,
    REMARK1_CONFIG,
    ControllerConfig,
    ControllerOutput,
    ControllerParams,
    ControllerState,
    assistive_command,
    blend,
    controller_step,
    hold_rate_radps,
    incircle_radius,
    preset,
    projection_angle,
    rolling_rate,
    stability_bound_sq,
    stick_angle_rad,
    user_only_command,
    wrap_angle_rad,
)
from daemon.core.params import spec_of

# The reference table's parameter set (controller-notes.md).
REF = ControllerParams(R_v=0.133, mu_r=0.1, sigma=0.38, T=2.0, lambda_t=25.0, v_m=2.0, n=2.0)
R_V = 0.133
HALF_PI = math.pi / 2


def triangle_inradius(phi: float, R_v: float = R_V) -> float:
    """EQ:HeightQCO's square root, literally (triangle sides), with |phi| (erratum E1)."""
    a = abs(phi)
    r_i = R_v / math.cos(a)
    l_i = 2.0 * R_v * math.tan(a)
    S_i = (2.0 * r_i + l_i) / 2.0
    return math.sqrt((S_i - r_i) ** 2 * (S_i - l_i) / S_i)


def zeta_closed_form(dpsi: float) -> float:
    """zeta with u = |dpsi| / (2 pi): S_c/pi - h_c^2 = R_v^2 u (2 - u), so
    a_c / (2 R_v) = sqrt(u (2 - u)) and zeta = 2 atan(sqrt(u (2 - u))) (no R_v left)."""
    u = min(abs(dpsi), HALF_PI) / (2.0 * math.pi)
    return 2.0 * math.atan(math.sqrt(u * (2.0 - u)))


def delta_by_hand(u_vu: float, v_prev: float, p: ControllerParams) -> float:
    v_c = p.v_m * (1.0 - p.sigma)
    s = abs(v_prev)
    return (u_vu if s <= v_c else u_vu * math.exp(-(s - v_c) / p.T)) / p.lambda_t


def u_c_by_hand(
    u_vu: float, phi: float, dpsi: float, v_prev: float, p: ControllerParams
) -> tuple[float, float]:
    R_i = p.R_v / p.mu_r + triangle_inradius(phi, p.R_v)
    d = delta_by_hand(u_vu, v_prev, p)
    zeta = math.copysign(zeta_closed_form(dpsi), dpsi)
    return d * (1.0 + p.R_v / R_i), d * math.tan(zeta) / R_i


# ---------------------------------------------------------------- R_i (EQ:HeightQCO, E1)


@pytest.mark.parametrize(
    ("phi", "expected"),
    [
        (0.0, 1.33),  # R_v / mu_r
        (math.pi / 6, 1.33 + 0.133 * 0.5 / 1.5),  # sin = 1/2
        (-math.pi / 6, 1.33 + 0.133 * 0.5 / 1.5),  # E1: same radius both sides
        (HALF_PI, 1.33 + 0.133 / 2.0),  # sin = 1: the maximum
        (-HALF_PI, 1.33 + 0.133 / 2.0),
        (math.pi / 4, 1.33 + 0.133 * (math.sqrt(0.5) / (1.0 + math.sqrt(0.5)))),
    ],
)
def test_incircle_radius_by_hand(phi: float, expected: float) -> None:
    assert incircle_radius(phi, REF) == pytest.approx(expected, rel=1e-14)


@pytest.mark.parametrize("phi", [0.1, 0.5, -0.5, 1.0, -1.2, 1.5, -1.55])
def test_incircle_radius_matches_the_literal_triangle(phi: float) -> None:
    assert incircle_radius(phi, REF) == pytest.approx(1.33 + triangle_inradius(phi), rel=1e-12)


@pytest.mark.parametrize("eps", [1e-3, 1e-6])
def test_incircle_radius_accurate_near_half_pi(eps: float) -> None:
    """E1's accuracy claim. At phi = pi/2 - eps, sin = cos(eps), and by hand
    s / (1 + s) = 1/2 - eps^2/8 + O(eps^4); the triangle form loses digits there (tan -> inf)."""
    expected = 1.33 + 0.133 * (0.5 - eps * eps / 8.0)
    assert incircle_radius(HALF_PI - eps, REF) == pytest.approx(expected, rel=1e-13)
    assert incircle_radius(-(HALF_PI - eps), REF) == pytest.approx(expected, rel=1e-13)
    if eps < 1e-5:
        literal = 1.33 + triangle_inradius(HALF_PI - eps)
        assert abs(literal - expected) / expected > 1e-9


def test_literal_negative_angle_would_be_asymmetric() -> None:
    """Erratum E1's claim: the literal triangle at -0.5 has an inradius 2.84x that at +0.5."""

    def literal(phi: float) -> float:  # EQ:HeightQCO without |.|: l_i < 0 for phi < 0
        r_i = R_V / math.cos(phi)
        l_i = 2 * R_V * math.tan(phi)
        S_i = (2 * r_i + l_i) / 2
        return math.sqrt((S_i - r_i) ** 2 * (S_i - l_i) / S_i)

    assert literal(-0.5) / literal(0.5) == pytest.approx(2.84, abs=0.005)
    assert incircle_radius(-0.5, REF) == incircle_radius(0.5, REF)


def test_incircle_radius_clamps_to_the_domain() -> None:
    assert incircle_radius(3.0, REF) == incircle_radius(HALF_PI, REF)
    assert incircle_radius(-1e300, REF) == incircle_radius(HALF_PI, REF)


# ------------------------------------------------------ zeta (Eq:Finalcapparameters)


@pytest.mark.parametrize(
    ("dpsi", "expected"),
    [
        (0.0, 0.0),
        # |dpsi| = pi/2: u = 1/4, u (2 - u) = 7/16.
        (HALF_PI, 2.0 * math.atan(math.sqrt(7.0) / 4.0)),
        (-HALF_PI, 2.0 * math.atan(math.sqrt(7.0) / 4.0)),
        # |dpsi| = pi/4: u = 1/8, u (2 - u) = 15/64.
        (math.pi / 4, 2.0 * math.atan(math.sqrt(15.0) / 8.0)),
        (-math.pi / 4, 2.0 * math.atan(math.sqrt(15.0) / 8.0)),
        (3.0, 2.0 * math.atan(math.sqrt(7.0) / 4.0)),  # clamped to pi/2
    ],
)
def test_projection_angle_by_hand(dpsi: float, expected: float) -> None:
    assert projection_angle(dpsi, REF) == pytest.approx(expected, rel=1e-14, abs=1e-300)


@pytest.mark.parametrize("dpsi", [1e-12, 1e-6, 0.01, 0.3, -0.7, 1.2, -1.5])
def test_projection_angle_closed_form(dpsi: float) -> None:
    assert projection_angle(dpsi, REF) == pytest.approx(zeta_closed_form(dpsi), rel=1e-12)


def test_projection_angle_does_not_depend_on_R_v() -> None:
    other = dataclasses.replace(REF, R_v=0.3)
    for dpsi in (0.05, 0.4, 1.3):
        assert projection_angle(dpsi, other) == pytest.approx(zeta_closed_form(dpsi), rel=1e-12)


def test_projection_angle_small_dpsi_grows_like_sqrt() -> None:
    """The infinite slope at 0 that the controller layer's linear zone exists for."""
    for dpsi in (1e-10, 1e-8, 1e-6):
        assert projection_angle(dpsi, REF) == pytest.approx(2 * math.sqrt(dpsi / math.pi), 1e-5)


# --------------------------------------------------------- delta (Eq:Thedeltafunction)


def test_rolling_rate_below_and_at_v_c() -> None:
    # v_c = 2.0 * (1 - 0.38) = 1.24 m/s.
    assert rolling_rate(1.0, 0.0, REF) == pytest.approx(0.04, rel=1e-15)
    assert rolling_rate(1.0, 1.24, REF) == pytest.approx(0.04, rel=1e-15)
    assert rolling_rate(2.5, -1.0, REF) == pytest.approx(0.1, rel=1e-15)


def test_rolling_rate_above_v_c() -> None:
    assert rolling_rate(1.0, 3.24, REF) == pytest.approx(0.04 / math.e, rel=1e-13)
    assert rolling_rate(1.0, 5.24, REF) == pytest.approx(0.04 * math.exp(-2.0), rel=1e-13)
    # E4: reverse compares |v| with v_c.
    assert rolling_rate(1.0, -3.24, REF) == pytest.approx(0.04 / math.e, rel=1e-13)


def test_rolling_rate_continuous_at_v_c() -> None:
    below = rolling_rate(1.0, 1.24 - 1e-12, REF)
    above = rolling_rate(1.0, 1.24 + 1e-9, REF)
    assert above < below
    assert above == pytest.approx(below, rel=1e-9)


def test_rolling_rate_sign_follows_u_vu() -> None:
    assert rolling_rate(-1.0, 0.0, REF) == pytest.approx(-0.04, rel=1e-15)
    assert rolling_rate(-1.0, 3.24, REF) == pytest.approx(-0.04 / math.e, rel=1e-13)
    assert rolling_rate(0.0, 3.0, REF) == 0.0


# ------------------------------------------------ u_c (Eq:Geoemtricocontrolvector), blend


@pytest.mark.parametrize(
    ("u_vu", "phi", "dpsi", "v_prev"),
    [
        (1.0, 0.0, 0.0, 0.0),
        (1.0, -0.4, -0.4, 0.3),
        (1.0, 0.4, -0.2, 0.3),
        (2.0, 1.5, 1.5, 1.8),
        (0.5, 1.55, -1.55, 0.0),
        (1.3, -1.0, 0.1, 3.0),
        (-1.0, 0.3, 0.3, -0.5),
    ],
)
def test_assistive_command_against_independent_formula(
    u_vu: float, phi: float, dpsi: float, v_prev: float
) -> None:
    v_c, w_c = assistive_command(u_vu, phi, dpsi, v_prev, REF)
    ev, ew = u_c_by_hand(u_vu, phi, dpsi, v_prev, REF)
    assert v_c == pytest.approx(ev, rel=1e-12)
    assert w_c == pytest.approx(ew, rel=1e-12, abs=1e-300)


def test_assistive_command_straight_by_hand() -> None:
    # phi = dpsi = 0: R_i = 1.33, delta = 1/25, u_v_c = 0.04 (1 + 0.1), no yaw.
    v_c, w_c = assistive_command(1.0, 0.0, 0.0, 0.0, REF)
    assert v_c == pytest.approx(0.044, rel=1e-14)
    assert w_c == 0.0


def test_assistive_command_sign_follows_dpsi() -> None:
    """E2: the literal zeta >= 0 would only ever turn left."""
    assert assistive_command(1.0, 0.3, 0.3, 0.0, REF)[1] > 0
    assert assistive_command(1.0, -0.3, -0.3, 0.0, REF)[1] < 0
    assert assistive_command(1.0, 0.3, -0.3, 0.0, REF)[1] < 0


REFERENCE_TABLE = [
    # phi, dpsi, u_vu, v_prev, R_i, zeta, delta, u_vc, u_omegac  (controller-notes.md)
    (0.0, 0.0, 1.0, 0.0, 1.330000000, 0.000000000, 0.040000000, 0.044000000, 0.000000000),
    (0.3, 0.3, 1.0, 0.5, 1.360338537, 0.592639546, 0.040000000, 0.043910791, 0.019800521),
    (-0.5, -0.5, 1.0, 0.5, 1.373100241, 0.745317438, 0.040000000, 0.043874444, -0.026884795),
    (1.2, 1.2, 1.5, 1.0, 1.394160813, 1.062785290, 0.060000000, 0.065723873, 0.077299714),
    (0.7, 0.2, 2.0, 1.5, 1.382110468, 0.490517012, 0.070247634, 0.077007539, 0.027143937),
    (-1.0, -1.0, 2.0, 2.0, 1.390775131, 0.992241148, 0.054708913, 0.059940733, -0.060230698),
]


@pytest.mark.parametrize("row", REFERENCE_TABLE, ids=[f"row{i}" for i in range(6)])
def test_reference_table(row: tuple[float, ...]) -> None:
    phi, dpsi, u_vu, v_prev, R_i, zeta, delta, u_vc, u_wc = row
    # The table is printed to 9 decimals, so agreement to 1e-9 means within half a last digit.
    tol = 0.5e-9 + 1e-15
    assert abs(incircle_radius(phi, REF) - R_i) <= tol
    assert abs(projection_angle(dpsi, REF) - zeta) <= tol
    assert abs(rolling_rate(u_vu, v_prev, REF) - delta) <= tol
    got_v, got_w = assistive_command(u_vu, phi, dpsi, v_prev, REF)
    assert abs(got_v - u_vc) <= tol
    assert abs(got_w - u_wc) <= tol


def test_paper_preset_is_the_reference_set() -> None:
    assert PAPER == REF


def test_blend_by_hand() -> None:
    assert blend((1.0, 0.5), (0.2, -0.5), 2.0) == pytest.approx((0.6, 0.0))
    assert blend((1.0, 0.5), (0.2, -0.5), 4.0) == pytest.approx((0.4, -0.25))
    got = blend(Command(1.0, 0.5), Command(0.2, -0.5), 4.0)
    assert isinstance(got, Command)
    assert (got.v_mps, got.omega_radps) == pytest.approx((0.4, -0.25))


def test_blend_n_one_is_the_user_exactly() -> None:
    user = Command(0.123456789, -0.987654321)
    assert blend(user, Command(5.0, 5.0), 1.0) == user
    assert blend((0.1, 0.2), (7.0, -7.0), 1.0) == (0.1, 0.2)


def test_blend_refuses_bad_n_without_raising() -> None:
    for n in (0.5, math.nan, math.inf):
        v, w = blend((1.0, 1.0), (0.0, 0.0), n)
        assert math.isnan(v) and math.isnan(w)


def test_stability_bound_by_hand() -> None:
    # tan(zeta(pi/2)) = tan(2 atan(sqrt(7)/4)) = 2t/(1 - t^2) = 8 sqrt(7) / 9.
    tz = 8.0 * math.sqrt(7.0) / 9.0
    d = 0.04
    expected = d * d * ((1.1) ** 2 + (0.1 * tz / 0.133) ** 2)
    assert stability_bound_sq(1.0, 0.0, REF) == pytest.approx(expected, rel=1e-13)


def test_paper_stability_bound_as_written_fails() -> None:
    """E5's reason: the printed bound, gamma_s at max R_i, is exceeded at phi = dpsi = 0."""
    m = 1.0 / REF.n
    d = rolling_rate(1.0, 0.0, REF)
    R_i_max, R_i_min = 1.33 + 0.133 / 2, 1.33
    tz = 8.0 * math.sqrt(7.0) / 9.0
    printed = (1 - m) ** 2 * d**2 * ((1 + 0.133 / R_i_max) ** 2 + (tz / R_i_min) ** 2)
    v_c, w_c = assistive_command(1.0, 0.0, 0.0, 0.0, REF)
    assert v_c**2 + w_c**2 > printed
    assert v_c**2 + w_c**2 <= stability_bound_sq(1.0, 0.0, REF)


def test_named_functions_never_raise_on_non_finite() -> None:
    for bad in (math.nan, math.inf, -math.inf):
        assert math.isnan(incircle_radius(bad, REF))
        assert math.isnan(projection_angle(bad, REF))
        assert math.isnan(rolling_rate(bad, 0.0, REF))
        assert math.isnan(rolling_rate(1.0, bad, REF))
        assert math.isnan(stability_bound_sq(1.0, bad, REF))
        for args in ((bad, 0.1, 0.1, 0.0), (1.0, bad, 0.1, 0.0), (1.0, 0.1, bad, 0.0)):
            assert all(math.isnan(x) for x in assistive_command(*args, REF))
        assert all(math.isnan(x) for x in assistive_command(1.0, 0.1, 0.1, bad, REF))


# ------------------------------------------------------------------ parameters, presets


def test_every_field_is_declared_with_a_range() -> None:
    for cls in (ControllerParams, ControllerConfig):
        obj = cls()
        for field in dataclasses.fields(cls):
            spec = spec_of(field)
            assert spec is not None and spec.doc, field.name
            value = getattr(obj, field.name)
            if isinstance(value, bool):
                continue
            assert spec.lo is not None and spec.hi is not None, field.name
            assert spec.lo <= value <= spec.hi, field.name


def test_n_range_fits_the_bus() -> None:
    (n_field,) = [f for f in dataclasses.fields(ControllerParams) if f.name == "n"]
    spec = spec_of(n_field)
    assert spec is not None and (spec.lo, spec.hi) == (1.0, 25.5)
    ControllerParams(n=25.5)
    ControllerParams(n=1.0)
    for bad in (25.6, 0.99, math.nan, math.inf):
        with pytest.raises(ValueError, match="n"):
            ControllerParams(n=bad)


def test_config_construction_refuses_out_of_range() -> None:
    with pytest.raises(ValueError, match="stick_deadband"):
        ControllerConfig(stick_deadband=0.9)


def test_presets() -> None:
    assert PRESETS == {"paper": PAPER, "default": DEFAULT, "remark1": REMARK1}
    # REMARK1 is DEFAULT with the other reading of mu_r (and the hold gain that reading needs).
    assert dataclasses.replace(REMARK1, mu_r=DEFAULT.mu_r, lambda_t=DEFAULT.lambda_t) == DEFAULT
    assert dataclasses.replace(REMARK1_CONFIG, hold_gain=DEFAULT_CONFIG.hold_gain) == DEFAULT_CONFIG
    assert (PAPER.R_v, PAPER.sigma, PAPER.T, PAPER.lambda_t) == (0.133, 0.38, 2.0, 25.0)
    assert DEFAULT.v_m == DEFAULT_CONFIG.v_max_mps  # v_m is the forward speed limit
    assert DEFAULT_CONFIG.v_max_mps == pytest.approx(6 / 3.6)
    assert DEFAULT_CONFIG.v_rev_max_mps == pytest.approx(2 / 3.6)
    assert DEFAULT_CONFIG.omega_max_radps == 1.5
    assert DEFAULT_CONFIG.heading_hold and not PAPER_CONFIG.heading_hold
    assert PAPER_CONFIG.zeta_linear_zone_rad == 0.0
    assert preset("paper") == (PAPER, PAPER_CONFIG)
    assert preset("default") == (DEFAULT, DEFAULT_CONFIG)
    assert preset("remark1") == (REMARK1, REMARK1_CONFIG)
    assert set(CONFIGS) == set(PRESETS)


def test_default_assistance_is_meaningful() -> None:
    """With DEFAULT, straight driving below v_c is not slowed by the blend (choice 2)."""
    v_c, _ = assistive_command(1.2, 0.0, 0.0, 0.5, DEFAULT)
    assert v_c == pytest.approx(1.2, rel=1e-12)  # (1 + mu_r) / lambda_t = 1
    v_paper, _ = assistive_command(1.2, 0.0, 0.0, 0.5, PAPER)
    assert v_paper == pytest.approx(1.2 * 1.1 / 25)


# --------------------------------------------------------------------- controller layer

S0 = ControllerState()
DT_S = 0.01  # one tick at 100 Hz


def step(
    f: float,
    s: float,
    *,
    speed: float = 0.5,
    yaw: float = 0.0,
    state: ControllerState = S0,
    params: ControllerParams = DEFAULT,
    cfg: ControllerConfig = DEFAULT_CONFIG,
    assist: bool = True,
    dt_s: float = DT_S,
    heading_trusted: bool = True,
    yaw_limited_radps: float | None = None,
) -> ControllerOutput:
    return controller_step(
        f,
        s,
        speed,
        yaw,
        state,
        params,
        cfg,
        assist,
        dt_s=dt_s,
        heading_trusted=heading_trusted,
        yaw_limited_radps=yaw_limited_radps,
    )


def test_user_only_mapping() -> None:
    cfg = DEFAULT_CONFIG
    assert user_only_command(1.0, 0.0, cfg) == Command(6 / 3.6, -0.0)
    assert user_only_command(-1.0, 0.0, cfg).v_mps == pytest.approx(-2 / 3.6)
    assert user_only_command(0.5, 1.0, cfg) == Command(0.5 * 6 / 3.6, -1.5)
    assert user_only_command(0.0, -1.0, cfg) == Command(0.0, 1.5)
    assert user_only_command(3.0, -7.0, cfg) == Command(6 / 3.6, 1.5)  # clamped


def test_stick_angle() -> None:
    assert stick_angle_rad(1.0, 0.0) == 0.0
    assert stick_angle_rad(1.0, -1.0) == pytest.approx(math.pi / 4)  # left: positive
    assert stick_angle_rad(1.0, 1.0) == pytest.approx(-math.pi / 4)
    assert stick_angle_rad(0.0, 1.0) == pytest.approx(-HALF_PI)
    assert stick_angle_rad(-1.0, -1.0) == pytest.approx(math.pi / 4)  # mirrored, not 3pi/4


@pytest.mark.parametrize(("params", "cfg"), [(DEFAULT, DEFAULT_CONFIG), (PAPER, PAPER_CONFIG)])
def test_side_right_is_negative_omega(params: ControllerParams, cfg: ControllerConfig) -> None:
    held = ControllerState(psi_ref_rad=0.0)  # a tick into a drive (heading hold integrating)
    o = step(0.8, 0.5, params=params, cfg=cfg, state=held)
    assert o.user.omega_radps < 0 and o.assist.omega_radps < 0 and o.command.omega_radps < 0
    assert o.phi_rad < 0 and o.dpsi_rad < 0
    o = step(0.8, -0.5, params=params, cfg=cfg, state=held)
    assert o.user.omega_radps > 0 and o.assist.omega_radps > 0 and o.command.omega_radps > 0


def test_centred_stick_is_neutral() -> None:
    latched = ControllerState(psi_ref_rad=0.2, last_valid=Command(1.0, 0.1))
    for f, s in [(0.0, 0.0), (0.05, 0.05), (-0.07, 0.0), (0.0, 0.08)]:
        o = step(f, s, state=latched)
        assert o.neutral and not o.fault
        assert o.command == STOP
        assert o.state.psi_ref_rad is None  # hold released
        assert o.state.last_valid == Command(1.0, 0.1)  # the controlled stop starts here
    o = step(0.1, 0.0)
    assert not o.neutral and o.command.v_mps > 0


@pytest.mark.parametrize("f_s", [(1.0, 0.0), (0.4, -0.7), (-0.6, 0.3), (0.0, 1.0), (0.2, 0.9)])
def test_assist_off_or_n_one_is_the_user_exactly(f_s: tuple[float, float]) -> None:
    f, s = f_s
    expected = user_only_command(f, s, DEFAULT_CONFIG)
    o = step(f, s, assist=False, yaw=0.7, state=ControllerState(psi_ref_rad=0.0))
    assert o.command == expected and o.user == expected and o.state.psi_ref_rad is None
    one = dataclasses.replace(DEFAULT, n=1.0)
    assert step(f, s, params=one, yaw=0.7).command == expected


def test_paper_config_layer_is_the_paper_function() -> None:
    o = step(0.9, -0.4, speed=1.5, yaw=2.0, params=PAPER, cfg=PAPER_CONFIG)
    u_vu = 0.9 * PAPER_CONFIG.v_max_mps
    phi = math.atan2(0.4, 0.9)
    assert o.dpsi_rad == o.phi_rad == pytest.approx(phi)
    v_c, w_c = u_c_by_hand(u_vu, phi, phi, 1.5, PAPER)
    assert o.assist.v_mps == pytest.approx(v_c, rel=1e-12)
    assert o.assist.omega_radps == pytest.approx(w_c, rel=1e-12)
    n = PAPER.n
    assert o.command.v_mps == pytest.approx((u_vu + (n - 1) * v_c) / n, rel=1e-12)
    assert o.command.omega_radps == pytest.approx((0.4 * 1.5 + (n - 1) * w_c) / n, rel=1e-12)


def test_heading_hold_starts_at_the_heading_and_integrates_the_stick() -> None:
    gain = DEFAULT_CONFIG.hold_gain
    # The first driving tick after a reset holds the heading the chair has: no error.
    o1 = step(1.0, 0.1, yaw=0.3)
    assert o1.holding and o1.state.psi_ref_rad == 0.3 and o1.dpsi_rad == 0.0
    # The next tick's reference has turned by the user-only yaw rate times dt.
    o2 = step(1.0, 0.1, yaw=0.3, state=o1.state, dt_s=0.02)
    omega_u = -0.1 * DEFAULT_CONFIG.omega_max_radps
    assert o2.state.psi_ref_rad == pytest.approx(0.3 + omega_u * 0.02, abs=1e-15)
    assert o2.dpsi_rad == pytest.approx(gain * omega_u * 0.02, abs=1e-15)
    assert o2.assist.omega_radps < 0 and o2.command.omega_radps < o2.user.omega_radps / 2
    # The chair turning as asked keeps the error at zero: the hold does not fight the user.
    o3 = step(1.0, 0.1, yaw=o2.state.psi_ref_rad + omega_u * 0.01, state=o2.state)
    assert o3.dpsi_rad == pytest.approx(0.0, abs=1e-15)


def test_heading_hold_corrects_a_drift_off_a_straight_stick() -> None:
    held = ControllerState(psi_ref_rad=0.3)
    o = step(1.0, 0.0, yaw=0.4, state=held)  # drifted 0.1 rad to the left
    assert o.state.psi_ref_rad == 0.3
    assert o.dpsi_rad == pytest.approx(-0.1 * DEFAULT_CONFIG.hold_gain)
    assert o.assist.omega_radps < 0 and o.command.omega_radps < 0  # turns back right


def test_heading_hold_has_no_dead_zone() -> None:
    """Any stick angle, however small, turns the reference (the old deadband is gone)."""
    held = ControllerState(psi_ref_rad=0.0)
    for side in (-0.01, 0.001, 0.02, 0.0804):
        o = step(1.0, side, state=held)
        assert o.state.psi_ref_rad == pytest.approx(-side * 1.5 * DT_S, abs=1e-15)
        assert math.copysign(1.0, o.command.omega_radps) == -math.copysign(1.0, side)


def test_heading_hold_error_is_leashed() -> None:
    held = ControllerState(psi_ref_rad=0.0)
    limit = DEFAULT_CONFIG.hold_max_error_rad
    o = step(1.0, 0.0, yaw=1.0, state=held)
    assert o.dpsi_rad == pytest.approx(-limit * DEFAULT_CONFIG.hold_gain)
    assert o.state.psi_ref_rad == pytest.approx(1.0 - limit)  # dragged along
    o = step(1.0, 0.0, yaw=-1.0, state=held)
    assert o.state.psi_ref_rad == pytest.approx(-1.0 + limit)
    o = step(1.0, 0.0, yaw=0.1, state=held)
    assert o.state.psi_ref_rad == 0.0  # inside the leash: not moved
    # A stick held hard over while the chair cannot follow: the reference stays a leash ahead.
    state, yaw = held, 0.0
    for _ in range(500):
        state = step(1.0, -1.0, yaw=yaw, state=state).state
    assert state.psi_ref_rad == pytest.approx(limit)


@pytest.mark.parametrize(
    ("f", "s", "kw"),
    [
        (0.0, 0.0, {}),  # neutral: controlled stop
        (1.0, 0.0, {"assist": False}),  # assist off
        (1.0, 0.0, {"params": dataclasses.replace(DEFAULT, n=1.0), "assist": False}),
        (0.0, 1.0, {}),  # turning on the spot: n_eff = 1
        (0.0, -0.5, {}),
        (1.0, 0.0, {"heading_trusted": False}),  # no heading to hold
        (1.0, math.nan, {}),  # fault
        (1.0, 0.0, {"dt_s": math.inf}),
    ],
)
def test_heading_hold_resets(f: float, s: float, kw: dict[str, Any]) -> None:
    o = step(f, s, yaw=0.5, state=ControllerState(psi_ref_rad=0.2), **kw)
    assert o.state.psi_ref_rad is None and not o.holding
    # The next driving tick starts from the heading the chair then has.
    again = step(1.0, 0.0, yaw=-1.2, state=o.state)
    assert again.state.psi_ref_rad == -1.2 and again.dpsi_rad == 0.0


def test_heading_hold_keeps_integrating_where_the_spin_wedge_fades() -> None:
    a = 0.5 * (DEFAULT_CONFIG.spin_blend_start_rad + HALF_PI)
    f, s = math.cos(a), math.sin(a)
    o = step(f, s, yaw=0.0, state=ControllerState(psi_ref_rad=0.0))
    assert 1.0 < o.n_eff < DEFAULT.n and o.holding
    assert o.state.psi_ref_rad == pytest.approx(-s * 1.5 * DT_S)


def test_heading_hold_negative_dt_does_not_advance() -> None:
    o = step(1.0, 0.5, yaw=0.0, state=ControllerState(psi_ref_rad=0.1), dt_s=-0.5)
    assert o.state.psi_ref_rad == 0.1


def test_hold_rate_is_the_users_or_what_the_envelope_let_through() -> None:
    assert hold_rate_radps(0.8, None) == 0.8
    assert hold_rate_radps(0.8, 0.3) == 0.3  # clipped: no faster than the chair was allowed
    assert hold_rate_radps(-0.8, 0.3) == -0.3
    assert hold_rate_radps(0.2, -0.5) == 0.2  # the chair may turn that fast: the user's
    assert hold_rate_radps(0.0, 0.4) == 0.0  # a clipped correction does not move psi_ref


def test_anti_windup_in_the_step() -> None:
    held = ControllerState(psi_ref_rad=0.0)
    free = step(1.0, -1.0, state=held)
    clipped = step(1.0, -1.0, state=held, yaw_limited_radps=0.6)
    assert free.state.psi_ref_rad == pytest.approx(1.5 * DT_S)
    assert clipped.state.psi_ref_rad == pytest.approx(0.6 * DT_S)
    # Held against a yaw limit for a long time, the reference stays with the chair.
    state, yaw, w_allowed = held, 0.0, 0.6
    for _ in range(300):
        state = step(1.0, -1.0, yaw=yaw, state=state, yaw_limited_radps=w_allowed).state
        yaw += w_allowed * DT_S
    assert state.psi_ref_rad is not None
    assert abs(wrap_angle_rad(state.psi_ref_rad - yaw)) < 1e-9  # no wind-up


def test_no_trusted_heading_leaves_the_yaw_to_the_user() -> None:
    for f, s in [(1.0, 0.07), (0.6, -0.4), (-0.8, 0.3)]:
        o = step(f, s, yaw=0.7, state=ControllerState(psi_ref_rad=0.0), heading_trusted=False)
        assert o.command.omega_radps == o.user.omega_radps
        # The speed is still the blend's.
        assert o.command.v_mps == pytest.approx(blend(o.user, o.assist, DEFAULT.n).v_mps)
        assert not o.holding
    # Without heading hold configured, the paper's literal reading: dpsi = phi.
    cfg = dataclasses.replace(DEFAULT_CONFIG, heading_hold=False)
    o = step(1.0, 0.1, cfg=cfg, heading_trusted=False)
    assert o.dpsi_rad == o.phi_rad and o.command.omega_radps != o.user.omega_radps
    assert step(1.0, 0.1, cfg=cfg).command == o.command


def test_heading_hold_off_ignores_yaw() -> None:
    cfg = dataclasses.replace(DEFAULT_CONFIG, heading_hold=False)
    a = step(1.0, 0.0, yaw=0.0, cfg=cfg)
    b = step(1.0, 0.0, yaw=0.4, cfg=cfg, state=a.state)
    assert not b.holding and b.command == a.command and b.dpsi_rad == 0.0


@pytest.mark.parametrize(
    ("x", "expected"),
    [
        (0.0, 0.0),
        (math.pi, math.pi),
        (-math.pi, math.pi),
        (3 * math.pi, math.pi),
        (7.0, 7.0 - 2 * math.pi),
        (-7.0, -7.0 + 2 * math.pi),
        (1e6, 1e6 - 159155 * 2 * math.pi),
    ],
)
def test_wrap_angle(x: float, expected: float) -> None:
    got = wrap_angle_rad(x)
    assert -math.pi < got <= math.pi
    assert got == pytest.approx(expected, abs=1e-9)


def test_heading_hold_wraps_across_pi() -> None:
    # Latched at 3.1 rad; the heading went on past +pi and now reads -3.1 rad.
    gain = DEFAULT_CONFIG.hold_gain
    o = step(1.0, 0.0, yaw=-3.1, state=ControllerState(psi_ref_rad=3.1))
    assert o.dpsi_rad == pytest.approx(gain * (6.2 - 2 * math.pi))  # err -0.083: turn right
    assert o.command.omega_radps < 0 and o.state.psi_ref_rad == 3.1
    o = step(1.0, 0.0, yaw=3.1, state=ControllerState(psi_ref_rad=-3.1))
    assert o.dpsi_rad == pytest.approx(gain * (2 * math.pi - 6.2))
    assert o.command.omega_radps > 0
    # Integrating the stick across +pi wraps the reference into (-pi, pi].
    o = step(1.0, -1.0, yaw=3.13, state=ControllerState(psi_ref_rad=3.13), dt_s=0.02)
    assert o.state.psi_ref_rad == pytest.approx(3.16 - 2 * math.pi)
    assert o.dpsi_rad == pytest.approx(gain * 0.03)


def _omega_near_zero(cfg: ControllerConfig, half_width: float, n_pts: int) -> list[float]:
    yaws = [half_width * (2 * i / (n_pts - 1) - 1) for i in range(n_pts)]
    return [
        step(
            1.0, 0.0, speed=0.5, yaw=y, cfg=cfg, state=ControllerState(psi_ref_rad=0.0)
        ).command.omega_radps
        for y in yaws
    ]


def test_no_chatter_omega_is_lipschitz_near_zero() -> None:
    """Near dpsi = 0 the held command is Lipschitz with the linear zone, not without it."""
    cfg = DEFAULT_CONFIG
    d0 = cfg.zeta_linear_zone_rad
    half, n_pts = 0.1, 2001
    step_yaw = 2 * half / (n_pts - 1)
    om = _omega_near_zero(cfg, half, n_pts)
    slope = max(abs(b - a) for a, b in itertools.pairwise(om)) / step_yaw
    # Independent bound: d/d(dpsi) of ((n-1)/n) delta tan(zeta) / R_i with the chord slope
    # zeta(d0)/d0, sec^2 taken at the largest |dpsi| swept.
    # dpsi = hold_gain * err, so zeta's chord slope is taken per unit of heading error.
    delta = DEFAULT_CONFIG.v_max_mps / DEFAULT.lambda_t  # speed 0.5 < v_c
    R_i0 = DEFAULT.R_v / DEFAULT.mu_r
    gain = cfg.hold_gain
    chord = zeta_closed_form(d0) / d0
    sec2 = 1.0 / math.cos(zeta_closed_form(gain * half)) ** 2
    bound = (DEFAULT.n - 1) / DEFAULT.n * delta * sec2 * chord * gain / R_i0
    assert 0.5 * bound < slope <= bound
    # Continuous at 0 (odd function through the origin).
    assert om[n_pts // 2] == 0.0
    # The paper's zeta (no zone) has a far steeper slope right at 0: what would chatter.
    exact = dataclasses.replace(cfg, zeta_linear_zone_rad=0.0)
    tiny = _omega_near_zero(exact, 1e-8, 3)
    assert abs(tiny[2] - tiny[1]) / 1e-8 > 100 * bound


def _closed_loop_sign_flips(cfg: ControllerConfig, err0: float) -> tuple[int, float]:
    """Heading hold at 100 Hz on a chair that follows the command exactly."""
    state = ControllerState(psi_ref_rad=0.0)
    yaw, flips, last_sign, dt = err0, 0, 0.0, 0.01
    for _ in range(800):
        o = step(1.0, 0.0, speed=1.0, yaw=yaw, cfg=cfg, state=state)
        state = o.state
        w = o.command.omega_radps
        sign = math.copysign(1.0, w) if w != 0.0 else 0.0
        if sign and last_sign and sign != last_sign:
            flips += 1
        last_sign = sign or last_sign
        yaw += w * dt
    return flips, yaw


def test_no_chatter_in_closed_loop() -> None:
    flips, yaw = _closed_loop_sign_flips(DEFAULT_CONFIG, 0.2)
    assert flips == 0 and abs(yaw) < 1e-3
    # Without the linear zone the same loop chatters about the reference.
    exact = dataclasses.replace(DEFAULT_CONFIG, zeta_linear_zone_rad=0.0)
    flips_exact, _ = _closed_loop_sign_flips(exact, 0.2)
    assert flips_exact > 50


def test_reverse_is_mirrored() -> None:
    o = step(-1.0, 0.0)
    assert o.user.v_mps == pytest.approx(-2 / 3.6)
    assert o.assist.v_mps < 0 and o.command.v_mps < 0 and o.phi_rad == 0.0
    # Back-left: the user-only mapping turns counter-clockwise; the controller agrees.
    o = step(-0.8, -0.3, cfg=dataclasses.replace(DEFAULT_CONFIG, heading_hold=False))
    assert o.user.omega_radps > 0 and o.assist.omega_radps > 0 and o.command.omega_radps > 0
    assert 0 < o.phi_rad < HALF_PI
    # With equal speed limits, reverse is forward with the speed's sign flipped.
    cfg = dataclasses.replace(DEFAULT_CONFIG, v_rev_max_mps=1.0, v_max_mps=1.0)
    fwd, rev = step(0.7, -0.4, cfg=cfg), step(-0.7, -0.4, cfg=cfg)
    assert rev.assist.v_mps == -fwd.assist.v_mps
    assert rev.assist.omega_radps == fwd.assist.omega_radps
    assert rev.command.v_mps == -fwd.command.v_mps


def test_reverse_heading_hold_corrects_the_right_way() -> None:
    o = step(-1.0, 0.0, yaw=0.1, state=ControllerState(psi_ref_rad=0.0))
    assert o.holding and o.command.omega_radps < 0  # drifted CCW: turn CW, rolling backwards


@pytest.mark.parametrize(("params", "cfg"), [(DEFAULT, DEFAULT_CONFIG), (PAPER, PAPER_CONFIG)])
def test_spin_on_the_spot(params: ControllerParams, cfg: ControllerConfig) -> None:
    for s in (1.0, -1.0, 0.5):
        o = step(0.0, s, params=params, cfg=cfg, speed=0.0)
        assert o.command == Command(0.0, -s * 1.5)  # the user's own spin, bounded by omega_max
        assert o.n_eff == 1.0
    for f in (0.02, -0.02, 0.1):
        o = step(f, 1.0, params=params, cfg=cfg)
        assert o.command.is_finite() and abs(o.command.omega_radps) <= 1.5
        assert o.command.omega_radps < -1.0  # a real spin, not 1.5/n


@pytest.mark.parametrize("hold", [False, True])
def test_spin_wedge_is_continuous(hold: bool) -> None:
    """Sweeping a full-deflection stick from straight ahead to sideways: no jumps (heading
    hold off, dpsi = phi; and on, from one held state)."""
    cfg = dataclasses.replace(DEFAULT_CONFIG, heading_hold=hold)
    held = ControllerState(psi_ref_rad=0.1)
    n_pts = 4000
    cmds = []
    for i in range(n_pts + 1):
        a = HALF_PI * i / n_pts
        cmds.append(step(math.cos(a), math.sin(a), cfg=cfg, state=held).command)
    dw = max(abs(b.omega_radps - a.omega_radps) for a, b in itertools.pairwise(cmds))
    dv = max(abs(b.v_mps - a.v_mps) for a, b in itertools.pairwise(cmds))
    assert dw < 0.01 and dv < 0.01
    assert step(math.cos(1.2), math.sin(1.2), cfg=cfg).n_eff == DEFAULT.n  # before the wedge


def test_mirror_symmetry_of_the_layer() -> None:
    for f, s in [(1.0, 0.3), (0.5, 0.9), (-0.6, 0.4), (0.9, 0.02)]:
        a, b = step(f, s, yaw=0.2), step(f, -s, yaw=0.2)
        assert a.command.v_mps == b.command.v_mps
        assert a.command.omega_radps == -b.command.omega_radps
    # Held heading: drift to one side mirrors drift to the other.
    a = step(1.0, 0.0, yaw=0.05, state=ControllerState(psi_ref_rad=0.0))
    b = step(1.0, 0.0, yaw=-0.05, state=ControllerState(psi_ref_rad=0.0))
    assert a.command.omega_radps == -b.command.omega_radps != 0.0


@pytest.mark.parametrize("which", ["forward", "side", "speed_mps", "yaw_rad"])
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_input_is_a_fault(which: str, bad: float) -> None:
    args = {"forward": 0.8, "side": 0.1, "speed_mps": 0.5, "yaw_rad": 0.0}
    args[which] = bad
    before = ControllerState(psi_ref_rad=0.1, last_valid=Command(0.9, 0.05))
    o = controller_step(
        args["forward"],
        args["side"],
        args["speed_mps"],
        args["yaw_rad"],
        before,
        DEFAULT,
        DEFAULT_CONFIG,
        True,
        dt_s=DT_S,
    )
    assert o.fault and not o.neutral
    assert o.command == STOP and o.command.is_finite()
    assert which in o.fault_reason
    assert o.state.psi_ref_rad is None and o.state.last_valid == Command(0.9, 0.05)


def test_non_finite_state_is_a_fault() -> None:
    o = step(1.0, 0.0, state=ControllerState(psi_ref_rad=math.nan))
    assert o.fault and o.command == STOP


def test_fault_even_with_assist_off() -> None:
    assert step(1.0, 0.0, yaw=math.nan, assist=False).fault


def test_the_remark1_preset_keeps_remark_1_and_default_does_not() -> None:
    """Remark 1: a larger stick angle gives a larger R_i and so a lower controller speed.
    The ``remark1`` preset's u_v,c at a 60-degree stick is at least 15 % below its value
    straight ahead (same u'_v,u and v_prev), by EQ:HeightQCO written out here
    (R_v/mu_r + R_v s/(1+s)); DEFAULT, the evaluated better reading (docs/remark1.md), lowers
    it by about 0.1 % only."""
    u_vu, v_prev = 1.0, 0.5
    got = {}
    for name, p in (("remark1", REMARK1), ("default", DEFAULT)):
        delta = u_vu / p.lambda_t  # v_prev < v_c
        R_i = [p.R_v / p.mu_r + p.R_v * s / (1 + s) for s in (0.0, math.sin(math.pi / 3))]
        by_hand = [delta * (1 + p.R_v / r) for r in R_i]
        got[name] = [assistive_command(u_vu, phi, 0.0, v_prev, p)[0] for phi in (0.0, math.pi / 3)]
        assert got[name] == pytest.approx(by_hand, rel=1e-12)
        # Straight ahead below v_c the controller's speed is the user's (lambda_t = 1 + mu_r).
        assert got[name][0] == pytest.approx(u_vu, rel=1e-12)
    assert got["remark1"][1] <= 0.85 * got["remark1"][0]
    assert 0.995 * got["default"][0] < got["default"][1] < got["default"][0]
    # The paper preset keeps the paper's numbers and the paper's law.
    assert PAPER == REF and not PAPER_CONFIG.heading_hold
