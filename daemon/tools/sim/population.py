"""The evaluation's people: named simulated-driver profiles (docs/drivers.md).

Each :class:`DriverProfile` is one kind of person as a set of ``HumanDriverParams`` habits
(reaction delay, hand lag, steering gain, over-correction, tremor, preview, tolerance of
steering trouble), each value inside a range docs/drivers.md gives with its source. A profile
is a person; the evaluation's seed (the ``numpy.random.Generator`` handed to
``HumanDriver``) is the day: profile x seed is a person x a day.

Three roles, disjoint:

- ``reference``: today's ``HumanDriverParams()`` defaults exactly, so the evaluation can run
  the driver it always ran, at the cost it always had;
- ``tuning``: the people the controller's parameters may be tuned on;
- ``reported``: the people the results are reported on, never used for tuning.

No profile knows anything about the controller or the daemon: only the pose the driver
perceives (delayed), the route and v_m, which ``driver_params`` sets per run.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, Literal

from daemon.tools.sim.people import HumanDriverParams

Role = Literal["reference", "tuning", "reported"]


@dataclass(frozen=True, slots=True)
class DriverProfile:
    """One simulated person: a short name, a one-line summary, a role and the habits.

    ``params.v_m_mps`` is a placeholder: ``driver_params`` replaces it per run with the run's
    v_m (the driver is told what full forward means).
    """

    name: str
    summary: str
    role: Role
    params: HumanDriverParams


def _profile(name: str, summary: str, role: Role, **habits: Any) -> DriverProfile:
    """A profile; ``habits`` are ``HumanDriverParams`` fields (the rest keep their defaults)."""
    return DriverProfile(name=name, summary=summary, role=role, params=HumanDriverParams(**habits))


# Novices have no speed plan and let go when the chair goes where they did not mean it to.
_NOVICE: dict[str, Any] = {"plans_speed": False, "lets_go_for_trouble": True}

_ALL: tuple[DriverProfile, ...] = (
    _profile(
        "reference",
        "today's driver (HumanDriverParams defaults): alert, previews bends, mild noise",
        "reference",
    ),
    # ---------------------------------------------------------------- tuning
    _profile(
        "tuning-steady",
        "a steady, moderately quick driver who previews bends (tuning only)",
        "tuning",
        reaction_delay_s=0.3,
        stick_lag_s=0.14,
        stick_noise_std=0.03,
        side_per_rad=1.1,
        overcorrection_per_mps=0.3,
        lookahead_base_m=1.2,
        comfort_lateral_mps2=1.0,
        speed_preview_s=1.0,
    ),
    _profile(
        "tuning-novice",
        "a novice without preview who lets go in steering trouble (tuning only)",
        "tuning",
        **_NOVICE,
        reaction_delay_s=0.45,
        stick_lag_s=0.16,
        stick_noise_std=0.05,
        side_per_rad=0.65,
        overcorrection_per_mps=0.25,
        lookahead_base_m=1.2,
        lookahead_time_s=0.6,
        cruise_fraction=0.9,
        trouble_heading_rad=1.0,
        trouble_lateral_m=0.6,
        reaim_s=1.6,
    ),
    # ---------------------------------------------------------------- reported
    _profile(
        "expert",
        "an experienced user: quick, smooth, reads bends well ahead",
        "reported",
        reaction_delay_s=0.2,
        stick_lag_s=0.08,
        stick_noise_std=0.02,
        side_per_rad=1.2,
        overcorrection_per_mps=0.15,
        lookahead_base_m=0.9,
        lookahead_time_s=0.5,
        comfort_lateral_mps2=1.5,
        comfort_decel_mps2=1.0,
        speed_preview_s=1.2,
    ),
    _profile(
        "cautious",
        "a careful driver: slower than told, gentle in bends, brakes early",
        "reported",
        reaction_delay_s=0.3,
        stick_lag_s=0.15,
        cruise_fraction=0.8,
        comfort_lateral_mps2=0.8,
        comfort_decel_mps2=0.6,
        speed_preview_s=1.5,
        overcorrection_per_mps=0.2,
    ),
    _profile(
        "older-adult",
        "an older user: choice-reaction delay, slower hand, gentle gain, previews bends",
        "reported",
        reaction_delay_s=0.5,
        stick_lag_s=0.2,
        stick_noise_std=0.05,
        side_per_rad=0.6,
        overcorrection_per_mps=0.15,
        lookahead_base_m=1.6,
        lookahead_time_s=0.8,
        comfort_lateral_mps2=1.0,
        speed_preview_s=1.0,
    ),
    _profile(
        "overcorrector",
        "a nervous driver: high gain, strong over-correction at speed, short look-ahead",
        "reported",
        reaction_delay_s=0.3,
        side_per_rad=1.3,
        overcorrection_per_mps=0.6,
        lookahead_base_m=0.7,
        lookahead_time_s=0.4,
        stick_noise_std=0.05,
    ),
    _profile(
        "corner-cutter",
        "a relaxed driver: low gain, long look-ahead, cuts bends",
        "reported",
        reaction_delay_s=0.35,
        side_per_rad=0.6,
        overcorrection_per_mps=0.1,
        lookahead_base_m=2.0,
        lookahead_time_s=1.0,
        comfort_lateral_mps2=1.4,
    ),
    _profile(
        "essential-tremor",
        "a user with a mild essential tremor (6 Hz) who previews bends",
        "reported",
        reaction_delay_s=0.3,
        stick_lag_s=0.14,
        tremor_amplitude=0.1,
        tremor_hz=6.0,
        stick_noise_std=0.05,
        comfort_lateral_mps2=1.0,
    ),
    _profile(
        "parkinson",
        "a user with Parkinsonian rest tremor (4.5 Hz), slow reaction and a slow hand",
        "reported",
        reaction_delay_s=0.6,
        stick_lag_s=0.25,
        tremor_amplitude=0.07,
        tremor_hz=4.5,
        stick_noise_std=0.04,
        cruise_fraction=0.85,
        side_per_rad=0.5,
        overcorrection_per_mps=0.1,
        lookahead_base_m=1.8,
        lookahead_time_s=0.9,
        comfort_lateral_mps2=0.9,
        speed_preview_s=0.6,
    ),
    _profile(
        "novice",
        "a first-time driver: no preview, cruises, lets go when the chair goes astray",
        "reported",
        **_NOVICE,
        reaction_delay_s=0.35,
        stick_lag_s=0.15,
        stick_noise_std=0.04,
        side_per_rad=0.8,
        overcorrection_per_mps=0.25,
        lookahead_base_m=1.0,
        lookahead_time_s=0.6,
        trouble_heading_rad=1.0,
        trouble_lateral_m=0.5,
        reaim_s=1.5,
    ),
    _profile(
        "novice-tremor",
        "a novice with a mild 5 Hz tremor: no preview, lets go in steering trouble",
        "reported",
        **_NOVICE,
        reaction_delay_s=0.4,
        stick_lag_s=0.15,
        stick_noise_std=0.04,
        tremor_amplitude=0.06,
        tremor_hz=5.0,
        side_per_rad=0.7,
        overcorrection_per_mps=0.25,
        lookahead_base_m=1.1,
        lookahead_time_s=0.6,
        trouble_heading_rad=1.1,
        trouble_lateral_m=0.7,
        reaim_s=1.8,
    ),
    _profile(
        "novice-slow",
        "a novice with slow reactions: no preview, cruises below v_m, low tolerance",
        "reported",
        **_NOVICE,
        reaction_delay_s=0.7,
        stick_lag_s=0.2,
        stick_noise_std=0.04,
        cruise_fraction=0.85,
        side_per_rad=0.45,
        overcorrection_per_mps=0.1,
        lookahead_base_m=1.6,
        lookahead_time_s=0.8,
        trouble_heading_rad=0.9,
        trouble_lateral_m=0.6,
        reaim_s=2.0,
    ),
)

PROFILES: Mapping[str, DriverProfile] = MappingProxyType({p.name: p for p in _ALL})
"""Every profile by name, in a fixed order (reference, tuning, reported)."""

REFERENCE = "reference"
TUNING: tuple[str, ...] = tuple(p.name for p in _ALL if p.role == "tuning")
REPORTED: tuple[str, ...] = tuple(p.name for p in _ALL if p.role == "reported")

_GROUPS: Mapping[str, tuple[str, ...]] = MappingProxyType(
    {
        "reported": REPORTED,
        "tuning": TUNING,
        "all": tuple(PROFILES),
        "reference": (REFERENCE,),
    }
)


def driver_params(profile: DriverProfile, v_m_mps: float) -> HumanDriverParams:
    """The profile's habits for a run at v_m (the only field a run changes)."""
    return dataclasses.replace(profile.params, v_m_mps=v_m_mps)


