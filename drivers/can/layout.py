"""A DBC message as the codec uses it, compiled from config/whill.dbc at start-up.

``layout_from_message`` checks that a cantools message fits what the codec relies on (11-bit
identifier, 8 bytes, integer signals with an explicit [min|max] that is a whole number of
steps, an 8-bit ``Crc`` in byte 7, a 4-bit ``Counter`` within bytes 0-6, ``XInv`` encoded like
``X``) and raises ``DbcError`` otherwise, at start-up and never later. It derives each
signal's ``SignalSpec`` and, where the layout fits it, the fast path's ``struct`` format with
one (field, shift, mask) step per signal: byte-aligned 8/16/32/64-bit signals are struct
fields of their own, sub-byte signals are masked out of their byte. No layout is written by
hand: editing the DBC is all it takes to change a frame. The generated decoder and encoder of
a layout are ``drivers.can.compiled``'s; the rules the layout serves are in docs/protocol.md.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from cantools.database.can import Message, Signal
from cantools.database.conversion import (
    BaseConversion,
    IdentityConversion,
    LinearIntegerConversion,
)

from drivers.can.e2e import (
    COUNTER_BITS,
    COUNTER_MODULO,
    CRC_START_BIT,
    MAX_STANDARD_ID,
    PAYLOAD_CRC_BYTES,
    id_register,
)

COUNTER_SIGNAL = "Counter"
CRC_SIGNAL = "Crc"
E2E_SIGNALS = (COUNTER_SIGNAL, CRC_SIGNAL)
"""The signals every message carries for its E2E protection, outside its payload."""
INVERTED_SUFFIX = "Inv"
"""``XInv`` in the same message as ``X`` is X's redundant, negated second channel."""
INVERTED_TOLERANCE_RAW = 1
RECORDING_ONLY_ATTRIBUTE = "RecordingOnly"
FRAME_LENGTH = 8
RANGE_TOLERANCE = 1e-6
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


Extract = tuple[str, int, int, int, int, int, int, Any, Any, bool]
"""One decode step of the fast path: (name, struct field index, shift, mask, sign bit,
raw_min, raw_max, scale, offset, identity). A zero mask means the struct field is the signal."""
Pack = tuple[str, int, int, int]
"""One encode step: (name, struct field index, shift, mask)."""
Decoder = Callable[[bytes | bytearray], dict[str, float] | str]
"""A compiled decode: the payload values of 8 bytes, or why one is out of range."""
Encoder = Callable[[Mapping[str, float], int], bytes | None]
"""A compiled encode: the frame, or None for anything it does not take (the generic path then
raises the exact error)."""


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
    extract: tuple[Extract, ...] = field(repr=False, compare=False)
    """Fast-path decode steps of the payload signals."""
    pack_plan: tuple[Pack, ...] = field(repr=False, compare=False)
    """Fast-path encode steps of every signal."""
    n_fields: int = field(repr=False, compare=False)
    decoder: Decoder | None = field(default=None, repr=False, compare=False)
    """The compiled decode of ``extract`` (``drivers.can.compiled``); None off the fast path."""
    encoder: Encoder | None = field(default=None, repr=False, compare=False)
    """The compiled encode of ``pack_plan`` (``drivers.can.compiled``); None off the fast path."""

    @property
    def fast(self) -> bool:
        return self.unpacker is not None

    def signal(self, name: str) -> SignalSpec:
        for spec in self.signals:
            if spec.name == name:
                return spec
        raise KeyError(name)


def spec_from_signal(message: Message, sig: Signal) -> SignalSpec:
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
        if abs(exact - raw) > RANGE_TOLERANCE * max(1.0, abs(exact)):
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


def compile_struct(
    specs: tuple[SignalSpec, ...], length: int
) -> tuple[str, list[Extract], list[Pack]] | None:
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
    extract: list[Extract] = []
    pack: list[Pack] = []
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


def _extraction(spec: SignalSpec, index: int, shift: int, mask: int) -> Extract:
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


