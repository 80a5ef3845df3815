"""Simulated joystick users (scripts, the route follower) and the routes they drive.

A ``JoystickSource`` is sampled once per Joystick frame with the time and the chair's true
pose (as a person sees where the chair is); it returns the stick as the Joystick frame will
carry it: ``forward`` and ``side`` in [-1, 1] (``side`` +1 = full right, as the user sees
it) and the button bits. Sources know nothing about the daemon's controller.

Routes are (n, 2) float arrays of planar points (x_m, y_m), followed from the first point.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from daemon.core.params import param
from drivers.whill_sim.stick import (
    BUTTON_ASSIST_TOGGLE,
    BUTTON_PROFILE_STEP,
    NEUTRAL,
    JoystickSample,
    PoseLike,
    clamp_unit,
)

Route = NDArray[np.float64]


class ScriptedJoystick:
    """A stick trace of ``(t_s, forward, side)`` or ``(t_s, forward, side, buttons)`` rows.

    Between rows the stick moves linearly (``linear=True``) or holds the earlier row (step
    trace); buttons always step. Before the first row the stick is neutral; after the last it
    holds the last row, so a trace that should end at rest ends with a neutral row.
    """

    def __init__(self, trace: Sequence[Sequence[float]], *, linear: bool = True) -> None:
        if not trace:
            raise ValueError("a scripted joystick needs at least one row")
        times_us: list[int] = []
        rows: list[tuple[float, float, int]] = []
        for row in trace:
            if len(row) not in (3, 4):
                raise ValueError(f"row {row!r}: expected (t_s, forward, side[, buttons])")
            if not all(math.isfinite(float(v)) for v in row):
                raise ValueError(f"row {row!r}: non-finite value")
            t_us = round(float(row[0]) * 1e6)
            if times_us and t_us < times_us[-1]:
                raise ValueError(f"row {row!r}: times must not decrease")
            buttons = int(row[3]) if len(row) == 4 else 0
            if not 0 <= buttons <= BUTTON_ASSIST_TOGGLE | BUTTON_PROFILE_STEP:
                raise ValueError(f"row {row!r}: buttons are bit 0 and bit 1 only")
            times_us.append(t_us)
            rows.append((clamp_unit(float(row[1])), clamp_unit(float(row[2])), buttons))
        self._times_us = times_us
        self._rows = rows
        self._linear = linear

    def sample(self, t_us: int, truth: PoseLike) -> JoystickSample:
        del truth
        times = self._times_us
        if t_us < times[0]:
            return NEUTRAL
        # Index of the last row at or before t_us.
        lo, hi = 0, len(times) - 1
        while lo < hi:
            mid = (lo + hi + 1) // 2
            if times[mid] <= t_us:
                lo = mid
            else:
                hi = mid - 1
        forward, side, buttons = self._rows[lo]
        if self._linear and lo + 1 < len(times):
            span_us = times[lo + 1] - times[lo]
            frac = (t_us - times[lo]) / span_us
            next_forward, next_side, _ = self._rows[lo + 1]
            forward += (next_forward - forward) * frac
            side += (next_side - side) * frac
        return JoystickSample(forward, side, buttons)


# ------------------------------------------------------------------ shared by route users
#
# ``RouteFollower`` (below) and ``HumanDriver`` (people.py) know a route the same way (arc
# length, the point at a length, their own projection on it, when they are done) and take
# their hand off the stick by the same rule. What they share is here once: the habits as
# parameter declarations (each user class picks its own default only where the two differ)
# and as ``RouteUserHabits``, the route as ``RouteGeometry`` and ``RouteProgress``, the hand
# as ``LetGo``.


class RouteUserHabits(Protocol):
    """The habits every route user has (``RouteFollowerParams``, ``HumanDriverParams``)."""

    @property
    def finish_radius_m(self) -> float: ...

    @property
    def search_window_m(self) -> float: ...

    @property
    def start_delay_s(self) -> float: ...

    @property
    def release_after_s(self) -> float: ...

    @property
    def release_s(self) -> float: ...


def side_per_rad_param(default_per_rad: float) -> Any:
    """A user's ``side_per_rad`` field."""
    return param(
        default_per_rad,
        unit="1/rad",
        lo=0.05,
        hi=10.0,
        doc="side deflection per rad of bearing to the aim (at rest)",
    )


