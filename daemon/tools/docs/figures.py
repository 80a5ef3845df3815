"""The figures of docs/remark1.md: the paper's functions of layer 1, per preset, as PNGs.

``wheelassist figures [--out DIR]`` (``make figures``; default ``docs/img``) writes:

- ``remark1-lambda-s.png``: lambda_s(v_v(t-1)) of Eq:Thedeltafunction (like the paper's
  Fig:VelocityvsArclength1) for the paper's v_m values and for the ``default`` preset;
- ``remark1-incircle-radius.png``: R_i(phi) of EQ:HeightQCO, absolute and as R_i(phi)/R_i(0);
- ``remark1-projection-angle.png``: zeta(dpsi) (Eq:Finalcapparameters with
  Eq:FinalformulaguessSc), with the controller layer's linear zone near dpsi = 0;
- ``remark1-controller-speed.png``: u_v,c against the stick angle (Eq:Geoemtricocontrolvector),
  per preset at a few chair speeds, and relative to its value at phi = 0 (Remark 1).

Every curve is computed by the functions of ``daemon.core.controller`` (layer 1) with the
presets read by name from ``PRESETS``, so the figures follow whatever the presets are; the old
default (mu_r = 0.05, lambda_t = 1.05) is drawn beside them for comparison. matplotlib is the
optional ``plots`` extra: the CLI refuses the command without it before anything is drawn.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from daemon.core.controller import (
    CONFIGS,
    HALF_PI,
    PRESETS,
    ControllerParams,
    assistive_command,
    incircle_radius,
    projection_angle,
    rolling_rate,
    smoothed_projection_angle,
)
from daemon.exitcodes import ExitCode

OLD_DEFAULT = ControllerParams(mu_r=0.05, lambda_t=1.05)
"""The default preset before Remark 1 was kept (mu_r = 0.05, lambda_t = 1.05): comparison only."""

PAPER_V_M_MPS = (1.0, 2.0, 2.5, 3.0, 3.5)
"""The paper's maximum velocity allowances v_m, as printed (m/s)."""

CHAIR_SPEEDS_MPS = (0.5, 1.2, 1.6)
"""The chair speeds v_v(t-1) of the u_v,c figure: 0.5 m/s below every preset's v_c, 1.2 and
1.6 m/s above the default's (1.03 m/s)."""

USER_SPEED_MPS = CONFIGS["default"].v_max_mps
"""u_v,u of the u_v,c figure: full forward with the default configuration (6 km/h, WHILL)."""

REMARK1_ANGLE_RAD = math.radians(60.0)
REMARK1_MIN_DROP = 0.15
"""Issue 15's reading of Remark 1 for DEFAULT: u_v,c at a 60-degree stick at least 15 % below
u_v,c at 0 degrees (same u_v,u and chair speed). Drawn here; tests/core/test_remark1.py
asserts it."""

SAMPLES = 361
DPI = 110

FIGURES = (
    "remark1-lambda-s.png",
    "remark1-incircle-radius.png",
    "remark1-projection-angle.png",
    "remark1-controller-speed.png",
)


def compared_presets() -> dict[str, ControllerParams]:
    """The parameter sets drawn: every named preset, then the old default (if it differs)."""
    sets = dict(PRESETS)
    if OLD_DEFAULT not in sets.values():
        sets["old default"] = OLD_DEFAULT
    return sets


def label(name: str, params: ControllerParams) -> str:
    return f"{name} (mu_r={params.mu_r:g}, lambda_t={params.lambda_t:g})"


def _grid(lo: float, hi: float, n: int = SAMPLES) -> list[float]:
    return [lo + (hi - lo) * k / (n - 1) for k in range(n)]


def _degrees(xs: Sequence[float]) -> list[float]:
    return [math.degrees(x) for x in xs]


def lambda_s(u_vu_mps: float, v_prev_mps: float, params: ControllerParams) -> float:
    """lambda_s of Eq:Thedeltafunction [m/s]: delta * lambda_t (``rolling_rate``)."""
    return rolling_rate(u_vu_mps, v_prev_mps, params) * params.lambda_t


def controller_speed(phi_rad: float, v_prev_mps: float, params: ControllerParams) -> float:
    """u_v,c [m/s] at the stick angle ``phi_rad`` for u_v,u = ``USER_SPEED_MPS`` (dpsi = phi,
    the paper's reading: psi_ref = psi + phi)."""
    return assistive_command(USER_SPEED_MPS, phi_rad, phi_rad, v_prev_mps, params)[0]


def plot_lambda_s(plt: Any, path: Path) -> None:
    """lambda_s(v) for u_v,u = 1: flat up to v_c = v_m (1 - sigma), then exp(-(v - v_c)/T)."""
    paper, default = PRESETS["paper"], PRESETS["default"]
    speeds = _grid(0.0, 4.0)
    fig, ax = plt.subplots(figsize=(7, 4.2))
    cmap = plt.get_cmap("viridis")
    for k, v_m in enumerate(PAPER_V_M_MPS):
        p = dataclasses.replace(paper, v_m=v_m)
        ys = [lambda_s(1.0, v, p) for v in speeds]
        ax.plot(speeds, ys, color=cmap(k / len(PAPER_V_M_MPS)), label=f"paper, v_m = {v_m:g}")
    ys = [lambda_s(1.0, v, default) for v in speeds]
    ax.plot(speeds, ys, "k--", lw=2, label=f"default, v_m = {default.v_m:.3g}")
    ax.set_xlabel("chair speed v_v(t-1) [m/s]")
    ax.set_ylabel("lambda_s / u_v,u")
    ax.set_title(f"lambda_s (Eq:Thedeltafunction): sigma = {paper.sigma:g}, T = {paper.T:g} m/s")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    _save(fig, path)


