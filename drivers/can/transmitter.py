"""``Transmitter``: the frames a sender puts on the bus, one alive counter per message.

Each message's counter starts at 0 and steps +1 modulo 16 with every frame built; a value the
codec refuses (ValueError, as ``Codec.encode``) builds no frame and leaves no gap in the
sequence. ``set_counter`` lets a sender continue another's sequence (log replay). No clock,
no I/O: the caller sends the bytes.
"""

from __future__ import annotations

from collections.abc import Mapping

from drivers.can.codec import Codec
from drivers.can.e2e import COUNTER_MODULO, validate_counter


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
        self._next[name] = validate_counter(name, counter)

    def reset(self, name: str | None = None) -> None:
        """Start the counter of one message, or of all, at 0 again."""
        if name is None:
            self._next.clear()
        else:
            self._next.pop(name, None)


__all__ = ["Transmitter"]
