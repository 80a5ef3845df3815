"""``FrameSender``: one frame per call onto the bus; a failure is counted and returned, not raised.

For the control loop: the wheel command of each tick goes out through ``send``, never through
python-can's ``send_periodic`` (a kernel broadcast task would keep repeating the last command if
the daemon stalled or died, where silence makes the motor controller brake on its own).
``send_timeout_s`` bounds how long a full transmit queue can hold the loop.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import can

from drivers.can.busconfig import BusConfig
from drivers.can.buserror import BusError, BusErrorKind, classify_error, describe_error
from drivers.can.stamps import monotonic_us


@dataclass(slots=True)
class SendStats:
    sent: int = 0
    failed: int = 0
    failed_by_kind: dict[BusErrorKind, int] = field(
        default_factory=lambda: dict.fromkeys(BusErrorKind, 0)
    )
    last_error: BusError | None = None


class FrameSender:
    """Sends one frame per call; a failure is counted and returned, never raised.

    For the control loop: the wheel command of each tick goes out through ``send`` (never
    through ``send_periodic``: see the module docstring). ``send_timeout_s`` bounds how long
    a full transmit queue can hold the loop.
    """

    def __init__(
        self,
        bus: can.BusABC,
        *,
        send_timeout_s: float = 0.001,
        clock_us: Callable[[], int] = monotonic_us,
    ) -> None:
        if not (math.isfinite(send_timeout_s) and send_timeout_s >= 0.0):
            raise ValueError(f"send_timeout_s must be finite and >= 0, got {send_timeout_s!r}")
        self._bus = bus
        self._timeout_s = send_timeout_s
        self._clock_us = clock_us
        self.stats = SendStats()

    @classmethod
    def from_config(
        cls, bus: can.BusABC, config: BusConfig, *, clock_us: Callable[[], int] = monotonic_us
    ) -> FrameSender:
        return cls(bus, send_timeout_s=config.send_timeout_s, clock_us=clock_us)

    def send(
        self, arbitration_id: int, data: bytes, *, timestamp_us: int | None = None
    ) -> BusError | None:
        """Send a classic 11-bit data frame; None when it went out, else the counted error.

        ``timestamp_us`` sets the frame's timestamp, which only the virtual bus (opened with
        preserve_timestamps) passes on to receivers, e.g. a simulation's own clock.
        """
        try:
            message = can.Message(
                timestamp=0.0 if timestamp_us is None else timestamp_us / 1e6,
                arbitration_id=arbitration_id,
                data=data,
                is_extended_id=False,
                check=True,
            )
            self._bus.send(message, timeout=self._timeout_s)
        except Exception as exc:  # the control loop must survive any interface failure
            error = BusError(
                kind=classify_error(exc), detail=describe_error(exc), t_us=self._clock_us()
            )
            self.stats.failed += 1
            self.stats.failed_by_kind[error.kind] += 1
            self.stats.last_error = error
            return error
        self.stats.sent += 1
        return None


__all__ = ["FrameSender", "SendStats"]