def stop_bearing_param(default_rad: float) -> Any:
    """A user's ``stop_bearing_rad`` field."""
    return param(
        default_rad,
        unit="rad",
        lo=0.1,
        hi=math.pi,
        doc="bearing to the aim at which forward fades to zero (turn nearly on the spot)",
    )


def finish_radius_param(default_m: float) -> Any:
    """A user's ``finish_radius_m`` field."""
    return param(
        default_m, unit="m", lo=0.02, hi=5.0, doc="this close to the end point: stick to neutral"
    )


def search_window_param() -> Any:
    """A user's ``search_window_m`` field."""
    return param(
        3.0,
        unit="m",
        lo=0.2,
        hi=50.0,
        doc="route length ahead of the last progress searched for the user's own position",
    )


def start_delay_param() -> Any:
    """A user's ``start_delay_s`` field."""
    return param(
        1.0,
        unit="s",
        lo=0.0,
        hi=60.0,
        doc="the stick stays neutral this long after power-up (the chair comes up first)",
    )


def release_after_param() -> Any:
    """A user's ``release_after_s`` field."""
    return param(
        1.0,
        unit="s",
        lo=0.1,
        hi=60.0,
        doc="the chair not answering a deflected stick this long: the user lets go",
    )


def release_param() -> Any:
    """A user's ``release_s`` field."""
    return param(
        0.5, unit="s", lo=0.05, hi=10.0, doc="how long the user holds neutral before trying again"
    )


class RouteGeometry:
    """A route as a polyline with arc length, repeated points dropped."""

    def __init__(self, route: Route) -> None:
        points = np.asarray(route, dtype=np.float64)
        if points.ndim != 2 or points.shape[1] != 2 or points.shape[0] < 2:
            raise ValueError("a route is an (n >= 2, 2) array of points")
        if not np.all(np.isfinite(points)):
            raise ValueError("a route must be finite")
        seg = np.diff(points, axis=0)
        keep = np.concatenate(([True], np.hypot(seg[:, 0], seg[:, 1]) > 1e-12))
        self.points = points[keep]
        if self.points.shape[0] < 2:
            raise ValueError("a route needs two distinct points")
        self.seg = np.diff(self.points, axis=0)
        self.seg_len = np.hypot(self.seg[:, 0], self.seg[:, 1])
        self.s_start = np.concatenate(([0.0], np.cumsum(self.seg_len)))
        self.length_m = float(self.s_start[-1])

    def point_at(self, s_m: float) -> tuple[float, float]:
        """The route point at arc length ``s_m`` (clamped to the route)."""
        s_m = min(self.length_m, max(0.0, s_m))
        i = int(np.searchsorted(self.s_start, s_m, side="right")) - 1
        i = min(max(i, 0), len(self.seg_len) - 1)
        frac = (s_m - self.s_start[i]) / self.seg_len[i]
        x, y = self.points[i] + frac * self.seg[i]
        return float(x), float(y)

    def project(self, x_m: float, y_m: float, from_s_m: float, window_m: float) -> float:
        """Arc length of the closest route point in the ``window_m`` of route from from_s_m."""
        first = int(np.searchsorted(self.s_start, from_s_m, side="right")) - 1
        first = min(max(first, 0), len(self.seg_len) - 1)
        last = int(np.searchsorted(self.s_start, from_s_m + window_m, side="right"))
        last = min(max(last, first + 1), len(self.seg_len))
        a = self.points[first:last]
        d = self.seg[first:last]
        length = self.seg_len[first:last]
        here = np.array([x_m, y_m])
        u = np.clip(np.einsum("ij,ij->i", here - a, d) / (length * length), 0.0, 1.0)
        dist2 = np.sum((a + u[:, None] * d - here) ** 2, axis=1)
        k = int(np.argmin(dist2))
        return float(self.s_start[first + k] + u[k] * length[k])


