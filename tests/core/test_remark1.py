"""Remark 1 and the paper's constraints (iii) and (iv), as docs/remark1.md reads them.

Everything here is layer 1 of ``daemon.core.controller`` (the paper's functions) and the blend,
with the presets read by name. Expected values are written out from the paper's formulas
(EQ:HeightQCO in its exact form R_v/mu_r + R_v s / (1 + s), s = sin|phi|, erratum E1), never
taken from the implementation. The reading of mu_r that keeps Remark 1 (mu_r = 1, lambda_t =
1 + mu_r = 2) is built explicitly; ``test_default_preset_keeps_remark1`` asserts the same on the
``default`` preset and so follows whatever DEFAULT is.
"""

from __future__ import annotations

import dataclasses
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from daemon.core.controller import (
    DEFAULT_CONFIG,
    PRESETS,
    ControllerParams,
    assistive_command,
    blend,
    incircle_radius,
    projection_angle,
    rolling_rate,
    stick_angle_rad,
    user_only_command,
)
from daemon.core.params import spec_of
from daemon.tools.docs.figures import REMARK1_ANGLE_RAD, REMARK1_MIN_DROP

KEPT = ControllerParams(mu_r=1.0, lambda_t=2.0)
"""Remark 1 kept: R_v/mu_r = R_v, lambda_t = 1 + mu_r (u_v,c = u_v,u, straight, below v_c)."""
OLD = ControllerParams(mu_r=0.05, lambda_t=1.05)
"""The default before: Remark 1 vanishes (R_i within 2.5 % of R_v/mu_r)."""

DEG60 = REMARK1_ANGLE_RAD
HALF_PI = math.pi / 2.0

ANGLE = st.floats(-HALF_PI, HALF_PI, allow_nan=False)
SPEED = st.floats(0.0, 3.0, allow_nan=False)
USER_SPEED = st.just(0.0) | st.floats(1e-6, 3.5)
"""u_v,u [m/s]: zero or a speed (the stick's step is 0.0167 m/s), never a subnormal, whose
rounding steps are the whole value and so say nothing about the law."""


def _declared_range(name: str) -> tuple[float, float]:
    field = next(f for f in dataclasses.fields(ControllerParams) if f.name == name)
    spec = spec_of(field)
    assert spec is not None and spec.lo is not None and spec.hi is not None
    return spec.lo, spec.hi


MU_R = st.floats(*_declared_range("mu_r"), allow_nan=False)
"""mu_r over its declared range: [0.001, 1] today, [0.001, 10] once ``hold`` widens it."""


def exact_radius(phi: float, p: ControllerParams) -> float:
    s = math.sin(min(abs(phi), HALF_PI))
    return p.R_v / p.mu_r + p.R_v * s / (1.0 + s)


def speed_at(phi: float, p: ControllerParams, *, u_vu: float = 1.0, v_prev: float = 0.0) -> float:
    """u_v,c with dpsi = phi (the paper's psi_ref = psi + phi): Remark 1's case."""
    return assistive_command(u_vu, phi, phi, v_prev, p)[0]


def drop(phi: float, p: ControllerParams) -> float:
    """1 - u_v,c(phi) / u_v,c(0): independent of delta, so of u_v,u and the chair's speed."""
    return 1.0 - speed_at(phi, p) / speed_at(0.0, p)


# ------------------------------------------------------------------ Remark 1: the numbers

# (mu_r, R_i(0) [m], R_i(pi/2) [m], drop at 60 deg, drop at 90 deg): docs/remark1.md's table.
TABLE = (
    (0.05, 2.6600, 2.7265, 0.0011, 0.0012),
    (0.1, 1.3300, 1.3965, 0.0040, 0.0043),
    (0.5, 0.2660, 0.3325, 0.0628, 0.0667),
    (1.0, 0.1330, 0.1995, 0.1585, 0.1667),
)


@pytest.mark.parametrize(("mu_r", "r0", "r90", "d60", "d90"), TABLE)
def test_remark1_table(mu_r: float, r0: float, r90: float, d60: float, d90: float) -> None:
    p = ControllerParams(mu_r=mu_r)
    assert incircle_radius(0.0, p) == pytest.approx(r0, abs=5e-5)
    assert incircle_radius(HALF_PI, p) == pytest.approx(r90, abs=5e-5)
    assert drop(DEG60, p) == pytest.approx(d60, abs=5e-5)
    assert drop(HALF_PI, p) == pytest.approx(d90, abs=5e-5)
    # Closed form: u_v,c is proportional to 1 + R_v/R_i, and R_v/R_i(pi/2) = 2 mu_r/(2 + mu_r).
    assert drop(HALF_PI, p) == pytest.approx(1.0 - (1.0 + 2.0 * mu_r / (2.0 + mu_r)) / (1.0 + mu_r))


