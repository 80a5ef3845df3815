"""Encode and decode every frame of config/whill.dbc, with the E2E checks of ``drivers.can.e2e``.

Two decode paths give the same values:

- the fast path: at start-up each message's layout is compiled from the DBC (every signal's
  start bit, length, signedness, scale and offset) into one ``struct.Struct`` plus a table of
  (field, shift, mask) extractions; byte-aligned 8/16/32/64-bit signals come straight out of
  ``struct.unpack``, sub-byte signals are masked out of their byte. No layout is written by
  hand, so editing the DBC is all it takes to change a frame. From that table each message
  then gets a generated straight-line decoder and encoder (``_compile_decoder``,
  ``_compile_encoder``: no loop over the signals, one-byte fields through 256-entry tables),
  which compute exactly what the generic loops compute (``Codec.values_generic``,
  ``Codec.encode_generic``; tested against them and against cantools). Messages whose layout
  does not fit that scheme (big-endian signals, sub-byte signals crossing a byte) fall back to
  cantools for the unpacking and keep every other check.
- ``Codec.decode_cantools``: cantools' own generic decoder, the reference the tests compare
  the fast path against (and what ``benchmark`` measures it against).

Receiving (``Receiver.receive``) checks, in this order, each failure with its own counted
``RejectReason``: error/remote/extended frame, unknown identifier, identifier not accepted by
this receiver, DLC, CRC, alive counter (repeated, wrong sequence and the ``sync_steps`` good
frames that re-confirm the sequence after one; lost frames counted), signal ranges (the
DBC's [min|max]) and redundant channels (a signal ``XInv`` must be ``-X`` within one
count). The counter is checked before the content: a frame with a good CRC really was the next
one its sender sent, so it moves the reference even if its content is then rejected.

Sending (``Codec.encode``, ``Transmitter.next_frame``) refuses (ValueError) missing or unknown
signals and non-finite or out-of-range values, with exactly cantools' range rule, so a sender
can never put a frame on the bus that a receiver would reject for its content. The compiled
encoder declines whatever it cannot check itself, and the generic path then raises.
``Transmitter.set_counter`` lets a sender continue another's counter sequence (log replay).

Timestamps are integer microseconds (``t_us``) taken when the frame was read; this module
never reads a clock (except ``benchmark``, which is not used by the daemon).
"""

from __future__ import annotations

import functools
import math
import struct
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cantools.database.can import Database, Message, Signal
from cantools.database.conversion import (
    BaseConversion,
    IdentityConversion,
    LinearIntegerConversion,
)

from daemon.core.frames import Decoded, Rejected, RejectReason
from drivers.can.dbc import DBC_PATH, load_database
from drivers.can.e2e import (
    COUNTER_MODULO,
    CRC8_J1850_TABLE,
    CRC8_J1850_XOR_OUT,
    DEFAULT_MAX_GAP,
    DEFAULT_SYNC_STEPS,
    PAYLOAD_CRC_BYTES,
    CounterChecker,
    CounterStatus,
    id_register,
    validate_max_gap,
    validate_sync_steps,
)

COUNTER_SIGNAL = "Counter"
CRC_SIGNAL = "Crc"
INVERTED_SUFFIX = "Inv"
"""``XInv`` in the same message as ``X`` is X's redundant, negated second channel."""
INVERTED_TOLERANCE_RAW = 1
RECORDING_ONLY_ATTRIBUTE = "RecordingOnly"
FRAME_LENGTH = 8
_RANGE_TOLERANCE = 1e-6
"""cantools' own slack on [min|max] at encode, as a fraction of the signal's scale."""


class DbcError(ValueError):
    """The DBC breaks an assumption the codec relies on (found at start-up, never later)."""


@dataclass(frozen=True, slots=True)
class SignalSpec:
    """One signal as the codec uses it, derived from the DBC at start-up."""

    name: str
    start: int
    length: int
    signed: bool
    little_endian: bool
    scale: int | float
    offset: int | float
    minimum: int | float
    maximum: int | float
    raw_min: int
    raw_max: int
    unit: str
    identity: bool
    """Scale 1 and offset 0: cantools returns the raw int unchanged, and so does the codec."""
    integer_conversion: bool
    """Integer scale and offset (cantools' LinearIntegerConversion): raw rounded by divmod."""

    def to_raw(self, value: float) -> int:
        """cantools' own physical-to-raw rounding, so both encoders give the same bytes."""
        if self.identity:
            return round(value)
        if self.integer_conversion:
            shifted = value - self.offset
            quotient, remainder = divmod(shifted, self.scale)
            return round(quotient if remainder == 0 else shifted / self.scale)
        return round((value - self.offset) / self.scale)

    def to_physical(self, raw: int) -> float:
        return raw if self.identity else raw * self.scale + self.offset


# One decode step of the fast path: (name, struct field index, shift, mask, sign bit,
# raw_min, raw_max, scale, offset, identity). A zero mask means the struct field is the signal.
_Extract = tuple[str, int, int, int, int, int, int, Any, Any, bool]
# One encode step: (name, struct field index, shift, mask).
_Pack = tuple[str, int, int, int]
# A compiled decode: the payload values of 8 bytes, or why one is out of range.
_Decoder = Callable[[bytes | bytearray], dict[str, float] | str]
# A compiled encode: the frame, or None for anything it does not take (the generic path then
# raises the exact error).
_Encoder = Callable[[Mapping[str, float], int], bytes | None]