class RouteProgress:
    """How far along a route its user is, and whether they are done.

    Progress only moves forward and is searched within ``search_window_m`` of route ahead of
    the last, so a route that crosses itself (the figure-eight) is followed in order. The user
    is done, for good, at the route's end or within ``finish_radius_m`` of its end point once
    that is within the search window.
    """

    def __init__(self, geometry: RouteGeometry, habits: RouteUserHabits) -> None:
        self.geometry = geometry
        self._window_m = habits.search_window_m
        self._finish_radius_m = habits.finish_radius_m
        self.progress_m = 0.0
        self.finished = False

    @property
    def remaining_m(self) -> float:
        return self.geometry.length_m - self.progress_m

    def update(self, x_m: float, y_m: float) -> bool:
        """Move the progress to the user's position (x_m, y_m); True once finished."""
        g = self.geometry
        self.progress_m = max(self.progress_m, g.project(x_m, y_m, self.progress_m, self._window_m))
        end_x, end_y = g.point_at(g.length_m)
        near_end = self.remaining_m <= self._window_m
        if self.progress_m >= g.length_m or (
            near_end and math.hypot(end_x - x_m, end_y - y_m) <= self._finish_radius_m
        ):
            self.finished = True
        return self.finished

    def lateral_m(self, x_m: float, y_m: float) -> float:
        """Distance from (x_m, y_m) to the route point at the progress: how far off the route
        the user sees themselves (the progress is their own projection on it)."""
        here_x, here_y = self.geometry.point_at(self.progress_m)
        return math.hypot(x_m - here_x, y_m - here_y)

    def bearing_rad(self, x_m: float, y_m: float, psi_rad: float, lookahead_m: float) -> float:
        """Bearing, in (-pi, pi] from the heading psi_rad, of the route point ``lookahead_m``
        beyond the progress (positive: to the left)."""
        aim_x, aim_y = self.geometry.point_at(self.progress_m + lookahead_m)
        bearing = math.atan2(aim_y - y_m, aim_x - x_m) - psi_rad
        return math.atan2(math.sin(bearing), math.cos(bearing))


class LetGo:
    """When a simulated user's hand is off the stick (the stick springs back to neutral).

    Off for ``start_delay_s`` after the first sample (power-up: the chair comes up first) and
    for ``release_s`` after the chair has not answered a deflected stick for
    ``release_after_s``: people let go when the chair stops answering (a fault stop) and try
    again after a moment, which is also what a latched fault waits for.
    """

    def __init__(self, habits: RouteUserHabits) -> None:
        self._start_delay_us = habits.start_delay_s * 1e6
        self._release_after_us = habits.release_after_s * 1e6
        self._release_us = round(habits.release_s * 1e6)
        self._t0_us: int | None = None
        self._unanswered_since_us: int | None = None
        self._released_until_us = 0
        self.releases = 0

    def let_go(self, t_us: int, hold_s: float) -> None:
        """The user's own let-go at ``t_us`` (not the chair's silence): the hand is off the
        stick for ``hold_s``; not counted in ``releases``."""
        self._released_until_us = max(self._released_until_us, t_us + round(hold_s * 1e6))
        self._unanswered_since_us = None

    def driving(self, t_us: int, *, deflected: bool, moving: bool) -> bool:
        """False while the hand is off the stick. ``deflected``: the user holds the stick off
        centre; ``moving``: the chair (as the user sees it) moves."""
        if self._t0_us is None:
            self._t0_us = t_us
        if t_us - self._t0_us < self._start_delay_us or t_us < self._released_until_us:
            self._unanswered_since_us = None
            return False
        if not deflected or moving:
            self._unanswered_since_us = None
            return True
        if self._unanswered_since_us is None:
            self._unanswered_since_us = t_us
        if t_us - self._unanswered_since_us >= self._release_after_us:
            self._released_until_us = t_us + self._release_us
            self._unanswered_since_us = None
            self.releases += 1
            return False
        return True