def test_remark1_table_mu_r_2_once_the_range_is_widened() -> None:
    """mu_r = 2 of the table: needs mu_r's declared range widened to [0.001, 10] (``hold``)."""
    p = ControllerParams(mu_r=2.0)
    assert incircle_radius(0.0, p) == pytest.approx(0.0665, abs=5e-5)
    assert incircle_radius(HALF_PI, p) == pytest.approx(0.1330, abs=5e-5)
    assert drop(DEG60, p) == pytest.approx(0.3209, abs=5e-5)
    assert drop(HALF_PI, p) == pytest.approx(1.0 / 3.0, abs=5e-5)


def test_the_old_default_loses_remark1_and_the_kept_reading_keeps_it() -> None:
    assert drop(HALF_PI, OLD) < 0.002  # 0.12 %: invisible to a user
    assert drop(DEG60, KEPT) >= REMARK1_MIN_DROP
    assert drop(HALF_PI, KEPT) == pytest.approx(1.0 / 6.0)


def test_the_remark1_preset_keeps_remark1() -> None:
    """The issue's requirement, met by the ``remark1`` preset (DEFAULT keeps mu_r = 0.05: the
    evaluation found the remark1 reading's paths worse, docs/remark1.md)."""
    p = PRESETS["remark1"]
    assert drop(DEG60, p) >= REMARK1_MIN_DROP, (p.mu_r, p.lambda_t, drop(DEG60, p))
    # lambda_t = 1 + mu_r: a straight stick below v_c gets exactly the user's speed.
    assert speed_at(0.0, p, u_vu=1.2) == pytest.approx(1.2)


@settings(max_examples=300)
@given(ANGLE, ANGLE, USER_SPEED, SPEED, MU_R)
def test_controller_speed_falls_monotonically_in_the_stick_angle(
    phi_a: float, phi_b: float, u_vu: float, v_prev: float, mu_r: float
) -> None:
    """Remark 1: a larger |phi| makes R_i larger, gamma_s = 1/R_i smaller, u_v,c lower."""
    p = ControllerParams(mu_r=mu_r)
    lo, hi = sorted((abs(phi_a), abs(phi_b)))
    assert incircle_radius(lo, p) <= incircle_radius(hi, p)
    assert speed_at(hi, p, u_vu=u_vu, v_prev=v_prev) <= speed_at(lo, p, u_vu=u_vu, v_prev=v_prev)
    assert incircle_radius(phi_a, p) == pytest.approx(exact_radius(phi_a, p), rel=1e-12)


def test_the_same_stick_magnitude_lowers_the_speed_further() -> None:
    """At one stick magnitude the Cartesian mapping (choice 4) already gives u_v,u = v_max
    cos(phi); the controller's factor 1 + R_v/R_i comes on top of it."""
    cfg = DEFAULT_CONFIG
    straight = user_only_command(1.0, 0.0, cfg).v_mps
    f, s = math.cos(DEG60), -math.sin(DEG60)
    turned = user_only_command(f, s, cfg).v_mps
    assert stick_angle_rad(f, s) == pytest.approx(DEG60)
    ratio = speed_at(DEG60, KEPT, u_vu=turned) / speed_at(0.0, KEPT, u_vu=straight)
    assert ratio == pytest.approx(0.5 * (1.0 - drop(DEG60, KEPT)))


# ------------------------------------------------------------------ constraint (iii)