@dataclass(frozen=True, slots=True)
class MessageLayout:
    """A message as the codec uses it: its signals and its compiled fast-path layout."""

    name: str
    arbitration_id: int
    length: int
    senders: tuple[str, ...]
    cycle_time_ms: int | None
    recording_only: bool
    signals: tuple[SignalSpec, ...]
    """Every signal, Counter and Crc included, in DBC order."""
    payload: tuple[str, ...]
    """Signal names without Counter and Crc: what ``encode`` takes and ``Decoded`` holds."""
    inverted_pairs: tuple[tuple[SignalSpec, SignalSpec], ...]
    """(X, XInv) pairs: XInv must carry -X within one count."""
    pair_checks: tuple[tuple[str, str, float, float], ...] = field(repr=False, compare=False)
    """(X, XInv, 2 * offset, limit): |X + XInv - 2 offset| must not exceed limit."""
    crc_register: int
    """CRC register after the identifier's two bytes (constant per identifier)."""
    counter_byte: int
    counter_shift: int
    struct_format: str | None
    """The fast path's struct format; None when this message is unpacked by cantools."""
    unpacker: struct.Struct | None = field(repr=False, compare=False)
    extract: tuple[_Extract, ...] = field(repr=False, compare=False)
    """Fast-path decode steps of the payload signals."""
    pack_plan: tuple[_Pack, ...] = field(repr=False, compare=False)
    """Fast-path encode steps of every signal."""
    n_fields: int = field(repr=False, compare=False)
    decoder: _Decoder | None = field(default=None, repr=False, compare=False)
    """The compiled decode of ``extract`` (see ``_compile_decoder``); None off the fast path."""
    encoder: _Encoder | None = field(default=None, repr=False, compare=False)
    """The compiled encode of ``pack_plan`` (see ``_compile_encoder``); None off the fast path."""

    @property
    def fast(self) -> bool:
        return self.unpacker is not None

    def signal(self, name: str) -> SignalSpec:
        for spec in self.signals:
            if spec.name == name:
                return spec
        raise KeyError(name)


def _spec_from_signal(message: Message, sig: Signal) -> SignalSpec:
    where = f"{message.name}.{sig.name}"
    if sig.is_float:
        raise DbcError(f"{where}: float signals are not supported")
    if sig.is_multiplexer or sig.multiplexer_ids is not None:
        raise DbcError(f"{where}: multiplexed signals are not supported")
    if sig.minimum is None or sig.maximum is None:
        raise DbcError(f"{where}: needs an explicit [min|max] range (the codec enforces it)")
    # The conversion cantools itself applies (without the value table), so that identity
    # signals stay int and integer-scaled ones round the way cantools rounds them.
    conversion = BaseConversion.factory(
        scale=sig.conversion.scale, offset=sig.conversion.offset, choices=None, is_float=False
    )
    scale, offset = conversion.scale, conversion.offset
    if not scale > 0:
        raise DbcError(f"{where}: scale must be positive, got {scale}")
    raw_bounds = []
    for label, limit in (("min", sig.minimum), ("max", sig.maximum)):
        exact = (limit - offset) / scale
        raw = round(exact)
        if abs(exact - raw) > _RANGE_TOLERANCE * max(1.0, abs(exact)):
            raise DbcError(f"{where}: {label} {limit} is not a whole number of steps of {scale}")
        raw_bounds.append(raw)
    raw_min, raw_max = raw_bounds
    if sig.is_signed:
        lo, hi = -(1 << (sig.length - 1)), (1 << (sig.length - 1)) - 1
    else:
        lo, hi = 0, (1 << sig.length) - 1
    if not lo <= raw_min <= raw_max <= hi:
        raise DbcError(f"{where}: range [{sig.minimum}|{sig.maximum}] does not fit its bits")
    if sig.choices:
        outside = [v for v in sig.choices if not raw_min <= int(v) <= raw_max]
        if outside:
            raise DbcError(f"{where}: value table entries {outside} lie outside its range")
    return SignalSpec(
        name=sig.name,
        start=sig.start,
        length=sig.length,
        signed=sig.is_signed,
        little_endian=sig.byte_order == "little_endian",
        scale=scale,
        offset=offset,
        minimum=sig.minimum,
        maximum=sig.maximum,
        raw_min=raw_min,
        raw_max=raw_max,
        unit=sig.unit or "",
        identity=isinstance(conversion, IdentityConversion),
        integer_conversion=isinstance(conversion, LinearIntegerConversion),
    )


_ALIGNED_CODES = {8: "b", 16: "h", 32: "i", 64: "q"}