# ------------------------------------------------------------------ the route follower


@dataclass(frozen=True, slots=True)
class RouteFollowerParams:
    """A simulated driver's habits (not the daemon's: it never sees these)."""

    lookahead_m: float = param(
        1.2, unit="m", lo=0.2, hi=10.0, doc="how far ahead along the route the user aims"
    )
    cruise_forward: float = param(
        0.8, lo=0.0, hi=1.0, doc="forward deflection the user holds on a straight"
    )
    side_per_rad: float = side_per_rad_param(1.2)
    stop_bearing_rad: float = stop_bearing_param(1.2)
    stick_rate_per_s: float = param(
        2.5, unit="1/s", lo=0.1, hi=100.0, doc="fastest stick movement on each axis"
    )
    slow_down_m: float = param(
        2.0, unit="m", lo=0.0, hi=20.0, doc="distance before the end where the user eases off"
    )
    end_forward_fraction: float = param(
        0.25, lo=0.05, hi=1.0, doc="share of cruise_forward left when arriving at the end"
    )
    finish_radius_m: float = finish_radius_param(0.3)
    search_window_m: float = search_window_param()
    start_delay_s: float = start_delay_param()
    release_after_s: float = release_after_param()
    release_s: float = release_param()


class RouteFollower:
    """A plain pure-pursuit-like driver that steers the stick toward a look-ahead point.

    It starts from neutral, moves the stick at a limited rate, aims at the route point
    ``lookahead_m`` beyond its own projection on the route, eases off in sharp bearings and
    near the end, and returns to neutral (for good) once at the route's end (``RouteProgress``).
    It lets go of the stick by the ``LetGo`` rule, counting as unanswered a deflection beyond
    0.3 and a smaller one the hand has settled on, while the chair stands.
    """

    def __init__(self, route: Route, params: RouteFollowerParams | None = None) -> None:
        self._p = params if params is not None else RouteFollowerParams()
        self._route = RouteProgress(RouteGeometry(route), self._p)
        self._hand = LetGo(self._p)
        self._forward = 0.0
        self._side = 0.0
        self._settled = False  # the stick is where the user means it (not in transit)
        self._last_t_us: int | None = None

    @property
    def finished(self) -> bool:
        return self._route.finished

    @property
    def progress_m(self) -> float:
        return self._route.progress_m

    @property
    def length_m(self) -> float:
        return self._route.geometry.length_m

    @property
    def releases(self) -> int:
        """How many times the user let go of a stick the chair did not answer."""
        return self._hand.releases

    def point_at(self, s_m: float) -> tuple[float, float]:
        """The route point at arc length ``s_m`` (clamped to the route)."""
        return self._route.geometry.point_at(s_m)

    def _target(self, truth: PoseLike) -> tuple[float, float]:
        x, y, psi = truth.x_m, truth.y_m, truth.psi_rad
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(psi)):
            return 0.0, 0.0
        p = self._p
        if self._route.update(x, y):
            return 0.0, 0.0
        bearing = self._route.bearing_rad(x, y, psi, p.lookahead_m)
        forward = p.cruise_forward * max(0.0, 1.0 - abs(bearing) / p.stop_bearing_rad)
        if p.slow_down_m > 0.0:
            ease = min(1.0, self._route.remaining_m / p.slow_down_m)
            forward *= max(p.end_forward_fraction, ease)
        side = clamp_unit(-p.side_per_rad * bearing)
        return forward, side

    def sample(self, t_us: int, truth: PoseLike) -> JoystickSample:
        # Unanswered: a stick beyond 0.3 from the moment it is there, and a smaller one once
        # the hand has settled on it. Easing off for the route's end the follower holds 0.2,
        # beyond the daemon's 0.08 deadband: a fault latched there waits for a neutral stick,
        # and a follower that let go of large deflections only would wait for it for good.
        radius = math.hypot(self._forward, self._side)
        deflected = radius > 0.3 or (radius > 0.0 and self._settled)
        moving = (
            abs(getattr(truth, "v_mps", 1.0)) > 0.02
            or abs(getattr(truth, "omega_radps", 0.0)) > 0.05
        )
        if self._hand.driving(t_us, deflected=deflected, moving=moving):
            target_forward, target_side = self._target(truth)
        else:
            # Let go: a real hand releases at once (the stick springs back to centre).
            self._forward = self._side = 0.0
            self._settled = False
            self._last_t_us = t_us
            return JoystickSample(0.0, 0.0, 0)
        dt_s = 0.0 if self._last_t_us is None else max(0.0, (t_us - self._last_t_us) * 1e-6)
        self._last_t_us = t_us
        step = self._p.stick_rate_per_s * dt_s
        self._settled = (
            abs(target_forward - self._forward) <= step and abs(target_side - self._side) <= step
        )
        self._forward += min(step, max(-step, target_forward - self._forward))
        self._side += min(step, max(-step, target_side - self._side))
        return JoystickSample(self._forward, self._side, 0)


