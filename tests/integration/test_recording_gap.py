"""Recording gaps: frames the black box loses leave a RECORDING_GAP marker, and replay reports
the gap instead of taking what follows from it for regressions.

The recorder runs on a simulated clock (its syncs, retries and close deadline follow it), the
frames carry simulated timestamps, and the disk is a real file whose writes a test can make
fail or hold; the only waiting is for the writer thread to get there (``wait_until``).
"""

from __future__ import annotations

import dataclasses
import errno
import io
import os
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import can
import pytest
from reference_logs import MAKER

from daemon.config.sections import Recording
from daemon.config.settings import Config, load_config
from daemon.core.frames import Decoded
from daemon.protocol.framed import GAP_FRAMES_MAX, GAP_SPAN_MAX_S, LogKind
from daemon.runtime.blackbox import BlackBoxRecorder, gap_record, gap_value_s
from daemon.runtime.blackbox_read import read_recording
from daemon.runtime.blackbox_read import recording_files as files_of
from daemon.tools.replay.run import replay
from drivers.can.codec import Codec

CODEC = Codec.from_dbc()
LOG_EVENT = CODEC.arbitration_id("LogEvent")
WHEEL = CODEC.arbitration_id("WheelCommand")
DATA = Path(__file__).resolve().parents[1] / "data"
T0_S = 5000.0  # a monotonic clock's seconds, as the service stamps frames
STEP_S = 0.001


# ------------------------------------------------------------------------------ helpers


class Clock:
    """The recorder's simulated monotonic clock."""

    def __init__(self) -> None:
        self.now_s = 100.0

    def __call__(self) -> float:
        return self.now_s

    def advance(self, dt_s: float) -> None:
        self.now_s += dt_s


class Disk:
    """Writes to the card can fail (full) or hang (held) until released."""

    def __init__(self) -> None:
        self.full = False
        self.gate = threading.Event()
        self.gate.set()
        self.waiting = 0  # writes that reached a held gate

    def hold(self) -> None:
        self.gate.clear()

    def release(self) -> None:
        self.gate.set()

    def opener(self, path: Path) -> io.RawIOBase:
        return _Raw(path, self)


class _Raw(io.RawIOBase):
    def __init__(self, path: Path, disk: Disk) -> None:
        self._f = io.FileIO(path, "xb")
        self._disk = disk

    def writable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return True

    def write(self, b: Any) -> int:
        if not self._disk.gate.is_set():
            self._disk.waiting += 1
            self._disk.gate.wait(10.0)
        if self._disk.full:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return self._f.write(b)

    def seek(self, pos: int, whence: int = 0) -> int:
        return self._f.seek(pos, whence)

    def tell(self) -> int:
        return self._f.tell()

    def fileno(self) -> int:
        return self._f.fileno()

    def close(self) -> None:
        self._f.close()
        super().close()


def frames(n: int, *, start: int = 0) -> list[can.Message]:
    """Frame ``i`` at ``T0_S + i * STEP_S``: 8 bytes naming ``i``, received, ids 0x100-0x104."""
    return [
        can.Message(
            timestamp=T0_S + i * STEP_S,
            arbitration_id=0x100 + i % 5,
            is_extended_id=False,
            data=i.to_bytes(4, "little") + bytes(4),
            is_rx=True,
        )
        for i in range(start, start + n)
    ]


def number(m: can.Message) -> int:
    return int.from_bytes(bytes(m.data[:4]), "little")


def marker(m: can.Message) -> Decoded | None:
    """``m`` decoded if it is a RECORDING_GAP marker with a good CRC and range, else None."""
    if m.arbitration_id != LOG_EVENT or m.is_extended_id or len(m.data) != 8:
        return None
    d = CODEC.decode(LOG_EVENT, bytes(m.data), 0)
    assert isinstance(d, Decoded), f"a LogEvent that fails its CRC or range: {d}"
    return d if d.values["Kind"] == LogKind.RECORDING_GAP else None


def read_back(r: BlackBoxRecorder) -> list[can.Message]:
    out: list[can.Message] = []
    for p in files_of(r.directory):
        out.extend(read_recording(p).frames)
    return out


def wait_until(pred: Callable[[], bool], timeout_s: float = 5.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.002)
    return pred()