def _compile_struct(
    specs: tuple[SignalSpec, ...], length: int
) -> tuple[str, list[_Extract], list[_Pack]] | None:
    """Struct format and decode/encode steps for ``specs``, or None if they do not fit it.

    A byte-aligned little-endian signal of 8/16/32/64 bits gets its own struct field; any
    other little-endian signal must lie within one byte and is masked out of that byte's
    unsigned field. Bytes no signal touches are skipped ('x') and encode as zero.
    """
    aligned: dict[int, SignalSpec] = {}
    in_byte: dict[int, list[SignalSpec]] = {}
    for spec in specs:
        if not spec.little_endian:
            return None
        first, last = spec.start // 8, (spec.start + spec.length - 1) // 8
        if spec.start % 8 == 0 and spec.length in _ALIGNED_CODES:
            aligned[first] = spec
        elif first == last:
            in_byte.setdefault(first, []).append(spec)
        else:
            return None
    fmt = "<"
    extract: list[_Extract] = []
    pack: list[_Pack] = []
    index = 0
    byte = 0
    while byte < length:
        if byte in aligned:
            spec = aligned[byte]
            code = _ALIGNED_CODES[spec.length]
            fmt += code if spec.signed else code.upper()
            extract.append(_extraction(spec, index, 0, 0))
            pack.append((spec.name, index, 0, 0))
            index += 1
            byte += spec.length // 8
        elif byte in in_byte:
            fmt += "B"
            for spec in in_byte[byte]:
                mask = (1 << spec.length) - 1
                extract.append(_extraction(spec, index, spec.start % 8, mask))
                pack.append((spec.name, index, spec.start % 8, mask))
            index += 1
            byte += 1
        else:
            fmt += "x"
            byte += 1
    return fmt, extract, pack


def _extraction(spec: SignalSpec, index: int, shift: int, mask: int) -> _Extract:
    sign_bit = 1 << (spec.length - 1) if (mask and spec.signed) else 0
    return (
        spec.name,
        index,
        shift,
        mask,
        sign_bit,
        spec.raw_min,
        spec.raw_max,
        spec.scale,
        spec.offset,
        spec.identity,
    )


# ---- compiled fast paths -------------------------------------------------------------------
#
# Each fast-path message gets one straight-line decode and one encode function, generated at
# start-up from its layout (as ``dataclasses`` and ``collections.namedtuple`` generate theirs):
# the generic loops below them cost a tuple unpacking and a test per signal per frame, which
# was most of a decode. They compute exactly what the generic code computes, with the same
# expressions (tests/drivers/test_codec.py compares both with cantools and with each other), and the
# encoder takes only what it can check on its own: anything else (a missing or unexpected
# signal, a non-number, NaN, a value out of range, a counter that is not an int in 0..15)
# makes it return None, and ``Codec.encode`` then raises the generic path's error.


def _literal(value: object) -> str:
    """A constant as source text, exactly (repr of an int or float reads back bit-identical)."""
    if type(value) is int or type(value) is float:
        text = repr(value)
        if math.isfinite(float(value)):
            return text
    raise DbcError(f"not a finite int or float constant: {value!r}")


def _compile(source: str, namespace: dict[str, Any], name: str) -> Any:
    code = compile(source, f"<drivers.can.codec {name}>", "exec")
    exec(code, namespace)  # the source is generated here, from the validated layout
    return namespace[name]