# ------------------------------------------------------------------ routes


def align_route(
    points: Route, *, x_m: float = 0.0, y_m: float = 0.0, psi_rad: float = 0.0
) -> Route:
    """Move and turn ``points`` so they start at (x_m, y_m) heading along psi_rad."""
    pts = np.asarray(points, dtype=np.float64)
    tangent = pts[1] - pts[0]
    turn = psi_rad - math.atan2(float(tangent[1]), float(tangent[0]))
    c, s = math.cos(turn), math.sin(turn)
    rot = np.array([[c, -s], [s, c]])
    out: Route = (pts - pts[0]) @ rot.T + np.array([x_m, y_m])
    return out


def viviani_route(
    a_m: float = 4.0,
    n_points: int = 1200,
    *,
    x_m: float = 0.0,
    y_m: float = 0.0,
    psi_rad: float = 0.0,
) -> Route:
    """The projected Viviani curve: the figure-eight (a sin t, 2a sin(t/2)), t in [0, 4 pi).

    It is the shadow of Viviani's curve x = a(1 + cos t), y = a sin t, z = 2a sin(t/2) on the
    y-z plane: 2a wide, 4a long, length 12.19 a, crossing itself at its start (t = 0 and
    t = 2 pi, at right angles). Its tightest bend has radius 0.4175 a; with the default
    a = 4 m (a 8 m x 16 m figure-eight, 48.8 m) that is 1.67 m, which a WHILL at 6 km/h
    (1.67 m/s) would take at 1.67 m/s^2 lateral: the driver has to slow there, as in the
    paper. The route starts at (x_m, y_m) heading psi_rad along the curve's initial tangent.
    """
    if not (math.isfinite(a_m) and a_m > 0.0) or n_points < 8:
        raise ValueError("viviani_route needs a_m > 0 and n_points >= 8")
    t = np.linspace(0.0, 4.0 * math.pi, n_points, endpoint=False)
    curve = np.column_stack((a_m * np.sin(t), 2.0 * a_m * np.sin(0.5 * t)))
    # The tangent at t = 0 is (a, a): align that exactly, not the first chord's direction.
    turn = psi_rad - math.pi / 4.0
    c, s = math.cos(turn), math.sin(turn)
    out: Route = curve @ np.array([[c, -s], [s, c]]).T + np.array([x_m, y_m])
    return out


