"""Failures of the bus as values: ``BusError`` (a kind, a detail, a time) and how one is classified.

Reading (``drivers.can.source``) and sending (``drivers.can.sender``) never raise an interface's
exception into the control loop: ``classify_error`` maps it to a ``BusErrorKind`` (by errno
where it carries one, else by its text), and the failure is counted and returned.
``BusOpenError`` is the one exception: the bus could not be opened at all.
"""

from __future__ import annotations

import enum
import errno
from dataclasses import dataclass

import can

CAN_ERR_BUSOFF = 0x040
"""SocketCAN error class bit (linux/can/error.h) carried in an error frame's identifier."""


class BusErrorKind(enum.StrEnum):
    INTERFACE_DOWN = "interface-down"
    BUS_OFF = "bus-off"
    CLOSED = "closed"
    """The bus was shut down (or its file descriptor closed): final, the reader stops."""
    TX_BUFFER_FULL = "tx-buffer-full"
    READER_STALLED = "reader-stalled"
    """bus.recv() has not come back for stall_timeout_s past its own timeout."""
    IO_ERROR = "io-error"
    """Any other failure of the interface."""


@dataclass(frozen=True, slots=True)
class BusError:
    """A failure of the bus, reported as a value (never raised into the control loop)."""

    kind: BusErrorKind
    detail: str
    t_us: int


class BusOpenError(Exception):
    """The bus could not be opened (the CLI's exit code 3)."""


def classify_error(exc: BaseException) -> BusErrorKind:
    """Map an interface's exception to a kind, by errno where it carries one, else by text."""
    code = getattr(exc, "error_code", None) if isinstance(exc, can.CanError) else None
    if code is None:
        code = getattr(exc, "errno", None)
    cause = exc.__cause__
    if code is None and isinstance(cause, OSError):
        code = cause.errno
    text = str(exc).lower()
    if code in (errno.ENETDOWN, errno.ENODEV, errno.ENXIO) or "network is down" in text:
        return BusErrorKind.INTERFACE_DOWN
    if "bus-off" in text or "bus off" in text or "busoff" in text:
        return BusErrorKind.BUS_OFF
    if code == errno.EBADF or "closed" in text or "shut down" in text:
        return BusErrorKind.CLOSED
    if code in (errno.ENOBUFS, errno.EAGAIN) or "buffer full" in text:
        return BusErrorKind.TX_BUFFER_FULL
    return BusErrorKind.IO_ERROR


def describe_error(exc: BaseException) -> str:
    """An exception as the ``detail`` of its ``BusError``: its type and message."""
    return f"{type(exc).__name__}: {exc}"


__all__ = [
    "CAN_ERR_BUSOFF",
    "BusError",
    "BusErrorKind",
    "BusOpenError",
    "classify_error",
    "describe_error",
]
