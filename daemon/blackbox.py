"""The service's black-box recorder: every frame, off the control loop, rotated and bounded.

``record()`` is called from the asyncio control loop and only appends to a bounded deque (no
lock, no I/O, no clock): a full queue drops the frame and counts it. One writer thread drains
the queue in ``record()`` order into python-can's writers (BLF, ASC, candump .log, CSV) and

- makes the data durable at least every ``flush_interval_s`` while frames arrive (BLF's
  pending log container is forced out, then ``flush`` + ``os.fsync``), so a power cut loses
  at most that much;
- rotates at ``max_file_mb`` and, before each new file, deletes its own oldest files (never the
  one being written) while their total exceeds ``max_total_mb``;
- survives a failing disk (ENOSPC, EIO, EACCES ...): the file is abandoned (its durable prefix
  stays readable), frames are dropped and counted by cause and errno, the error is logged at
  most once per interval, and a fresh file is tried after a backoff. Control never waits.

File names are ``wheelassist-YYYYmmdd-HHMMSS-NNNNNN.<fmt>``: the session's start time in UTC
and a sequence number, so a sort by name is the order of recording. The file being written
already has its final name (python-can's ``SizedRotatingLogger`` writes to a fixed base name
and renames at rollover, and at start-up truncates that base name: the file that was open at a
power cut, the one a black box exists for, would be overwritten). Files are created with
``O_EXCL``: a recording is never overwritten. If the newest file on disk sorts after "now" (a
clock without RTC, or a restart within the same second) the session continues that newest
name's time and sequence, so the name order stays the recording order.

Timestamps are the daemon's monotonic seconds and are kept absolute in every format: BLF and
ASC normally store times relative to the first frame (with the absolute start only at 1 ms
resolution, and not at all for non-Unix times), so each file is started at time 0. Every file
open logs the wall-clock/monotonic anchor to the journal; BLF (as a global marker) and ASC (as
an event line) also carry it in the file. CSV does not keep the rx/tx direction.

Gaps. Every frame that was offered to ``record()`` but is not in the recording leaves a
``LogEvent`` of kind ``RECORDING_GAP`` (config/whill.dbc) in its place, written as soon as the
writer can write again: Code = frames lost (saturating at 65535), Value = seconds from the first
to the last of them rounded up to 0.1 (saturating at 3276.7), timestamp = the first lost
frame's, clamped between the frames written before and after it, so the file stays in time
order (the service stamps what it records in non-decreasing time, see
``daemon.service.Service._ingest``; BLF stores object times as offsets and readers assume they
do not go back). One marker per contiguous run of losses, whatever their causes:

- queue full: ``record()`` counts the run and, with the next frame it accepts, queues a gap
  token just before it. After a drop it accepts again only once the writer has drained the
  queue to half its capacity: a writer that keeps falling behind then leaves a few long gaps,
  one marker each, instead of a marker for nearly every frame (which would only add load);
- write error: the frames not yet durable in the abandoned file, and those dropped while no
  file could be opened, are marked at the start of the next file that opens (Code counts what
  was not known durable: a few of them may still be readable in the abandoned file's tail);
- invalid: a frame the writer cannot encode is marked before the next frame;
- at close: frames still queued when ``close()`` runs out of time are marked as the last record
  of the open file before it is finished. If no file is open then (the disk failed), or the
  file fails as it is finished, nothing more can be written: the loss is only counted
  (``gap_frames_unmarked``) and logged.

A marker that is itself lost (its file abandoned before it was durable) is folded into the
next one. Markers are the recorder's own records: their Counter is a sequence of their own
(+1 modulo 16 per marker written in the session, from 0: a value skipped is a marker lost with
its file, its losses in the next one), outside the daemon's LogEvent sequence, which
``DaemonCore`` alone advances and which replay checks; replay takes a marker as the point where
the daemon's state becomes unknown (``daemon.replay``). ``dropped_closed`` (frames offered
after ``close()``) leaves no marker: nothing is recorded after it.

Threading: ``record()`` and ``close()`` are meant to be called from one thread (the control
loop); each counter in :class:`BlackBoxStats` has a single writing thread.
"""

from __future__ import annotations

import contextlib
import dataclasses
import errno
import functools
import io
import logging
import math
import os
import re
import struct
import threading
import time
import zlib
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

