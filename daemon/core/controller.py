"""The geometric assistive controller (Tafrishi et al., ICRA 2022) and the layer that drives it.

Two layers, both pure (no clock, no I/O, no module-level mutable state; the memo of
``with_reliance`` only reuses results of a pure function):

1. **The paper's control law**, one function per equation: ``incircle_radius`` (EQ:HeightQCO),
   ``projection_angle`` (Eq:Finalcapparameters with Eq:FinalformulaguessSc), ``rolling_rate``
   (Eq:Thedeltafunction), ``assistive_command`` (Eq:Geoemtricocontrolvector with
   Eq:Thegammafunction and Eq:Alphageodesicarclength), ``blend`` (Eq:theControllerMainDefi) and
   ``stability_bound_sq`` (Eq:TransformNewInqControllerStableBound, corrected), with the errata
   E1-E5 of ``controller-notes.md``. Angles are clamped to the paper's domain [-pi/2, pi/2]; a
   non-finite argument gives NaN results, never an exception.
2. **The controller step** ``controller_step``: joystick mapping (choice 4), heading reference
   and heading hold (choice 1), reverse, spin on the spot, neutral and faults (choice 6), and the
   blend. It returns the blended target *before* the safety gate (``daemon.core.safety``), which
   enforces the hard envelope (choice 3) and ramps every stop; it never raises.

Presets: ``PAPER`` (the paper's numbers), ``DEFAULT`` (a WHILL-class chair in SI units) and
``REMARK1`` (DEFAULT with the reading of mu_r that keeps the paper's Remark 1; docs/remark1.md).
Units: SI everywhere; stick deflections in [-1, 1]. The errata, the presets' choices and the
controller-layer choices (heading hold, the linear zone of zeta, spin on the spot, reverse) are
specified in docs/controller.md.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass
from typing import Any, overload

from daemon.core.command import STOP, Command
from daemon.core.params import param, spec_of
from daemon.core.units import wrap_angle_rad

HALF_PI = math.pi / 2.0
_NAN = math.nan

Pair = tuple[float, float]


def _validate(obj: Any) -> None:
    """Refuse a dataclass whose numeric fields are non-finite or outside their declared range.

    Construction-time only (config load): the ranges come from the ``param`` declarations, so
    they are stated once. The hot path never raises.
    """
    for field in dataclasses.fields(obj):
        spec = spec_of(field)
        value = getattr(obj, field.name)
        if spec is None or isinstance(value, bool) or not isinstance(value, int | float):
            continue
        if not math.isfinite(value):
            raise ValueError(f"{type(obj).__name__}.{field.name}: {value!r} is not finite")
        if (spec.lo is not None and value < spec.lo) or (spec.hi is not None and value > spec.hi):
            raise ValueError(
                f"{type(obj).__name__}.{field.name}: {value!r} outside [{spec.lo}, {spec.hi}]"
            )


@dataclass(frozen=True, slots=True)
class ControllerParams:
    """Parameters of the paper's control law, under the paper's symbols (SI units).

    - ``R_v``: virtual wheel radius [m] (= the drive wheel radius R, WHILL 0.133 m).
    - ``mu_r``: the "small scaler" of EQ:HeightQCO [1]; R_i >= R_v / mu_r.
    - ``sigma``: critical velocity ratio [1], v_c = v_m (1 - sigma) (Eq:Thedeltafunction).
    - ``T``: speed scale of the exponential in lambda_s [m/s] (erratum E3).
    - ``lambda_t``: the "time step difference" dividing lambda_s [1] (Eq:Thedeltafunction).
    - ``v_m``: maximum velocity allowance [m/s].
    - ``n``: reliance on the controller [1] (Eq:theControllerMainDefi), n = 1 is the user alone;
      at most 25.5 because it travels as uint8 at 0.1 resolution on the bus.

    The class defaults are the ``DEFAULT`` preset (see docs/controller.md).
    """

    R_v: float = param(0.133, unit="m", lo=0.01, hi=1.0, doc="virtual wheel radius R_v")
    mu_r: float = param(
        0.05, unit="1", lo=0.001, hi=10.0, doc="scaler of the minimum incircle radius R_v/mu_r"
    )
    sigma: float = param(
        0.38, unit="1", lo=0.0, hi=1.0, doc="critical velocity ratio, v_c = v_m (1 - sigma)"
    )
    T: float = param(
        2.0, unit="m/s", lo=0.01, hi=100.0, doc="speed scale of lambda_s's decay above v_c"
    )
    lambda_t: float = param(
        1.05, unit="1", lo=0.5, hi=1000.0, doc="divisor of lambda_s in delta = lambda_s/lambda_t"
    )
    v_m: float = param(6.0 / 3.6, unit="m/s", lo=0.1, hi=10.0, doc="maximum velocity allowance v_m")
    n: float = param(
        2.0, unit="1", lo=1.0, hi=25.5, doc="reliance on the controller (1 = user alone)"
    )

    def __post_init__(self) -> None:
        _validate(self)

    @property
    def v_c(self) -> float:
        """Critical velocity v_c = v_m (1 - sigma) [m/s] (Eq:Thedeltafunction)."""
        return self.v_m * (1.0 - self.sigma)


PAPER = ControllerParams(R_v=0.133, mu_r=0.1, sigma=0.38, T=2.0, lambda_t=25.0, v_m=2.0, n=2.0)
"""The paper's numbers (mu_r, v_m and n are not fixed by the paper: see docs/controller.md)."""

