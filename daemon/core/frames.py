"""The frames the tick consumes, as the codec hands them over: ``Decoded`` and ``Rejected``.

They are declared here, in the pure core, so that the tick depends on nothing but the standard
library; ``drivers.can.codec`` builds them from bytes. The button bits are the Joystick frame's
``Buttons`` signal (config/whill.dbc), read by the tick and set by the simulated stick.
"""

from __future__ import annotations

import enum
from typing import NamedTuple

BUTTON_ASSIST_TOGGLE = 0x01
"""``Joystick.Buttons`` bit: a rising edge toggles the assistance."""
BUTTON_PROFILE_STEP = 0x02
"""``Joystick.Buttons`` bit: a rising edge steps to the next speed profile."""


class RejectReason(enum.StrEnum):
    """Why a received frame was dropped. The values are the names used in logs and stats."""

    ERROR_FRAME = "error-frame"
    REMOTE_FRAME = "remote-frame"
    EXTENDED_ID = "extended-id"
    UNKNOWN_ID = "unknown-id"
    NOT_ACCEPTED = "not-accepted"
    """A message of the DBC that this receiver does not take (e.g. LogEvent on the live bus)."""
    WRONG_DLC = "wrong-dlc"
    BAD_CRC = "bad-crc"
    REPEATED_COUNTER = "repeated-counter"
    WRONG_SEQUENCE = "wrong-sequence"
    """A counter step beyond max_gap, and the good frames after it until the sequence is
    confirmed again (``CounterStatus.SYNC``, detail ``re-synchronising``)."""
    OUT_OF_RANGE = "out-of-range"
    CHANNEL_MISMATCH = "channel-mismatch"


class Decoded(NamedTuple):
    """An accepted frame: physical values of its signals (without Counter and Crc).

    A NamedTuple rather than a frozen dataclass: it is built for every frame on the hot path
    and a frozen dataclass costs three times as much to construct (0.67 vs 0.23 us).
    """

    name: str
    arbitration_id: int
    t_us: int
    values: dict[str, float]
    counter: int
    lost: int = 0
    """Frames of this message lost just before this one (counter step - 1)."""


class Rejected(NamedTuple):
    """A dropped frame and why; ``name`` is the message's when the identifier is known."""

    reason: RejectReason
    arbitration_id: int
    t_us: int
    detail: str = ""
    name: str | None = None