def habits_text(profile: DriverProfile) -> str:
    """The profile's habits that differ from the reference driver's, as ``field=value`` in
    field order (``v_m_mps`` left out: a run sets it); "" for the reference itself."""
    today = HumanDriverParams()
    parts = []
    for field in dataclasses.fields(HumanDriverParams):
        value = getattr(profile.params, field.name)
        if field.name == "v_m_mps" or value == getattr(today, field.name):
            continue
        parts.append(
            f"{field.name}={str(value).lower() if isinstance(value, bool) else f'{value:g}'}"
        )
    return ", ".join(parts)


def select(spec: str) -> tuple[str, ...]:
    """Profile names from a ``--drivers`` value, in the order given, without repeats.

    ``spec`` is a group (``reported``, ``tuning``, ``all``, ``reference``) or comma-separated
    profile names, groups allowed among them. Raises ``ValueError`` naming the unknown name
    and the known ones.
    """
    chosen: list[str] = []
    items = [item.strip() for item in spec.split(",")]
    if not any(items):
        raise ValueError(f"no driver profile given; {_known()}")
    for item in items:
        if not item:
            raise ValueError(f"empty name in the driver list {spec!r}; {_known()}")
        if item in _GROUPS:
            names = _GROUPS[item]
        elif item in PROFILES:
            names = (item,)
        else:
            raise ValueError(f"unknown driver profile {item!r}; {_known()}")
        chosen.extend(n for n in names if n not in chosen)
    return tuple(chosen)


def _known() -> str:
    return f"groups: {', '.join(_GROUPS)}; profiles: {', '.join(PROFILES)}"


__all__ = [
    "PROFILES",
    "REFERENCE",
    "REPORTED",
    "TUNING",
    "DriverProfile",
    "driver_params",
    "habits_text",
    "select",
]