DEFAULT = ControllerParams()
"""SI-meaningful assistance for a WHILL-class chair (reasoning in docs/controller.md): the
evaluated better of the two readings of mu_r (docs/remark1.md)."""

REMARK1 = ControllerParams(mu_r=1.0, lambda_t=2.0)
"""DEFAULT with the reading of mu_r under which the paper's Remark 1 holds (R_v/mu_r small:
a 60-degree stick lowers u_v,c by 16 %), lambda_t = 1 + mu_r (docs/remark1.md). Not the
default: the evaluation found its paths worse than the user's own (docs/evaluation.md)."""

PRESETS: dict[str, ControllerParams] = {"paper": PAPER, "default": DEFAULT, "remark1": REMARK1}


def with_reliance(params: ControllerParams, n: float) -> ControllerParams:
    """``params`` with the reliance ``n`` (a live reload changes only n).

    The same value as ``dataclasses.replace(params, n=n)``, validated by ``__post_init__`` as
    that is, but built once per (params, n) and then reused: the tick asks for it a hundred
    times a second, and validating the same seven numbers each time was a tenth of a tick.
    ValueError for an n outside its declared range, as ``replace`` raises.
    """
    if n == params.n:
        return params
    return _with_reliance(params, n)


@functools.lru_cache(maxsize=16)
def _with_reliance(params: ControllerParams, n: float) -> ControllerParams:
    # A memo of a pure function of immutable values (n steps by 0.1 on the bus): it holds no
    # state any result depends on.
    return dataclasses.replace(params, n=n)


# --------------------------------------------------------------------------------------------
# Layer 1: the paper's functions
# --------------------------------------------------------------------------------------------


def _clamp(x: float, lo: float, hi: float) -> float:
    return min(max(x, lo), hi)


def _clamp_angle(angle_rad: float) -> float:
    return _clamp(angle_rad, -HALF_PI, HALF_PI)


