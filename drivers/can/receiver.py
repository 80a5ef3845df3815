"""``Receiver``: the checks every live frame passes before the tick sees it, with their counts.

``Receiver.receive`` checks, in this order, each failure with its own counted ``RejectReason``:
error/remote/extended frame, unknown identifier, identifier not accepted by this receiver, DLC,
CRC, alive counter (repeated, wrong sequence and the ``sync_steps`` good frames that re-confirm
the sequence after one; lost frames counted), signal ranges and redundant channels
(``Codec.decode_content``). The counter is checked before the content: a frame with a good CRC
really was the next one its sender sent, so it moves the reference even if its content is then
rejected. ``receive`` never raises and never reads a clock; docs/protocol.md has the rules.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field

from daemon.core.frames import Decoded, Rejected, RejectReason
from drivers.can.codec import Codec
from drivers.can.e2e import (
    COUNTER_MASK,
    CRC8_J1850_TABLE,
    CRC8_J1850_XOR_OUT,
    DEFAULT_MAX_GAP,
    DEFAULT_SYNC_STEPS,
    PAYLOAD_CRC_BYTES,
    CounterChecker,
    CounterStatus,
    validate_max_gap,
    validate_sync_steps,
)

_TABLE = CRC8_J1850_TABLE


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
                Rejected(
                    reason=RejectReason.BAD_CRC,
                    arbitration_id=arbitration_id,
                    t_us=t_us,
                    name=layout.name,
                )
            )
        counter = (data[layout.counter_byte] >> layout.counter_shift) & COUNTER_MASK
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
                Rejected(
                    reason=reason,
                    arbitration_id=arbitration_id,
                    t_us=t_us,
                    detail=f"counter {counter}",
                    name=layout.name,
                )
            )
        elif status is CounterStatus.SYNC:
            if check.new_reference:
                message_stats.references += 1
            # Counted under the wrong sequence that caused it (see RejectReason.WRONG_SEQUENCE).
            return self._reject(
                Rejected(
                    reason=RejectReason.WRONG_SEQUENCE,
                    arbitration_id=arbitration_id,
                    t_us=t_us,
                    detail=f"counter {counter} (re-synchronising)",
                    name=layout.name,
                )
            )
        elif status is CounterStatus.INITIAL:
            message_stats.references += 1
        else:
            message_stats.lost += check.lost
        result = self._codec.decode_content(layout, data, t_us, check.lost)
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
        found = self._codec.find_layout(
            arbitration_id,
            data,
            t_us,
            is_extended=is_extended,
            is_remote=is_remote,
            is_error=is_error,
        )
        if isinstance(found, Rejected):
            return found
        return Rejected(
            reason=RejectReason.NOT_ACCEPTED,
            arbitration_id=arbitration_id,
            t_us=t_us,
            name=found.name,
        )

    def _reject(self, rejected: Rejected) -> Rejected:
        self.stats.rejected[rejected.reason] += 1
        if rejected.name is not None:
            self.stats.messages[rejected.name].rejected[rejected.reason] += 1
        return rejected


__all__ = ["MessageStats", "Receiver", "ReceiverStats"]