def _compile_decoder(
    message: str, unpacker: struct.Struct, extract: Iterable[_Extract], n_fields: int
) -> _Decoder:
    """``_generic_values`` for one layout, as straight-line code.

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
                table.append(_step_value(step, field_value))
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
        found = _generic_values(unpacker, steps, data)
        if type(found) is not str:  # pragma: no cover - the two tests are the same ranges
            raise AssertionError(f"{message}: compiled and generic range tests disagree")
        return found

    namespace["outside"] = outside
    decoder: _Decoder = _compile("\n".join(lines) + "\n", namespace, "decode")
    decoder.__qualname__ = decoder.__name__ = f"decode_{message}"
    return decoder


def _step_value(step: _Extract, field_value: int) -> float | None:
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


def _compile_encoder(
    message: str,
    specs: tuple[SignalSpec, ...],
    unpacker: struct.Struct,
    pack_plan: Iterable[_Pack],
    n_fields: int,
    crc_register: int,
) -> _Encoder:
    """``Codec.encode``'s fast path for one layout, as straight-line code.

    Range and finiteness in one test: ``lo <= v <= hi`` is False for NaN and both infinities,
    with lo and hi the generic path's bounds (minimum - slack, maximum + slack) to the bit.
    """
    by_name = {spec.name: spec for spec in specs}
    payload = [s for s in specs if s.name not in (COUNTER_SIGNAL, CRC_SIGNAL)]
    lines = [
        "def encode(values, counter):",
        f"    if len(values) != {len(payload)} or type(counter) is not int:",
        "        return None",
        "    if counter < 0 or counter > 15:",
        "        return None",
        "    try:",
    ]
    namespace: dict[str, Any] = {"pack": unpacker.pack, "T": CRC8_J1850_TABLE}
    raws: dict[str, str] = {COUNTER_SIGNAL: "counter"}
    checks = []
    for k, spec in enumerate(payload):
        lines.append(f"        v{k} = values[{spec.name!r}]")
        slack = abs(spec.scale) * _RANGE_TOLERANCE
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
    if crc_index < 0 or parts[crc_index] or by_name[CRC_SIGNAL].start != 56:
        raise DbcError(f"{message}: the Crc must be a byte field of its own")
    body = ["crc" if i == crc_index else " | ".join(p) if p else "0" for i, p in enumerate(parts)]
    zero = ["0" if i == crc_index else b for i, b in enumerate(body)]
    lines.append(f"    data = pack({', '.join(zero)})")
    lines.append(f"    crc = {crc_register}")
    for i in range(PAYLOAD_CRC_BYTES):
        lines.append(f"    crc = T[crc ^ data[{i}]]")
    lines.append(f"    crc ^= {CRC8_J1850_XOR_OUT}")
    lines.append(f"    return pack({', '.join(body)})")
    encoder: _Encoder = _compile("\n".join(lines) + "\n", namespace, "encode")
    encoder.__qualname__ = encoder.__name__ = f"encode_{message}"
    return encoder


# Generated functions by everything they are generated from (its repr, which tells 2 from
# 2.0): compiling them took 9 ms per Codec, and tests and tools build many codecs of one DBC.
# The functions are pure and share nothing mutable, so one copy serves every codec.
_COMPILED: dict[str, tuple[_Decoder, _Encoder]] = {}


def _compiled_paths(
    message: str,
    specs: tuple[SignalSpec, ...],
    unpacker: struct.Struct,
    extract: tuple[_Extract, ...],
    pack_plan: tuple[_Pack, ...],
    n_fields: int,
    crc_register: int,
) -> tuple[_Decoder, _Encoder]:
    key = repr((message, specs, unpacker.format, extract, pack_plan, n_fields, crc_register))
    found = _COMPILED.get(key)
    if found is None:
        found = (
            _compile_decoder(message, unpacker, extract, n_fields),
            _compile_encoder(message, specs, unpacker, pack_plan, n_fields, crc_register),
        )
        _COMPILED[key] = found
    return found


def _layout_from_message(message: Message) -> MessageLayout:
    name = message.name
    if message.is_extended_frame or not 0 <= message.frame_id <= 0x7FF:
        raise DbcError(f"{name}: only 11-bit identifiers are supported")
    if message.is_fd or message.is_container or message.is_multiplexed():
        raise DbcError(f"{name}: CAN FD, container and multiplexed messages are not supported")
    if message.length != FRAME_LENGTH:
        raise DbcError(f"{name}: DLC must be {FRAME_LENGTH}, got {message.length}")
    specs = tuple(_spec_from_signal(message, s) for s in message.signals)
    by_name = {s.name: s for s in specs}
    crc = by_name.get(CRC_SIGNAL)
    if crc is None or (crc.start, crc.length, crc.signed, crc.little_endian) != (
        56,
        8,
        False,
        True,
    ):
        raise DbcError(f"{name}: needs an unsigned 8-bit little-endian {CRC_SIGNAL} in byte 7")
    counter = by_name.get(COUNTER_SIGNAL)
    if (
        counter is None
        or (counter.length, counter.signed, counter.little_endian) != (4, False, True)
        or counter.start // 8 != (counter.start + 3) // 8
        or counter.start // 8 >= PAYLOAD_CRC_BYTES
        or (counter.raw_min, counter.raw_max) != (0, 15)
        or not counter.identity
    ):
        raise DbcError(f"{name}: needs an unsigned 4-bit {COUNTER_SIGNAL} within bytes 0-6")
    payload = tuple(s.name for s in specs if s.name not in (COUNTER_SIGNAL, CRC_SIGNAL))
    pairs = []
    for spec in specs:
        stem = spec.name[: -len(INVERTED_SUFFIX)]
        if spec.name.endswith(INVERTED_SUFFIX) and stem in by_name:
            primary = by_name[stem]
            same = (primary.length, primary.signed, primary.scale, primary.offset)
            if same != (spec.length, spec.signed, spec.scale, spec.offset):
                raise DbcError(f"{name}.{spec.name}: must be encoded like {primary.name}")
            pairs.append((primary, spec))
    compiled = _compile_struct(specs, message.length)
    unpacker = None if compiled is None else struct.Struct(compiled[0])
    recording_only = False
    if message.dbc is not None:
        attr = message.dbc.attributes.get(RECORDING_ONLY_ATTRIBUTE)
        recording_only = attr is not None and bool(attr.value)
    extract = (
        ()
        if compiled is None
        else tuple(e for e in compiled[1] if e[0] not in (COUNTER_SIGNAL, CRC_SIGNAL))
    )
    pack_plan = () if compiled is None else tuple(compiled[2])
    n_fields = 0 if unpacker is None else len(unpacker.unpack(bytes(message.length)))
    crc_register = id_register(message.frame_id)
    compiled_paths = (
        (None, None)
        if unpacker is None
        else _compiled_paths(name, specs, unpacker, extract, pack_plan, n_fields, crc_register)
    )
    return MessageLayout(
        name=name,
        arbitration_id=message.frame_id,
        length=message.length,
        senders=tuple(message.senders),
        cycle_time_ms=message.cycle_time,
        recording_only=recording_only,
        signals=specs,
        payload=payload,
        inverted_pairs=tuple(pairs),
        # (raw_x + raw_inv) is an integer, so a limit of 1.5 steps admits exactly one count of
        # disagreement while staying clear of float rounding in the physical values.
        pair_checks=tuple(
            (p.name, q.name, 2 * p.offset, (INVERTED_TOLERANCE_RAW + 0.5) * p.scale)
            for p, q in pairs
        ),
        crc_register=crc_register,
        counter_byte=counter.start // 8,
        counter_shift=counter.start % 8,
        struct_format=None if compiled is None else compiled[0],
        unpacker=unpacker,
        extract=extract,
        pack_plan=pack_plan,
        n_fields=n_fields,
        decoder=None if unpacker is None else compiled_paths[0],
        encoder=None if unpacker is None else compiled_paths[1],
    )


def _checked_raw(message: str, spec: SignalSpec, value: Any) -> int:
    try:
        finite = math.isfinite(value)
    except TypeError:
        raise ValueError(f"{message}.{spec.name}: not a number: {value!r}") from None
    if not finite:
        raise ValueError(f"{message}.{spec.name}: non-finite value {value!r}")
    slack = abs(spec.scale) * _RANGE_TOLERANCE
    if value < spec.minimum - slack or value > spec.maximum + slack:
        raise ValueError(
            f"{message}.{spec.name}: {value!r} outside [{spec.minimum}, {spec.maximum}]"
        )
    # int(): round() of a NumPy scalar stays a NumPy scalar, which struct refuses.
    raw = int(spec.to_raw(value))
    if not spec.raw_min <= raw <= spec.raw_max:
        raise ValueError(f"{message}.{spec.name}: {value!r} rounds outside its range")
    return raw


class Codec:
    """Encode and check/decode the DBC's messages.

    Stateless: the alive counters live in ``Transmitter`` and ``Receiver``.
    """

    def __init__(self, database: Database) -> None:
        self.database = database
        self.layouts: dict[str, MessageLayout] = {}
        self.by_id: dict[int, MessageLayout] = {}
        for message in database.messages:
            layout = _layout_from_message(message)
            if layout.arbitration_id in self.by_id:
                raise DbcError(f"{layout.name}: identifier {layout.arbitration_id:#x} used twice")
            self.layouts[layout.name] = layout
            self.by_id[layout.arbitration_id] = layout
        self._messages: dict[str, Message] = {m.name: m for m in database.messages}
        # decode_values by name in one lookup: the compiled decoder, else the cantools path.
        self._decoders: dict[str, _Decoder] = {
            name: layout.decoder or functools.partial(self._values_cantools, layout)
            for name, layout in self.layouts.items()
        }

    @classmethod
    def from_dbc(cls, path: Path | str = DBC_PATH) -> Codec:
        return cls(load_database(path))

    @property
    def bitrate(self) -> int | None:
        """The DBC's ``Baudrate`` attribute in bit/s."""
        buses = self.database.buses
        return buses[0].baudrate if buses else None

    def names(self, *, sender: str | None = None, live_only: bool = True) -> tuple[str, ...]:
        """Message names, optionally only those ``sender`` sends; ``live_only`` leaves out the
        recording-only ones (LogEvent)."""
        return tuple(
            name
            for name, layout in self.layouts.items()
            if (sender is None or sender in layout.senders)
            and not (live_only and layout.recording_only)
        )

    def arbitration_id(self, name: str) -> int:
        return self.layouts[name].arbitration_id

    # ---- encode ---------------------------------------------------------------------------

    def encode(self, name: str, values: Mapping[str, float], counter: int) -> bytes:
        """The 8 bytes of a ``name`` frame carrying ``values``, ``counter`` and its Crc.

        ``values`` holds exactly the message's signals but Counter and Crc. Raises ValueError
        for an unknown message, a missing or unexpected signal, a counter outside 0..15, and a
        non-finite value or one outside its signal's [min|max] (cantools' rule: a slack of
        scale * 1e-6, then rounded to the nearest step).
        """
        layout = self.layouts.get(name)
        if layout is None:
            raise ValueError(f"unknown message {name!r}")
        encoder = layout.encoder
        if encoder is not None:
            data = encoder(values, counter)
            if data is not None:
                return data
        return self.encode_generic(name, values, counter)

    def encode_generic(self, name: str, values: Mapping[str, float], counter: int) -> bytes:
        """``encode`` without the compiled fast path: the reference it is tested against, and
        what raises every refusal."""
        layout = self.layouts.get(name)
        if layout is None:
            raise ValueError(f"unknown message {name!r}")
        if isinstance(counter, bool) or not isinstance(counter, int) or not 0 <= counter <= 15:
            raise ValueError(f"{name}: counter must be an int in 0..15, got {counter!r}")
        if len(values) != len(layout.payload) or not all(k in values for k in layout.payload):
            missing = sorted(set(layout.payload) - set(values))
            extra = sorted(set(values) - set(layout.payload))
            raise ValueError(f"{name}: missing signals {missing}, unexpected signals {extra}")
        raws = {COUNTER_SIGNAL: counter, CRC_SIGNAL: 0}
        for spec in layout.signals:
            if spec.name not in raws:
                raws[spec.name] = _checked_raw(name, spec, values[spec.name])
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
            message = self._messages[name]
            body = bytearray(message.encode(dict(raws), scaling=False, strict=True))
        register = layout.crc_register
        for byte in body[:PAYLOAD_CRC_BYTES]:
            register = CRC8_J1850_TABLE[register ^ byte]
        body[PAYLOAD_CRC_BYTES] = register ^ CRC8_J1850_XOR_OUT
        return bytes(body)

    # ---- decode ---------------------------------------------------------------------------

    def decode(
        self,
        arbitration_id: int,
        data: bytes | bytearray,
        t_us: int,
        *,
        is_extended: bool = False,
        is_remote: bool = False,
        is_error: bool = False,
    ) -> Decoded | Rejected:
        """Check and decode one frame on its own, without a counter sequence.

        For recordings and one-off frames: every message of the DBC is taken (recording-only
        ones included) and every check but the counter's applies.
        """
        found = self._lookup(arbitration_id, data, t_us, is_extended, is_remote, is_error)
        if isinstance(found, Rejected):
            return found
        if not _crc_ok(found, data):
            return Rejected(RejectReason.BAD_CRC, arbitration_id, t_us, "", found.name)
        return self._content(found, data, t_us, 0)

    def decode_cantools(self, arbitration_id: int, data: bytes | bytearray) -> dict[str, float]:
        """cantools' generic decode, value-table entries as numbers, Counter and Crc included.

        The reference path for tests and ``benchmark``: no E2E or range check; raises what
        cantools raises.
        """
        decoded = self.database.decode_message(arbitration_id, bytes(data), decode_choices=False)
        if not isinstance(decoded, dict):
            raise TypeError("container messages are not supported")
        return {k: v for k, v in decoded.items() if isinstance(v, int | float)}

    def decode_values(self, name: str, data: bytes | bytearray) -> dict[str, float] | str:
        """Payload values of an 8-byte ``name`` frame, or why one of them is out of range.

        No CRC or counter check. Integer signals (scale 1, offset 0) come back as int.
        """
        return self._decoders[name](data)

    def _values(self, layout: MessageLayout, data: bytes | bytearray) -> dict[str, float] | str:
        decoder = layout.decoder
        if decoder is not None:
            return decoder(data)
        return self._values_cantools(layout, data)

    def values_generic(self, name: str, data: bytes | bytearray) -> dict[str, float] | str:
        """``decode_values`` by the generic loop over the layout (the reference the compiled
        decoder is tested against); cantools for a layout off the fast path."""
        layout = self.layouts[name]
        unpacker = layout.unpacker
        if unpacker is None:
            return self._values_cantools(layout, data)
        return _generic_values(unpacker, layout.extract, data)

    # ---- shared pieces --------------------------------------------------------------------

    def _lookup(
        self,
        arbitration_id: int,
        data: bytes | bytearray,
        t_us: int,
        is_extended: bool,
        is_remote: bool,
        is_error: bool,
    ) -> MessageLayout | Rejected:
        if is_error:
            return Rejected(RejectReason.ERROR_FRAME, arbitration_id, t_us)
        if is_remote:
            return Rejected(RejectReason.REMOTE_FRAME, arbitration_id, t_us)
        if is_extended:
            return Rejected(RejectReason.EXTENDED_ID, arbitration_id, t_us)
        layout = self.by_id.get(arbitration_id)
        if layout is None:
            return Rejected(RejectReason.UNKNOWN_ID, arbitration_id, t_us)
        if len(data) != layout.length:
            detail = f"DLC {len(data)}, expected {layout.length}"
            return Rejected(RejectReason.WRONG_DLC, arbitration_id, t_us, detail, layout.name)
        return layout

    def _content(
        self, layout: MessageLayout, data: bytes | bytearray, t_us: int, lost: int
    ) -> Decoded | Rejected:
        """Ranges, redundant channels and the ``Decoded`` of a frame whose E2E checks passed."""
        decoder = layout.decoder
        values = decoder(data) if decoder is not None else self._values_cantools(layout, data)
        if isinstance(values, str):
            return Rejected(
                RejectReason.OUT_OF_RANGE, layout.arbitration_id, t_us, values, layout.name
            )
        for primary, inverted, twice_offset, limit in layout.pair_checks:
            if abs(values[primary] + values[inverted] - twice_offset) > limit:
                detail = f"{inverted} {values[inverted]} is not -{primary} {values[primary]}"
                return Rejected(
                    RejectReason.CHANNEL_MISMATCH, layout.arbitration_id, t_us, detail, layout.name
                )
        counter = (data[layout.counter_byte] >> layout.counter_shift) & 0x0F
        return Decoded(layout.name, layout.arbitration_id, t_us, values, counter, lost)

    def _values_cantools(
        self, layout: MessageLayout, data: bytes | bytearray
    ) -> dict[str, float] | str:
        raw = self._messages[layout.name].decode(bytes(data), decode_choices=False, scaling=False)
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