def layout_from_message(message: Message) -> MessageLayout:
    """The layout of one DBC message; DbcError for anything the codec cannot take.

    The compiled decoder and encoder are left empty (``drivers.can.compiled.with_compiled``
    adds them).
    """
    name = message.name
    _check_frame(message)
    specs = tuple(spec_from_signal(message, s) for s in message.signals)
    by_name = {s.name: s for s in specs}
    counter = _checked_e2e_signals(name, by_name)
    payload = tuple(s.name for s in specs if s.name not in E2E_SIGNALS)
    pairs = _inverted_pairs(name, specs, by_name)
    compiled = compile_struct(specs, message.length)
    unpacker = None if compiled is None else struct.Struct(compiled[0])
    recording_only = False
    if message.dbc is not None:
        attr = message.dbc.attributes.get(RECORDING_ONLY_ATTRIBUTE)
        recording_only = attr is not None and bool(attr.value)
    extract = () if compiled is None else tuple(e for e in compiled[1] if e[0] not in E2E_SIGNALS)
    return MessageLayout(
        name=name,
        arbitration_id=message.frame_id,
        length=message.length,
        senders=tuple(message.senders),
        cycle_time_ms=message.cycle_time,
        recording_only=recording_only,
        signals=specs,
        payload=payload,
        inverted_pairs=pairs,
        # (raw_x + raw_inv) is an integer, so a limit of 1.5 steps admits exactly one count of
        # disagreement while staying clear of float rounding in the physical values.
        pair_checks=tuple(
            (p.name, q.name, 2 * p.offset, (INVERTED_TOLERANCE_RAW + 0.5) * p.scale)
            for p, q in pairs
        ),
        crc_register=id_register(message.frame_id),
        counter_byte=counter.start // 8,
        counter_shift=counter.start % 8,
        struct_format=None if compiled is None else compiled[0],
        unpacker=unpacker,
        extract=extract,
        pack_plan=() if compiled is None else tuple(compiled[2]),
        n_fields=0 if unpacker is None else len(unpacker.unpack(bytes(message.length))),
    )


def _check_frame(message: Message) -> None:
    """An 11-bit classic frame of ``FRAME_LENGTH`` bytes, neither FD, container nor multiplexed."""
    name = message.name
    if message.is_extended_frame or not 0 <= message.frame_id <= MAX_STANDARD_ID:
        raise DbcError(f"{name}: only 11-bit identifiers are supported")
    if message.is_fd or message.is_container or message.is_multiplexed():
        raise DbcError(f"{name}: CAN FD, container and multiplexed messages are not supported")
    if message.length != FRAME_LENGTH:
        raise DbcError(f"{name}: DLC must be {FRAME_LENGTH}, got {message.length}")


def _checked_e2e_signals(name: str, by_name: Mapping[str, SignalSpec]) -> SignalSpec:
    """The message's Counter, after checking that its Crc and Counter sit where E2E needs them."""
    crc = by_name.get(CRC_SIGNAL)
    if crc is None or (crc.start, crc.length, crc.signed, crc.little_endian) != (
        CRC_START_BIT,
        8,
        False,
        True,
    ):
        raise DbcError(f"{name}: needs an unsigned 8-bit little-endian {CRC_SIGNAL} in byte 7")
    counter = by_name.get(COUNTER_SIGNAL)
    if (
        counter is None
        or (counter.length, counter.signed, counter.little_endian) != (COUNTER_BITS, False, True)
        or counter.start // 8 != (counter.start + COUNTER_BITS - 1) // 8
        or counter.start // 8 >= PAYLOAD_CRC_BYTES
        or (counter.raw_min, counter.raw_max) != (0, COUNTER_MODULO - 1)
        or not counter.identity
    ):
        raise DbcError(f"{name}: needs an unsigned 4-bit {COUNTER_SIGNAL} within bytes 0-6")
    return counter


def _inverted_pairs(
    name: str, specs: tuple[SignalSpec, ...], by_name: Mapping[str, SignalSpec]
) -> tuple[tuple[SignalSpec, SignalSpec], ...]:
    """(X, XInv) for every redundant channel; DbcError if XInv is not encoded like X."""
    pairs = []
    for spec in specs:
        stem = spec.name[: -len(INVERTED_SUFFIX)]
        if spec.name.endswith(INVERTED_SUFFIX) and stem in by_name:
            primary = by_name[stem]
            same = (primary.length, primary.signed, primary.scale, primary.offset)
            if same != (spec.length, spec.signed, spec.scale, spec.offset):
                raise DbcError(f"{name}.{spec.name}: must be encoded like {primary.name}")
            pairs.append((primary, spec))
    return tuple(pairs)
