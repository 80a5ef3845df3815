"""End-to-end protection of every frame: CRC-8 SAE J1850 and a 4-bit alive counter.

- ``Crc`` (byte 7): CRC-8 SAE J1850 (polynomial 0x1D, initial value and final XOR 0xFF, not
  reflected) over the two identifier bytes, little-endian, then payload bytes 0-6
  (``frame_crc``), so a frame under the wrong identifier fails it.
- ``Counter`` (low nibble of byte 6): +1 modulo 16 per frame of a message (``TxCounters``).
- ``CounterChecker``: the receiver's side; steps of 1..max_gap are accepted (step - 1 frames
  lost), a repeat or a larger step is rejected, and after a wrong sequence the frames are
  rejected until ``sync_steps`` good steps have confirmed the new one (``SYNC``).

The full rules, and why: docs/protocol.md ("End-to-end protection"). Everything here is
pure: no clock, no I/O.
"""

from __future__ import annotations

import enum
from collections.abc import Hashable
from dataclasses import dataclass

CRC8_J1850_POLY = 0x1D
CRC8_J1850_INIT = 0xFF
CRC8_J1850_XOR_OUT = 0xFF

COUNTER_BITS = 4
COUNTER_MODULO = 1 << COUNTER_BITS
COUNTER_MASK = COUNTER_MODULO - 1
"""A counter's largest value, and the mask that takes it out of its byte."""
DEFAULT_MAX_GAP = 3
MAX_GAP = COUNTER_MODULO - 1
"""A step of 16 would read as 0, so at most 15 frames can be told apart from a repeat."""
DEFAULT_SYNC_STEPS = 1
"""One confirming step is the least that stops every second frame of a jumping counter: with it
a lost burst beyond max_gap costs the receiver two good frames (the wrong sequence and the new
reference), 20 ms at 100 Hz, one more than without re-synchronisation."""
MAX_SYNC_STEPS = COUNTER_MODULO - 1
PAYLOAD_CRC_BYTES = 7
"""The CRC covers payload bytes 0-6; byte 7 carries it."""
CRC_START_BIT = 8 * PAYLOAD_CRC_BYTES
MAX_STANDARD_ID = 0x7FF
"""The largest 11-bit CAN identifier."""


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
    if not 0 <= arbitration_id <= MAX_STANDARD_ID:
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


_INITIAL = CounterCheck(status=CounterStatus.INITIAL, new_reference=True)
_OK = CounterCheck(status=CounterStatus.OK)
_REPEATED = CounterCheck(status=CounterStatus.REPEATED)
_WRONG = CounterCheck(status=CounterStatus.WRONG_SEQUENCE)
_SYNC_REFERENCE = CounterCheck(status=CounterStatus.SYNC, new_reference=True)
_SYNC = CounterCheck(status=CounterStatus.SYNC)


def validate_max_gap(max_gap: int) -> int:
    """``max_gap`` if it is an int in [1, MAX_GAP]; TypeError or ValueError else."""
    if isinstance(max_gap, bool) or not isinstance(max_gap, int):
        raise TypeError(f"max_gap must be an int, got {max_gap!r}")
    if not 1 <= max_gap <= MAX_GAP:
        raise ValueError(f"max_gap must be within [1, {MAX_GAP}], got {max_gap}")
    return max_gap


def validate_counter(name: str, counter: int) -> int:
    """A counter a sender may put on a frame of ``name``: an int in 0..15 (ValueError else)."""
    if (
        isinstance(counter, bool)
        or not isinstance(counter, int)
        or not 0 <= counter <= COUNTER_MASK
    ):
        raise ValueError(f"{name}: counter must be an int in 0..{COUNTER_MASK}, got {counter!r}")
    return counter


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
        counter &= COUNTER_MASK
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
        return _OK if step == 1 else CounterCheck(status=CounterStatus.OK_SOME_LOST, lost=step - 1)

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
    "COUNTER_BITS",
    "COUNTER_MASK",
    "COUNTER_MODULO",
    "CRC8_J1850_INIT",
    "CRC8_J1850_POLY",
    "CRC8_J1850_TABLE",
    "CRC8_J1850_XOR_OUT",
    "CRC_START_BIT",
    "DEFAULT_MAX_GAP",
    "DEFAULT_SYNC_STEPS",
    "MAX_GAP",
    "MAX_STANDARD_ID",
    "MAX_SYNC_STEPS",
    "PAYLOAD_CRC_BYTES",
    "CounterCheck",
    "CounterChecker",
    "CounterStatus",
    "TxCounters",
    "crc8_j1850",
    "crc8_j1850_register",
    "frame_crc",
    "id_bytes",
    "id_register",
    "validate_counter",
    "validate_max_gap",
    "validate_sync_steps",
]