def _generic_values(
    unpacker: struct.Struct, extract: Iterable[_Extract], data: bytes | bytearray
) -> dict[str, float] | str:
    """The fast path's decode as a loop over its steps (the compiled decoder's reference)."""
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


_TABLE = CRC8_J1850_TABLE


def _crc_ok(layout: MessageLayout, data: bytes | bytearray) -> bool:
    register = layout.crc_register
    table = CRC8_J1850_TABLE
    for byte in data[:PAYLOAD_CRC_BYTES]:
        register = table[register ^ byte]
    return (register ^ CRC8_J1850_XOR_OUT) == data[PAYLOAD_CRC_BYTES]


class Transmitter:
    """Builds frames to send, one alive counter per message (+1 modulo 16 per frame)."""

    __slots__ = ("_codec", "_next")

    def __init__(self, codec: Codec) -> None:
        self._codec = codec
        self._next: dict[str, int] = {}
        """The Counter of each message's next frame (0 until its first)."""

    def next_frame(self, name: str, values: Mapping[str, float]) -> tuple[int, bytes]:
        """(arbitration_id, data) of the next ``name`` frame; ValueError as ``Codec.encode``.

        The counter advances only when a frame was built, so a refused value leaves no gap.
        """
        counter = self._next.get(name, 0)
        data = self._codec.encode(name, values, counter)
        self._next[name] = (counter + 1) % COUNTER_MODULO
        return self._codec.layouts[name].arbitration_id, data

    def counter(self, name: str) -> int:
        """The Counter the next ``name`` frame will carry."""
        return self._next.get(name, 0)

    def set_counter(self, name: str, counter: int) -> None:
        """Make the next ``name`` frame carry ``counter`` (e.g. to continue a log's sequence).

        ValueError for an unknown message or a counter that is not an int in 0..15.
        """
        if name not in self._codec.layouts:
            raise ValueError(f"unknown message {name!r}")
        if isinstance(counter, bool) or not isinstance(counter, int) or not 0 <= counter <= 15:
            raise ValueError(f"{name}: counter must be an int in 0..15, got {counter!r}")
        self._next[name] = counter

    def reset(self, name: str | None = None) -> None:
        """Start the counter of one message, or of all, at 0 again."""
        if name is None:
            self._next.clear()
        else:
            self._next.pop(name, None)


