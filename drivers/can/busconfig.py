"""``BusConfig``: how to reach the CAN bus, declared once with the range of every field.

Any python-can interface (``socketcan`` on the chair, ``virtual`` for in-process tests); the
config layer reads it from the ``bus`` section of the YAML and checks each field against its
``param(...)`` declaration. Opening is ``drivers.can.bus.open_bus``.
"""

from __future__ import annotations

from dataclasses import dataclass

from daemon.core.params import param


@dataclass(frozen=True, slots=True)
class BusConfig:
    """How to reach the bus. Any python-can interface; ``virtual`` for in-process tests."""

    interface: str = param(
        "socketcan", doc="python-can interface (socketcan, virtual, pcan, kvaser, slcan, ...)"
    )
    channel: str = param("can0", doc="interface channel (can0, vcan0; any name for virtual)")
    bitrate: int = param(
        500_000,
        unit="bit/s",
        lo=10_000,
        hi=1_000_000,
        doc="bit rate, as the DBC's Baudrate (SocketCAN takes it from `ip link` instead)",
    )
    receive_timeout_s: float = param(
        0.05,
        unit="s",
        lo=0.001,
        hi=1.0,
        doc="longest single bus.recv() call of the reader thread (bounds how soon it stops)",
    )
    send_timeout_s: float = param(
        0.001,
        unit="s",
        lo=0.0,
        hi=0.005,
        doc="how long a send may wait for room in the transmit queue before it counts as failed",
    )
    queue_frames: int = param(
        1024,
        lo=16,
        hi=1_000_000,
        doc="received frames buffered for the control loop; past it the oldest are dropped",
    )
    error_backoff_s: float = param(
        0.1, unit="s", lo=0.001, hi=10.0, doc="pause after a receive error before trying again"
    )
    stall_timeout_s: float = param(
        0.5,
        unit="s",
        lo=0.01,
        hi=10.0,
        doc="a bus.recv() call overdue by this much is reported as a stalled reader",
    )
    kernel_filters: bool = param(
        True, doc="install receive filters for the identifiers the receiver accepts"
    )


__all__ = ["BusConfig"]
