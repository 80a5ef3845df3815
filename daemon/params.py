"""Declare every tunable parameter once: default, allowed range, unit and meaning.

Like ROS 2's parameter declarations, each configurable dataclass declares its fields with
``param(...)``; the config loader (``daemon.config``) validates YAML against these declarations
and the configuration reference in the docs is generated from them, so a range is never
written down in two places.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True, slots=True)
class ParamSpec:
    """Range and meaning of one parameter. ``lo``/``hi`` are inclusive; None means unbounded."""

    unit: str
    doc: str
    lo: float | None = None
    hi: float | None = None
    choices: tuple[str, ...] | None = None


PARAM_KEY = "wheelassist_param"


def param(
    default: Any,
    *,
    unit: str = "",
    doc: str,
    lo: float | None = None,
    hi: float | None = None,
    choices: tuple[str, ...] | None = None,
) -> Any:
    """A dataclass field with its declared range and meaning attached as metadata."""
    spec = ParamSpec(unit=unit, doc=doc, lo=lo, hi=hi, choices=choices)
    return dataclasses.field(default=default, metadata={PARAM_KEY: spec})


def spec_of(field: dataclasses.Field[Any]) -> ParamSpec | None:
    spec = field.metadata.get(PARAM_KEY)
    return spec if isinstance(spec, ParamSpec) else None