@dataclass(slots=True)
class MessageStats:
    """Counts of one message at a receiver."""

    accepted: int = 0
    lost: int = 0
    """Frames inferred missing from counter steps of 2..max_gap."""
    references: int = 0
    """Frames that set a fresh counter reference: at start or reset (accepted) and after a wrong
    sequence (rejected while the sequence is re-confirmed)."""
    rejected: dict[RejectReason, int] = field(
        default_factory=lambda: dict.fromkeys(RejectReason, 0)
    )


@dataclass(slots=True)
class ReceiverStats:
    """Counts of a receiver: per reason, and per message (by name)."""

    frames: int = 0
    accepted: int = 0
    rejected: dict[RejectReason, int] = field(
        default_factory=lambda: dict.fromkeys(RejectReason, 0)
    )
    messages: dict[str, MessageStats] = field(default_factory=dict)

    @property
    def rejected_total(self) -> int:
        return sum(self.rejected.values())

    @property
    def lost_total(self) -> int:
        return sum(m.lost for m in self.messages.values())


class Receiver:
    """Checks and decodes live bus frames; owns the alive-counter references.

    ``accept`` names the messages this receiver takes (default: every message of the DBC
    that is not recording-only); a frame of any other DBC message is NOT_ACCEPTED. The
    daemon passes ``codec.names(sender="Chair")`` so its own frames echoed back, and
    LogEvent, are foreign. ``receive`` never raises and never reads a clock.
    """

    __slots__ = ("_accepted", "_by_id", "_checker", "_codec", "stats")

    def __init__(
        self,
        codec: Codec,
        accept: Iterable[str] | None = None,
        *,
        max_gap: int = DEFAULT_MAX_GAP,
        sync_steps: int = DEFAULT_SYNC_STEPS,
    ) -> None:
        names = codec.names() if accept is None else tuple(accept)
        unknown = [n for n in names if n not in codec.layouts]
        if unknown:
            raise ValueError(f"not messages of the DBC: {unknown}")
        self._codec = codec
        self._by_id = codec.by_id
        self._accepted: frozenset[int] = frozenset(codec.layouts[n].arbitration_id for n in names)
        self._checker = CounterChecker(validate_max_gap(max_gap), validate_sync_steps(sync_steps))
        self.stats = ReceiverStats(messages={n: MessageStats() for n in codec.layouts})

    @property
    def accepted_ids(self) -> frozenset[int]:
        """Identifiers this receiver takes: what kernel receive filters should let through."""
        return self._accepted

    def reset(self, name: str | None = None) -> None:
        """Forget the counter reference of one message (its sender rebooted) or of all."""
        self._checker.reset(name)

    def receive(
        self,
        arbitration_id: int,
        data: bytes | bytearray,
        t_us: int,
        *,
        is_extended: bool = False,
        is_remote: bool = False,
        is_error: bool = False,
    ) -> Decoded | Rejected:
        """Check one frame read at ``t_us``: a ``Decoded`` or a counted ``Rejected``."""
        stats = self.stats
        stats.frames += 1
        layout = None if (is_error or is_remote or is_extended) else self._by_id.get(arbitration_id)
        if layout is None or arbitration_id not in self._accepted or len(data) != layout.length:
            return self._reject(
                self._screen(arbitration_id, data, t_us, is_extended, is_remote, is_error)
            )
        # The CRC loop is inlined: it runs for every frame and a call costs as much as it does.
        register = layout.crc_register
        for byte in data[:PAYLOAD_CRC_BYTES]:
            register = _TABLE[register ^ byte]
        if register ^ CRC8_J1850_XOR_OUT != data[PAYLOAD_CRC_BYTES]:
            return self._reject(
                Rejected(RejectReason.BAD_CRC, arbitration_id, t_us, "", layout.name)
            )
        counter = (data[layout.counter_byte] >> layout.counter_shift) & 0x0F
        check = self._checker.check(layout.name, counter)
        status = check.status
        message_stats = stats.messages[layout.name]
        if status is CounterStatus.OK:
            pass
        elif status is CounterStatus.REPEATED or status is CounterStatus.WRONG_SEQUENCE:
            reason = (
                RejectReason.REPEATED_COUNTER
                if status is CounterStatus.REPEATED
                else RejectReason.WRONG_SEQUENCE
            )
            return self._reject(
                Rejected(reason, arbitration_id, t_us, f"counter {counter}", layout.name)
            )
        elif status is CounterStatus.SYNC:
            if check.new_reference:
                message_stats.references += 1
            # Counted under the wrong sequence that caused it: the RejectReason set (and the
            # simulated chair's FrameFault values that mirror it) stays as it was.
            detail = f"counter {counter} (re-synchronising)"
            return self._reject(
                Rejected(RejectReason.WRONG_SEQUENCE, arbitration_id, t_us, detail, layout.name)
            )
        elif status is CounterStatus.INITIAL:
            message_stats.references += 1
        else:
            message_stats.lost += check.lost
        result = self._codec._content(layout, data, t_us, check.lost)
        if type(result) is Rejected:
            return self._reject(result)
        stats.accepted += 1
        message_stats.accepted += 1
        return result

    def _screen(
        self,
        arbitration_id: int,
        data: bytes | bytearray,
        t_us: int,
        is_extended: bool,
        is_remote: bool,
        is_error: bool,
    ) -> Rejected:
        """The reason a frame failed the receiver's first test (the slow path)."""
        found = self._codec._lookup(arbitration_id, data, t_us, is_extended, is_remote, is_error)
        if isinstance(found, Rejected):
            return found
        return Rejected(RejectReason.NOT_ACCEPTED, arbitration_id, t_us, "", found.name)

    def _reject(self, rejected: Rejected) -> Rejected:
        self.stats.rejected[rejected.reason] += 1
        if rejected.name is not None:
            self.stats.messages[rejected.name].rejected[rejected.reason] += 1
        return rejected