def incircle_radius(phi: float, params: ControllerParams) -> float:
    """R_i(phi) of EQ:HeightQCO [m], with |phi| (erratum E1), phi clamped to [-pi/2, pi/2].

    The square root of EQ:HeightQCO is the inradius of the isosceles triangle with legs
    r_i = R_v / cos(phi) and base l_i = 2 R_v tan(phi); it equals R_v sin|phi| / (1 + sin|phi|)
    exactly, which is the form used (no tan(pi/2), no lost digits near |phi| = pi/2). Range:
    [R_v/mu_r, R_v/mu_r + R_v/2]. Non-finite phi gives NaN.
    """
    if not math.isfinite(phi):
        return _NAN
    s = math.sin(abs(_clamp_angle(phi)))
    return params.R_v / params.mu_r + params.R_v * s / (1.0 + s)


def projection_angle(dpsi: float, params: ControllerParams) -> float:
    """zeta(dpsi) >= 0 [rad] (Eq:Finalcapparameters with S_c from Eq:FinalformulaguessSc).

    S_c = R_v^2 |dpsi| (Gauss-Bonnet, Eq:Gauss-Bonnetbase), h_c = S_c / (2 pi R_v),
    a_c = 2 sqrt(S_c/pi - h_c^2), zeta = 2 atan(a_c / (2 R_v)); dpsi clamped to [-pi/2, pi/2].
    S_c/pi - h_c^2 = R_v^2 |dpsi|/pi (1 - |dpsi|/(4 pi)) is >= 0 for |dpsi| <= 4 pi, so inside
    the domain it can only go negative by rounding; it is floored at 0 so the square root never
    sees a negative number. zeta is unsigned, as in the paper; its sign (erratum E2) is applied
    by ``assistive_command``. Maximum on the domain: zeta(pi/2) ~= 1.1687 rad. Non-finite dpsi
    gives NaN.
    """
    if not math.isfinite(dpsi):
        return _NAN
    R_v = params.R_v
    S_c = R_v * R_v * abs(_clamp_angle(dpsi))
    h_c = S_c / (2.0 * math.pi * R_v)
    a_c = 2.0 * math.sqrt(max(0.0, S_c / math.pi - h_c * h_c))
    return 2.0 * math.atan(a_c / (2.0 * R_v))


def rolling_rate(u_vu: float, v_prev: float, params: ControllerParams) -> float:
    """delta = lambda_s / lambda_t [m/s] (Eq:Thedeltafunction), |v_prev| against v_c (E4).

    lambda_s = u_vu while |v_prev| <= v_c, else u_vu exp(-(|v_prev| - v_c) / T), with
    v_c = v_m (1 - sigma) and v_prev the vehicle speed of the previous step. delta has the sign
    of u_vu. Non-finite arguments give NaN.
    """
    if not (math.isfinite(u_vu) and math.isfinite(v_prev)):
        return _NAN
    speed = abs(v_prev)
    v_c = params.v_c
    lambda_s = u_vu if speed <= v_c else u_vu * math.exp(-(speed - v_c) / params.T)
    return lambda_s / params.lambda_t


def command_from_projection(
    u_vu: float, phi: float, zeta: float, v_prev: float, params: ControllerParams
) -> Pair:
    """u_c = (delta (1 + R_v gamma_s), delta alpha_s) for a given *signed* projection angle.

    The body of ``assistive_command`` (Eq:Geoemtricocontrolvector, gamma_s = 1/R_i by
    Eq:Thegammafunction, alpha_s = tan(zeta)/R_i by Eq:Alphageodesicarclength), exposed so the
    controller layer can pass a smoothed zeta (linear zone near dpsi = 0). ``zeta`` is clamped
    to [-zeta(pi/2), zeta(pi/2)], the range ``projection_angle`` can produce, so the bounds of
    the paper hold for any argument. Non-finite arguments give (NaN, NaN).
    """
    if not (
        math.isfinite(u_vu) and math.isfinite(phi) and math.isfinite(zeta) and math.isfinite(v_prev)
    ):
        return _NAN, _NAN
    zeta_max = projection_angle(HALF_PI, params)
    R_i = incircle_radius(phi, params)
    gamma_s = 1.0 / R_i
    alpha_s = math.tan(_clamp(zeta, -zeta_max, zeta_max)) / R_i
    delta = rolling_rate(u_vu, v_prev, params)
    return delta * (1.0 + params.R_v * gamma_s), delta * alpha_s


