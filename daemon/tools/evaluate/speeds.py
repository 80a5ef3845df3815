"""The two readings of the paper's v_m, and the overrides each drive runs with.

The paper drove a WHILL Model C (6 km/h at most) at v_m = 1-3.5, printed as m/s. Both
readings are run (docs/evaluation.md, "Two readings of v_m"):

- ``kmh`` (the default): the numbers as km/h, 0.28-0.97 m/s, which the chair can drive.
  Nothing is lifted: ``controller.v_m`` and ``controller.v_max_mps`` are set to the speed in
  m/s, every limit stays the chair's (a v_m above ``limits.max_forward_mps`` is refused), on
  routes scaled to an indoor floor tracked by an HTC Vive (``DEFAULT_ROUTE_SCALE``).
- ``mps``: the numbers as printed, m/s, past the chair's top speed. For the experiment only,
  each drive lifts the limits that bound v_m through config overrides validated against
  their declared simulation ceilings (``simulation.lift_limits`` and the keys of
  ``lifted_overrides``); every output says so (``reading_note``).

In both, the user's ``--set`` overrides come after the reading's and win; ``controller.n = 1``
for the drives without assistance is applied last; the shipped defaults are never touched.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import Any

from daemon.config.settings import Config
from daemon.core.params import spec_of
from daemon.core.safety import Limits
from daemon.tools.evaluate.units import SPEED_UNITS, SpeedUnits
from drivers.whill_sim.model import WhillParams

MPS_PER_KMH = 1.0 / 3.6
PAPER_V_M = (1.0, 2.0, 2.5, 3.0, 3.5)
"""The paper's maximum velocities, in the units of the reading."""
DEFAULT_ROUTE_SCALE: dict[str, float] = {"kmh": 0.5, "mps": 1.0}
"""Route scale per reading: kmh 0.5 puts the figure-eight on 4 m x 8 m (24.4 m, tightest
bend 0.83 m) and the spiral on 6 m x 6 m (1 m between legs), an indoor floor within an HTC
Vive 2.0 tracked area (docs/evaluation.md argues it); mps keeps today's routes (1.0)."""


def v_m_mps(v_m: float, units: SpeedUnits) -> float:
    """The paper's number ``v_m`` in m/s under ``units``."""
    return v_m * MPS_PER_KMH if units == "kmh" else v_m


def _declared_hi(cls: type[Any], name: str, *, lifted: bool = False) -> float:
    """A field's declared maximum; ``lifted``: its simulation ceiling where it has one."""
    for f in dataclasses.fields(cls):
        if f.name == name:
            spec = spec_of(f)
            hi = None if spec is None else spec.hi
            if lifted and spec is not None and spec.sim_hi is not None:
                hi = spec.sim_hi
            if hi is not None:
                return hi
    return math.inf


def lifted_overrides(speed_mps: float, base: Config) -> list[str]:
    """The ``--set`` overrides that let the daemon drive at ``speed_mps`` (the mps reading)."""
    rim_mps = max(speed_mps, base.limits.max_wheel_rim_mps)
    rim_mps = min(rim_mps, _declared_hi(Limits, "max_wheel_rim_mps", lifted=True))
    veh = base.vehicle
    smallest_radius_m = veh.wheel_radius_m * min(
        veh.left_radius_multiplier, veh.right_radius_multiplier
    )
    plausible_radps = max(base.estimator.max_wheel_speed_radps, 2.0 * rim_mps / smallest_radius_m)
    plausible_radps = min(plausible_radps, 100.0)
    return [
        "simulation.lift_limits=true",
        f"controller.v_m={speed_mps:g}",
        f"controller.v_max_mps={speed_mps:g}",
        f"limits.max_forward_mps={speed_mps:g}",
        f"limits.max_wheel_rim_mps={rim_mps:g}",
        f"estimator.max_wheel_speed_radps={plausible_radps:.6g}",
    ]


def chair_overrides(speed_mps: float) -> list[str]:
    """The kmh reading: the controller's v_m and full stick at ``speed_mps``, nothing lifted."""
    return [f"controller.v_m={speed_mps:.6g}", f"controller.v_max_mps={speed_mps:.6g}"]