def recorder(tmp_path: Path, fmt: str, disk: Disk, clock: Clock, **kw: Any) -> BlackBoxRecorder:
    cfg = dataclasses.replace(
        Recording(),
        directory=str(tmp_path / "rec"),
        format=fmt,
        flush_interval_s=0.05,
        queue_frames=kw.pop("queue_frames", 100),
    )
    r = BlackBoxRecorder(
        cfg, opener=disk.opener, clock=clock, retry_backoff_s=(1.0,), log_interval_s=60.0, **kw
    )
    # The writer opens the first file on its own; a test that holds the disk holds it after.
    assert r.wait_started(5.0)
    return r


def advance_until(clock: Clock, pred: Callable[[], bool], timeout_s: float = 5.0) -> bool:
    """Let simulated time run (50 ms a step) until the writer has done what ``pred`` says: its
    syncs are due by the simulated clock, whenever its thread gets there."""

    def step() -> bool:
        if pred():
            return True
        clock.advance(0.05)
        return False

    return wait_until(step, timeout_s)


def failed(r: BlackBoxRecorder, clock: Clock, dropped: int) -> None:
    """Wait until a failing sync has cost ``dropped`` frames in all and the writer has
    scheduled its retry (after the count: time must not run on before it does)."""
    assert advance_until(clock, lambda: r.stats.dropped_write_error == dropped), r.stats
    assert wait_until(lambda: r._retry_at > clock.now_s)


def sync_now(r: BlackBoxRecorder, clock: Clock, written: int) -> None:
    """Wait until ``written`` frames are durable (the sync is due after 25 ms simulated)."""
    assert advance_until(clock, lambda: r.stats.frames_written == written), r.stats


@pytest.fixture
def cleanup() -> Iterator[list[tuple[BlackBoxRecorder, Disk]]]:
    made: list[tuple[BlackBoxRecorder, Disk]] = []
    yield made
    for r, disk in made:
        disk.full = False
        disk.release()
        r.close()


FORMATS = ("blf", "asc", "log", "csv")


# --------------------------------------------------------------------------- the marker


def test_marker_fields_round_up_and_saturate() -> None:
    # Value rounds *up* to 0.1 s, so every lost frame lies within [t, t + Value].
    assert gap_value_s(10.0, 10.0) == 0.0
    assert gap_value_s(10.0, 10.0001) == 0.1
    assert gap_value_s(10.0, 10.3) == 0.3  # a whole number of tenths stays, despite float error
    assert gap_value_s(10.0, 10.31) == 0.4
    assert gap_value_s(None, 10.0) == 0.0
    assert gap_value_s(0.0, 1e9) == GAP_SPAN_MAX_S
    d = CODEC.decode(LOG_EVENT, gap_record(CODEC, 70_000, 0.0, 1e9, 17), 0)
    assert isinstance(d, Decoded)
    assert d.values == {"Kind": 6, "Code": GAP_FRAMES_MAX, "Value": pytest.approx(3276.7)}
    assert d.counter == 1


@pytest.mark.parametrize("fmt", FORMATS)
def test_a_recording_without_drops_has_no_marker(tmp_path: Path, fmt: str) -> None:
    disk, clock = Disk(), Clock()
    r = recorder(tmp_path, fmt, disk, clock, queue_frames=1000)
    sent = frames(500)
    for m in sent:
        r.record(m)
    r.close()
    back = read_back(r)
    assert [number(m) for m in back] == list(range(500))
    assert not any(m.arbitration_id == LOG_EVENT for m in back)
    s = r.stats
    assert s.gap_markers == s.gap_frames_marked == s.gap_frames_unmarked == 0


