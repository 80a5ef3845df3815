"""Frame-level fault injection of the simulated chair: ``FrameFault`` and ``FrameTamper``.

``FrameTamper.set(message, kind, active, frames=None)`` switches one ``FrameFault`` on or off for
one message the chair sends; ``WhillNode`` asks ``consume`` before each frame and applies what
is active (``corrupt``, ``mismatched``; dropouts and counter faults in the node itself).
``FrameFault``'s values are the ``RejectReason`` values the daemon's receiver counts for each
kind (plus ``dropout``), so a test can name what it expects to see; each tampered frame is
otherwise well-formed (a good Crc where the fault is not the Crc), so only the check under test
can catch it. The kinds and what each sends are tabled in docs/protocol.md.
"""

from __future__ import annotations

import enum
from collections.abc import Iterable, Mapping

from daemon.core.frames import RejectReason
from drivers.can.codec import Codec
from drivers.can.e2e import PAYLOAD_CRC_BYTES, frame_crc
from drivers.can.layout import SignalSpec

WRONG_SEQUENCE_STEP = 8
"""Counter step of a ``wrong-sequence`` frame: rejected by any receiver whose max_gap is below
8 (the DBC's default is 3)."""
WRONG_DLC_BYTES = 7
CHANNEL_MISMATCH_RAW = 10
"""How far ``XInv`` is off ``-X`` under ``channel-mismatch``: 0.1 of full stick, far beyond
the one count the receiver tolerates."""


class FrameFault(enum.StrEnum):
    """A frame-level fault of one sent message; values match ``RejectReason``'s."""

    DROPOUT = "dropout"
    BAD_CRC = "bad-crc"
    REPEATED_COUNTER = "repeated-counter"
    WRONG_SEQUENCE = "wrong-sequence"
    WRONG_DLC = "wrong-dlc"
    OUT_OF_RANGE = "out-of-range"
    CHANNEL_MISMATCH = "channel-mismatch"

    @property
    def reject_reason(self) -> RejectReason | None:
        """What a receiver counts for a tampered frame (None: a dropout sends nothing)."""
        return None if self is FrameFault.DROPOUT else RejectReason(self.value)


