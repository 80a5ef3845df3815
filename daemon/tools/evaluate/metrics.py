"""Metrics of one drive for the evaluation (``wheelassist evaluate``): pure numpy, no I/O.

Inputs are plain arrays taken from a ``Simulation`` trace (``t_s, x, y, psi, v, omega,
forward, side, mode`` rows) and a route polyline; nothing here knows about the daemon.

- ``path_errors_m``: the distance of every trajectory point to the route *polyline* (the
  nearest point of any segment). On a route that crosses itself (the figure-eight) this is
  the distance to the nearest branch, a lower bound on the error along the intended branch.
- ``jerk_rms_mps3``: the RMS jerk of the linear speed, d^2 v / dt^2. The speed is first
  smoothed by a centred moving average of ``window_s`` (0.1 s by default: ten 100 Hz ticks,
  to remove the 10 ms command steps without touching manoeuvres) and then differentiated
  twice by central differences (``numpy.gradient``); the moving average and central
  differences are both exact for cubic speed profiles, so the only error on a smooth profile
  is the trimmed edges: half a window plus two samples at each end are left out.
- ``curvature_variation_per_m``: the total variation of the path curvature kappa = omega / v
  per metre driven, sum |kappa_k+1 - kappa_k| / distance, over consecutive samples with
  |v| >= ``min_speed_mps`` (turning on the spot has no meaningful curvature).
- ``max_lateral_accel_mps2``: max |v omega| (the centripetal acceleration of the unicycle).
- ``effort_count``: the paper's user effort as controller-notes.md defines it: the number of
  falls of ``Forward`` from >= 0.5 to <= 0.05, each counted once (the stick must rise to
  >= 0.5 again before the next fall counts).
- ``effort_count_en_route``: the same count without the arrival. A drive that reaches the
  finish with the stick pushed ends with one fall that is no effort (the driver is done): the
  last fall is left out when the chair is then within ``ARRIVAL_RADIUS_M`` of the route's
  last point and moves less than that after it (a small push to roll the last few
  centimetres is still the arrival; a figure-eight passes its end point half-way, with half
  the route still to drive). Counting it adds one to every drive with and without, which
  pulls every with/without ratio toward 1.
- ``drive_time_s``: from the first sample moving faster than ``moving_mps`` to the last.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

EFFORT_HIGH = 0.5
EFFORT_LOW = 0.05
MOVING_MPS = 0.05
ARRIVAL_RADIUS_M = 2.0
"""A last fall this close to the route's end, with less than this driven after it, is the
arrival (``effort_count_en_route``): the driver lets go within their finish radius (0.4 m)
as they see it, a reaction delay and a stick lag late (0.25 s + 0.36 s to fall from 1 to
0.05), at most ~1.5 m further at the speeds the plan allows into the finish."""


def _as_1d(values: ArrayLike) -> FloatArray:
    out: FloatArray = np.asarray(values, dtype=np.float64).reshape(-1)
    return out


def effort_count(forward: ArrayLike, high: float = EFFORT_HIGH, low: float = EFFORT_LOW) -> int:
    """Falls of the forward stick from >= ``high`` to <= ``low``, with hysteresis.

    A fall is armed when the stick reaches ``high`` and counted when it then reaches ``low``;
    it re-arms only at ``high`` again, so dithering around ``low`` or a dip that stops above
    ``low`` counts nothing. Non-finite samples are skipped (they neither arm nor count).
    """
    return len(_fall_indices(_as_1d(forward), high, low))


def _fall_indices(forward: FloatArray, high: float, low: float) -> list[int]:
    """The sample index of each fall ``effort_count`` counts."""
    armed = False
    falls: list[int] = []
    for i, value in enumerate(forward):
        if not np.isfinite(value):
            continue
        if value >= high:
            armed = True
        elif armed and value <= low:
            falls.append(i)
            armed = False
    return falls


def effort_count_en_route(
    forward: ArrayLike,
    xy: ArrayLike,
    finish_xy: ArrayLike,
    *,
    arrival_radius_m: float = ARRIVAL_RADIUS_M,
    high: float = EFFORT_HIGH,
    low: float = EFFORT_LOW,
) -> int:
    """``effort_count`` without the arrival (module docstring): the last fall is left out
    when the chair's position (``xy``, (k, 2), the same samples) there is within
    ``arrival_radius_m`` of ``finish_xy`` and the path driven after it is shorter than that."""
    f = _as_1d(forward)
    pts = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    if pts.shape[0] != f.size:
        raise ValueError("forward and xy must have one sample each")
    falls = _fall_indices(f, high, low)
    if not falls:
        return 0
    last = falls[-1]
    gap_m = float(np.hypot(*(pts[last] - np.asarray(finish_xy, dtype=np.float64).reshape(2))))
    after = pts[last:]
    after = after[np.all(np.isfinite(after), axis=1)]
    driven_m = float(np.sum(np.hypot(*np.diff(after, axis=0).T))) if after.shape[0] > 1 else 0.0
    arrived = math.isfinite(gap_m) and gap_m <= arrival_radius_m and driven_m < arrival_radius_m
    return len(falls) - 1 if arrived else len(falls)


def path_errors_m(xy: ArrayLike, route: ArrayLike, chunk: int = 512) -> FloatArray:
    """Distance of each point of ``xy`` ((k, 2)) to the polyline ``route`` ((n >= 2, 2)).

    Non-finite points give NaN. Computed in chunks of points so memory stays bounded.
    """
    pts = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    poly = np.asarray(route, dtype=np.float64).reshape(-1, 2)
    if poly.shape[0] < 2:
        raise ValueError("a route polyline needs at least two points")
    a = poly[:-1]
    d = np.diff(poly, axis=0)
    length2 = np.maximum(np.sum(d * d, axis=1), 1e-300)
    out = np.full(pts.shape[0], np.nan)
    finite = np.all(np.isfinite(pts), axis=1)
    good = pts[finite]
    dist = np.empty(good.shape[0])
    for start in range(0, good.shape[0], chunk):
        p = good[start : start + chunk]
        rel = p[:, None, :] - a[None, :, :]
        u = np.clip(np.einsum("kij,ij->ki", rel, d) / length2, 0.0, 1.0)
        gap = rel - u[:, :, None] * d[None, :, :]
        dist[start : start + chunk] = np.sqrt(np.min(np.einsum("kij,kij->ki", gap, gap), axis=1))
    out[finite] = dist
    return out


def rms(values: ArrayLike) -> float:
    """Root mean square of the finite values (NaN when there are none)."""
    v = _as_1d(values)
    v = v[np.isfinite(v)]
    return float(np.sqrt(np.mean(v * v))) if v.size else float("nan")


def _moving_average(values: FloatArray, width: int) -> FloatArray:
    if width <= 1:
        return values.copy()
    kernel = np.full(width, 1.0 / width)
    out: FloatArray = np.convolve(values, kernel, mode="same")
    return out


def jerk_mps3(t_s: ArrayLike, v_mps: ArrayLike, window_s: float = 0.1) -> FloatArray:
    """d^2 v / dt^2 on the interior samples (see the module docstring for the filter).

    ``t_s`` must be (close to) uniformly spaced, as a trace on the tick grid is. The moving
    average uses an odd number of samples (the nearest to ``window_s``) so it is centred.
    Returns an empty array when the trace is too short for the trimmed interior.
    """
    t = _as_1d(t_s)
    v = _as_1d(v_mps)
    if t.size != v.size:
        raise ValueError("t_s and v_mps must have the same length")
    if t.size < 5:
        return np.empty(0)
    dt = float(np.median(np.diff(t)))
    if not dt > 0.0:
        return np.empty(0)
    width = max(1, round(window_s / dt))
    if width % 2 == 0:
        width += 1
    smooth = _moving_average(v, width)
    accel = np.gradient(smooth, t)
    jerk: FloatArray = np.gradient(accel, t)
    trim = width // 2 + 2
    if t.size <= 2 * trim:
        return np.empty(0)
    return jerk[trim:-trim]


def jerk_rms_mps3(t_s: ArrayLike, v_mps: ArrayLike, window_s: float = 0.1) -> float:
    """RMS of ``jerk_mps3`` (NaN for a trace too short to differentiate)."""
    return rms(jerk_mps3(t_s, v_mps, window_s))


def lateral_accel_mps2(v_mps: ArrayLike, omega_radps: ArrayLike) -> FloatArray:
    out: FloatArray = np.abs(_as_1d(v_mps) * _as_1d(omega_radps))
    return out


def curvature_variation_per_m(
    t_s: ArrayLike, v_mps: ArrayLike, omega_radps: ArrayLike, min_speed_mps: float = 0.2
) -> float:
    """Total variation of kappa = omega / v per metre driven (see the module docstring).

    Only pairs of consecutive samples that both move at >= ``min_speed_mps`` contribute;
    the distance is the integral of |v| over those pairs. NaN when nothing qualifies.
    """
    t, v, w = _as_1d(t_s), _as_1d(v_mps), _as_1d(omega_radps)
    moving = np.abs(v) >= min_speed_mps
    kappa = np.where(moving, w / np.where(moving, v, 1.0), np.nan)
    pair = moving[1:] & moving[:-1]
    if not np.any(pair):
        return float("nan")
    variation = float(np.sum(np.abs(np.diff(kappa))[pair]))
    distance = float(np.sum((0.5 * (np.abs(v[1:]) + np.abs(v[:-1])) * np.diff(t))[pair]))
    return variation / distance if distance > 0.0 else float("nan")


def drive_time_s(t_s: ArrayLike, v_mps: ArrayLike, moving_mps: float = MOVING_MPS) -> float:
    """Time from the first to the last sample with |v| > ``moving_mps`` (0 if never)."""
    t, v = _as_1d(t_s), _as_1d(v_mps)
    idx = np.flatnonzero(np.abs(v) > moving_mps)
    return float(t[idx[-1]] - t[idx[0]]) if idx.size else 0.0


@dataclass(frozen=True, slots=True)
class DriveMetrics:
    """Everything ``evaluate`` reports about one run's trajectory and stick."""

    path_rms_m: float
    path_max_m: float
    jerk_rms_mps3: float
    curvature_variation_per_m: float
    max_lateral_accel_mps2: float
    time_s: float
    effort_count: int
    effort_count_en_route: int
    max_speed_mps: float
    mean_speed_mps: float


