"""Declare every tunable parameter once: default, allowed range, unit and meaning.

Like ROS 2's parameter declarations, each configurable dataclass declares its fields with
``param(...)``; the config loader (``daemon.config.loader``) validates YAML against these
declarations
and the configuration reference in the docs is generated from them, so a range is never
written down in two places.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True, slots=True)
class ParamSpec:
    """Range and meaning of one parameter. ``lo``/``hi`` are inclusive; None means unbounded.

    ``sim_hi`` (the envelope's limits only) is the ceiling the offline tools may lift ``hi`` to
    with ``simulation.lift_limits`` (the evaluation drives the paper's v_m up to 3.5 m/s); a
    service configuration never goes past ``hi``, the chair's own maximum. ``max_len`` bounds a
    string's length in characters (None: the loader's default, ``daemon.config.loader``).
    """

    unit: str
    doc: str
    lo: float | None = None
    hi: float | None = None
    choices: tuple[str, ...] | None = None
    sim_hi: float | None = None
    max_len: int | None = None


PARAM_KEY = "wheelassist_param"


def param(
    default: Any,
    *,
    unit: str = "",
    doc: str,
    lo: float | None = None,
    hi: float | None = None,
    choices: tuple[str, ...] | None = None,
    sim_hi: float | None = None,
    max_len: int | None = None,
) -> Any:
    """A dataclass field with its declared range and meaning attached as metadata."""
    spec = ParamSpec(
        unit=unit, doc=doc, lo=lo, hi=hi, choices=choices, sim_hi=sim_hi, max_len=max_len
    )
    return dataclasses.field(default=default, metadata={PARAM_KEY: spec})


def spec_of(field: dataclasses.Field[Any]) -> ParamSpec | None:
    spec = field.metadata.get(PARAM_KEY)
    return spec if isinstance(spec, ParamSpec) else None


def range_of(cls: type, name: str) -> tuple[float | None, float | None]:
    """The declared (lo, hi) of field ``name`` of the ``param``-declared dataclass ``cls``.

    For code that needs a bound at run time: it reads the declaration instead of repeating the
    number. Raises ``KeyError`` for a field that has no declaration (a programming error).
    """
    for field in dataclasses.fields(cls):
        if field.name == name:
            spec = spec_of(field)
            if spec is not None:
                return spec.lo, spec.hi
    raise KeyError(f"{cls.__name__}.{name} has no param(...) declaration")


def widest_hi(spec: ParamSpec) -> float | None:
    """The largest value any configuration may give: ``sim_hi`` where declared, else ``hi``."""
    if spec.sim_hi is None or spec.hi is None:
        return spec.hi
    return max(spec.hi, spec.sim_hi)
