"""The codec's reference paths: generic loops over a layout, and cantools for what they cannot take.

These are the paths the compiled decoder and encoder (``drivers.can.compiled``) are tested
against, and what the codec falls back to: ``generic_values`` decodes a fast-path layout step
by step, ``cantools_values`` unpacks a layout off the fast path (big-endian signals, sub-byte
signals crossing a byte) with cantools and applies the same range rule, and ``encode_generic``
builds a frame with every refusal spelled out (a missing or unexpected signal, a counter outside
0..15, a non-finite value or one outside its signal's [min|max] by cantools' own rule: a slack
of scale * 1e-6, then rounded to the nearest step). Pure: no clock, no I/O.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Iterable, Mapping
from typing import Any

from cantools.database.can import Message

from drivers.can.e2e import (
    CRC8_J1850_TABLE,
    CRC8_J1850_XOR_OUT,
    PAYLOAD_CRC_BYTES,
    validate_counter,
)
from drivers.can.layout import (
    COUNTER_SIGNAL,
    CRC_SIGNAL,
    RANGE_TOLERANCE,
    Extract,
    MessageLayout,
    SignalSpec,
)


def generic_values(
    unpacker: struct.Struct, extract: Iterable[Extract], data: bytes | bytearray
) -> dict[str, float] | str:
    """The fast path's decode as a loop over its steps: the payload values, or why one of them
    is out of range."""
    raw = unpacker.unpack(data)
    values: dict[str, float] = {}
    for signal_name, index, shift, mask, sign_bit, lo, hi, scale, offset, identity in extract:
        r = raw[index]
        if mask:
            r = (r >> shift) & mask
            if r & sign_bit:
                r -= sign_bit << 1
        if r < lo or r > hi:
            return f"{signal_name} raw {r} outside [{lo}, {hi}]"
        values[signal_name] = r if identity else r * scale + offset
    return values


def step_value(step: Extract, field_value: int) -> float | None:
    """One generic decode step on one struct field value: the physical value, None if the
    raw value is out of range."""
    _, _, shift, mask, sign_bit, lo, hi, scale, offset, identity = step
    r = field_value
    if mask:
        r = (r >> shift) & mask
        if r & sign_bit:
            r -= sign_bit << 1
    if r < lo or r > hi:
        return None
    return r if identity else r * scale + offset


def cantools_values(
    layout: MessageLayout, message: Message, data: bytes | bytearray
) -> dict[str, float] | str:
    """``generic_values`` for a layout off the fast path: cantools unpacks, the range rule is
    the codec's."""
    raw = message.decode(bytes(data), decode_choices=False, scaling=False)
    if not isinstance(raw, dict):
        raise TypeError("container messages are not supported")
    values: dict[str, float] = {}
    for name in layout.payload:
        spec = layout.signal(name)
        r = raw[name]
        if not isinstance(r, int):
            raise TypeError(f"{layout.name}.{name}: cantools returned {r!r}")
        if r < spec.raw_min or r > spec.raw_max:
            return f"{name} raw {r} outside [{spec.raw_min}, {spec.raw_max}]"
        values[name] = spec.to_physical(r)
    return values


def checked_raw(message: str, spec: SignalSpec, value: Any) -> int:
    """The raw value of ``value`` for ``spec``; ValueError if it is not a finite number within
    [min|max] (cantools' slack of scale * 1e-6) or rounds outside the raw range."""
    try:
        finite = math.isfinite(value)
    except TypeError:
        raise ValueError(f"{message}.{spec.name}: not a number: {value!r}") from None
    if not finite:
        raise ValueError(f"{message}.{spec.name}: non-finite value {value!r}")
    slack = abs(spec.scale) * RANGE_TOLERANCE
    if value < spec.minimum - slack or value > spec.maximum + slack:
        raise ValueError(
            f"{message}.{spec.name}: {value!r} outside [{spec.minimum}, {spec.maximum}]"
        )
    # int(): round() of a NumPy scalar stays a NumPy scalar, which struct refuses.
    raw = int(spec.to_raw(value))
    if not spec.raw_min <= raw <= spec.raw_max:
        raise ValueError(f"{message}.{spec.name}: {value!r} rounds outside its range")
    return raw


def encode_generic(
    layout: MessageLayout, message: Message, values: Mapping[str, float], counter: int
) -> bytes:
    """The 8 bytes of a ``layout`` frame by the generic path; ValueError for every refusal."""
    name = layout.name
    validate_counter(name, counter)
    if len(values) != len(layout.payload) or not all(k in values for k in layout.payload):
        missing = sorted(set(layout.payload) - set(values))
        extra = sorted(set(values) - set(layout.payload))
        raise ValueError(f"{name}: missing signals {missing}, unexpected signals {extra}")
    raws = {COUNTER_SIGNAL: counter, CRC_SIGNAL: 0}
    for spec in layout.signals:
        if spec.name not in raws:
            raws[spec.name] = checked_raw(name, spec, values[spec.name])
    if layout.unpacker is not None:
        fields = [0] * layout.n_fields
        for signal_name, index, shift, mask in layout.pack_plan:
            raw = raws[signal_name]
            if mask:
                fields[index] |= (raw & mask) << shift
            else:
                fields[index] = raw
        body = bytearray(layout.unpacker.pack(*fields))
    else:
        body = bytearray(message.encode(dict(raws), scaling=False, strict=True))
    register = layout.crc_register
    for byte in body[:PAYLOAD_CRC_BYTES]:
        register = CRC8_J1850_TABLE[register ^ byte]
    body[PAYLOAD_CRC_BYTES] = register ^ CRC8_J1850_XOR_OUT
    return bytes(body)


__all__ = ["cantools_values", "checked_raw", "encode_generic", "generic_values", "step_value"]