class FrameTamper:
    """Switchable frame faults per sent message (docs/protocol.md tables each kind).

    ``set(message, kind, True)`` holds a fault until ``set(message, kind, False)`` or
    ``clear``; ``frames=n`` applies it to the next n frames (slots, for a dropout) only.
    """

    def __init__(self, codec: Codec, messages: Iterable[str]) -> None:
        self._messages = tuple(messages)
        self._has_pairs = {m: bool(codec.layouts[m].inverted_pairs) for m in self._messages}
        self._out_of_range = {m: _out_of_range_plan(codec, m) for m in self._messages}
        # Remaining frames per active kind; None: until switched off.
        self._active: dict[str, dict[FrameFault, int | None]] = {m: {} for m in self._messages}

    def set(
        self,
        message: str,
        kind: FrameFault | str,
        active: bool = True,
        *,
        frames: int | None = None,
    ) -> None:
        """Switch ``kind`` on or off for ``message``. ValueError for an unknown message or
        kind, a kind the message cannot carry, or ``frames`` below 1."""
        fault = FrameFault(kind)
        if message not in self._active:
            raise ValueError(f"{message!r} is not sent by the chair (one of {self._messages})")
        if not active:
            self._active[message].pop(fault, None)
            return
        if fault is FrameFault.CHANNEL_MISMATCH and not self._has_pairs[message]:
            raise ValueError(f"{message} has no redundant channels to mismatch")
        if fault is FrameFault.OUT_OF_RANGE and self._out_of_range[message] is None:
            raise ValueError(f"{message} has no signal with room outside its range")
        if frames is not None and (isinstance(frames, bool) or frames < 1):
            raise ValueError(f"frames must be a positive count, got {frames!r}")
        self._active[message][fault] = frames

    def clear(self, message: str | None = None) -> None:
        """Switch every fault off, of one message or of all."""
        for name, kinds in self._active.items():
            if message is None or name == message:
                kinds.clear()

    def active(self, message: str) -> frozenset[FrameFault]:
        return frozenset(self._active.get(message, {}))

    def any_active(self) -> bool:
        return any(self._active.values())

    def consume(self, message: str) -> frozenset[FrameFault]:
        """The faults for ``message``'s next frame; counts down the limited ones."""
        kinds = self._active[message]
        if not kinds:
            return frozenset()
        now = frozenset(kinds)
        for fault, remaining in list(kinds.items()):
            if remaining is not None:
                if remaining <= 1:
                    del kinds[fault]
                else:
                    kinds[fault] = remaining - 1
        return now

    def out_of_range_plan(self, message: str) -> tuple[SignalSpec, int] | None:
        """The signal an ``out-of-range`` frame of ``message`` breaks, and its raw value."""
        return self._out_of_range[message]

    def corrupt(
        self, message: str, arbitration_id: int, data: bytes, faults: frozenset[FrameFault]
    ) -> bytes:
        """``data`` with the byte-level faults among ``faults`` applied (range, Crc, DLC)."""
        body = bytearray(data)
        if FrameFault.OUT_OF_RANGE in faults:
            plan = self._out_of_range[message]
            if plan is not None:
                _write_raw(body, plan[0], plan[1])
                body[PAYLOAD_CRC_BYTES] = frame_crc(arbitration_id, body[:PAYLOAD_CRC_BYTES])
        if FrameFault.BAD_CRC in faults:
            body[PAYLOAD_CRC_BYTES] ^= 0xFF
        if FrameFault.WRONG_DLC in faults:
            del body[WRONG_DLC_BYTES:]
        return bytes(body)


def mismatched(
    values: Mapping[str, float],
    specs: Mapping[str, SignalSpec],
    pairs: Iterable[tuple[SignalSpec, SignalSpec]],
) -> dict[str, float]:
    """``values`` with every ``XInv`` of ``pairs`` off ``-X`` by ``CHANNEL_MISMATCH_RAW`` counts."""
    out = dict(values)
    for primary, inverted in ((p.name, q.name) for p, q in pairs):
        inv_spec = specs[inverted]
        expected = -int(specs[primary].to_raw(values[primary]))
        raw = expected + CHANNEL_MISMATCH_RAW
        if raw > inv_spec.raw_max:
            raw = expected - CHANNEL_MISMATCH_RAW
        out[inverted] = inv_spec.to_physical(raw)
    return out


def _out_of_range_plan(codec: Codec, message: str) -> tuple[SignalSpec, int] | None:
    """The first payload signal with a raw value its bits can hold but its range refuses."""
    layout = codec.layouts[message]
    for name in layout.payload:
        spec = layout.signal(name)
        if not spec.little_endian:
            continue
        if spec.signed:
            type_lo, type_hi = -(1 << (spec.length - 1)), (1 << (spec.length - 1)) - 1
        else:
            type_lo, type_hi = 0, (1 << spec.length) - 1
        if spec.raw_max < type_hi:
            return spec, type_hi
        if spec.raw_min > type_lo:
            return spec, type_lo
    return None


def _write_raw(body: bytearray, spec: SignalSpec, raw: int) -> None:
    """Put ``raw`` into a little-endian signal's bits (two's complement for signed ones)."""
    mask = (1 << spec.length) - 1
    word = int.from_bytes(body, "little")
    word &= ~(mask << spec.start)
    word |= (raw & mask) << spec.start
    body[:] = word.to_bytes(len(body), "little")


__all__ = [
    "CHANNEL_MISMATCH_RAW",
    "WRONG_DLC_BYTES",
    "WRONG_SEQUENCE_STEP",
    "FrameFault",
    "FrameTamper",
    "mismatched",
]
