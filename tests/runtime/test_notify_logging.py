from __future__ import annotations

import logging
import os
import socket
import threading
import time
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest

from daemon.runtime.logsetup import QUEUE_RECORDS, RateLimitedLog, configure, flush_logs
from daemon.runtime.notify import Notifier, watchdog_interval_us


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


class _StuckStream:
    """A stderr whose ``write`` blocks until released: a pipe that journald stopped reading."""

    def __init__(self) -> None:
        self.release = threading.Event()
        self.lines: list[str] = []

    def write(self, text: str) -> int:
        self.release.wait()
        self.lines.append(text)
        return len(text)

    def flush(self) -> None:
        pass


@pytest.fixture
def root_handlers() -> Iterator[None]:
    """``configure`` replaces the root logger's handlers: put pytest's back afterwards."""
    root = logging.getLogger()
    saved, level = root.handlers[:], root.level
    yield
    root.handlers[:] = saved
    root.setLevel(level)


def _log_from_a_thread(n: int) -> threading.Thread:
    def work() -> None:
        for i in range(n):
            logging.getLogger("wheelassist").warning("line %d of the flood", i)

    thread = threading.Thread(target=work, daemon=True)
    thread.start()
    return thread


def test_a_stuck_stderr_never_blocks_the_caller_and_drops_are_reported(
    root_handlers: None,
) -> None:
    """With stderr stuck, 5,000 log calls return at once (the queue is full after 2,000: the
    rest are dropped and counted); once stderr writes again the queue goes out, followed by
    one line saying how many were dropped. A plain StreamHandler blocked at the first call."""
    stream = _StuckStream()
    handler = configure(stream=stream)
    thread = _log_from_a_thread(5000)
    thread.join(10.0)
    finished = not thread.is_alive()
    stream.release.set()  # let a blocked caller (the old handler) go, whatever happened
    thread.join(10.0)
    assert finished, "a logging call blocked on the stuck stream"
    assert handler.dropped >= 5000 - QUEUE_RECORDS - 1
    assert flush_logs(10.0)
    text = "".join(stream.lines)
    assert f"{handler.dropped} log lines dropped" in text
    assert "line 0 of the flood" in text
    assert len(stream.lines) == handler.written == 5000 - handler.dropped + 1


def test_the_exit_flush_is_bounded_on_a_stuck_stderr(root_handlers: None) -> None:
    stream = _StuckStream()
    configure(stream=stream)
    logging.getLogger("wheelassist").warning("stopped: the final line")
    t0 = time.monotonic()
    assert not flush_logs(0.3), "nothing can be written to a stuck stream"
    assert time.monotonic() - t0 < 3.0
    stream.release.set()
    assert flush_logs(10.0)
    assert "stopped: the final line" in "".join(stream.lines)


def test_a_record_that_cannot_be_formatted_is_reported_not_raised(root_handlers: None) -> None:
    stream = _StuckStream()
    stream.release.set()
    configure(stream=stream)
    logging.getLogger("wheelassist").warning("%d frames", "not a number")
    assert flush_logs(10.0)
    assert "unformattable record" in "".join(stream.lines)


def test_only_the_thread_that_made_the_notifier_feeds_the_watchdog(tmp_path: Path) -> None:
    """WATCHDOG=1 from any thread but the control loop's would keep a stalled loop alive."""
    path = str(tmp_path / "notify")
    server = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    server.bind(path)
    server.settimeout(2)
    n = Notifier(path)
    results: list[bool] = []
    helper = threading.Thread(target=lambda: results.append(n.watchdog()))
    helper.start()
    helper.join()
    assert results == [False] and n.foreign_watchdog == 1
    assert n.status("from elsewhere is fine")
    assert server.recv(4096) == b"STATUS=from elsewhere is fine"
    assert n.watchdog()
    assert server.recv(4096) == b"WATCHDOG=1"
    server.close()
    n.close()