def plot_incircle_radius(plt: Any, path: Path) -> None:
    """R_i(phi) (EQ:HeightQCO): absolute (log scale) and relative to R_i(0) per preset."""
    phis = _grid(-HALF_PI, HALF_PI)
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    for name, params in compared_presets().items():
        radii = [incircle_radius(phi, params) for phi in phis]
        ax1.plot(_degrees(phis), radii, label=label(name, params))
        ax2.plot(_degrees(phis), [r / radii[SAMPLES // 2] for r in radii], label=name)
    ax1.set_yscale("log")
    ax1.set_ylabel("R_i [m]")
    ax1.set_title("R_i(phi) = R_v/mu_r + inradius (EQ:HeightQCO)")
    ax2.set_ylabel("R_i(phi) / R_i(0)")
    ax2.set_title("its relative range (Remark 1 needs a visible one)")
    for ax in (ax1, ax2):
        ax.set_xlabel("stick angle phi [deg]")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8)
    _save(fig, path)


def plot_projection_angle(plt: Any, path: Path) -> None:
    """zeta(dpsi), signed (erratum E2), and the default configuration's linear zone."""
    cfg = CONFIGS["default"]
    params = PRESETS["default"]
    zone = cfg.zeta_linear_zone_rad
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    for ax, half_width in ((ax1, HALF_PI), (ax2, 4.0 * zone if zone > 0.0 else 0.2)):
        dpsis = _grid(-half_width, half_width)
        paper = [math.copysign(projection_angle(d, params), d) for d in dpsis]
        smooth = [smoothed_projection_angle(d, params, zone) for d in dpsis]
        ax.plot(_degrees(dpsis), paper, label="paper: zeta(dpsi)")
        ax.plot(_degrees(dpsis), smooth, "--", label=f"controller: linear zone {zone:g} rad")
        if zone > 0.0:
            for edge in (-zone, zone):
                ax.axvline(math.degrees(edge), color="grey", lw=0.8, ls=":")
        ax.set_xlabel("heading difference dpsi [deg]")
        ax.set_ylabel("zeta [rad]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    ax1.set_title("zeta (Eq:Finalcapparameters, S_c = R_v^2 |dpsi|)")
    ax2.set_title("near dpsi = 0: sqrt-like slope vs the linear zone")
    _save(fig, path)


def plot_controller_speed(plt: Any, path: Path) -> None:
    """u_v,c(phi) per preset at ``CHAIR_SPEEDS_MPS``, and u_v,c(phi) / u_v,c(0) (Remark 1)."""
    phis = _grid(0.0, HALF_PI)
    sets = compared_presets()
    fig, axes = plt.subplots(1, len(sets) + 1, figsize=(5 * (len(sets) + 1), 4.2))
    for ax, (name, params) in zip(axes, sets.items(), strict=False):
        for v_prev, style in zip(CHAIR_SPEEDS_MPS, ("-", "--", ":"), strict=True):
            ys = [controller_speed(phi, v_prev, params) for phi in phis]
            ax.plot(_degrees(phis), ys, style, lw=2, label=f"v_v = {v_prev:g} m/s")
        ax.set_title(label(name, params), fontsize=9)
        ax.set_ylabel("u_v,c [m/s]")
    rel = axes[-1]
    for name, params in sets.items():
        base = controller_speed(0.0, 0.0, params)
        ratios = [controller_speed(phi, 0.0, params) / base for phi in phis]
        rel.plot(_degrees(phis), ratios, label=name)
    rel.axhline(1.0 - REMARK1_MIN_DROP, color="grey", lw=0.8, ls=":")
    rel.axvline(math.degrees(REMARK1_ANGLE_RAD), color="grey", lw=0.8, ls=":")
    rel.set_title("u_v,c(phi) / u_v,c(0), any chair speed", fontsize=9)
    rel.set_ylabel("relative controller speed")
    for ax in axes:
        ax.set_xlabel("stick angle phi [deg]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    title = "controller speed u_v,c (Eq:Geoemtricocontrolvector)"
    fig.suptitle(f"{title}, u_v,u = {USER_SPEED_MPS:.3g} m/s")
    _save(fig, path)


def _save(fig: Any, path: Path) -> None:
    fig.tight_layout()
    # No Software/date chunks: the same tree and matplotlib give the same bytes.
    fig.savefig(path, dpi=DPI, metadata={"Software": None})
    fig.clear()


PLOTTERS: tuple[Callable[[Any, Path], None], ...] = (
    plot_lambda_s,
    plot_incircle_radius,
    plot_projection_angle,
    plot_controller_speed,
)


def write_figures(out_dir: Path) -> list[Path]:
    """Draw every figure into ``out_dir`` (created if missing); the paths written.

    ImportError if matplotlib is missing: the CLI checks the ``plots`` extra before this runs.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for name, plot in zip(FIGURES, PLOTTERS, strict=True):
        path = out_dir / name
        plot(plt, path)
        written.append(path)
    plt.close("all")
    return written


def main(args: argparse.Namespace) -> int:
    """``wheelassist figures``: every figure into ``args.out``; exit 1 if it cannot be written."""
    try:
        paths = write_figures(Path(args.out))
    except OSError as exc:
        print(f"wheelassist figures: cannot write the figures: {exc}", file=sys.stderr)
        return ExitCode.FAILURE
    for path in paths:
        print(f"wrote {path}")
    return ExitCode.OK
