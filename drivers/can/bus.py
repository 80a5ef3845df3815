"""The one place that opens a python-can bus: ``open_bus``, with the receiver's filters.

``open_bus(config, receive_ids=...)`` opens any python-can interface from a ``BusConfig``, with
exact-match receive filters for the identifiers the receiver takes (in the kernel where the
interface supports it, as SocketCAN does; python-can filters in software otherwise), and raises
``BusOpenError`` for anything that keeps the bus from opening. The ``virtual`` interface is
opened with ``preserve_timestamps=True``, so that frames keep their sender's timestamps. Reading
is ``drivers.can.source``, sending ``drivers.can.sender``; docs/protocol.md has the rules.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import can

from drivers.can.busconfig import BusConfig
from drivers.can.buserror import BusOpenError
from drivers.can.e2e import MAX_STANDARD_ID


def receive_filters(ids: Iterable[int]) -> list[dict[str, Any]]:
    """python-can exact-match filters for 11-bit ``ids``.

    Refuses an empty set: python-can reads no filters as "let everything through".
    """
    wanted = sorted(set(ids))
    if not wanted:
        raise ValueError("no identifiers to receive")
    for i in wanted:
        if not 0 <= i <= MAX_STANDARD_ID:
            raise ValueError(f"not an 11-bit identifier: {i!r}")
    return [{"can_id": i, "can_mask": MAX_STANDARD_ID, "extended": False} for i in wanted]


def open_bus(config: BusConfig, *, receive_ids: Iterable[int] | None = None) -> can.BusABC:
    """Open the configured bus; with ``receive_ids``, only those identifiers are received.

    Raises BusOpenError for anything that keeps the bus from opening.
    """
    kwargs: dict[str, Any] = {
        "interface": config.interface,
        "channel": config.channel,
        "bitrate": config.bitrate,
    }
    if receive_ids is not None and config.kernel_filters:
        kwargs["can_filters"] = receive_filters(receive_ids)
    if config.interface == "virtual":
        kwargs["preserve_timestamps"] = True
    try:
        return can.Bus(**kwargs)
    except Exception as exc:  # any interface, any driver: all of it means "not opened"
        raise BusOpenError(
            f"cannot open {config.interface} channel {config.channel!r}: {exc}"
        ) from exc


__all__ = ["open_bus", "receive_filters"]