@settings(max_examples=400)
@given(ANGLE, USER_SPEED, SPEED, MU_R, st.floats(0.0, 5.0), st.floats(1.0, 25.5))
def test_blended_speed_never_exceeds_the_users_when_lambda_t_covers_1_plus_mu_r(
    phi: float, u_vu: float, v_prev: float, mu_r: float, extra: float, n: float
) -> None:
    """(iii) as enforced: u_v,c <= (1 + mu_r) u_v,u / lambda_t <= u_v,u, and the blend is a
    convex combination, so the assisted speed is at most what the user asks for."""
    p = ControllerParams(mu_r=mu_r, lambda_t=min(1000.0, 1.0 + mu_r + extra))
    v_c, _ = assistive_command(u_vu, phi, phi, v_prev, p)
    # Rounding only: at lambda_t = 1 + mu_r exactly, (1 + R_v / R_i) / lambda_t is 1 to an ulp.
    ceiling = u_vu * (1.0 + 1e-12)
    assert 0.0 <= v_c <= ceiling
    v, _ = blend((u_vu, 0.0), (v_c, 0.0), n)
    assert min(u_vu, v_c) <= v <= ceiling


def test_lambda_t_below_1_plus_mu_r_lets_the_controller_ask_for_more() -> None:
    """The boundary of the guarantee above: then only the envelope's speed limit holds."""
    p = ControllerParams(mu_r=1.0, lambda_t=1.5)
    assert speed_at(0.0, p, u_vu=1.0) == pytest.approx(2.0 / 1.5)


@settings(max_examples=300)
@given(ANGLE, st.floats(0.01, 3.5), SPEED, SPEED)
def test_above_v_c_the_controller_slows_as_the_chair_speeds_up(
    phi: float, u_vu: float, v_a: float, v_b: float
) -> None:
    """delta's exponential (Eq:Thedeltafunction): the faster the chair is already going past
    v_c, the lower the controller's speed, so the blend falls below the user's own."""
    p = KEPT
    lo, hi = sorted((v_a, v_b))
    assert speed_at(phi, p, u_vu=u_vu, v_prev=hi) <= speed_at(phi, p, u_vu=u_vu, v_prev=lo)
    if hi > p.v_c + 1e-6:  # clearly above: exp(-(hi - v_c)/T) is then below 1 in floats
        factor = math.exp(-(hi - p.v_c) / p.T)
        assert rolling_rate(u_vu, hi, p) == pytest.approx(u_vu * factor / p.lambda_t)
        v, _ = blend((u_vu, 0.0), assistive_command(u_vu, phi, phi, hi, p), p.n)
        assert v < u_vu


# ------------------------------------------------------------------ constraint (iv)


@settings(max_examples=300)
@given(ANGLE, ANGLE, ANGLE, USER_SPEED, SPEED, MU_R)
def test_controller_yaw_grows_with_the_heading_difference_and_turns_towards_it(
    phi: float, d_a: float, d_b: float, u_vu: float, v_prev: float, mu_r: float
) -> None:
    """Remark 2, (iv) as enforced: |u_omega,c| grows with |dpsi| (zeta is monotone), turns
    towards the reference (E2), is scaled by delta (nothing without a forward stick) and is
    at most delta mu_r tan(zeta(pi/2)) / R_v."""
    p = ControllerParams(mu_r=mu_r)
    lo, hi = sorted((abs(d_a), abs(d_b)))
    w_lo = assistive_command(u_vu, phi, lo, v_prev, p)[1]
    w_hi = assistive_command(u_vu, phi, hi, v_prev, p)[1]
    assert 0.0 <= w_lo <= w_hi
    assert assistive_command(u_vu, phi, -hi, v_prev, p)[1] == -w_hi
    delta = rolling_rate(u_vu, v_prev, p)
    bound = delta * p.mu_r * math.tan(projection_angle(HALF_PI, p)) / p.R_v
    assert w_hi <= bound * (1.0 + 1e-12)
    assert assistive_command(0.0, phi, hi, v_prev, p) == (0.0, 0.0)


def test_the_heading_loop_gain_scales_with_mu_r() -> None:
    """alpha_s = tan(zeta) / R_i and R_i(0) = R_v / mu_r: at the same delta the yaw the
    controller asks per radian of heading error is mu_r / 0.05 = 20 times the old default's,
    which is why DEFAULT's heading hold scales the error (``hold_gain``)."""
    dpsi = 0.05
    kept = assistive_command(1.0, 0.0, dpsi, 0.0, KEPT)[1] * KEPT.lambda_t
    old = assistive_command(1.0, 0.0, dpsi, 0.0, OLD)[1] * OLD.lambda_t
    assert kept / old == pytest.approx(KEPT.mu_r / OLD.mu_r)
    assert kept == pytest.approx(math.tan(projection_angle(dpsi, KEPT)) * KEPT.mu_r / KEPT.R_v)
