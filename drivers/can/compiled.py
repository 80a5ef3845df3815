"""The codec's fast paths: a straight-line decoder and encoder generated for each layout.

At start-up each fast-path layout (``drivers.can.layout``) gets one decode and one encode
function, generated from its steps as ``dataclasses`` and ``collections.namedtuple`` generate
theirs: a loop over the signals costs a tuple unpacking and a test per signal per frame, which
was most of a decode. They compute exactly what the reference paths compute
(``drivers.can.reference``), with the same expressions; tests/drivers/test_codec.py compares
both with cantools and with each other. The encoder takes only what it can check on its own:
anything else (a missing or unexpected signal, a non-number, NaN, a value out of range, a
counter that is not an int in 0..15) makes it return None, and the codec then raises the
generic path's error. The generated functions are pure and shared by every codec of one DBC.
"""

from __future__ import annotations

import dataclasses
import math
import struct
from collections.abc import Iterable
from typing import Any

from drivers.can.e2e import (
    COUNTER_MASK,
    CRC8_J1850_TABLE,
    CRC8_J1850_XOR_OUT,
    CRC_START_BIT,
    PAYLOAD_CRC_BYTES,
)
from drivers.can.layout import (
    COUNTER_SIGNAL,
    CRC_SIGNAL,
    E2E_SIGNALS,
    RANGE_TOLERANCE,
    DbcError,
    Decoder,
    Encoder,
    Extract,
    MessageLayout,
    Pack,
    SignalSpec,
)
from drivers.can.reference import generic_values, step_value


def _literal(value: object) -> str:
    """A constant as source text, exactly (repr of an int or float reads back bit-identical)."""
    if type(value) is int or type(value) is float:
        text = repr(value)
        if math.isfinite(float(value)):
            return text
    raise DbcError(f"not a finite int or float constant: {value!r}")


def _compile(source: str, namespace: dict[str, Any], name: str) -> Any:
    code = compile(source, f"<drivers.can.compiled {name}>", "exec")
    exec(code, namespace)  # the source is generated here, from the validated layout
    return namespace[name]


def compile_decoder(
    message: str, unpacker: struct.Struct, extract: Iterable[Extract], n_fields: int
) -> Decoder:
    """``generic_values`` for one layout, as straight-line code.

    A signal within a one-byte field is looked up in a 256-entry table indexed by that byte
    (its physical value, None where the raw value is out of range), built here by the generic
    steps themselves; a wider field is range-tested (only at the ends the field can pass) and
    scaled with the generic expression. One test for the whole frame decides; which signal
    failed, and the message, come from the generic loop.
    """
    steps = tuple(extract)
    codes = unpacker.format.lstrip("<").replace("x", "")
    # One-byte fields unpacked unsigned, as table indices.
    unsigned = struct.Struct(
        "<" + "".join("B" if c in "bB" else c for c in unpacker.format.lstrip("<"))
    )
    fields = ", ".join(f"f{i}" for i in range(n_fields))
    lines = ["def decode(data):", f"    ({fields},) = unpack(data)"]
    namespace: dict[str, Any] = {"unpack": unsigned.unpack}
    entries = []
    checks = []
    for k, step in enumerate(steps):
        name, index, _, mask, _, lo, hi, scale, offset, identity = step
        if codes[index] in "bB":
            table = []
            for byte in range(256):
                field_value = byte - 256 if codes[index] == "b" and byte > 127 else byte
                table.append(step_value(step, field_value))
            namespace[f"T{k}"] = tuple(table)
            lines.append(f"    v{k} = T{k}[f{index}]")
            checks.append(f"v{k} is not None")
            entries.append(f"{name!r}: v{k}")
            continue
        if mask:  # pragma: no cover - _compile_struct puts sub-byte signals in byte fields
            raise DbcError(f"{message}.{name}: a masked signal outside a byte field")
        raw = f"f{index}"
        bits = 8 * struct.calcsize("<" + codes[index])
        signed = codes[index].islower()
        span = (-(1 << (bits - 1)), (1 << (bits - 1)) - 1) if signed else (0, (1 << bits) - 1)
        if lo > span[0] and hi < span[1]:
            checks.append(f"{lo} <= {raw} <= {hi}")
        elif lo > span[0]:
            checks.append(f"{raw} >= {lo}")
        elif hi < span[1]:
            checks.append(f"{raw} <= {hi}")
        if identity:
            value = raw
        elif offset == 0:
            # r * scale + 0 is r * scale exactly: with scale > 0 the product is never -0.0.
            value = f"{raw} * {_literal(scale)}"
        else:
            value = f"{raw} * {_literal(scale)} + {_literal(offset)}"
        entries.append(f"{name!r}: {value}")
    if checks:
        lines.append("    if not (" + " and ".join(checks) + "):")
        lines.append("        return outside(data)")
    lines.append("    return {" + ", ".join(entries) + "}")

    def outside(data: bytes | bytearray) -> str:
        found = generic_values(unpacker, steps, data)
        if type(found) is not str:  # pragma: no cover - the two tests are the same ranges
            raise AssertionError(f"{message}: compiled and generic range tests disagree")
        return found

    namespace["outside"] = outside
    decoder: Decoder = _compile("\n".join(lines) + "\n", namespace, "decode")
    decoder.__qualname__ = decoder.__name__ = f"decode_{message}"
    return decoder