def assistive_command(
    u_vu: float, phi: float, dpsi: float, v_prev: float, params: ControllerParams
) -> Pair:
    """(u_v_c [m/s], u_omega_c [rad/s]) of Eq:Geoemtricocontrolvector (Prop. 2).

    u_v_c = delta (1 + R_v gamma_s), u_omega_c = delta alpha_s, with gamma_s = 1/R_i(phi)
    (Eq:Thegammafunction, EQ:HeightQCO), alpha_s = sign(dpsi) tan(zeta(dpsi)) / R_i(phi)
    (Eq:Alphageodesicarclength, erratum E2) and delta = rolling_rate(u_vu, v_prev)
    (Eq:Thedeltafunction). ``phi`` is the stick angle u'_psi,u, ``dpsi`` the heading difference
    (both clamped to [-pi/2, pi/2]), ``u_vu`` the user's speed [m/s], ``v_prev`` the vehicle's
    speed of the previous step [m/s]. Taken literally for u_vu < 0 (delta < 0, so u_omega_c
    flips sign); the controller layer mirrors reverse instead. Non-finite gives (NaN, NaN).
    """
    if not math.isfinite(dpsi):
        return _NAN, _NAN
    zeta = projection_angle(dpsi, params)
    return command_from_projection(u_vu, phi, zeta if dpsi >= 0.0 else -zeta, v_prev, params)


def stability_bound_sq(u_vu: float, v_prev: float, params: ControllerParams) -> float:
    """Upper bound on ||u_c||^2 [(m/s)^2 + (rad/s)^2]: erratum E5's corrected form of
    Eq:TransformNewInqControllerStableBound.

    delta^2 [(1 + mu_r)^2 + (mu_r tan(zeta(pi/2)) / R_v)^2], from R_i >= R_v/mu_r (so
    R_v gamma_s <= mu_r and |alpha_s| <= tan(zeta_max) mu_r / R_v) and zeta <= zeta(pi/2).
    The paper's form takes gamma_s at max R_i, its minimum, and so does not bound u_c.
    (Like the paper, ||u_c||^2 adds m/s and rad/s as plain numbers.) Non-finite gives NaN.
    """
    delta = rolling_rate(u_vu, v_prev, params)
    tan_zeta_max = math.tan(projection_angle(HALF_PI, params))
    lin = 1.0 + params.mu_r
    ang = params.mu_r * tan_zeta_max / params.R_v
    return delta * delta * (lin * lin + ang * ang)


def _blend1(u: float, c: float, n: float) -> float:
    if not (math.isfinite(u) and math.isfinite(c) and math.isfinite(n)) or n < 1.0:
        return _NAN
    if n == 1.0:
        return u
    mixed = u / n + (1.0 - 1.0 / n) * c
    # Mathematically a convex combination; the clamp only removes rounding outside [u, c].
    return _clamp(mixed, min(u, c), max(u, c))


@overload
def blend(u_user: Command, u_ctrl: Command | Pair, n: float) -> Command: ...
@overload
def blend(u_user: Pair, u_ctrl: Command | Pair, n: float) -> Pair: ...
def blend(u_user: Command | Pair, u_ctrl: Command | Pair, n: float) -> Command | Pair:
    """Shared control u = (1/n) [u_u + (n - 1) u_c] (Eq:theControllerMainDefi), componentwise.

    ``u_user`` and ``u_ctrl`` are each a ``Command`` or a ``(v_mps, omega_radps)`` tuple; the
    result has the type of ``u_user``. n = 1 returns ``u_user``'s values unchanged; every result
    lies between the user's and the controller's value in each component (the rounding of the
    formula is clamped away). n < 1, or any non-finite value, gives NaN components (never an
    exception; the controller layer turns that into a fault).
    """
    uv, uw = (u_user.v_mps, u_user.omega_radps) if isinstance(u_user, Command) else u_user
    cv, cw = (u_ctrl.v_mps, u_ctrl.omega_radps) if isinstance(u_ctrl, Command) else u_ctrl
    v, w = _blend1(uv, cv, n), _blend1(uw, cw, n)
    if isinstance(u_user, Command):
        return Command(v, w)
    return v, w