import can
from can.io.asc import ASCWriter
from can.io.blf import BLFParseError, BLFWriter
from can.io.canutils import CanutilsLogWriter
from can.io.csv import CSVWriter
from can.io.generic import MessageWriter

from daemon.core import GAP_FRAMES_MAX, GAP_SPAN_MAX_S, LogKind
from daemon.logsetup import RateLimitedLog
from daemon.sections import Recording
from daemon.service import Recorder
from drivers.codec import Codec
from drivers.e2e import COUNTER_MODULO

log = logging.getLogger("wheelassist.blackbox")

FORMATS = ("blf", "asc", "log", "csv")
FILE_PREFIX = "wheelassist"
SEQ_DIGITS = 6
NAME_RE = re.compile(
    rf"^{FILE_PREFIX}-(\d{{8}}-\d{{6}})-(\d{{{SEQ_DIGITS}}})\.({'|'.join(FORMATS)})$"
)
_STAMP_FMT = "%Y%m%d-%H%M%S"
_MIB = 1024 * 1024
_BUFFER_BYTES = 64 * 1024
# The writer thread holds the GIL while it formats frames; giving it up every so many frames
# bounds the delay it can add to the control loop to well under a millisecond.
_YIELD_EVERY = 64
_CLOSE_GRACE_S = 0.5

Opener = Callable[[Path], io.RawIOBase]
LOG_EVENT = "LogEvent"


def open_exclusive(path: Path) -> io.RawIOBase:
    """The default opener: a new file, never an existing one (``O_EXCL``)."""
    return io.FileIO(path, "xb")


@functools.cache
def _default_codec() -> Codec:
    return Codec.from_dbc()


@dataclass(slots=True)
class _Gap:
    """A run of lost frames: how many, and the timestamps of the first and the last of them
    (None where no lost frame had a usable timestamp). Also the queue's gap token."""

    frames: int = 0
    first_s: float | None = None
    last_s: float | None = None

    def add(self, frames: int, first_s: float | None, last_s: float | None) -> None:
        if frames <= 0:
            return
        self.frames += frames
        # min/max, not order of arrival: a failing file's unsynced frames are counted lost
        # when it fails, after frames dropped later may already have been.
        if first_s is not None and (self.first_s is None or first_s < self.first_s):
            self.first_s = first_s
        if last_s is not None and (self.last_s is None or last_s > self.last_s):
            self.last_s = last_s

    def merge(self, other: _Gap) -> None:
        self.add(other.frames, other.first_s, other.last_s)


def _finite(value: object) -> float | None:
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    return float(value) if math.isfinite(value) else None


def _timestamp(msg: object) -> float | None:
    return _finite(getattr(msg, "timestamp", None))


def gap_value_s(first_s: float | None, last_s: float | None) -> float:
    """A RECORDING_GAP's Value: seconds from the first to the last lost frame, rounded *up* to
    the signal's 0.1 (so every lost frame lies within [timestamp, timestamp + Value]; the
    1e-6 slack absorbs the float error of a span that is a whole number of tenths), saturating."""
    if first_s is None or last_s is None or not last_s > first_s:
        return 0.0
    return min(GAP_SPAN_MAX_S, math.ceil((last_s - first_s) * 10.0 - 1e-6) / 10.0)


def gap_record(
    codec: Codec, frames: int, first_s: float | None, last_s: float | None, counter: int
) -> bytes:
    """The 8 bytes of a RECORDING_GAP LogEvent for ``frames`` lost (see config/whill.dbc)."""
    return codec.encode(
        LOG_EVENT,
        {
            "Kind": int(LogKind.RECORDING_GAP),
            "Code": min(max(frames, 0), GAP_FRAMES_MAX),
            "Value": gap_value_s(first_s, last_s),
        },
        counter % COUNTER_MODULO,
    )