# ---- measurement ---------------------------------------------------------------------------


def _time_per_call_us(fn: Any, stream: list[bytes], n: int, repeats: int = 5) -> float:
    """Best of ``repeats`` runs: the least disturbed by other load on the machine."""
    best = math.inf
    for _ in range(repeats):
        start = time.perf_counter_ns()
        for i in range(n):
            fn(stream[i & 15], i)
        best = min(best, (time.perf_counter_ns() - start) / n / 1000.0)
    return best


BENCHMARK_SAMPLES: dict[str, dict[str, float]] = {
    "WheelSpeeds": {"LeftSpeed": 3.25, "RightSpeed": -1.5},
    "Joystick": {"Forward": 0.5, "Side": -0.25, "ForwardInv": -0.5, "SideInv": 0.25, "Buttons": 1},
}


def benchmark(codec: Codec | None = None, *, frames: int = 20000) -> dict[str, float]:
    """Decode cost per frame in microseconds, fast path vs cantools (``python -m
    drivers.can.codec``).

    On WheelSpeeds (four signals counting Counter and Crc) and Joystick (seven): cantools'
    generic decode alone, the fast path's values alone, and the full ``Receiver.receive``
    (lookup, DLC, CRC, counter, ranges, channels, ``Decoded``).
    """
    codec = codec or Codec.from_dbc()
    n = max(16, frames - frames % 16)
    out: dict[str, float] = {}
    for name, values in BENCHMARK_SAMPLES.items():
        arbitration_id = codec.arbitration_id(name)
        stream = [codec.encode(name, values, i % 16) for i in range(16)]
        receiver = Receiver(codec, accept=[name])
        cantools_decode = functools.partial(_call_cantools, codec, arbitration_id)
        fast_values = functools.partial(_call_values, codec, name)
        full = functools.partial(_call_receiver, receiver, arbitration_id)
        out[f"{name}.cantools_decode_us"] = _time_per_call_us(cantools_decode, stream, n)
        out[f"{name}.fast_values_us"] = _time_per_call_us(fast_values, stream, n)
        out[f"{name}.receiver_full_us"] = _time_per_call_us(full, stream, n)
    return out


def _call_cantools(codec: Codec, arbitration_id: int, data: bytes, i: int) -> object:
    return codec.decode_cantools(arbitration_id, data)


def _call_values(codec: Codec, name: str, data: bytes, i: int) -> object:
    return codec.decode_values(name, data)


def _call_receiver(receiver: Receiver, arbitration_id: int, data: bytes, i: int) -> object:
    return receiver.receive(arbitration_id, data, i)


def _main() -> None:
    for key, value in benchmark().items():
        print(f"{key:36s} {value:7.2f}")


if __name__ == "__main__":
    _main()