# --------------------------------------------------------------------------------------------
# Layer 2: the controller step
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class ControllerConfig:
    """The controller layer around the paper's law: stick mapping, heading hold, smoothing.

    Defaults are the project's default configuration (``DEFAULT_CONFIG``); ``PAPER_CONFIG``
    turns heading hold and the zeta linear zone off so the law is the paper's exactly.
    """

    v_max_mps: float = param(
        6.0 / 3.6,
        unit="m/s",
        lo=0.1,
        hi=4.0,
        doc="user-only forward speed at Forward = +1 (WHILL: 6 km/h)",
    )
    v_rev_max_mps: float = param(
        2.0 / 3.6,
        unit="m/s",
        lo=0.0,
        hi=2.0,
        doc="user-only reverse speed at Forward = -1 (WHILL: 2 km/h)",
    )
    omega_max_radps: float = param(
        1.5, unit="rad/s", lo=0.1, hi=3.0, doc="user-only yaw rate at |Side| = 1"
    )
    stick_deadband: float = param(
        0.08,
        unit="1",
        lo=0.0,
        hi=0.5,
        doc="radial stick deadband: hypot(Forward, Side) <= this is neutral (controlled stop)",
    )
    heading_hold: bool = param(
        True,
        doc="hold the heading the stick asks for (psi_ref integrates the user's yaw rate); "
        "off in the paper preset",
    )
    hold_gain: float = param(
        1.5,
        unit="1",
        lo=0.01,
        hi=5.0,
        doc="the heading loop's gain before the paper's zeta: dpsi = hold_gain * error "
        "(1 = the error as is)",
    )
    hold_max_error_rad: float = param(
        0.35,
        unit="rad",
        lo=0.0,
        hi=HALF_PI,
        doc="largest heading error heading hold corrects; the reference is dragged beyond it",
    )
    zeta_linear_zone_rad: float = param(
        0.05,
        unit="rad",
        lo=0.0,
        hi=0.5,
        doc="|dpsi| below this uses the chord of zeta (no infinite slope); 0 = paper exactly",
    )
    spin_blend_start_rad: float = param(
        1.309,
        unit="rad",
        lo=0.5,
        hi=1.5,
        doc="stick angle from which the blend fades to the user alone (spin on the spot)",
    )

    def __post_init__(self) -> None:
        _validate(self)


DEFAULT_CONFIG = ControllerConfig()
PAPER_CONFIG = ControllerConfig(heading_hold=False, zeta_linear_zone_rad=0.0)
REMARK1_CONFIG = ControllerConfig(hold_gain=0.15)
"""With mu_r = 1, R_i = R_v straight ahead makes the heading loop 20 times stiffer than with
mu_r = 0.05; hold_gain = 0.15 keeps it from ringing on a 0.3 s motor (docs/controller.md)."""

CONFIGS: dict[str, ControllerConfig] = {
    "paper": PAPER_CONFIG,
    "default": DEFAULT_CONFIG,
    "remark1": REMARK1_CONFIG,
}


def preset(name: str) -> tuple[ControllerParams, ControllerConfig]:
    """The (params, config) pair of a named preset: ``"paper"``, ``"default"`` or ``"remark1"``
    (KeyError else)."""
    return PRESETS[name], CONFIGS[name]


@dataclass(frozen=True, slots=True)
class ControllerState:
    """What the step carries between ticks.

    ``psi_ref_rad``: the heading-hold reference psi_ref (None while no heading is held: reset,
    the next driving tick starts it at the heading the chair has); ``last_valid``: the last
    finite blended command, the starting point of a controlled stop.
    """

    psi_ref_rad: float | None = None
    last_valid: Command = STOP


