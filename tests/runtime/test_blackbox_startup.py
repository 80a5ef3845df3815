"""The black box's start and end: a hung disk holds up neither the constructor nor close(), and
a recorder, however early it is closed or if the program exits without closing it, leaves a
finished file or none."""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import can
import pytest

from daemon.config.sections import Recording
from daemon.core.frames import Decoded
from daemon.protocol.framed import LogKind
from daemon.runtime.blackbox import BlackBoxRecorder
from daemon.runtime.blackbox_read import read_recording, recording_files
from drivers.can.codec import Codec

CODEC = Codec.from_dbc()
LOG_EVENT = CODEC.arbitration_id("LogEvent")
FORMATS = ("blf", "asc", "log", "csv")
BLF_HEADER_SIZE = 144


def frames(n: int) -> list[can.Message]:
    return [
        can.Message(
            timestamp=1000.0 + i * 0.001,
            arbitration_id=0x100 + i % 5,
            data=i.to_bytes(4, "little") + bytes(4),
            is_rx=True,
        )
        for i in range(n)
    ]


def wait_until(pred: Any, timeout_s: float = 5.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.005)
    return bool(pred())


def finished_file(path: Path) -> bool:
    """``path`` was finished by its writer, not left as it was when writing stopped: it reads
    to its end, and a BLF header holds the final size (python-can writes it last)."""
    if not read_recording(path).complete:
        return False
    data = path.read_bytes()
    if path.suffix == ".blf":
        file_size = int.from_bytes(data[16:24], "little")
        return len(data) > BLF_HEADER_SIZE and file_size == len(data)
    if path.suffix == ".asc":
        return data.endswith(b"End TriggerBlock\n")
    return data == b"" or data.endswith(b"\n")


def gap_codes(path: Path) -> list[int]:
    out = []
    for m in read_recording(path).frames:
        if m.arbitration_id == LOG_EVENT:
            d = CODEC.decode(LOG_EVENT, bytes(m.data), 0)
            if isinstance(d, Decoded) and d.values["Kind"] == LogKind.RECORDING_GAP:
                out.append(int(d.values["Code"]))
    return out


def test_a_hung_mkdir_holds_up_neither_the_constructor_nor_close(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # The frozen file system of the report: mkdir of the recording directory does not return.
    target = tmp_path / "rec"
    gate, entered = threading.Event(), threading.Event()
    real_mkdir = os.mkdir

    def mkdir(path: Any, *args: Any, **kw: Any) -> None:
        if Path(os.fsdecode(path)) == target:
            entered.set()
            gate.wait(30.0)
        real_mkdir(path, *args, **kw)

    monkeypatch.setattr(os, "mkdir", mkdir)
    cfg = dataclasses.replace(Recording(), directory=str(target), format="blf")
    made: list[BlackBoxRecorder] = []
    caller = threading.Thread(target=lambda: made.append(BlackBoxRecorder(cfg)), daemon=True)
    try:
        t0 = time.monotonic()
        caller.start()
        caller.join(2.0)
        assert made, "the constructor waited for the hung disk"
        constructed_s = time.monotonic() - t0
        r = made[0]
        assert entered.wait(5.0)  # the writer thread is the one stuck in mkdir
        sent = frames(50)
        for m in sent:
            r.record(m)  # the queue takes them
        assert r.stats.recorded == 50
        t0 = time.monotonic()
        r.close(timeout_s=0.3)
        close_s = time.monotonic() - t0
        assert not r.finished  # and says so
    finally:
        gate.set()
    # Generous against a loaded machine: what is judged is "not held by the disk" (the disk
    # held it for as long as the test kept the gate closed).
    assert constructed_s < 1.0
    assert close_s < 0.3 + 0.7
    # Once the disk answers, the writer ends on its own: what close() had no time for is
    # marked as the last record of a finished file.
    assert wait_until(lambda: r.finished, 10.0)
    (path,) = recording_files(target)
    assert finished_file(path)
    assert r.stats.dropped_at_close == 50 and gap_codes(path) == [50]
    assert r.stats.gap_frames_unmarked == 0


@pytest.mark.parametrize("fmt", FORMATS)
def test_closed_right_after_construction_it_leaves_a_finished_file_or_none(
    tmp_path: Path, fmt: str
) -> None:
    # The writer starts on its own thread, so close() can come before, during or after its
    # first file is opened: in every case a finished file (with what was recorded) or none.
    for i, n in enumerate((0, 1, 0, 3, 0, 2)):
        cfg = dataclasses.replace(Recording(), directory=str(tmp_path / str(i)), format=fmt)
        r = BlackBoxRecorder(cfg)
        for m in frames(n):
            r.record(m)
        r.close()
        assert r.finished
        files = recording_files(r.directory) if r.directory.exists() else []
        assert len(files) <= 1
        if n:
            assert len(files) == 1
            assert len(read_recording(files[0]).frames) == n
            assert r.stats.frames_written == n
        assert all(finished_file(p) for p in files), files


EXIT_WITHOUT_CLOSE = """
import sys
import can
from daemon.runtime.blackbox import BlackBoxRecorder
from daemon.config.sections import Recording
r = BlackBoxRecorder(Recording(directory=sys.argv[1], format="blf"))
for i in range(200):
    r.record(can.Message(timestamp=1000.0 + i * 0.001, arbitration_id=0x100, data=bytes(8)))
raise SystemExit(1)  # a start-up failure: the program never gets to close()
"""


def test_a_recorder_the_program_exits_without_closing_finishes_its_file(tmp_path: Path) -> None:
    # The report's "rc 1 with no message and an unfinished black-box file": the writer thread
    # is a daemon thread, so an exit without close() used to stop it wherever it was.
    d = tmp_path / "rec"
    done = subprocess.run(
        [sys.executable, "-c", EXIT_WITHOUT_CLOSE, str(d)],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert done.returncode == 1, done.stderr
    (path,) = recording_files(d)
    assert finished_file(path)
    assert len(read_recording(path).frames) == 200