@dataclass(slots=True)
class BlackBoxStats:
    """Counters for the service's status and the soak test.

    After ``close()``: ``recorded == frames_written + dropped_write_error + dropped_invalid +
    dropped_at_close``; every frame offered is in ``recorded``, ``dropped_queue_full`` or
    ``dropped_closed``; and every frame lost but ``dropped_closed`` ones is accounted for by a
    gap marker in the recording or else counted as unmarked: ``dropped_queue_full +
    dropped_write_error + dropped_invalid + dropped_at_close == gap_frames_marked +
    gap_frames_unmarked``. Markers are not frames: ``frames_written`` does not count them.
    """

    recorded: int = 0  # accepted into the queue
    dropped_queue_full: int = 0  # the writer fell behind by ``queue_frames``
    dropped_closed: int = 0  # offered after close()
    frames_written: int = 0  # durable: fsynced, or in a properly finished file
    dropped_write_error: int = 0  # lost to a failing disk (or dropped while it recovers)
    dropped_invalid: int = 0  # the writer could not encode the frame
    dropped_at_close: int = 0  # still queued when close() ran out of time
    gap_markers: int = 0  # RECORDING_GAP markers durable in the recording
    gap_frames_marked: int = 0  # lost frames those markers account for (not saturated)
    gap_frames_unmarked: int = 0  # lost frames no marker could be written for (at close)
    write_errors: dict[str, int] = field(default_factory=dict)  # by errno name
    files_written: int = 0  # files created
    files_deleted: int = 0  # own oldest files deleted for the total bound
    files_abandoned: int = 0  # created but failed before any frame was durable; removed
    bytes_written: int = 0  # durable bytes written this session
    bytes_on_disk: int = 0  # own files in the directory, as of the last rotation or flush
    flushes: int = 0
    max_flush_s: float = 0.0  # longest flush + fsync
    queue_high_water: int = 0
    current_file: str = ""
    writer_failed: bool = False  # the writer thread died (a bug): nothing is recorded


@dataclass(frozen=True, slots=True)
class RecordingContents:
    """One file read back: the frames, and whether it ended cleanly (False: a torn tail)."""

    frames: list[can.Message]
    complete: bool


def recording_files(directory: str | os.PathLike[str]) -> list[Path]:
    """The recorder's own files in ``directory``, oldest first (name order is recording order)."""
    d = Path(directory)
    return sorted((d / n for n in os.listdir(d) if NAME_RE.match(n)), key=lambda p: p.name)


def read_recording(path: str | os.PathLike[str]) -> RecordingContents:
    """Read one file, also one still being written or cut short by a power loss.

    python-can's readers take an unfinished file (BLF's header is only updated at the end and
    ``BLFReader`` reads containers to EOF regardless) but raise at a torn last object or line;
    here the frames before it are returned and ``complete`` is False.
    """
    frames: list[can.Message] = []
    torn = (BLFParseError, struct.error, zlib.error, ValueError, IndexError, UnicodeDecodeError)
    try:
        reader = can.LogReader(str(path))  # BLF reads its header here: a cut there raises
    except torn:
        return RecordingContents(frames, complete=False)
    try:
        for msg in reader:
            frames.append(msg)
    except torn:
        return RecordingContents(frames, complete=False)
    finally:
        reader.stop()
    return RecordingContents(frames, complete=True)


class _DurableFile(io.BufferedWriter):
    """A buffered file whose ``close`` makes the data durable (fsync) unless abandoned."""

    def __init__(self, raw: io.RawIOBase, buffer_size: int) -> None:
        super().__init__(raw, buffer_size)
        self.sync_on_close = True

    def sync(self) -> None:
        self.flush()
        os.fsync(self.fileno())

    def close(self) -> None:
        if self.closed:
            return
        try:
            if self.sync_on_close:
                self.sync()
        finally:
            super().close()