@dataclass(frozen=True, slots=True)
class ControllerOutput:
    """One step's result.

    ``command`` is the blended target before the safety gate (STOP when ``neutral`` or
    ``fault``: the caller then runs a controlled stop, from ``state.last_valid``). ``user``
    is the user-only command, ``assist`` the controller's u_c (STOP when not evaluated).
    ``phi_rad``/``dpsi_rad`` are the stick angle and heading difference used, ``n_eff`` the
    reliance actually applied (n, reduced in the spin wedge; 1 when assistance is off),
    ``holding`` whether heading hold runs (a reference is held), ``fault_reason`` empty unless
    ``fault``.
    """

    command: Command
    state: ControllerState
    user: Command
    assist: Command
    neutral: bool
    fault: bool
    phi_rad: float
    dpsi_rad: float
    n_eff: float
    holding: bool
    fault_reason: str = ""


def stick_angle_rad(forward: float, side: float) -> float:
    """u'_psi,u = atan2(-Side, |Forward|) in [-pi/2, pi/2], positive to the left (choice 4).

    Reverse is mirrored onto the forward half (|Forward|), never extrapolated past pi/2.
    """
    return math.atan2(-side, abs(forward))


def user_only_command(forward: float, side: float, cfg: ControllerConfig) -> Command:
    """u_u = c u'_u (choice 4): v = v_max Forward (v_rev_max when Forward < 0),
    omega = omega_max (-Side). Inputs are clamped to [-1, 1]."""
    f = _clamp(forward, -1.0, 1.0)
    s = _clamp(side, -1.0, 1.0)
    v = (cfg.v_max_mps if f >= 0.0 else cfg.v_rev_max_mps) * f
    return Command(v, cfg.omega_max_radps * -s)


def smoothed_projection_angle(dpsi: float, params: ControllerParams, zone_rad: float) -> float:
    """Signed zeta with the linear zone: zeta(d0) |dpsi| / d0 for |dpsi| < d0 = ``zone_rad``,
    else zeta(dpsi); the sign of dpsi (E2). zone_rad = 0 is the paper's zeta."""
    if not math.isfinite(dpsi):
        return _NAN
    mag = abs(dpsi)
    if mag < zone_rad:
        zeta = projection_angle(zone_rad, params) * mag / zone_rad
    else:
        zeta = projection_angle(dpsi, params)
    return zeta if dpsi >= 0.0 else -zeta


