"""A human-like joystick driver for the evaluation (``wheelassist evaluate``).

``RouteFollower`` (``daemon.tools.sim.routes``) is an ideal, instant, noiseless pure-pursuit
user: good for testing the daemon, useless for judging an *assistive* controller, whose whole
point is to help people with what people get wrong. ``HumanDriver`` adds what a person adds,
each a documented parameter of :class:`HumanDriverParams`: a reaction delay on what they
perceive, a neuromuscular lag of the hand, seeded motor noise and an optional rhythmic tremor,
and over-correction at speed; it aims at a look-ahead point and, if it previews the route
(``plans_speed``), plans a comfortable speed along it. docs/drivers.md gives the model, every
parameter and the population of profiles built from them (``daemon.tools.sim.population``).

It knows nothing about the daemon or its controller: only the route, v_m and the pose it
sees (delayed). It lets go of the stick for two causes, counted apart: the chair not
answering (a fault stop: stick deflected, the chair not moving for ``release_after_s``; then
neutral for ``release_s``, counted in ``releases``), and steering trouble (with
``lets_go_for_trouble``: the bearing to the aim point or the distance off the route beyond
the driver's tolerance; then neutral for ``reaim_s`` while the chair makes its controlled
stop, re-aim and push again, counted in ``trouble_releases``). At power-up the stick stays
neutral for ``start_delay_s`` (the daemon's start-up rule). Seeded through the
``numpy.random.Generator`` it is given, so a run repeats exactly; the stick's deflection
always lies within the unit circle.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from daemon.core.params import param, spec_of
from daemon.tools.sim.routes import (
    LetGo,
    Route,
    RouteGeometry,
    RouteProgress,
    finish_radius_param,
    release_after_param,
    release_param,
    search_window_param,
    side_per_rad_param,
    start_delay_param,
    stop_bearing_param,
)
from drivers.whill_sim.stick import JoystickSample, PoseLike

NEUTRAL_SAMPLE = JoystickSample(0.0, 0.0, 0)


@dataclass(frozen=True, slots=True)
class HumanDriverParams:
    """The simulated person's habits (the daemon never sees these)."""

    v_m_mps: float = param(
        6.0 / 3.6,
        unit="m/s",
        lo=0.1,
        hi=10.0,
        doc="the run's maximum velocity v_m, as the driver was told: full forward means v_m",
    )
    cruise_fraction: float = param(
        1.0, lo=0.1, hi=1.0, doc="share of v_m the driver aims for on a straight"
    )
    reaction_delay_s: float = param(
        0.25, unit="s", lo=0.0, hi=1.0, doc="delay between seeing the chair's pose and acting"
    )
    stick_lag_s: float = param(
        0.12, unit="s", lo=0.01, hi=1.0, doc="neuromuscular first-order time constant per axis"
    )
    stick_noise_std: float = param(
        0.04, lo=0.0, hi=0.5, doc="stationary std of the irregular motor noise on each stick axis"
    )
    stick_noise_tau_s: float = param(
        0.2,
        unit="s",
        lo=0.01,
        hi=5.0,
        doc="correlation time of the motor noise (Ornstein-Uhlenbeck)",
    )
    lookahead_base_m: float = param(
        1.0, unit="m", lo=0.2, hi=10.0, doc="look-ahead distance along the route at standstill"
    )
    lookahead_time_s: float = param(
        0.6, unit="s", lo=0.0, hi=5.0, doc="look-ahead grows by this much travel time at speed"
    )
    side_per_rad: float = side_per_rad_param(1.0)
    overcorrection_per_mps: float = param(
        0.35,
        unit="s/m",
        lo=0.0,
        hi=5.0,
        doc="steering gain growth with perceived speed: K(v) = side_per_rad (1 + this v)",
    )
    stop_bearing_rad: float = stop_bearing_param(1.3)
    comfort_lateral_mps2: float = param(
        1.2,
        unit="m/s^2",
        lo=0.1,
        hi=10.0,
        doc="lateral acceleration the driver plans to take a bend at",
    )
    comfort_decel_mps2: float = param(
        0.8, unit="m/s^2", lo=0.1, hi=5.0, doc="deceleration the driver plans to brake into a bend"
    )
    corner_window_m: float = param(
        1.0,
        unit="m",
        lo=0.1,
        hi=10.0,
        doc="route length over which a bend's heading change is judged (a square corner "
        "reads as a bend of this length)",
    )
    min_plan_speed_mps: float = param(
        0.4, unit="m/s", lo=0.05, hi=3.0, doc="slowest speed the driver plans anywhere"
    )
    plans_speed: bool = param(
        True,
        doc="the driver plans a speed along the route and reads it ahead (preview: slows "
        "before a bend); False: plans nothing and cruises at cruise_fraction of v_m",
    )
    speed_preview_s: float = param(
        0.8, unit="s", lo=0.0, hi=5.0, doc="the speed plan is read this far ahead of the driver"
    )
    speed_gain_per_mps: float = param(
        0.8,
        unit="s/m",
        lo=0.0,
        hi=10.0,
        doc="forward deflection added per m/s the perceived speed is below the plan",
    )
    speed_window_s: float = param(
        0.1, unit="s", lo=0.02, hi=1.0, doc="span of delayed poses the speed is perceived from"
    )
    finish_radius_m: float = finish_radius_param(0.4)
    search_window_m: float = search_window_param()
    start_delay_s: float = start_delay_param()
    release_after_s: float = release_after_param()
    release_s: float = release_param()
    tremor_amplitude: float = param(
        0.0,
        lo=0.0,
        hi=0.5,
        doc="amplitude of the hand's rhythmic tremor on each stick axis (share of full "
        "deflection), added after the neuromuscular lag; 0: none",
    )
    tremor_hz: float = param(
        5.0, unit="Hz", lo=1.0, hi=15.0, doc="frequency of the rhythmic tremor"
    )
    lets_go_for_trouble: bool = param(
        False,
        doc="the driver lets go when the chair is not where they want it (heading or "
        "lateral error beyond their tolerance), waits reaim_s, re-aims and pushes again",
    )
    trouble_heading_rad: float = param(
        1.0,
        unit="rad",
        lo=0.05,
        hi=math.pi,
        doc="bearing to the aim point beyond which the driver lets go (lets_go_for_trouble)",
    )
    trouble_lateral_m: float = param(
        0.6,
        unit="m",
        lo=0.02,
        hi=10.0,
        doc="distance off the route beyond which the driver lets go (lets_go_for_trouble)",
    )
    reaim_s: float = param(
        1.5,
        unit="s",
        lo=0.1,
        hi=10.0,
        doc="after a let-go for steering trouble the stick stays neutral this long (the "
        "chair makes its controlled stop) before the driver re-aims and pushes again",
    )


