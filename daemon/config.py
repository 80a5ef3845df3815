"""Load and validate the YAML configuration against the parameters' own declarations.

Every section is a frozen dataclass whose fields were declared with ``daemon.params.param``
(range, unit, meaning). Validation refuses unknown keys, wrong types, non-finite numbers and
out-of-range values with one message per problem that names the dotted key and the allowed
range; all problems are reported together. ``--set dotted.key=value`` overrides are merged into
the raw document before validation, so they pass through exactly the same checks.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any, TypeVar

import yaml

from daemon.params import spec_of

T = TypeVar("T")


class ConfigError(Exception):
    """Configuration refused; ``problems`` lists every reason, each naming its key."""

    def __init__(self, problems: Iterable[str]) -> None:
        self.problems = list(problems)
        super().__init__("; ".join(self.problems))


def _is_dataclass_type(tp: Any) -> bool:
    return isinstance(tp, type) and dataclasses.is_dataclass(tp)


def _describe_range(lo: float | None, hi: float | None, unit: str) -> str:
    lo_s = "-inf" if lo is None else f"{lo:g}"
    hi_s = "inf" if hi is None else f"{hi:g}"
    return f"[{lo_s}, {hi_s}]" + (f" {unit}" if unit not in ("", "1") else "")


def check_scalar(value: Any, tp: Any, field: dataclasses.Field[Any], key: str) -> list[str]:
    spec = spec_of(field)
    if tp is bool:
        return [] if isinstance(value, bool) else [f"{key}: expected true or false, got {value!r}"]
    if tp is str:
        if not isinstance(value, str):
            return [f"{key}: expected a string, got {value!r}"]
        if spec is not None and spec.choices is not None and value not in spec.choices:
            return [f"{key}: {value!r} is not one of {', '.join(spec.choices)}"]
        return []
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            return [f"{key}: expected an integer, got {value!r}"]
    elif tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            return [f"{key}: expected a number, got {value!r}"]
        try:
            finite = math.isfinite(value)
        except OverflowError:  # an integer beyond the float range
            finite = False
        if not finite:
            return [f"{key}: {value!r} is not a finite number"]
    else:
        return [f"{key}: unsupported declared type {tp!r}"]
    if spec is not None:
        lo, hi = spec.lo, spec.hi
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            return [
                f"{key}: {value!r} is out of range, allowed {_describe_range(lo, hi, spec.unit)}"
            ]
    return []


def build(cls: type[T], data: Any, prefix: str, problems: list[str]) -> T | None:
    """Build dataclass ``cls`` from a mapping, appending every problem found to ``problems``.

    Missing keys take the declared default. Returns None when anything in this section failed.
    """
    if data is None:
        data = {}
    if not isinstance(data, Mapping):
        problems.append(f"{prefix or '<top>'}: expected a mapping, got {type(data).__name__}")
        return None
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    before = len(problems)
    for key in data:
        if key not in fields:
            allowed = ", ".join(sorted(fields))
            problems.append(f"{_join(prefix, str(key))}: unknown key (allowed: {allowed})")
    kwargs: dict[str, Any] = {}
    for name, field in fields.items():
        if name not in data:
            continue
        key = _join(prefix, name)
        value = data[name]
        tp = hints[name]
        if _is_dataclass_type(tp):
            kwargs[name] = build(tp, value, key, problems)
        elif typing.get_origin(tp) is tuple:
            kwargs[name] = _build_tuple(tp, value, key, problems)
        else:
            found = check_scalar(value, tp, field, key)
            problems.extend(found)
            if not found:
                kwargs[name] = float(value) if tp is float else value
    if len(problems) > before:
        return None
    return cls(**kwargs)


def _build_tuple(tp: Any, value: Any, key: str, problems: list[str]) -> tuple[Any, ...] | None:
    args = typing.get_args(tp)
    item_tp = args[0]
    if not isinstance(value, list | tuple) or not value:
        problems.append(f"{key}: expected a non-empty list")
        return None
    if not _is_dataclass_type(item_tp):
        problems.append(f"{key}: unsupported list item type {item_tp!r}")
        return None
    items = [build(item_tp, v, f"{key}.{i}", problems) for i, v in enumerate(value)]
    return tuple(items)


def _join(prefix: str, name: str) -> str:
    return f"{prefix}.{name}" if prefix else name


def parse_override(text: str) -> tuple[list[str], Any]:
    """Split ``dotted.key=value``; the value is read as YAML (``2.5``, ``true``, ``blf``)."""
    if "=" not in text:
        raise ConfigError([f"--set {text!r}: expected dotted.key=value"])
    key, _, raw = text.partition("=")
    parts = key.strip().split(".")
    if not all(parts):
        raise ConfigError([f"--set {text!r}: empty key segment"])
    try:
        value = yaml.safe_load(raw) if raw.strip() else ""
    except yaml.YAMLError as exc:
        raise ConfigError([f"--set {key}: value is not valid YAML ({exc})"]) from None
    return parts, value


def apply_overrides(doc: dict[str, Any], overrides: Iterable[str]) -> dict[str, Any]:
    """Merge ``--set`` overrides into a raw config document (a deep copy is returned)."""
    out: dict[str, Any] = _deep_copy(doc)
    for text in overrides:
        parts, value = parse_override(text)
        node: Any = out
        for i, part in enumerate(parts[:-1]):
            where = ".".join(parts[: i + 1])
            if isinstance(node, list):
                node = node[_list_index(node, part, where)]
                continue
            child = node.get(part)
            if child is None:
                child = {}
                node[part] = child
            elif not isinstance(child, dict | list):
                raise ConfigError([f"--set {where}: is a value, not a section"])
            node = child
        last = parts[-1]
        if isinstance(node, list):
            node[_list_index(node, last, ".".join(parts))] = value
        else:
            node[last] = value
    return out


def _list_index(node: list[Any], part: str, where: str) -> int:
    if not part.isdigit() or int(part) >= len(node):
        raise ConfigError([f"--set {where}: index out of range (list has {len(node)} items)"])
    return int(part)


def _deep_copy(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _deep_copy(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_deep_copy(v) for v in value]
    return value


def read_yaml(path: Path) -> dict[str, Any]:
    """Read a YAML mapping; any read or syntax error becomes a ConfigError naming the file."""
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError([f"{path}: cannot read ({exc.strerror})"]) from None
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError([f"{path}: not valid YAML ({exc})"]) from None
    except (ValueError, RecursionError) as exc:
        # PyYAML raises these for an impossible date (2001-13-14) or absurd nesting.
        raise ConfigError([f"{path}: not a usable YAML document ({type(exc).__name__})"]) from None
    if doc is None:
        return {}
    if not isinstance(doc, dict) or not all(isinstance(k, str) for k in doc):
        raise ConfigError([f"{path}: the top level must be a mapping of section names"])
    return doc


def describe(cls: type[Any], prefix: str = "") -> list[tuple[str, str, str, str]]:
    """(key, default, range, meaning) rows for the configuration reference."""
    rows: list[tuple[str, str, str, str]] = []
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        key = _join(prefix, f.name)
        tp = hints[f.name]
        if _is_dataclass_type(tp):
            rows.extend(describe(tp, key))
            continue
        if typing.get_origin(tp) is tuple:
            rows.extend(describe(typing.get_args(tp)[0], f"{key}.N"))
            continue
        spec = spec_of(f)
        default = f.default if f.default is not dataclasses.MISSING else ""
        if spec is None:
            rows.append((key, repr(default), "", ""))
            continue
        if spec.choices:
            allowed = " | ".join(spec.choices)
        elif tp in (int, float):
            allowed = _describe_range(spec.lo, spec.hi, spec.unit)
        else:
            allowed = tp.__name__ if isinstance(tp, type) else str(tp)
        rows.append((key, repr(default), allowed, spec.doc))
    return rows


__all__ = [
    "ConfigError",
    "apply_overrides",
    "build",
    "describe",
    "parse_override",
    "read_yaml",
]