def spin_weight(phi: float, cfg: ControllerConfig) -> float:
    """s in [0, 1]: 0 below ``spin_blend_start_rad``, smoothstep up to 1 at |phi| = pi/2."""
    start = cfg.spin_blend_start_rad
    x = _clamp((abs(phi) - start) / (HALF_PI - start), 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def hold_rate_radps(omega_user_radps: float, yaw_limited_radps: float | None) -> float:
    """The yaw rate psi_ref advances by: the user's own omega_u, or, while the envelope
    clipped the yaw rate on the previous tick (``yaw_limited_radps`` = the gated omega it let
    through), omega_u bounded to that magnitude.

    So the reference turns as the stick asks but never faster than the chair was allowed to
    turn: nothing winds up while a limit holds the chair back, and a clipped *correction*
    (omega_u = 0, the controller turning back to psi_ref) does not move psi_ref at all, so
    the hold does not chase itself.
    """
    if yaw_limited_radps is None:
        return omega_user_radps
    bound = abs(yaw_limited_radps)
    return _clamp(omega_user_radps, -bound, bound)


def hold_reference(
    psi_ref_rad: float | None, yaw_rad: float, advance_rad: float, limit_rad: float
) -> tuple[float, float]:
    """(psi_ref, error) of one tick of heading hold (docs/controller.md, "Heading hold").

    psi_ref(t) = psi_ref(t - dt) + ``advance_rad`` (omega dt), or psi(t) when no reference
    is held (``psi_ref_rad`` None: the first driving tick after a reset). The error
    wrap(psi_ref - psi) is clamped to +-``limit_rad``; when it is, psi_ref is dragged to
    psi +- limit, so no heading accumulates that the chair would chase later. Both wrapped
    to (-pi, pi].
    """
    ref = yaw_rad if psi_ref_rad is None else psi_ref_rad + advance_rad
    err = wrap_angle_rad(ref - yaw_rad)
    clamped = _clamp(err, -limit_rad, limit_rad)
    if clamped != err:
        return wrap_angle_rad(yaw_rad + clamped), clamped
    return wrap_angle_rad(ref), err


def _stopped(
    state: ControllerState, *, fault: bool, reason: str = "", user: Command = STOP
) -> ControllerOutput:
    return ControllerOutput(
        command=STOP,
        state=ControllerState(psi_ref_rad=None, last_valid=state.last_valid),
        user=user,
        assist=STOP,
        neutral=not fault,
        fault=fault,
        phi_rad=0.0,
        dpsi_rad=0.0,
        n_eff=1.0,
        holding=False,
        fault_reason=reason,
    )


def _non_finite_inputs(values: dict[str, float | None]) -> list[str]:
    return [k for k, v in values.items() if v is not None and not math.isfinite(v)]


def controller_step(
    forward: float,
    side: float,
    speed_mps: float,
    yaw_rad: float,
    state: ControllerState,
    params: ControllerParams,
    cfg: ControllerConfig,
    assist: bool,
    *,
    dt_s: float,
    heading_trusted: bool = True,
    yaw_limited_radps: float | None = None,
) -> ControllerOutput:
    """One control tick: stick -> user-only command, controller u_c, blended target.

    ``forward``/``side``: stick deflections (Forward +1 full forward, Side +1 full right),
    clamped to [-1, 1]; ``speed_mps``: measured speed v_v(t-1); ``yaw_rad``: the heading psi(t)
    heading hold measures (the tick passes the gyro's own integral, ``Drive.hold_heading_rad``:
    only its changes since a reset matter); ``assist``: the controller is engaged (False: the
    user-only command exactly); ``dt_s``: the time since the previous tick, which heading hold
    integrates over (negative counts as 0; the caller bounds a late tick's step, the tick by
    ``limits.max_step_s``, as the gate does). ``heading_trusted``: the heading comes from a
    trusted gyro; without one heading hold has no heading to hold, and a configuration with
    ``heading_hold`` on leaves the yaw channel to the user (docs/controller.md).
    ``yaw_limited_radps``: the previous tick's gated yaw rate if the envelope clipped it by a
    limit that bounds the yaw rate, else None (``hold_rate_radps``: anti-windup).
    Never raises; a non-finite input (or, defensively, a non-finite result) gives
    ``fault=True`` and the STOP target; a stick inside the radial deadband gives
    ``neutral=True`` and the STOP target. See docs/controller.md for the choices.
    """
    bad = _non_finite_inputs(
        {
            "forward": forward,
            "side": side,
            "speed_mps": speed_mps,
            "yaw_rad": yaw_rad,
            "dt_s": dt_s,
            "yaw_limited_radps": yaw_limited_radps,
            "state.psi_ref_rad": state.psi_ref_rad,
        }
    )
    if bad:
        return _stopped(state, fault=True, reason="non-finite input: " + ", ".join(bad))
    try:
        return _step(
            (forward, side, speed_mps, yaw_rad),
            state,
            params,
            cfg,
            assist=assist,
            heading_trusted=heading_trusted,
            hold_dt_s=max(dt_s, 0.0),
            yaw_limited_radps=yaw_limited_radps,
        )
    except (ArithmeticError, ValueError) as exc:  # pragma: no cover - defensive last line
        return _stopped(state, fault=True, reason=f"internal: {exc!r}")


def _heading_difference(
    user: Command,
    yaw_rad: float,
    state: ControllerState,
    cfg: ControllerConfig,
    *,
    hold_dt_s: float,
    yaw_limited_radps: float | None,
) -> tuple[float, float]:
    """(dpsi, psi_ref) heading hold gives the controller (choice 1): dpsi = ``hold_gain`` *
    err, with (psi_ref, err) from ``hold_reference`` and psi_ref integrating
    ``hold_rate_radps`` over the tick (without heading hold dpsi is the stick angle phi,
    the paper's psi_ref = psi + phi)."""
    advance_rad = hold_rate_radps(user.omega_radps, yaw_limited_radps) * hold_dt_s
    psi_ref, err = hold_reference(state.psi_ref_rad, yaw_rad, advance_rad, cfg.hold_max_error_rad)
    # The paper's domain of dpsi (the named functions clamp to it as well): a hold gain above 1
    # may scale the leashed error past it.
    return _clamp(cfg.hold_gain * err, -HALF_PI, HALF_PI), psi_ref


def _step(
    inputs: tuple[float, float, float, float],
    state: ControllerState,
    params: ControllerParams,
    cfg: ControllerConfig,
    *,
    assist: bool,
    heading_trusted: bool,
    hold_dt_s: float,
    yaw_limited_radps: float | None,
) -> ControllerOutput:
    forward, side, speed_mps, yaw_rad = inputs
    f = _clamp(forward, -1.0, 1.0)
    s = _clamp(side, -1.0, 1.0)
    if math.hypot(f, s) <= cfg.stick_deadband:
        return _stopped(state, fault=False)

    user = user_only_command(f, s, cfg)
    phi = stick_angle_rad(f, s)
    if not assist:
        return _output(user, user, STOP, phi=phi, dpsi=phi, n_eff=1.0, psi_ref=None)
    n_eff = 1.0 + (params.n - 1.0) * (1.0 - spin_weight(phi, cfg))
    # The heading is held only while the controller has a share (n_eff > 1) and a trusted
    # heading to hold; everywhere else the reference is reset (None).
    if cfg.heading_hold and heading_trusted and n_eff > 1.0:
        dpsi, psi_ref = _heading_difference(
            user, yaw_rad, state, cfg, hold_dt_s=hold_dt_s, yaw_limited_radps=yaw_limited_radps
        )
    else:
        dpsi, psi_ref = (0.0 if cfg.heading_hold else phi), None

    zeta = smoothed_projection_angle(dpsi, params, cfg.zeta_linear_zone_rad)
    speed_mag_mps = abs(user.v_mps)
    v_c_mag, omega_c = command_from_projection(speed_mag_mps, phi, zeta, speed_mps, params)
    assist_cmd = Command(math.copysign(v_c_mag, user.v_mps), omega_c)
    command = blend(user, assist_cmd, n_eff)
    if cfg.heading_hold and not heading_trusted:
        # No heading to hold: the yaw channel is the user's own (docs/controller.md).
        command = Command(command.v_mps, user.omega_radps)
    if not command.is_finite():
        return _stopped(state, fault=True, reason="non-finite command", user=user)
    return _output(command, user, assist_cmd, phi=phi, dpsi=dpsi, n_eff=n_eff, psi_ref=psi_ref)


def _output(
    command: Command,
    user: Command,
    assist_cmd: Command,
    *,
    phi: float,
    dpsi: float,
    n_eff: float,
    psi_ref: float | None,
) -> ControllerOutput:
    return ControllerOutput(
        command=command,
        state=ControllerState(psi_ref_rad=psi_ref, last_valid=command),
        user=user,
        assist=assist_cmd,
        neutral=False,
        fault=False,
        phi_rad=phi,
        dpsi_rad=dpsi,
        n_eff=n_eff,
        holding=psi_ref is not None,
    )