def param_problems(params: HumanDriverParams) -> list[str]:
    """Every field of ``params`` outside its declared range or of the wrong type, named."""
    problems: list[str] = []
    for field in dataclasses.fields(params):
        value = getattr(params, field.name)
        spec = spec_of(field)
        if isinstance(field.default, bool):
            if not isinstance(value, bool):
                problems.append(f"{field.name}: expected true or false, got {value!r}")
            continue
        if isinstance(value, bool) or not isinstance(value, int | float):
            problems.append(f"{field.name}: expected a number, got {value!r}")
            continue
        if not math.isfinite(value):
            problems.append(f"{field.name}: {value!r} is not finite")
            continue
        if spec is None:
            continue
        if (spec.lo is not None and value < spec.lo) or (spec.hi is not None and value > spec.hi):
            unit = f" {spec.unit}" if spec.unit else ""
            problems.append(f"{field.name}: {value:g}{unit} outside [{spec.lo}, {spec.hi}]")
    return problems


@dataclass(frozen=True, slots=True)
class _Seen:
    t_us: int
    x_m: float
    y_m: float
    psi_rad: float


class RoutePlan(RouteGeometry):
    """The route as the driver knows it: arc length, look-ahead points, and a speed plan.

    The speed plan is the classic driver-model profile on a 5 cm arc-length grid: the
    curvature of each point is judged as the heading change over ``corner_window_m`` centred
    on it, the bend speed is sqrt(a_lat / kappa), capped at the cruise speed, and a backward
    pass limits it to what braking at ``comfort_decel_mps2`` reaches, ending at
    ``min_plan_speed_mps``.
    """

    GRID_M = 0.05

    def __init__(self, route: Route, params: HumanDriverParams) -> None:
        super().__init__(route)
        self._p = params
        self.grid_s, self.plan_mps = self._speed_plan()

    def planned_speed_mps(self, s_m: float) -> float:
        return float(np.interp(s_m, self.grid_s, self.plan_mps))

    def _speed_plan(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        p = self._p
        n = max(2, math.ceil(self.length_m / self.GRID_M) + 1)
        s = np.linspace(0.0, self.length_m, n)
        # Heading of the segment each grid point lies on, unwrapped along the route.
        seg_heading = np.unwrap(np.arctan2(self.seg[:, 1], self.seg[:, 0]))
        idx = np.clip(np.searchsorted(self.s_start, s, side="right") - 1, 0, len(self.seg) - 1)
        heading = seg_heading[idx]
        half = p.corner_window_m / 2.0
        ahead = np.interp(s + half, s, heading)
        behind = np.interp(s - half, s, heading)
        kappa = np.abs(ahead - behind) / p.corner_window_m
        cruise = p.cruise_fraction * p.v_m_mps
        with np.errstate(divide="ignore"):
            bend = np.sqrt(p.comfort_lateral_mps2 / np.maximum(kappa, 1e-9))
        v = np.maximum(np.minimum(cruise, bend), min(p.min_plan_speed_mps, cruise))
        v[-1] = min(p.min_plan_speed_mps, cruise)
        ds = np.diff(s)
        for i in range(n - 2, -1, -1):
            v[i] = min(v[i], math.sqrt(v[i + 1] ** 2 + 2.0 * p.comfort_decel_mps2 * ds[i]))
        return s, v


class HumanDriver:
    """A person steering the joystick along ``route`` (a ``JoystickSource``; see module doc)."""

    def __init__(
        self,
        route: Route,
        params: HumanDriverParams | None = None,
        rng: np.random.Generator | None = None,
    ) -> None:
        self._p = params if params is not None else HumanDriverParams()
        problems = param_problems(self._p)
        if problems:
            raise ValueError("invalid driver parameters: " + "; ".join(problems))
        self._plan = RoutePlan(route, self._p)
        self._route = RouteProgress(self._plan, self._p)
        self._hand = LetGo(self._p)
        self._rng = rng if rng is not None else np.random.default_rng(0)
        self._seen: deque[_Seen] = deque()
        self._stick = [0.0, 0.0]  # (forward, side) as the hand holds it
        self._noise = [0.0, 0.0]
        self._last_t_us: int | None = None
        self._tremor_phase_rad = (0.0, 0.0)
        if self._p.tremor_amplitude > 0.0:  # drawn only then: a driver without keeps its stream
            phases = self._rng.uniform(0.0, 2.0 * math.pi, 2)
            self._tremor_phase_rad = (float(phases[0]), float(phases[1]))
        self._trouble_armed = False  # judged only once the chair was where the driver wants it
        self._bearing_rad = 0.0  # to the aim point, as last seen
        self._lateral_m = 0.0  # off the route, as last seen
        self.trouble_releases = 0
        """How many times the driver let go for steering trouble (``lets_go_for_trouble``)."""
        self.perceived_speed_mps = 0.0
        self.intended = (0.0, 0.0)

    @property
    def params(self) -> HumanDriverParams:
        return self._p

    @property
    def finished(self) -> bool:
        return self._route.finished

    @property
    def progress_m(self) -> float:
        return self._route.progress_m

    @property
    def length_m(self) -> float:
        return self._plan.length_m

    @property
    def plan(self) -> RoutePlan:
        return self._plan

    @property
    def releases(self) -> int:
        """How many times the driver let go of a stick the chair did not answer."""
        return self._hand.releases

    # ------------------------------------------------------------------ perception

    def _perceive(self, t_us: int, truth: PoseLike) -> tuple[_Seen, float, float] | None:
        """The delayed pose, and the speed and yaw rate seen from delayed poses."""
        x, y, psi = truth.x_m, truth.y_m, truth.psi_rad
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(psi)):
            return None  # nothing sensible to see this instant; the delay line keeps the rest
        seen = self._seen
        seen.append(_Seen(t_us, x, y, psi))
        delay_us = round(self._p.reaction_delay_s * 1e6)
        window_us = round(self._p.speed_window_s * 1e6)
        keep_from_us = t_us - delay_us - 2 * window_us
        while len(seen) > 2 and seen[1].t_us <= keep_from_us:
            seen.popleft()
        now = self._at_or_before(t_us - delay_us)
        before = self._at_or_before(now.t_us - window_us)
        dt_s = (now.t_us - before.t_us) * 1e-6
        if dt_s <= 0.0:
            return now, 0.0, 0.0
        along = (now.x_m - before.x_m) * math.cos(now.psi_rad) + (now.y_m - before.y_m) * math.sin(
            now.psi_rad
        )
        return now, along / dt_s, (now.psi_rad - before.psi_rad) / dt_s

    def _at_or_before(self, t_us: int) -> _Seen:
        chosen = self._seen[0]
        for item in self._seen:
            if item.t_us > t_us:
                break
            chosen = item
        return chosen

    # ------------------------------------------------------------------ deciding

    def _intent(self, seen: _Seen, speed_mps: float) -> tuple[float, float]:
        """The deflection the driver means to hold, from what they saw."""
        p, plan, route = self._p, self._plan, self._route
        if route.update(seen.x_m, seen.y_m):
            return 0.0, 0.0
        speed = max(0.0, speed_mps)
        look_m = p.lookahead_base_m + p.lookahead_time_s * speed
        bearing = route.bearing_rad(seen.x_m, seen.y_m, seen.psi_rad, look_m)
        self._bearing_rad = bearing
        self._lateral_m = route.lateral_m(seen.x_m, seen.y_m)
        gain = p.side_per_rad * (1.0 + p.overcorrection_per_mps * speed)
        side = -gain * bearing
        if p.plans_speed:
            v_plan = plan.planned_speed_mps(route.progress_m + p.speed_preview_s * speed)
        else:
            v_plan = p.cruise_fraction * p.v_m_mps
        forward = v_plan / p.v_m_mps + p.speed_gain_per_mps * (v_plan - speed_mps)
        forward = min(1.0, max(0.0, forward))
        forward *= max(0.0, 1.0 - abs(bearing) / p.stop_bearing_rad)
        return forward, side

    def _in_trouble(self) -> bool:
        """True when the driver gives up on the chair's course this instant (module doc).

        The tolerances are judged on what the driver last saw: the bearing to the aim point
        and the distance off the route. After a let-go the driver re-aims from where the
        chair stopped, which is usually outside a tolerance; they judge again only once the
        chair is back within both (hysteresis), so one bad corner is one let-go.
        """
        p = self._p
        if not p.lets_go_for_trouble or self._route.finished:
            return False
        beyond = abs(self._bearing_rad) > p.trouble_heading_rad or (
            self._lateral_m > p.trouble_lateral_m
        )
        if not self._trouble_armed:
            self._trouble_armed = not beyond
            return False
        if beyond:
            self._trouble_armed = False
            return True
        return False

    def _driving(self, t_us: int, speed_mps: float, yaw_rate_radps: float) -> bool:
        """False while the driver holds neutral (``LetGo``); a finished driver has nothing
        more to ask of the chair, so its stopping is no reason to let go."""
        deflected = math.hypot(*self._stick) > 0.3 and not self._route.finished
        moving = abs(speed_mps) > 0.03 or abs(yaw_rate_radps) > 0.05
        return self._hand.driving(t_us, deflected=deflected, moving=moving)

    # ------------------------------------------------------------------ acting

    def sample(self, t_us: int, truth: PoseLike) -> JoystickSample:
        dt_s = 0.0 if self._last_t_us is None else max(0.0, (t_us - self._last_t_us) * 1e-6)
        self._last_t_us = t_us
        perceived = self._perceive(t_us, truth)
        if perceived is None:
            seen, speed, yaw_rate = None, self.perceived_speed_mps, 0.0
        else:
            seen, speed, yaw_rate = perceived
        self.perceived_speed_mps = speed
        if not self._driving(t_us, speed, yaw_rate):
            return self._released()
        if seen is not None:
            self.intended = self._intent(seen, speed)
            if self._in_trouble():
                self._hand.let_go(t_us, self._p.reaim_s)
                self.trouble_releases += 1
                return self._released()
        if self._route.finished:
            self._stick = [0.0, 0.0]
            return NEUTRAL_SAMPLE
        p = self._p
        target = [self.intended[0], self.intended[1]]
        if p.stick_noise_std > 0.0 and dt_s > 0.0:
            decay = math.exp(-dt_s / p.stick_noise_tau_s)
            kick = p.stick_noise_std * math.sqrt(1.0 - decay * decay)
            shocks = self._rng.standard_normal(2)
            for k in range(2):
                self._noise[k] = self._noise[k] * decay + kick * float(shocks[k])
                target[k] += self._noise[k]
        radius = math.hypot(target[0], target[1])
        if radius > 1.0:  # the joystick's circular gate
            target = [target[0] / radius, target[1] / radius]
        follow = 1.0 - math.exp(-dt_s / p.stick_lag_s)
        for k in range(2):
            self._stick[k] += (target[k] - self._stick[k]) * follow
        forward, side = self._with_tremor(t_us)
        forward = min(1.0, max(-1.0, forward))
        side = min(1.0, max(-1.0, side))
        return JoystickSample(forward, side, 0)

    def _released(self) -> JoystickSample:
        """A released stick springs back to centre at once; the hand is off it (no tremor)."""
        self._stick = [0.0, 0.0]
        self._noise = [0.0, 0.0]
        self.intended = (0.0, 0.0)
        return NEUTRAL_SAMPLE

    def _with_tremor(self, t_us: int) -> tuple[float, float]:
        """The stick where the hand holds it: the lagged deflection plus the rhythmic tremor
        (a sinusoid per axis, seeded phase), kept within the joystick's circular gate."""
        forward, side = self._stick
        amplitude = self._p.tremor_amplitude
        if amplitude <= 0.0:
            return forward, side
        omega_t = 2.0 * math.pi * self._p.tremor_hz * t_us * 1e-6
        forward += amplitude * math.sin(omega_t + self._tremor_phase_rad[0])
        side += amplitude * math.sin(omega_t + self._tremor_phase_rad[1])
        radius = math.hypot(forward, side)
        if radius > 1.0:
            forward, side = forward / radius, side / radius
        return forward, side


__all__ = ["HumanDriver", "HumanDriverParams", "RoutePlan", "param_problems"]