class _LogFile:
    """One open recording file: python-can's writer on top of a durable buffered file."""

    def __init__(self, path: Path, fmt: str, raw: io.RawIOBase, anchor: tuple[str, float]):
        self.path = path
        self.unsynced = 0  # frames handed to the writer since the last durable sync
        self.synced = 0  # records (frames and gap markers) known durable in this file
        self.unsynced_first_s: float | None = None  # timestamp of the first of ``unsynced``
        self.unsynced_markers = 0  # gap markers handed to the writer since the last sync
        self.unsynced_gap = _Gap()  # the losses those markers account for
        self.last_s: float | None = None  # timestamp of the last record handed to the writer
        self._raw = raw
        self._buf = _DurableFile(raw, _BUFFER_BYTES)
        text, mono_s = anchor
        writer: MessageWriter
        self._blf: BLFWriter | None = None
        if fmt == "blf":
            blf = BLFWriter(self._buf)
            # Object times are stored relative to start_timestamp; from 0 they are absolute.
            blf.start_timestamp = 0.0
            blf.log_event(text, mono_s)
            self._blf = writer = blf
        else:
            # write_through: each line goes straight to the byte buffer, so tell() is the size.
            stream = io.TextIOWrapper(self._buf, encoding="utf-8", newline="\n", write_through=True)
            if fmt == "asc":
                asc = ASCWriter(stream)
                # The first event fixes the measurement start; at 0 times stay absolute.
                asc.log_event(text, 0.0)
                writer = asc
            elif fmt == "log":
                writer = CanutilsLogWriter(stream, channel="can0")
            else:
                writer = CSVWriter(stream)
        self.writer = writer

    def write(self, msg: can.Message) -> None:
        self.writer.on_message_received(msg)
        t = msg.timestamp
        if not self.unsynced:
            self.unsynced_first_s = t
        self.unsynced += 1
        self.last_s = t

    def write_marker(self, msg: can.Message, gap: _Gap) -> None:
        self.writer.on_message_received(msg)
        self.unsynced_markers += 1
        self.unsynced_gap.merge(gap)
        self.last_s = msg.timestamp

    @property
    def dirty(self) -> bool:
        return bool(self.unsynced or self.unsynced_markers)

    def lost(self) -> _Gap:
        """What is lost if the file is abandoned now: its frames not yet durable, and the
        losses its markers not yet durable stood for."""
        gap = _Gap()
        gap.add(self.unsynced, self.unsynced_first_s, self.last_s)
        gap.merge(self.unsynced_gap)
        return gap

    def size(self) -> int:
        if self._blf is not None:
            return self._blf.file_size()  # on disk plus the uncompressed pending container
        return self._buf.tell()

    def sync(self) -> tuple[int, int, int]:
        """Make everything written so far durable; returns how many frames and gap markers
        became so, and how many lost frames those markers account for."""
        if self._blf is not None:
            # BLFWriter only writes a container when 128 KiB are pending; force it out.
            self._blf._flush()
        self._buf.sync()
        return self._settle()

    def finish(self) -> tuple[int, int, int]:
        """Complete the file (BLF header, ASC trailer), make it durable and close it."""
        self.writer.stop()
        return self._settle()

    def _settle(self) -> tuple[int, int, int]:
        settled = (self.unsynced, self.unsynced_markers, self.unsynced_gap.frames)
        self.synced += self.unsynced + self.unsynced_markers
        self.unsynced = self.unsynced_markers = 0
        self.unsynced_first_s = None
        if self.unsynced_gap.frames:
            self.unsynced_gap = _Gap()
        return settled

    def forget_unsynced(self) -> None:
        """The unsynced records were counted as lost (the file is being abandoned)."""
        self.unsynced = self.unsynced_markers = 0
        self.unsynced_first_s = None
        self.unsynced_gap = _Gap()

    def abandon(self) -> None:
        """Close without trying to make anything more durable; never raises."""
        self._buf.sync_on_close = False
        with contextlib.suppress(Exception):
            self._buf.close()
        with contextlib.suppress(Exception):
            self._raw.close()


def _errno_name(exc: OSError) -> str:
    if exc.errno is not None:
        return errno.errorcode.get(exc.errno, f"errno{exc.errno}")
    return type(exc).__name__


def _stamp(t_s: float) -> str:
    return datetime.fromtimestamp(t_s, UTC).strftime(_STAMP_FMT)


def _stamp_after(stamp: str, t_s: float) -> str:
    """A stamp for a new session that sorts after ``stamp`` and is ``t_s`` if that does."""
    then = datetime.strptime(stamp, _STAMP_FMT).replace(tzinfo=UTC).timestamp()
    return _stamp(max(t_s, then + 1.0))