def lifted_whill(speed_mps: float, cfg: Config) -> WhillParams:
    """The simulated chair with its wheel-speed ceiling above the lifted envelope (20 %)."""
    base = WhillParams()
    radius_m = base.wheel_radius_m * min(base.left_radius_scale, base.right_radius_scale)
    needed = 1.2 * max(speed_mps, cfg.limits.max_wheel_rim_mps) / radius_m
    ceiling = min(
        max(base.max_wheel_speed_radps, needed), _declared_hi(WhillParams, "max_wheel_speed_radps")
    )
    return dataclasses.replace(base, max_wheel_speed_radps=ceiling)


def reading_whill(speed_mps: float, units: SpeedUnits, cfg: Config) -> WhillParams:
    """The simulated chair: as built for kmh, its ceiling lifted for mps."""
    return lifted_whill(speed_mps, cfg) if units == "mps" else WhillParams()


def run_overrides(
    speed_mps: float,
    base: Config,
    user: Sequence[str],
    assist: bool,
    units: SpeedUnits = "mps",
) -> list[str]:
    """The reading's overrides, then the user's ``--set``, then n = 1 without assistance."""
    reading = lifted_overrides(speed_mps, base) if units == "mps" else chair_overrides(speed_mps)
    overrides = [*reading, *user]
    if not assist:
        overrides.append("controller.n=1")
    return overrides


def reading_problems(v_ms: Sequence[float], units: SpeedUnits, base: Config) -> list[str]:
    """Why a kmh v_m cannot be driven without lifting (above the chair's forward limit)."""
    if units != "kmh":
        return []
    top = base.limits.max_forward_mps
    return [
        f"--v-m {v:g} km/h is {v_m_mps(v, units):.3g} m/s, above limits.max_forward_mps "
        f"({top:g} m/s): the km/h reading lifts nothing; use --speed-units mps to lift the "
        "limits for the experiment"
        for v in v_ms
        if v_m_mps(v, units) > top + 1e-9
    ]


def reading_note(units: SpeedUnits, v_ms: Sequence[float], base: Config, scale: float) -> str:
    """One paragraph for the console, results.md and experiment.json: what the reading did."""
    speeds = ", ".join(f"{v:g}" for v in v_ms)
    if units == "kmh":
        return (
            f"Speed reading kmh: the paper's v_m read as km/h ({speeds} km/h = "
            + ", ".join(f"{v_m_mps(v, units):.2f}" for v in v_ms)
            + " m/s), nothing lifted: every limit is the chair's "
            f"(limits.max_forward_mps {base.limits.max_forward_mps:g} m/s, lateral bound "
            f"{base.limits.max_lateral_accel_mps2:g} m/s^2). Routes scaled by {scale:g}."
        )
    high = max(v_ms)
    keys = ", ".join(
        o.split("=")[0] for o in lifted_overrides(high, base) if not o.startswith("simulation.")
    )
    return (
        f"Speed reading mps: the paper's v_m read as m/s ({speeds} m/s). Note: a WHILL is "
        "limited to 6 km/h (1.67 m/s). For this experiment only, the simulated chair's "
        f"wheel-speed ceiling and the daemon's speed limits ({keys}) are LIFTED "
        f"(simulation.lift_limits) to each run's v_m (up to {high:g} m/s); accelerations, "
        f"jerk, the lateral bound ({base.limits.max_lateral_accel_mps2:g} m/s^2), the "
        "yaw-rate limit and the monitors stay as configured. The shipped defaults are "
        f"unchanged. Routes scaled by {scale:g}."
    )


__all__ = [
    "DEFAULT_ROUTE_SCALE",
    "MPS_PER_KMH",
    "PAPER_V_M",
    "SPEED_UNITS",
    "SpeedUnits",
    "chair_overrides",
    "lifted_overrides",
    "lifted_whill",
    "reading_note",
    "reading_problems",
    "reading_whill",
    "run_overrides",
    "v_m_mps",
]