@pytest.mark.parametrize("fmt", FORMATS)
def test_a_queue_full_drop_leaves_one_marker_in_its_place(
    tmp_path: Path, fmt: str, cleanup: list[tuple[BlackBoxRecorder, Disk]]
) -> None:
    disk, clock = Disk(), Clock()
    r = recorder(tmp_path, fmt, disk, clock)
    cleanup.append((r, disk))
    sent = frames(200)
    for m in sent[:10]:
        r.record(m)
    sync_now(r, clock, 10)
    # The card hangs in the next sync: the writer is stuck there with the queue empty.
    disk.hold()
    r.record(sent[10])
    assert advance_until(clock, lambda: disk.waiting > 0)
    for m in sent[11:148]:  # 100 fill the queue, the 37 after them are dropped
        r.record(m)
    assert r.stats.dropped_queue_full == 37
    disk.release()
    assert wait_until(lambda: not r._queue)
    for m in sent[148:]:
        r.record(m)
    r.close()

    back = read_back(r)
    marks = [(i, d) for i, m in enumerate(back) if (d := marker(m)) is not None]
    assert len(marks) == 1
    at, d = marks[0]
    # In the place of frames 111-147: after 110, before 148, at the time of 111.
    assert [number(m) for m in back[:at]] == list(range(111))
    assert [number(m) for m in back[at + 1 :]] == list(range(148, 200))
    assert back[at].timestamp == pytest.approx(sent[111].timestamp, abs=1e-6)
    assert d.values["Code"] == 37
    assert d.values["Value"] == pytest.approx(gap_value_s(sent[111].timestamp, sent[147].timestamp))
    assert d.values["Value"] == pytest.approx(0.1)  # 36 ms, rounded up
    assert d.counter == 0  # the recorder's own sequence starts at 0
    if fmt != "csv":  # CSV keeps no direction
        assert not back[at].is_rx
    stamps = [m.timestamp for m in back]
    assert stamps == sorted(stamps)
    s = r.stats
    assert (s.gap_markers, s.gap_frames_marked, s.gap_frames_unmarked) == (1, 37, 0)
    assert s.frames_written == 200 - 37


def test_after_a_drop_frames_are_taken_again_only_below_half_the_queue(
    tmp_path: Path, cleanup: list[tuple[BlackBoxRecorder, Disk]]
) -> None:
    # So that a writer that keeps falling behind leaves few long gaps, not a marker between
    # nearly every two frames. The writer is held; the test takes frames out of the queue
    # itself, as the writer would, to put the queue at the lengths that matter.
    disk, clock = Disk(), Clock()
    r = recorder(tmp_path, "log", disk, clock)
    cleanup.append((r, disk))
    sent = frames(200)
    disk.hold()
    r.record(sent[0])
    assert advance_until(clock, lambda: disk.waiting > 0)
    for m in sent[1:102]:  # 100 queued, 1 dropped
        r.record(m)
    assert r.stats.dropped_queue_full == 1
    for _ in range(30):
        r._queue.popleft()
    r.record(sent[102])  # 70 queued: room, but not yet below half
    assert r.stats.dropped_queue_full == 2 and len(r._queue) == 70
    for _ in range(21):
        r._queue.popleft()
    r.record(sent[103])  # 49: taken, with the gap token before it
    assert r.stats.dropped_queue_full == 2 and len(r._queue) == 51
    for m in sent[104:153]:  # and back to the full capacity before the next drop
        r.record(m)
    assert r.stats.dropped_queue_full == 2 and len(r._queue) == 100
    r.record(sent[153])
    assert r.stats.dropped_queue_full == 3


@pytest.mark.parametrize("fmt", ["blf", "log"])
def test_a_write_error_leaves_one_marker_at_the_start_of_the_next_file(
    tmp_path: Path, fmt: str, cleanup: list[tuple[BlackBoxRecorder, Disk]]
) -> None:
    disk, clock = Disk(), Clock()
    r = recorder(tmp_path, fmt, disk, clock)
    cleanup.append((r, disk))
    sent = frames(100)
    for m in sent[:20]:
        r.record(m)
    sync_now(r, clock, 20)
    disk.full = True
    for m in sent[20:50]:  # written, but their sync fails: the file is abandoned
        r.record(m)
    failed(r, clock, 30)
    for m in sent[50:60]:  # within the retry backoff: dropped without a file
        r.record(m)
    assert wait_until(lambda: r.stats.dropped_write_error == 40)
    disk.full = False
    clock.advance(2.0)  # past the backoff: the next frame opens a fresh file
    for m in sent[60:]:
        r.record(m)
    r.close()

    first, second = files_of(r.directory)
    assert [number(m) for m in read_recording(first).frames] == list(range(20))
    records = read_recording(second).frames
    d = marker(records[0])
    assert d is not None and d.values["Code"] == 40 and d.counter == 0
    assert records[0].timestamp == pytest.approx(sent[20].timestamp, abs=1e-6)
    assert d.values["Value"] == pytest.approx(0.1)  # frames 20..59: 39 ms
    assert [number(m) for m in records[1:]] == list(range(60, 100))
    assert sum(marker(m) is not None for m in read_back(r)) == 1
    s = r.stats
    assert (s.gap_markers, s.gap_frames_marked, s.gap_frames_unmarked) == (1, 40, 0)


