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
  sequence, both rejected. The first frame after start or after ``reset`` becomes the reference
  and is accepted (``INITIAL``). After a wrong sequence the next frame (that already passed its
  CRC) becomes the new reference but is rejected, and so are the frames after it until
  ``sync_steps`` consecutive steps of 1..max_gap have confirmed the sequence: the frame that
  completes the last of them is the first accepted again (``SYNC``, after AUTOSAR E2E's sync
  counter). Otherwise a sender whose counter keeps jumping would get every second frame through.
  A repeated frame does not start a re-synchronisation: it leaves the reference where it was, so
  nothing repeated is ever accepted, and the benign CAN double reception (an error in the last
  bit of end-of-frame makes the sender retransmit a frame some receivers already took) must not
  cost the good frame after it.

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
DEFAULT_SYNC_STEPS = 1
"""One confirming step is the least that stops every second frame of a jumping counter: with it
a lost burst beyond max_gap costs the receiver two good frames (the wrong sequence and the new
reference), 20 ms at 100 Hz, one more than without re-synchronisation."""
MAX_SYNC_STEPS = COUNTER_MODULO - 1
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
    """First frame after start or reset: it sets the reference and is accepted."""
    OK = "ok"
    OK_SOME_LOST = "ok-some-lost"
    REPEATED = "repeated"
    WRONG_SEQUENCE = "wrong-sequence"
    SYNC = "sync"
    """A good frame while re-synchronising after a wrong sequence: it sets or advances the
    reference but is not accepted (the one that completes ``sync_steps`` is OK/OK_SOME_LOST)."""

    @property
    def accepted(self) -> bool:
        return self in (CounterStatus.INITIAL, CounterStatus.OK, CounterStatus.OK_SOME_LOST)


@dataclass(frozen=True, slots=True)
class CounterCheck:
    status: CounterStatus
    lost: int = 0
    """Frames lost just before this one (step - 1), for OK_SOME_LOST."""
    new_reference: bool = False
    """This frame set a fresh reference (INITIAL, or the first SYNC after a wrong sequence)."""


_INITIAL = CounterCheck(CounterStatus.INITIAL, new_reference=True)
_OK = CounterCheck(CounterStatus.OK)
_REPEATED = CounterCheck(CounterStatus.REPEATED)
_WRONG = CounterCheck(CounterStatus.WRONG_SEQUENCE)
_SYNC_REFERENCE = CounterCheck(CounterStatus.SYNC, new_reference=True)
_SYNC = CounterCheck(CounterStatus.SYNC)


def validate_max_gap(max_gap: int) -> int:
    """A step of 16 would read as 0, so at most 15 frames can be told apart from a repeat."""
    if isinstance(max_gap, bool) or not isinstance(max_gap, int):
        raise TypeError(f"max_gap must be an int, got {max_gap!r}")
    if not 1 <= max_gap <= COUNTER_MODULO - 1:
        raise ValueError(f"max_gap must be within [1, {COUNTER_MODULO - 1}], got {max_gap}")
    return max_gap


def validate_sync_steps(sync_steps: int) -> int:
    """At least one step, or a jumping counter gets every second frame through again."""
    if isinstance(sync_steps, bool) or not isinstance(sync_steps, int):
        raise TypeError(f"sync_steps must be an int, got {sync_steps!r}")
    if not 1 <= sync_steps <= MAX_SYNC_STEPS:
        raise ValueError(f"sync_steps must be within [1, {MAX_SYNC_STEPS}], got {sync_steps}")
    return sync_steps


class CounterChecker:
    """Receiver side of the alive counter, one reference per message key.

    Call ``check`` only for frames whose CRC was good: a corrupted frame must neither advance
    nor clear the reference.
    """

    __slots__ = ("_last", "_sync", "max_gap", "sync_steps")

    def __init__(
        self, max_gap: int = DEFAULT_MAX_GAP, sync_steps: int = DEFAULT_SYNC_STEPS
    ) -> None:
        self.max_gap = validate_max_gap(max_gap)
        self.sync_steps = validate_sync_steps(sync_steps)
        self._last: dict[Hashable, int] = {}
        self._sync: dict[Hashable, int] = {}
        """Keys re-synchronising after a wrong sequence: steps still to confirm."""

    def check(self, key: Hashable, counter: int) -> CounterCheck:
        counter &= COUNTER_MODULO - 1
        last = self._last.get(key)
        sync = self._sync
        if last is None:
            self._last[key] = counter
            return _SYNC_REFERENCE if key in sync else _INITIAL
        step = (counter - last) % COUNTER_MODULO
        if step == 0:
            # The reference stays (and a re-synchronisation's progress with it): the next
            # genuine frame still steps by one from it.
            return _REPEATED
        if step > self.max_gap:
            # Cleared, so the next good frame re-references (e.g. the sender rebooted); it is
            # not accepted until the sequence has been confirmed from it.
            del self._last[key]
            sync[key] = self.sync_steps
            return _WRONG
        self._last[key] = counter
        if sync:  # empty unless some sender's counter jumped: one test on the common path
            remaining = sync.get(key)
            if remaining is not None:
                if remaining > 1:
                    sync[key] = remaining - 1
                    return _SYNC
                del sync[key]
        return _OK if step == 1 else CounterCheck(CounterStatus.OK_SOME_LOST, step - 1)

    def reset(self, key: Hashable | None = None) -> None:
        """Forget the reference of one message (e.g. its sender rebooted), or of all.

        Also ends a re-synchronisation: the next frame is INITIAL and accepted.
        """
        if key is None:
            self._last.clear()
            self._sync.clear()
        else:
            self._last.pop(key, None)
            self._sync.pop(key, None)

    def reference(self, key: Hashable) -> int | None:
        """The counter reference of ``key`` (also while re-synchronising), or None without one."""
        return self._last.get(key)

    def synchronising(self, key: Hashable) -> bool:
        """True from a wrong sequence of ``key`` until a frame of it is accepted again."""
        return key in self._sync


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
    "DEFAULT_SYNC_STEPS",
    "MAX_SYNC_STEPS",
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
    "validate_sync_steps",
]
