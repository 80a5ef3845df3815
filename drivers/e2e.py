"""End-to-end protection of every frame: CRC-8 SAE J1850 and a 4-bit alive counter.

The scheme is pinned (config/whill.dbc's global comment states it too) so that other
implementations can interoperate:

- ``Crc`` (byte 7): CRC-8 SAE J1850, polynomial 0x1D, initial value 0xFF, final XOR 0xFF,
  not reflected, over the two bytes of the frame identifier in little-endian order followed
  by payload bytes 0-6. Covering the identifier means a frame delivered under the wrong
  identifier (a masquerade, or a corrupted identifier) fails the CRC even though its DLC fits.
- ``Counter`` (low nibble of byte 6): +1 modulo 16 for every frame a sender sends of that
  message (``TxCounters``).
- Receiver (``CounterChecker``): a step of 1 is fine; a step of 2..max_gap is fine with
  step - 1 frames counted as lost; a step of 0 is a repeated frame and a larger step a wrong
  sequence, both rejected. After a wrong sequence the next frame (that already passed its CRC)
  becomes the new reference, as does the first frame after start or after ``reset``.

Everything here is pure: no clock, no I/O.
"""

from __future__ import annotations

import enum
from collections.abc import Hashable
from dataclasses import dataclass

CRC8_J1850_POLY = 0x1D
CRC8_J1850_INIT = 0xFF
CRC8_J1850_XOR_OUT = 0xFF

COUNTER_MODULO = 16
DEFAULT_MAX_GAP = 3
PAYLOAD_CRC_BYTES = 7
"""The CRC covers payload bytes 0-6; byte 7 carries it."""


def _make_table(poly: int) -> bytes:
    table = bytearray(256)
    for byte in range(256):
        reg = byte
        for _ in range(8):
            reg = ((reg << 1) ^ poly) & 0xFF if reg & 0x80 else (reg << 1) & 0xFF
        table[byte] = reg
    return bytes(table)


CRC8_J1850_TABLE: bytes = _make_table(CRC8_J1850_POLY)
"""Byte-wise lookup table of the (non-reflected) polynomial 0x1D."""


def crc8_j1850_register(data: bytes | bytearray | memoryview, register: int) -> int:
    """Advance the raw CRC register over ``data`` (no initial value, no final XOR applied).

    Split out so the codec can precompute the register after each identifier's two bytes.
    """
    table = CRC8_J1850_TABLE
    for byte in bytes(data):
        register = table[register ^ byte]
    return register


def crc8_j1850(
    data: bytes | bytearray | memoryview,
    *,
    init: int = CRC8_J1850_INIT,
    xor_out: int = CRC8_J1850_XOR_OUT,
) -> int:
    """CRC-8 SAE J1850 of ``data`` (check value 0x4B over ASCII ``123456789``)."""
    return crc8_j1850_register(data, init & 0xFF) ^ (xor_out & 0xFF)


def id_bytes(arbitration_id: int) -> bytes:
    """The two identifier bytes the CRC starts with (little-endian, 11-bit identifier)."""
    if not 0 <= arbitration_id <= 0x7FF:
        raise ValueError(f"not an 11-bit CAN identifier: {arbitration_id!r}")
    return arbitration_id.to_bytes(2, "little")


def id_register(arbitration_id: int) -> int:
    """The CRC register after the identifier bytes: constant per identifier."""
    return crc8_j1850_register(id_bytes(arbitration_id), CRC8_J1850_INIT)


def frame_crc(arbitration_id: int, payload7: bytes | bytearray | memoryview) -> int:
    """The ``Crc`` byte of a frame: CRC-8 SAE J1850 over the identifier and payload bytes 0-6."""
    if len(payload7) != PAYLOAD_CRC_BYTES:
        raise ValueError(f"the CRC covers exactly 7 payload bytes, got {len(payload7)}")
    return crc8_j1850(id_bytes(arbitration_id) + bytes(payload7))