def test_a_marker_lost_with_its_file_is_folded_into_the_next(
    tmp_path: Path, cleanup: list[tuple[BlackBoxRecorder, Disk]]
) -> None:
    disk, clock = Disk(), Clock()
    r = recorder(tmp_path, "blf", disk, clock)
    cleanup.append((r, disk))
    sent = frames(100)
    for m in sent[:20]:
        r.record(m)
    sync_now(r, clock, 20)
    disk.full = True
    for m in sent[20:30]:
        r.record(m)
    failed(r, clock, 10)
    disk.full = False
    clock.advance(2.0)
    for m in sent[30:40]:  # a fresh file: the marker (10 lost) and frames 30-39, not yet durable
        r.record(m)
    assert wait_until(lambda: r.stats.files_written == 2 and not r._queue)
    disk.full = True  # ... and that file fails too before anything in it was durable
    failed(r, clock, 20)
    disk.full = False
    clock.advance(2.0)
    for m in sent[40:]:
        r.record(m)
    r.close()

    back = read_back(r)
    marks = [(i, d) for i, m in enumerate(back) if (d := marker(m)) is not None]
    assert len(marks) == 1  # the second file held nothing durable and was removed
    at, d = marks[0]
    assert [number(m) for m in back[:at]] == list(range(20))
    assert [number(m) for m in back[at + 1 :]] == list(range(40, 100))
    assert d.values["Code"] == 20 and back[at].timestamp == pytest.approx(sent[20].timestamp)
    # Its own counter shows that one marker before it was lost.
    assert d.counter == 1
    s = r.stats
    assert (s.gap_markers, s.gap_frames_marked, s.gap_frames_unmarked) == (1, 20, 0)


def test_drops_before_close_are_marked_as_the_last_record(
    tmp_path: Path, cleanup: list[tuple[BlackBoxRecorder, Disk]]
) -> None:
    disk, clock = Disk(), Clock()
    r = recorder(tmp_path, "blf", disk, clock)
    cleanup.append((r, disk))
    sent = frames(150)
    disk.hold()
    r.record(sent[0])
    assert advance_until(clock, lambda: disk.waiting > 0)
    for m in sent[1:]:  # 100 queued, 49 dropped, and no frame after them
        r.record(m)
    disk.release()
    r.close()
    back = read_back(r)
    assert [number(m) for m in back[:-1]] == list(range(101))
    d = marker(back[-1])
    assert d is not None and d.values["Code"] == 49
    assert back[-1].timestamp == pytest.approx(sent[101].timestamp)
    assert (r.stats.gap_markers, r.stats.gap_frames_marked) == (1, 49)


def test_losses_at_close_without_a_writable_file_are_counted_unmarked(
    tmp_path: Path, cleanup: list[tuple[BlackBoxRecorder, Disk]], caplog: pytest.LogCaptureFixture
) -> None:
    disk, clock = Disk(), Clock()
    r = recorder(tmp_path, "blf", disk, clock)
    cleanup.append((r, disk))
    sent = frames(50)
    for m in sent[:20]:
        r.record(m)
    sync_now(r, clock, 20)
    disk.full = True
    for m in sent[20:]:
        r.record(m)
    assert advance_until(clock, lambda: r.stats.dropped_write_error == 30)
    r.close()  # the disk is still full: nothing after the loss can be written
    back = read_back(r)
    assert [number(m) for m in back] == list(range(20))
    s = r.stats
    assert (s.gap_markers, s.gap_frames_marked, s.gap_frames_unmarked) == (0, 0, 30)
    assert any("left without a gap marker" in rec.getMessage() for rec in caplog.records)


# ------------------------------------------------------------------------------- replay


@pytest.fixture(scope="module")
def cfg() -> Config:
    return load_config()


@pytest.fixture(scope="module")
def stops(tmp_path_factory: pytest.TempPathFactory, cfg: Config) -> Path:
    """The scripted drive with stops, from the daemon's start (replays exactly), with a short
    joystick dropout at rest at 6 s: fault LogEvents at 6.09 s and 6.30 s."""
    d = tmp_path_factory.mktemp("gap-stops")
    path: Path = MAKER.record(
        d / "stops.blf",
        cfg,
        trace=MAKER.STOPS_TRACE,
        duration_s=MAKER.STOPS_DURATION_S,
        hooks=[(MAKER.STOPS_RELOAD_US, MAKER.reload_n4)],
        faults=("joystick-dropout@6:0.3",),
    )
    return path