def drive_metrics(trace: ArrayLike, route: ArrayLike) -> DriveMetrics:
    """All metrics of one ``Simulation`` trace ((k, >= 8) rows: t, x, y, psi, v, omega,
    forward, side, ...). Path error is taken over the samples where the chair moves
    (|v| > 0.05 m/s), so the seconds spent parked at the start and end do not dilute it."""
    rows = np.asarray(trace, dtype=np.float64)
    if rows.ndim != 2 or rows.shape[0] == 0 or rows.shape[1] < 8:
        raise ValueError("a trace is a (k >= 1, >= 8) array of rows")
    t, x, y, v, w, forward = rows[:, 0], rows[:, 1], rows[:, 2], rows[:, 4], rows[:, 5], rows[:, 6]
    finish = np.asarray(route, dtype=np.float64).reshape(-1, 2)[-1]
    moving = np.abs(v) > MOVING_MPS
    errors = path_errors_m(np.column_stack((x[moving], y[moving])), route)
    finite = errors[np.isfinite(errors)]
    lateral = lateral_accel_mps2(v, w)
    duration = drive_time_s(t, v)
    distance = float(np.sum(0.5 * (np.abs(v[1:]) + np.abs(v[:-1])) * np.diff(t)))
    return DriveMetrics(
        path_rms_m=rms(finite),
        path_max_m=float(np.max(finite)) if finite.size else float("nan"),
        jerk_rms_mps3=jerk_rms_mps3(t, v),
        curvature_variation_per_m=curvature_variation_per_m(t, v, w),
        max_lateral_accel_mps2=float(np.max(lateral)) if lateral.size else 0.0,
        time_s=duration,
        effort_count=effort_count(forward),
        effort_count_en_route=effort_count_en_route(forward, np.column_stack((x, y)), finish),
        max_speed_mps=float(np.max(np.abs(v))),
        mean_speed_mps=distance / duration if duration > 0.0 else 0.0,
    )


__all__ = [
    "ARRIVAL_RADIUS_M",
    "EFFORT_HIGH",
    "EFFORT_LOW",
    "DriveMetrics",
    "curvature_variation_per_m",
    "drive_metrics",
    "drive_time_s",
    "effort_count",
    "effort_count_en_route",
    "jerk_mps3",
    "jerk_rms_mps3",
    "lateral_accel_mps2",
    "path_errors_m",
    "rms",
]