def spiral_route(
    first_leg_m: float = 12.0,
    spacing_m: float = 2.0,
    n_legs: int = 9,
    *,
    point_spacing_m: float = 0.1,
    turn_left: bool = True,
    x_m: float = 0.0,
    y_m: float = 0.0,
    psi_rad: float = 0.0,
) -> Route:
    """The "sharp spiral": straight legs joined by square (90 degree) corners, winding in.

    Leg lengths are L, L, L - s, L - s, L - 2s, ... (L = first_leg_m, s = spacing_m), so
    parallel legs lie s apart; legs stop at ``n_legs`` or when the next would be shorter
    than s. Corners are exact route points; legs are sampled every ``point_spacing_m``.
    """
    if not (
        math.isfinite(first_leg_m)
        and math.isfinite(spacing_m)
        and math.isfinite(point_spacing_m)
        and first_leg_m > 0.0
        and spacing_m > 0.0
        and point_spacing_m > 0.0
        and n_legs >= 1
    ):
        raise ValueError("spiral_route needs positive finite lengths and n_legs >= 1")
    turn = 0.5 * math.pi if turn_left else -0.5 * math.pi
    heading = psi_rad
    corner = np.array([x_m, y_m], dtype=np.float64)
    pieces = [corner[None, :]]
    for k in range(n_legs):
        leg_m = first_leg_m - spacing_m * (k // 2)
        if k > 0 and leg_m < spacing_m:
            break
        n = max(1, math.ceil(leg_m / point_spacing_m))
        direction = np.array([math.cos(heading), math.sin(heading)])
        steps = np.linspace(leg_m / n, leg_m, n)
        pieces.append(corner + steps[:, None] * direction)
        corner = corner + leg_m * direction
        heading += turn
    out: Route = np.concatenate(pieces)
    return out


def load_route_csv(path: str | Path) -> Route:
    """A route from a CSV file with the header ``x_m,y_m`` and one point per row."""
    with open(path, newline="", encoding="utf-8") as handle:
        reader = csv.reader(handle)
        header = next(reader, None)
        if header is None or [h.strip() for h in header] != ["x_m", "y_m"]:
            raise ValueError(f"{path}: expected the header x_m,y_m")
        points: list[tuple[float, float]] = []
        for line_no, row in enumerate(reader, start=2):
            if not row or all(not cell.strip() for cell in row):
                continue
            if len(row) != 2:
                raise ValueError(f"{path}:{line_no}: expected two columns")
            try:
                x, y = float(row[0]), float(row[1])
            except ValueError as exc:
                raise ValueError(f"{path}:{line_no}: not a number") from exc
            if not (math.isfinite(x) and math.isfinite(y)):
                raise ValueError(f"{path}:{line_no}: non-finite point")
            points.append((x, y))
    if len(points) < 2:
        raise ValueError(f"{path}: a route needs at least two points")
    return np.array(points, dtype=np.float64)


def route_length_m(points: Route) -> float:
    seg = np.diff(np.asarray(points, dtype=np.float64), axis=0)
    return float(np.sum(np.hypot(seg[:, 0], seg[:, 1])))


def distance_to_route_m(points: Route, x_m: float, y_m: float) -> float:
    """Distance from (x_m, y_m) to the nearest point of the polyline (the path error)."""
    pts = np.asarray(points, dtype=np.float64)
    a = pts[:-1]
    d = np.diff(pts, axis=0)
    length2 = np.maximum(np.sum(d * d, axis=1), 1e-300)
    rel = np.array([x_m, y_m]) - a
    u = np.clip(np.einsum("ij,ij->i", rel, d) / length2, 0.0, 1.0)
    closest = a + u[:, None] * d
    return float(np.sqrt(np.min(np.sum((closest - np.array([x_m, y_m])) ** 2, axis=1))))
