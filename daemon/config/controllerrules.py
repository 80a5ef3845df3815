"""Cross-field rules of the ``controller`` section: parameter sets the ranges alone let
through but under which the assistance does what the user did not ask for.

- **Constraint (iii) needs lambda_t >= 1 + mu_r.** At a straight stick below v_c the
  controller's speed is u_v,c = (u_v,u / lambda_t)(1 + mu_r) (Eq:Geoemtricocontrolvector with
  R_i(0) = R_v/mu_r, EQ:HeightQCO, and delta of Eq:Thedeltafunction): below 1 + mu_r it asks
  for more than the stick, and the blend of Eq:theControllerMainDefi, a convex combination,
  would drive the chair faster than the user asked. docs/remark1.md, "Constraint (iii)".
- **Without heading hold, the stick angle itself reaches zeta.** With ``heading_hold: false``
  the controller sees dpsi = phi (the paper's psi_ref = psi + phi), and alpha_s =
  tan(zeta)/R_i (Eq:Alphageodesicarclength) turns a gentle stick into a fast turn once R_i is
  small (mu_r large): with the remark1 preset's mu_r = 1, a 2-degree stick would turn the chair
  at over ten times the stick's own yaw rate. The rule measures that gain with the controller
  step itself, at the worst case the configuration allows (the controller alone, n at its
  ceiling; full forward at v_max, the chair at that speed), and refuses more than
  ``MAX_GENTLE_STEER_GAIN``.
"""

from __future__ import annotations

import dataclasses
import math

from daemon.core.controller import (
    ControllerConfig,
    ControllerParams,
    ControllerState,
    controller_step,
)
from daemon.core.params import spec_of

GENTLE_STICK_RAD = math.radians(2.0)
"""The gentle stick of the heading-hold rule: 2 degrees off straight ahead."""

MAX_GENTLE_STEER_GAIN = 2.0
"""The most a gentle stick's yaw rate may be amplified by the controller (chair's yaw rate over
the stick's own, user-only, yaw rate) when heading hold is off."""

_RULE_TOLERANCE = 1e-9  # lambda_t = 1 + mu_r is allowed; computing 1 + mu_r may round by an ulp


def gentle_steer_gain(params: ControllerParams, cfg: ControllerConfig) -> float:
    """Chair's commanded yaw rate over the user-only yaw rate for a 2-degree stick at full
    forward, the chair at v_max, the reliance n at its declared ceiling (the controller
    nearly alone), heading hold as configured (the first tick of a hold: no error yet)."""
    fields = {f.name: f for f in dataclasses.fields(ControllerParams)}
    spec = spec_of(fields["n"])
    n_max = spec.hi if spec is not None and spec.hi is not None else params.n
    worst = dataclasses.replace(params, n=n_max)
    side = -math.tan(GENTLE_STICK_RAD)  # Side < 0 steers left: a positive stick angle
    out = controller_step(
        1.0, side, cfg.v_max_mps, 0.0, ControllerState(), worst, cfg, True, dt_s=0.0
    )
    if out.fault or out.neutral or out.user.omega_radps == 0.0:
        return math.inf
    return out.command.omega_radps / out.user.omega_radps


def controller_problems(params: ControllerParams, cfg: ControllerConfig) -> list[str]:
    """The ``controller`` section's cross-field problems (empty when there is none)."""
    problems: list[str] = []
    floor = 1.0 + params.mu_r
    if params.lambda_t < floor - _RULE_TOLERANCE:
        problems.append(
            f"controller.lambda_t ({params.lambda_t:g}) must be at least 1 + controller.mu_r "
            f"({floor:g}): below it the controller asks for more speed than the stick "
            "(constraint (iii), docs/remark1.md)"
        )
    if not cfg.heading_hold:
        gain = gentle_steer_gain(params, cfg)
        if not gain <= MAX_GENTLE_STEER_GAIN:
            problems.append(
                f"controller.heading_hold: false feeds the stick angle itself to the paper's "
                f"zeta; with controller.mu_r = {params.mu_r:g} a 2-degree stick would turn the "
                f"chair at {gain:.1f} times the stick's own yaw rate (at most "
                f"{MAX_GENTLE_STEER_GAIN:g}): keep heading_hold on, or lower controller.mu_r "
                "(the default preset has 0.05, the paper preset 0.1; docs/remark1.md)"
            )
    return problems
