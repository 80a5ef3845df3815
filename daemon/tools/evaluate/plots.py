"""The evaluation's PNG figures (matplotlib, the ``plots`` extra; imported only to draw).

Like the paper's figures: trajectories over the route, without and with the controller, every
v_m (``plot_trajectories``); chair velocities and stick inputs against time
(``plot_time_series``); effort, jerk and path error against v_m, and path error against the
drive's mean speed (``plot_summary``). With two speed readings each figure is drawn per
reading, its name tagged with it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from daemon.tools.evaluate.tables import mean, std
from daemon.tools.sim.routes import Route

_PLOT_V_M_PREFERENCE = 3.0  # the paper's velocity figures are at v_m = 3
_UNIT = {"kmh": "km/h", "mps": "m/s"}


def _stick_angle(trace: NDArray[np.float64]) -> NDArray[np.float64]:
    angle: NDArray[np.float64] = np.arctan2(-trace[:, 7], np.abs(trace[:, 6]))
    return angle


def plot_trajectories(
    name: str,
    points: Route,
    traces: Mapping[tuple[float, bool], NDArray[np.float64]],
    path: Path,
    unit: str = "m/s",
) -> None:
    """Like the paper's trajectory figures: (a) without, (b) with, every v_m over the route."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    v_ms = sorted({v for v, _ in traces})
    cmap = plt.get_cmap("viridis")
    # The same window on both panels: the route and every trajectory, with a margin.
    xs = np.concatenate([points[:, 0], *(tr[:, 1] for tr in traces.values())])
    ys = np.concatenate([points[:, 1], *(tr[:, 2] for tr in traces.values())])
    margin_m = 0.5
    x_lim = (float(np.nanmin(xs)) - margin_m, float(np.nanmax(xs)) + margin_m)
    y_lim = (float(np.nanmin(ys)) - margin_m, float(np.nanmax(ys)) + margin_m)
    fig, axes = plt.subplots(1, 2, figsize=(12, 5.8))
    for ax, assist, title in ((axes[0], False, "(a) without"), (axes[1], True, "(b) with")):
        ax.plot(points[:, 0], points[:, 1], "k--", lw=1.0, label="route")
        for i, v_m in enumerate(v_ms):
            tr = traces.get((v_m, assist))
            if tr is None or tr.shape[0] == 0:
                continue
            colour = cmap(i / max(1, len(v_ms) - 1))
            ax.plot(tr[:, 1], tr[:, 2], color=colour, lw=1.2, label=f"v_m = {v_m:g} {unit}")
        ax.set_title(f"{name}: {title} the controller")
        ax.set_xlabel("x [m]")
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlim(*x_lim)
        ax.set_ylim(*y_lim)
        ax.grid(True, alpha=0.3)
    axes[0].set_ylabel("y [m]")
    axes[1].legend(loc="best", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_time_series(
    name: str,
    v_m: float,
    without: NDArray[np.float64] | None,
    with_: NDArray[np.float64] | None,
    path: Path,
    unit: str = "m/s",
) -> None:
    """Like the paper's velocity figures: chair velocities (top) and stick inputs (bottom)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(13, 7), sharex="col")
    for col, (tr, label) in enumerate(((without, "without"), (with_, "with"))):
        top, bottom = axes[0, col], axes[1, col]
        top.set_title(f"{name}, v_m = {v_m:g} {unit}, {label} the controller")
        if tr is not None and tr.shape[0] > 0:
            t = tr[:, 0]
            top.plot(t, tr[:, 4], label="v_v [m/s]")
            top.plot(t, tr[:, 5], label="psi' [rad/s]")
            bottom.plot(t, tr[:, 6], label="Forward (u'_v,u / v_max)")
            bottom.plot(t, _stick_angle(tr), label="stick angle u'_psi,u [rad]")
        top.grid(True, alpha=0.3)
        bottom.grid(True, alpha=0.3)
        bottom.set_xlabel("t [s]")
        top.legend(loc="upper right", fontsize=8)
        bottom.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_summary(rows: Sequence[Mapping[str, Any]], path: Path, unit: str = "m/s") -> None:
    """Effort, jerk and path error against v_m, per route, with and without (mean +- std),
    and path error against the drive's mean speed (one point per run)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = (
        ("effort_count", "effort (falls of Forward)"),
        ("jerk_rms_mps3", "RMS jerk [m/s^3]"),
        ("path_rms_m", "path error RMS [m]"),
    )
    routes = list(dict.fromkeys(r["route"] for r in rows))
    fig, axes = plt.subplots(1, len(panels) + 1, figsize=(20, 4.5))
    for ax, (key, label) in zip(axes[:-1], panels, strict=True):
        for route in routes:
            for assist, style in ((False, "--o"), (True, "-s")):
                v_ms = sorted({r["v_m"] for r in rows if r["route"] == route})
                means: list[float] = []
                stds: list[float] = []
                for v in v_ms:
                    vals = [
                        r.get(key)
                        for r in rows
                        if r["route"] == route and r["v_m"] == v and r["assist"] == assist
                    ]
                    means.append(mean(vals))
                    stds.append(std(vals))
                ax.errorbar(
                    v_ms,
                    means,
                    yerr=stds,
                    fmt=style,
                    capsize=3,
                    label=f"{route}, {'with' if assist else 'without'}",
                )
        ax.set_xlabel(f"v_m [{unit}]")
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    _speed_matched(axes[-1], rows, routes)
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _speed_matched(ax: Any, rows: Sequence[Mapping[str, Any]], routes: Sequence[str]) -> None:
    """Path error against the drive's mean speed, one point per drive: a controller that
    only slowed the chair down would put its points on the unassisted ones' curve, further
    left."""
    for route in routes:
        for assist, marker in ((False, "o"), (True, "s")):
            pts = [
                (r.get("mean_speed_mps"), r.get("path_rms_m"))
                for r in rows
                if r["route"] == route and r["assist"] == assist
            ]
            pts = [(x, y) for x, y in pts if x is not None and y is not None]
            if pts:
                ax.scatter(
                    [x for x, _ in pts],
                    [y for _, y in pts],
                    marker=marker,
                    s=18,
                    label=f"{route}, {'with' if assist else 'without'}",
                )
    ax.set_xlabel("mean speed [m/s]")
    ax.set_ylabel("path error RMS [m] (one point per drive)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)


def write_plots(
    out: Path,
    routes: Sequence[tuple[str, NDArray[np.float64]]],
    rows: Sequence[Mapping[str, Any]],
    traces: Mapping[tuple[str, str, float, bool], NDArray[np.float64]],
) -> list[Path]:
    """Every figure of the run. ``traces``: (speed units, route, v_m, assist) -> the trace of
    the plotted drive. With one reading the names are today's; with two, tagged per reading."""
    written: list[Path] = []
    readings = list(dict.fromkeys(r.get("speed_units") for r in rows))
    for units in readings:
        tag = "" if len(readings) == 1 else f"_{units}"
        unit = _UNIT.get(str(units), "m/s")
        mine = [r for r in rows if r.get("speed_units") == units]
        for name, points in routes:
            picked = {
                (v_m, assist): tr
                for (u, route, v_m, assist), tr in traces.items()
                if u == units and route == name
            }
            if not picked:
                continue
            scale = next(float(r.get("route_scale", 1.0)) for r in mine if r["route"] == name)
            target = out / f"trajectories_{name}{tag}.png"
            plot_trajectories(name, points * scale, picked, target, unit)
            written.append(target)
            v_ms = sorted({v for v, _ in picked})
            v_plot = min(v_ms, key=lambda v: (abs(v - _PLOT_V_M_PREFERENCE), -v))
            target = out / f"velocities_{name}{tag}_vm{v_plot:g}.png"
            plot_time_series(
                name, v_plot, picked.get((v_plot, False)), picked.get((v_plot, True)), target, unit
            )
            written.append(target)
        target = out / f"effort_smoothness{tag}.png"
        plot_summary(mine, target, unit)
        written.append(target)
    return written


__all__ = ["plot_summary", "plot_time_series", "plot_trajectories", "write_plots"]
