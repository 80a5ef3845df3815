from __future__ import annotations

import logging
import os
import socket
import uuid
from pathlib import Path

import pytest

from daemon.logsetup import RateLimitedLog
from daemon.notify import Notifier, watchdog_interval_us


def test_notify_path_socket(tmp_path: Path) -> None:
    path = str(tmp_path / "notify")
    server = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    server.bind(path)
    server.settimeout(2)
    n = Notifier(path)
    assert n.ready("bus open")
    assert server.recv(4096) == b"READY=1\nSTATUS=bus open"
    assert n.watchdog()
    assert server.recv(4096) == b"WATCHDOG=1"
    server.close()
    n.close()


def test_notify_abstract_namespace() -> None:
    name = f"wheelassist-test-{uuid.uuid4().hex}"
    server = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    server.bind("\0" + name)
    server.settimeout(2)
    n = Notifier("@" + name)
    assert n.status("driving")
    assert server.recv(4096) == b"STATUS=driving"
    server.close()


def test_notify_failure_is_counted_not_raised(tmp_path: Path) -> None:
    n = Notifier(str(tmp_path / "nobody-listens"))
    assert n.enabled
    assert n.ready("x") is False
    assert n.failures == 1


def test_notify_disabled_without_socket(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("NOTIFY_SOCKET", raising=False)
    n = Notifier()
    assert not n.enabled and n.ready("x") is False


def test_watchdog_interval(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("WATCHDOG_USEC", "500000")
    monkeypatch.setenv("WATCHDOG_PID", str(os.getpid()))
    assert watchdog_interval_us() == 500000
    monkeypatch.setenv("WATCHDOG_PID", str(os.getpid() + 1))
    assert watchdog_interval_us() is None, "a watchdog armed for another process is not ours"
    monkeypatch.delenv("WATCHDOG_PID")
    monkeypatch.setenv("WATCHDOG_USEC", "junk")
    assert watchdog_interval_us() is None


def test_rate_limit(caplog: pytest.LogCaptureFixture) -> None:
    now = [0.0]
    log = RateLimitedLog(logging.getLogger("t"), 5.0, clock=lambda: now[0])
    with caplog.at_level(logging.WARNING):
        assert log.log(logging.WARNING, "crc", "bad crc")
        for _ in range(1000):
            now[0] += 0.001
            assert not log.log(logging.WARNING, "crc", "bad crc")
        assert log.log(logging.WARNING, "other", "other fault"), "keys are independent"
        now[0] = 5.5
        assert log.log(logging.WARNING, "crc", "bad crc")
    msgs = [r.getMessage() for r in caplog.records]
    assert msgs == ["bad crc", "other fault", "bad crc (1000 similar suppressed)"]
    assert log.suppressed_total == 1000