def _frames(path: Path) -> list[Any]:
    return list(can.LogReader(str(path)))


def _with_gap(src: Path, dst: Path, t0_s: float, t1_s: float, *, mark: bool = True) -> Path:
    """``src`` without its frames in [t0_s, t1_s), and (``mark``) a marker in their place as
    the black box writes it."""
    lost = [m for m in _frames(src) if t0_s <= m.timestamp < t1_s]
    data = gap_record(CODEC, len(lost), lost[0].timestamp, lost[-1].timestamp, 0)
    placed = False

    def keep(m: Any) -> Any:
        nonlocal placed
        if t0_s <= m.timestamp < t1_s:
            if mark and not placed:
                placed = True
                return can.Message(
                    timestamp=lost[0].timestamp,
                    arbitration_id=LOG_EVENT,
                    data=data,
                    is_extended_id=False,
                    is_rx=False,
                )
            return None
        return m

    return MAKER.rewrite(src, dst, keep)  # type: ignore[no-any-return]


def _daemon_log_events(path: Path, t0_s: float, t1_s: float) -> list[int]:
    kinds = []
    for m in _frames(path):
        if m.arbitration_id == LOG_EVENT and t0_s <= m.timestamp < t1_s:
            v = CODEC.decode_values("LogEvent", m.data)
            assert isinstance(v, dict)
            kinds.append(int(v["Kind"]))
    return kinds


def test_replay_reports_a_gap_and_compares_again_after_it(
    stops: Path, cfg: Config, tmp_path: Path
) -> None:
    assert replay(stops, cfg).identical
    # 0.3 s lost at rest, with both fault LogEvents of the dropout in it.
    t0_s, t1_s = 6.05, 6.35
    assert _daemon_log_events(stops, t0_s, t1_s) == [LogKind.FAULT_RAISED, LogKind.FAULT_CLEARED]
    n_lost = sum(1 for m in _frames(stops) if t0_s <= m.timestamp < t1_s)

    # Without a marker the hole is reported as what it looks like: the daemon misbehaving.
    unmarked = replay(_with_gap(stops, tmp_path / "hole.blf", t0_s, t1_s, mark=False), cfg)
    assert unmarked.first_difference is not None and not unmarked.identical
    assert t0_s <= unmarked.first_difference.t_s < t1_s + 0.1
    assert unmarked.recording_gaps == []

    path = _with_gap(stops, tmp_path / "gap.blf", t0_s, t1_s)
    res = replay(path, cfg, out_dir=tmp_path / "out")
    assert res.first_difference is None, res.first_difference.describe()
    assert res.identical and res.starts_fresh
    (gap,) = res.recording_gaps
    assert gap.frames == n_lost and t0_s <= gap.t_s < t0_s + 0.011
    assert gap.span_s == pytest.approx(0.3)
    # Compared up to the gap; then not until the next point where the state is known again,
    # after the warm-up, in the next stop (10.8 s) and before the reload at 12.2 s, whose
    # LogEvent counter is compared after the two LogEvents lost in the gap. The curve from
    # 13.0 s runs under heading hold (not verifiable from a point R); the last stop (15.8 s)
    # is the next point.
    r1, r2 = res.reestablished_s
    assert t1_s + 3.0 <= r1 < 12.2 and r2 > 15.8
    assert all(t.compared for t in res.tick_log if t.t_s < t0_s)
    skipped = [t for t in res.tick_log if t0_s <= t.t_s <= r1]
    assert skipped and not any(t.compared for t in skipped)
    assert res.ticks_gap_affected == len(skipped)
    assert all(t.compared for t in res.tick_log if r1 + 0.5 < t.t_s < 13.0)
    assert all(t.compared for t in res.tick_log if t.t_s > r2 + 0.5)
    assert res.compared["LogEvent"] >= 3  # the start, the start-up clear, the reload after R
    assert res.ticks_compared + res.ticks_gap_affected + res.ticks_unverifiable == res.ticks
    text = res.summary()
    assert f"recording gaps  1 marked by the recorder, {n_lost} frames lost" in text
    assert f"frame {gap.frame_index}" in text
    assert f"gap-affected    {len(skipped)} ticks not compared" in text

    # The replayed recording lacks the same frames and keeps the mark. (Up to the gap it
    # replays identically; from R on its alive counters continue the original log's, a jump
    # in its own sequence, as in any log replayed from a point R.)
    again = replay(tmp_path / "out" / "replayed.blf", cfg)
    assert [(g.frames, g.t_s) for g in again.recording_gaps] == [(n_lost, gap.t_s)]
    assert again.first_difference is None or again.first_difference.t_s > r1
    assert all(t.compared for t in again.tick_log if t.t_s < t0_s)


