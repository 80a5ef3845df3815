"""systemd's notify protocol: one datagram to ``$NOTIFY_SOCKET`` per state change.

No libsystemd dependency: the protocol is a single ``AF_UNIX``/``SOCK_DGRAM`` datagram of
newline-separated ``KEY=VALUE`` pairs (sd_notify(3)); an address starting with ``@`` is in the
abstract namespace. Notification failures are reported to the caller, never raised: losing a
``STATUS=`` line must not take the chair's controller down (a missing ``WATCHDOG=1`` is what
gets a stalled daemon killed, by design).

Only the control loop may feed the watchdog: a ping from any other thread (a writer thread, a
helper) would keep a stalled loop alive. ``WATCHDOG=1`` is sent only from the thread that
created the Notifier or, once it has called ``claim_watchdog``, the service's loop thread;
from any other it is refused and counted in ``foreign_watchdog``. The reload child gets no
``$NOTIFY_SOCKET`` at all (``daemon.runtime.reloader.child_env``), and the unit's
``NotifyAccess=main``
makes systemd ignore any process but the daemon's main one.
"""

from __future__ import annotations

import os
import socket
import threading


class Notifier:
    """Sends READY/STATUS/WATCHDOG/STOPPING to systemd when ``$NOTIFY_SOCKET`` is set."""

    def __init__(self, address: str | None = None) -> None:
        raw = address if address is not None else os.environ.get("NOTIFY_SOCKET", "")
        self._address = "\0" + raw[1:] if raw.startswith("@") else raw
        self._sock: socket.socket | None = None
        self.failures = 0
        self.sent = 0
        self.foreign_watchdog = 0
        self._owner_thread = threading.get_ident()
        if self._address:
            try:
                self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
                self._sock.setblocking(False)
            except OSError:
                self._sock = None
                self.failures += 1

    def claim_watchdog(self) -> None:
        """From now on only the calling thread (the service's loop, as it starts) may send
        ``WATCHDOG=1``."""
        self._owner_thread = threading.get_ident()

    @property
    def enabled(self) -> bool:
        return self._sock is not None

    def send(self, **fields: str) -> bool:
        """Send one datagram, e.g. ``send(READY="1", STATUS="driving")``; False if it failed."""
        if "WATCHDOG" in fields and threading.get_ident() != self._owner_thread:
            self.foreign_watchdog += 1
            return False
        if self._sock is None:
            return False
        payload = "\n".join(f"{key}={value}" for key, value in fields.items()).encode()
        try:
            self._sock.sendto(payload, self._address)
        except OSError:
            self.failures += 1
            return False
        self.sent += 1
        return True

    def ready(self, status: str) -> bool:
        return self.send(READY="1", STATUS=status)

    def status(self, status: str) -> bool:
        return self.send(STATUS=status)

    def watchdog(self) -> bool:
        return self.send(WATCHDOG="1")

    def stopping(self, status: str) -> bool:
        return self.send(STOPPING="1", STATUS=status)

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None


def watchdog_interval_us() -> int | None:
    """systemd's ``WATCHDOG_USEC`` for this process, or None when no watchdog is armed."""
    usec = os.environ.get("WATCHDOG_USEC")
    pid = os.environ.get("WATCHDOG_PID")
    if not usec or (pid and pid.isdigit() and int(pid) != os.getpid()):
        return None
    try:
        value = int(usec)
    except ValueError:
        return None
    return value if value > 0 else None