class CounterStatus(enum.StrEnum):
    """Outcome of one counter check (names after AUTOSAR E2E's statuses)."""

    INITIAL = "initial"
    """First frame after start, reset or a wrong sequence: it sets the reference."""
    OK = "ok"
    OK_SOME_LOST = "ok-some-lost"
    REPEATED = "repeated"
    WRONG_SEQUENCE = "wrong-sequence"

    @property
    def accepted(self) -> bool:
        return self in (CounterStatus.INITIAL, CounterStatus.OK, CounterStatus.OK_SOME_LOST)


@dataclass(frozen=True, slots=True)
class CounterCheck:
    status: CounterStatus
    lost: int = 0
    """Frames lost just before this one (step - 1), for OK_SOME_LOST."""


_INITIAL = CounterCheck(CounterStatus.INITIAL)
_OK = CounterCheck(CounterStatus.OK)
_REPEATED = CounterCheck(CounterStatus.REPEATED)
_WRONG = CounterCheck(CounterStatus.WRONG_SEQUENCE)


def validate_max_gap(max_gap: int) -> int:
    """A step of 16 would read as 0, so at most 15 frames can be told apart from a repeat."""
    if isinstance(max_gap, bool) or not isinstance(max_gap, int):
        raise TypeError(f"max_gap must be an int, got {max_gap!r}")
    if not 1 <= max_gap <= COUNTER_MODULO - 1:
        raise ValueError(f"max_gap must be within [1, {COUNTER_MODULO - 1}], got {max_gap}")
    return max_gap


class CounterChecker:
    """Receiver side of the alive counter, one reference per message key.

    Call ``check`` only for frames whose CRC was good: a corrupted frame must neither advance
    nor clear the reference.
    """

    __slots__ = ("_last", "max_gap")

    def __init__(self, max_gap: int = DEFAULT_MAX_GAP) -> None:
        self.max_gap = validate_max_gap(max_gap)
        self._last: dict[Hashable, int] = {}

    def check(self, key: Hashable, counter: int) -> CounterCheck:
        counter &= COUNTER_MODULO - 1
        last = self._last.get(key)
        if last is None:
            self._last[key] = counter
            return _INITIAL
        step = (counter - last) % COUNTER_MODULO
        if step == 1:
            self._last[key] = counter
            return _OK
        if step == 0:
            # The reference stays: the next genuine frame still steps by one from it.
            return _REPEATED
        if step <= self.max_gap:
            self._last[key] = counter
            return CounterCheck(CounterStatus.OK_SOME_LOST, step - 1)
        # Cleared, so the next good frame resynchronises (e.g. the sender rebooted).
        del self._last[key]
        return _WRONG

    def reset(self, key: Hashable | None = None) -> None:
        """Forget the reference of one message (e.g. its sender rebooted), or of all."""
        if key is None:
            self._last.clear()
        else:
            self._last.pop(key, None)

    def reference(self, key: Hashable) -> int | None:
        """The last accepted counter of ``key``, or None while waiting for a reference."""
        return self._last.get(key)


class TxCounters:
    """Sender side: the next ``Counter`` of each message, starting at 0."""

    __slots__ = ("_next",)

    def __init__(self) -> None:
        self._next: dict[Hashable, int] = {}

    def next(self, key: Hashable) -> int:
        """The counter for the frame about to be sent of ``key``; advances it."""
        counter = self._next.get(key, 0)
        self._next[key] = (counter + 1) % COUNTER_MODULO
        return counter

    def peek(self, key: Hashable) -> int:
        return self._next.get(key, 0)

    def reset(self, key: Hashable | None = None) -> None:
        if key is None:
            self._next.clear()
        else:
            self._next.pop(key, None)


__all__ = [
    "COUNTER_MODULO",
    "CRC8_J1850_INIT",
    "CRC8_J1850_POLY",
    "CRC8_J1850_TABLE",
    "CRC8_J1850_XOR_OUT",
    "DEFAULT_MAX_GAP",
    "CounterCheck",
    "CounterChecker",
    "CounterStatus",
    "TxCounters",
    "crc8_j1850",
    "crc8_j1850_register",
    "frame_crc",
    "id_bytes",
    "id_register",
    "validate_max_gap",
]