def compile_encoder(
    message: str,
    specs: tuple[SignalSpec, ...],
    unpacker: struct.Struct,
    pack_plan: Iterable[Pack],
    n_fields: int,
    crc_register: int,
) -> Encoder:
    """``encode_generic``'s fast path for one layout, as straight-line code.

    Range and finiteness in one test: ``lo <= v <= hi`` is False for NaN and both infinities,
    with lo and hi the generic path's bounds (minimum - slack, maximum + slack) to the bit.
    """
    by_name = {spec.name: spec for spec in specs}
    payload = [s for s in specs if s.name not in E2E_SIGNALS]
    lines = [
        "def encode(values, counter):",
        f"    if len(values) != {len(payload)} or type(counter) is not int:",
        "        return None",
        f"    if counter < 0 or counter > {COUNTER_MASK}:",
        "        return None",
        "    try:",
    ]
    namespace: dict[str, Any] = {"pack": unpacker.pack, "T": CRC8_J1850_TABLE}
    raws: dict[str, str] = {COUNTER_SIGNAL: "counter"}
    checks = []
    for k, spec in enumerate(payload):
        lines.append(f"        v{k} = values[{spec.name!r}]")
        slack = abs(spec.scale) * RANGE_TOLERANCE
        lo, hi = _literal(spec.minimum - slack), _literal(spec.maximum + slack)
        checks.append(f"{lo} <= v{k} <= {hi}")
    if checks:
        lines.append("        if not (" + " and ".join(checks) + "):")
        lines.append("            return None")
    for k, spec in enumerate(payload):
        if spec.identity:
            expr = f"round(v{k})"
        elif spec.integer_conversion:
            namespace[f"to_raw{k}"] = spec.to_raw
            expr = f"to_raw{k}(v{k})"
        else:
            expr = f"round((v{k} - {_literal(spec.offset)}) / {_literal(spec.scale)})"
        # int(): round() of a NumPy scalar stays a NumPy scalar, which struct refuses.
        lines.append(f"        w{k} = int({expr})")
        lines.append(f"        if w{k} < {spec.raw_min} or w{k} > {spec.raw_max}:")
        lines.append("            return None")
        raws[spec.name] = f"w{k}"
    # Whatever a value cannot take part in (a string compared, an object without round) is
    # the generic path's to refuse, with its message.
    lines.append("    except (KeyError, TypeError, ValueError, ArithmeticError):")
    lines.append("        return None")
    parts: list[list[str]] = [[] for _ in range(n_fields)]
    crc_index = -1
    for name, index, shift, mask in pack_plan:
        if name == CRC_SIGNAL:
            crc_index = index
            continue
        if mask:
            parts[index].append(f"(({raws[name]} & {mask}) << {shift})")
        else:
            parts[index].append(raws[name])
    if crc_index < 0 or parts[crc_index] or by_name[CRC_SIGNAL].start != CRC_START_BIT:
        raise DbcError(f"{message}: the Crc must be a byte field of its own")
    body = ["crc" if i == crc_index else " | ".join(p) if p else "0" for i, p in enumerate(parts)]
    zero = ["0" if i == crc_index else b for i, b in enumerate(body)]
    lines.append(f"    data = pack({', '.join(zero)})")
    lines.append(f"    crc = {crc_register}")
    for i in range(PAYLOAD_CRC_BYTES):
        lines.append(f"    crc = T[crc ^ data[{i}]]")
    lines.append(f"    crc ^= {CRC8_J1850_XOR_OUT}")
    lines.append(f"    return pack({', '.join(body)})")
    encoder: Encoder = _compile("\n".join(lines) + "\n", namespace, "encode")
    encoder.__qualname__ = encoder.__name__ = f"encode_{message}"
    return encoder


# Generated functions by everything they are generated from (its repr, which tells 2 from
# 2.0): compiling them took 9 ms per Codec, and tests and tools build many codecs of one DBC.
# The functions are pure and share nothing mutable, so one copy serves every codec.
_COMPILED: dict[str, tuple[Decoder, Encoder]] = {}


def _compiled_paths(
    message: str,
    specs: tuple[SignalSpec, ...],
    unpacker: struct.Struct,
    extract: tuple[Extract, ...],
    pack_plan: tuple[Pack, ...],
    n_fields: int,
    crc_register: int,
) -> tuple[Decoder, Encoder]:
    key = repr((message, specs, unpacker.format, extract, pack_plan, n_fields, crc_register))
    found = _COMPILED.get(key)
    if found is None:
        found = (
            compile_decoder(message, unpacker, extract, n_fields),
            compile_encoder(message, specs, unpacker, pack_plan, n_fields, crc_register),
        )
        _COMPILED[key] = found
    return found


def with_compiled(layout: MessageLayout) -> MessageLayout:
    """``layout`` with its compiled decoder and encoder; unchanged off the fast path.

    DbcError if the layout's Crc is not a byte field of its own (the encoder needs it so).
    """
    unpacker = layout.unpacker
    if unpacker is None:
        return layout
    decoder, encoder = _compiled_paths(
        layout.name,
        layout.signals,
        unpacker,
        layout.extract,
        layout.pack_plan,
        layout.n_fields,
        layout.crc_register,
    )
    return dataclasses.replace(layout, decoder=decoder, encoder=encoder)


__all__ = ["compile_decoder", "compile_encoder", "with_compiled"]