class BlackBoxRecorder(Recorder):
    """Records frames to rotating, size-bounded python-can logs without ever blocking.

    Raises ``OSError`` if the directory cannot be created or its first file cannot be created,
    and ``ValueError`` for a configuration outside what the loader allows.
    """

    def __init__(
        self,
        config: Recording,
        *,
        clock: Callable[[], float] = time.monotonic,
        wall_clock: Callable[[], float] = time.time,
        opener: Opener = open_exclusive,
        retry_backoff_s: tuple[float, ...] = (1.0, 2.0, 5.0, 10.0, 30.0),
        log_interval_s: float = 30.0,
        close_timeout_s: float = 2.0,
        codec: Codec | None = None,
    ) -> None:
        if config.format not in FORMATS:
            raise ValueError(f"recording.format {config.format!r}: use one of {FORMATS}")
        numbers = (config.max_file_mb, config.max_total_mb, config.flush_interval_s)
        if not all(math.isfinite(x) and x > 0 for x in numbers) or config.queue_frames < 1:
            raise ValueError(f"recording: sizes, interval and queue must be positive: {config}")
        if not retry_backoff_s or min(retry_backoff_s) < 0:
            raise ValueError("retry_backoff_s: at least one non-negative delay")
        self.config = config
        self.directory = Path(config.directory)
        self.stats = BlackBoxStats()
        self._fmt = config.format
        self._clock = clock
        self._wall_clock = wall_clock
        self._opener = opener
        self._backoff_s = retry_backoff_s
        self._close_timeout_s = close_timeout_s
        self._max_file_bytes = max(1, round(config.max_file_mb * _MIB))
        self._max_total_bytes = max(1, round(config.max_total_mb * _MIB))
        self._capacity = config.queue_frames
        self._poll_s = min(0.05, config.flush_interval_s / 4)
        # A frame waits up to one poll to be written and the due sync up to one more.
        self._sync_after_s = config.flush_interval_s - 2 * self._poll_s
        self._queue: deque[can.Message | _Gap] = deque()
        # record() drops at this queue length: the capacity, and half of it after a drop until
        # a frame is accepted again (the hysteresis of the module docstring).
        self._limit = self._capacity
        self._resume_below = max(1, self._capacity // 2)
        # The control loop's run of queue-full drops not yet queued as a gap token.
        self._lost_n = 0
        self._lost_first_s: object = None
        self._lost_last_s: object = None
        # The writer's losses since the last record it wrote: the next gap marker.
        self._pending = _Gap()
        self._gap_counter = 0
        self._codec = codec if codec is not None else _default_codec()
        self._log_id = self._codec.arbitration_id(LOG_EVENT)
        self._closing = False
        self._closed = False
        self._close_deadline = math.inf
        self._wake = threading.Event()
        self._errlog = RateLimitedLog(log, log_interval_s, clock)
        self._file: _LogFile | None = None
        self._dirty_since = 0.0
        self._retry_at = 0.0
        self._retry_i = 0
        self._closed_bytes = 0
        self._queue_drops_seen = 0

        self.directory.mkdir(parents=True, exist_ok=True)
        # Own finished files, oldest first, with their sizes: the candidates for deletion.
        self._files: deque[tuple[Path, int]] = deque()
        self._files_bytes = 0
        for p in recording_files(self.directory):
            with contextlib.suppress(OSError):
                self._add_finished(p, p.stat().st_size)
        self._stamp, self._seq = self._session_name()
        self._open_next(strict=True)
        self._thread = threading.Thread(target=self._run, name="wheelassist-blackbox", daemon=True)
        self._thread.start()

    # ------------------------------------------------------------- the control loop's side

    def record(self, msg: can.Message) -> None:
        """Queue ``msg`` for writing; never blocks, never raises. The recorder owns ``msg``."""
        try:
            if self._closing:
                self.stats.dropped_closed += 1
                return
            q = self._queue
            n = len(q)
            if n >= self._limit:
                self.stats.dropped_queue_full += 1
                self._limit = self._resume_below
                t = getattr(msg, "timestamp", None)
                if not self._lost_n:
                    self._lost_first_s = t
                self._lost_n += 1
                self._lost_last_s = t
                return
            if self._lost_n:
                self._queue_gap()
            q.append(msg)
            self.stats.recorded += 1
            if n >= self.stats.queue_high_water:
                self.stats.queue_high_water = n + 1
        except Exception:  # try is free on the hot path; contextlib.suppress is not
            pass

    def _queue_gap(self) -> None:
        """The run of drops ends here: a token in its place, for the writer to mark."""
        self._queue.append(
            _Gap(self._lost_n, _finite(self._lost_first_s), _finite(self._lost_last_s))
        )
        self._lost_n = 0
        self._lost_first_s = self._lost_last_s = None
        self._limit = self._capacity

    def snapshot(self) -> BlackBoxStats:
        """A copy of the counters, safe to read while the writer runs."""
        return dataclasses.replace(self.stats, write_errors=dict(self.stats.write_errors))

    def close(self, timeout_s: float | None = None) -> None:
        """Drain the queue (for at most ``timeout_s``), finish the file, stop the thread."""
        if self._closed:
            return
        self._closed = True
        if self._lost_n:
            # Drops with no frame after them: the writer marks them at the end.
            with contextlib.suppress(Exception):
                self._queue_gap()
        wait_s = self._close_timeout_s if timeout_s is None else timeout_s
        self._close_deadline = self._clock() + wait_s
        self._closing = True
        self._wake.set()
        self._thread.join(wait_s + _CLOSE_GRACE_S)
        if self._thread.is_alive():
            log.error(
                "black-box writer still busy %.1f s after close (disk stalled?): "
                "the last file may be unfinished",
                wait_s + _CLOSE_GRACE_S,
            )

    # ---------------------------------------------------------------------- writer thread

    def _run(self) -> None:
        try:
            while True:
                closing = self._closing
                self._drain()
                self._report_queue_drops()
                if closing:
                    break
                self._maybe_sync()
                self._wake.wait(self._poll_s)
            self._close_gaps()
        except Exception:
            self.stats.writer_failed = True
            log.exception("black-box writer failed; recording stopped")
            if self._file is not None:
                self._file.abandon()

    def _close_gaps(self) -> None:
        """At close: what is still queued is lost; mark every loss as the open file's last
        record, then finish it. Without a file (or if finishing fails) only count it."""
        q = self._queue
        left = 0
        pending = self._pending
        while q:
            item = q.popleft()
            if isinstance(item, _Gap):
                pending.merge(item)
            else:
                left += 1
                t = _timestamp(item)
                pending.add(1, t, t)
        if left:
            self.stats.dropped_at_close += left
            log.error("black-box close: %d frames not written in time", left)
        f = self._file
        if self._pending.frames and f is not None:
            self._write_gap(f, None)
        f = self._file
        if f is not None:
            self._file = None
            self._retire(f, None)
        gap = self._pending
        if gap.frames:
            self.stats.gap_frames_unmarked += gap.frames
            self._pending = _Gap()
            first = "?" if gap.first_s is None else f"{gap.first_s:.6f}"
            log.error(
                "black-box close: %d lost frames (from t = %s s) left without a gap marker: "
                "no file could be written",
                gap.frames,
                first,
            )

    def _drain(self) -> None:
        q = self._queue
        n = 0
        while q:
            if self._closing and n % 256 == 0 and self._clock() > self._close_deadline:
                return
            item = q.popleft()
            if isinstance(item, _Gap):
                self._pending.merge(item)
                continue
            self._write(item)
            n += 1
            if n % _YIELD_EVERY == 0:
                time.sleep(0)
                self._maybe_sync()
                self._report_queue_drops()

    def _write(self, msg: can.Message) -> None:
        f = self._file
        if f is None and (self._clock() < self._retry_at or (f := self._open_next()) is None):
            self._lose_to_write_error(msg)
            return
        assert f is not None
        if self._pending.frames and not self._write_gap(f, _timestamp(msg)):
            self._lose_to_write_error(msg)
            return
        try:
            f.write(msg)
        except OSError as exc:
            self._lose_to_write_error(msg)
            self._fail(exc)
            return
        except Exception as exc:
            self.stats.dropped_invalid += 1
            t = _timestamp(msg)
            self._pending.add(1, t, t)
            self._errlog.log(logging.WARNING, "invalid", f"black box: frame not recordable: {exc}")
            return
        if f.unsynced == 1 and not f.unsynced_markers:
            self._dirty_since = self._clock()
        if f.size() >= self._max_file_bytes:
            self._file = None
            ok = self._retire(f, None)
            if ok:
                self._open_next()
            else:
                self._schedule_retry()

    def _lose_to_write_error(self, msg: can.Message) -> None:
        self.stats.dropped_write_error += 1
        t = _timestamp(msg)
        self._pending.add(1, t, t)

    def _write_gap(self, f: _LogFile, next_s: float | None) -> bool:
        """Write the pending losses' marker into ``f``, before a frame at ``next_s`` (None: as
        the file's last record). False if the file failed: it is retired and the losses stay
        pending (with the file's own)."""
        gap = self._pending
        # The first lost frame's time, kept between the records around it: time order.
        t = gap.first_s if gap.first_s is not None else next_s
        if t is None:
            t = f.last_s if f.last_s is not None else self._clock()
        if next_s is not None and t > next_s:
            t = next_s
        if f.last_s is not None and t < f.last_s:
            t = f.last_s
        data = gap_record(self._codec, gap.frames, gap.first_s, gap.last_s, self._gap_counter)
        marker = can.Message(
            timestamp=t, arbitration_id=self._log_id, data=data, is_extended_id=False, is_rx=False
        )
        try:
            f.write_marker(marker, gap)
        except OSError as exc:
            self._fail(exc)
            return False
        self._gap_counter = (self._gap_counter + 1) % COUNTER_MODULO
        self._pending = _Gap()
        if f.unsynced_markers == 1 and not f.unsynced:
            self._dirty_since = self._clock()
        self._errlog.log(
            logging.WARNING,
            "gap",
            f"black box: recording gap marked in {f.path.name}: {gap.frames} frames lost "
            f"from t = {t:.6f} s",
        )
        return True

    def _settled(self, counts: tuple[int, int, int]) -> None:
        frames, markers, gap_frames = counts
        self.stats.frames_written += frames
        self.stats.gap_markers += markers
        self.stats.gap_frames_marked += gap_frames

    def _report_queue_drops(self) -> None:
        dropped = self.stats.dropped_queue_full
        if dropped != self._queue_drops_seen:
            self._errlog.log(
                logging.WARNING,
                "queue_full",
                f"black box: queue full ({self._capacity} frames), "
                f"{dropped - self._queue_drops_seen} more frames dropped (disk too slow?)",
            )
            self._queue_drops_seen = dropped

    def _maybe_sync(self) -> None:
        f = self._file
        if f is None or not f.dirty:
            return
        t0 = self._clock()
        if t0 - self._dirty_since < self._sync_after_s:
            return
        try:
            counts = f.sync()
        except OSError as exc:
            self._fail(exc)
            return
        dt = self._clock() - t0
        self.stats.flushes += 1
        self._settled(counts)
        self.stats.max_flush_s = max(self.stats.max_flush_s, dt)
        size = f.size()
        self.stats.bytes_written = self._closed_bytes + size
        self.stats.bytes_on_disk = self._files_bytes + size
        self._retry_i = 0

    def _fail(self, exc: OSError) -> None:
        f = self._file
        self._file = None
        if f is not None:
            self._retire(f, exc)
        self._schedule_retry()

    def _schedule_retry(self) -> None:
        delay = self._backoff_s[min(self._retry_i, len(self._backoff_s) - 1)]
        self._retry_i += 1
        self._retry_at = self._clock() + delay

    def _note_error(self, exc: OSError, what: str, *, dropping: bool = True) -> None:
        name = _errno_name(exc)
        self.stats.write_errors[name] = self.stats.write_errors.get(name, 0) + 1
        then = "; frames are dropped and counted until a fresh file works" if dropping else ""
        self._errlog.log(logging.ERROR, f"oserror:{name}", f"black box: {what} failed: {exc}{then}")

    def _add_finished(self, path: Path, size: int) -> None:
        self._files.append((path, size))
        self._files_bytes += size
        self.stats.bytes_on_disk = self._files_bytes

    def _retire(self, f: _LogFile, exc: OSError | None) -> bool:
        """Close ``f``: finish it if ``exc`` is None, else (or if finishing fails) abandon it,
        counting its frames not yet durable as dropped (and, with the losses its markers not
        yet durable stood for, as the next gap). True if it finished properly."""
        self.stats.current_file = ""
        if exc is None:
            try:
                self._settled(f.finish())
            except OSError as e:
                exc = e
        if exc is not None:
            self._note_error(exc, f"writing {f.path.name}")
            self.stats.dropped_write_error += f.unsynced
            self._pending.merge(f.lost())
            f.forget_unsynced()
            f.abandon()
        if exc is not None and f.synced == 0:
            # Nothing durable in it: keeping it would leave one empty file per retry.
            with contextlib.suppress(OSError):
                f.path.unlink()
            self.stats.files_abandoned += 1
            return False
        try:
            size = f.path.stat().st_size
        except OSError:
            size = 0
        self._add_finished(f.path, size)
        self._closed_bytes += size
        self.stats.bytes_written = self._closed_bytes
        return exc is None

    # ------------------------------------------------------------------- files and names

    def _session_name(self) -> tuple[str, int]:
        now = _stamp(self._wall_clock())
        if not self._files:
            return now, 0
        m = NAME_RE.match(self._files[-1][0].name)
        assert m is not None
        stamp, seq = m.group(1), int(m.group(2))
        if stamp < now:
            return now, 0
        if stamp > now:
            log.warning(
                "black box: newest recording %s is later than the clock (%s UTC); "
                "continuing its name so that name order stays recording order",
                self._files[-1][0].name,
                now,
            )
        return stamp, seq

    def _next_path(self) -> Path:
        self._seq += 1
        if self._seq >= 10**SEQ_DIGITS:
            self._stamp = _stamp_after(self._stamp, self._wall_clock())
            self._seq = 1
        name = f"{FILE_PREFIX}-{self._stamp}-{self._seq:0{SEQ_DIGITS}d}.{self._fmt}"
        return self.directory / name

    def _prune(self) -> None:
        """Delete own oldest files while their total exceeds the bound (the open one is not
        in the list: it is never deleted)."""
        while self._files and self._files_bytes > self._max_total_bytes:
            path, size = self._files[0]
            try:
                path.unlink()
            except FileNotFoundError:
                pass
            except OSError as exc:
                self._note_error(exc, f"deleting {path.name}", dropping=False)
                break
            else:
                self.stats.files_deleted += 1
            self._files.popleft()
            self._files_bytes -= size
        self.stats.bytes_on_disk = self._files_bytes

    def _open_next(self, *, strict: bool = False) -> _LogFile | None:
        """Start the next file; on failure note it and schedule a retry (``strict``: raise)."""
        self._prune()
        # Someone may have removed the directory under us; its creation errors show at open.
        with contextlib.suppress(OSError):
            self.directory.mkdir(parents=True, exist_ok=True)
        for _ in range(100):
            path = self._next_path()
            mono_s = self._clock()
            wall = datetime.fromtimestamp(self._wall_clock(), UTC).isoformat(
                timespec="milliseconds"
            )
            anchor = f"wheelassist black box: wall clock {wall} = monotonic {mono_s:.6f} s"
            try:
                raw = self._opener(path)
            except FileExistsError:
                continue
            except OSError as exc:
                if strict:
                    raise
                self._note_error(exc, f"creating {path.name}")
                self._schedule_retry()
                return None
            f: _LogFile | None = None
            try:
                f = _LogFile(path, self._fmt, raw, (anchor, mono_s))
                # From its first moment on disk the file is a valid, readable log (BLF header).
                f.sync()
            except OSError as exc:
                if f is not None:
                    f.abandon()
                with contextlib.suppress(Exception):
                    raw.close()
                with contextlib.suppress(OSError):
                    path.unlink()
                if strict:
                    raise
                self.stats.files_abandoned += 1
                self._note_error(exc, f"starting {path.name}")
                self._schedule_retry()
                return None
            self._sync_directory()
            self._file = f
            self.stats.files_written += 1
            self.stats.current_file = str(path)
            log.info("recording to %s (%s)", path, anchor)
            return f
        taken = FileExistsError(errno.EEXIST, f"100 names in a row taken in {self.directory}")
        if strict:
            raise taken
        self._note_error(taken, f"naming a file in {self.directory}")
        self._schedule_retry()
        return None

    def _sync_directory(self) -> None:
        """Make the new file's directory entry durable too, not only its contents."""
        try:
            fd = os.open(self.directory, os.O_RDONLY)
        except OSError:
            return
        try:
            os.fsync(fd)
        except OSError:
            pass
        finally:
            os.close(fd)