def test_a_difference_after_a_gap_says_so(stops: Path, cfg: Config, tmp_path: Path) -> None:
    # A logged WheelCommand at 12.9 s (at rest in the stop compared again after the gap)
    # replaced by its predecessor (its alive counter one behind): a real difference, reported,
    # with the gap before it named in its note.
    def tamper(src: Path, dst: Path) -> Path:
        prev: list[bytes] = []

        def keep(m: Any) -> Any:
            if m.arbitration_id == WHEEL and not m.is_rx:
                if 12.9 <= m.timestamp < 12.91:
                    m.data = bytearray(prev[-1])
                prev.append(bytes(m.data))
            return m

        return MAKER.rewrite(src, dst, keep)  # type: ignore[no-any-return]

    plain = replay(tamper(stops, tmp_path / "plain.blf"), cfg).first_difference
    assert plain is not None and plain.t_s == pytest.approx(12.9, abs=0.011)
    assert "recording gap" not in plain.note
    gapped = _with_gap(stops, tmp_path / "gap.blf", 6.05, 6.35)
    d = replay(tamper(gapped, tmp_path / "tampered.blf"), cfg).first_difference
    assert d is not None and d.t_s == plain.t_s and d.message == "WheelCommand"
    assert "1 recording gap(s) before this point" in d.note and "at 6.05" in d.note
    assert "note: the log has 1 recording gap(s)" in d.describe()


def test_a_marker_at_the_end_of_a_log_is_reported_and_judges_nothing(
    stops: Path, cfg: Config, tmp_path: Path
) -> None:
    path = _with_gap(stops, tmp_path / "end.blf", 16.5, 99.0)
    res = replay(path, cfg)
    assert res.identical, res.first_difference
    (gap,) = res.recording_gaps
    assert gap.t_s == pytest.approx(16.5, abs=0.011)
    assert res.ticks_gap_affected == 0  # nothing came after it


def test_replay_of_a_black_box_queue_full_gap(
    stops: Path, cfg: Config, tmp_path: Path, cleanup: list[tuple[BlackBoxRecorder, Disk]]
) -> None:
    """End to end: the drive through the service's recorder, whose writer hangs mid-drive."""
    disk, clock = Disk(), Clock()
    r = recorder(tmp_path, "blf", disk, clock)
    cleanup.append((r, disk))
    logged = _frames(stops)
    i_hang = next(i for i, m in enumerate(logged) if m.timestamp >= 2.5)  # driving straight

    def paced(msgs: list[Any]) -> None:  # as a bus would: never far ahead of the writer
        for k, m in enumerate(msgs):
            r.record(m)
            if k % 40 == 39:
                assert wait_until(lambda: len(r._queue) < 50)

    paced(logged[:i_hang])
    sync_now(r, clock, i_hang)
    disk.hold()
    r.record(logged[i_hang])
    assert advance_until(clock, lambda: disk.waiting > 0)
    for m in logged[i_hang + 1 : i_hang + 161]:  # 100 queued, 60 dropped
        r.record(m)
    disk.release()
    assert wait_until(lambda: not r._queue)
    paced(logged[i_hang + 161 :])
    r.close()
    assert r.stats.dropped_queue_full == 60 and r.stats.gap_markers == 1

    res = replay(r.directory, cfg)
    assert res.first_difference is None, res.first_difference.describe()
    assert res.identical
    (gap,) = res.recording_gaps
    assert gap.frames == 60
    assert gap.t_s == pytest.approx(logged[i_hang + 101].timestamp, abs=1e-6)
    (r1,) = res.reestablished_s[:1]
    assert gap.t_s + 3.0 <= r1 < 7.5  # in the first stop
    assert res.ticks_gap_affected > 0
    assert res.ticks_compared + res.ticks_gap_affected + res.ticks_unverifiable == res.ticks


def test_reference_logs_show_no_gap(cfg: Config) -> None:
    res = replay(DATA / "default-route.blf", cfg)
    assert res.recording_gaps == [] and res.ticks_gap_affected == 0
    assert "gap" not in res.summary()
