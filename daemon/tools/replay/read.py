"""Reading recordings for ``daemon.tools.replay.run``: bounded, resynchronising, and open about
damage.

Replay is the project's regression oracle, so reading a log must never hide what it skipped.
Guarantees: only a regular file (or a gzipped one) of a known suffix, or a directory of them, is
opened (a device, FIFO or socket is refused first); no record is read unbounded
(``MAX_LINE_BYTES``, ``MAX_BLF_OBJECT_BYTES``, ``MAX_BLF_CONTAINER_BYTES``); every damaged
record is reported (``Damage``) and reading resynchronises where the format allows, a file that
cannot be resynchronised is marked ``unresynced``; a directory is one recording, its black-box
files in name order with each discontinuity (new session, deleted files) marked, and every
other file in it reported as foreign. The rules in full: docs/replay.md, "Reading".
"""

from __future__ import annotations

import gzip
import itertools
import re
import stat
import struct
import zlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO, cast

import can
from can.io.asc import ASCReader
from can.io.blf import (
    LOG_CONTAINER,
    LOG_CONTAINER_STRUCT,
    NO_COMPRESSION,
    OBJ_HEADER_BASE_STRUCT,
    ZLIB_DEFLATE,
    BLFParseError,
    BLFReader,
)
from can.io.canutils import CanutilsLogReader
from can.io.csv import CSVReader
from can.io.trc import TRCReader

from daemon.runtime.blackbox_names import NAME_RE, continues, session_stamp
from daemon.runtime.recorder import MF4_SUFFIX
from daemon.tools.replay.blfobjects import BlfObjects

READABLE_SUFFIXES = (".blf", ".asc", ".log", ".csv", ".trc", MF4_SUFFIX)
"""What replay reads: python-can's readers. Not ``.txt``, which python-can writes (its Printer,
``daemon.runtime.recorder.LOG_SUFFIXES``) but cannot read back; ``.mf4`` needs asammdf."""
LINE_FORMATS = (".csv", ".asc", ".log")
MAX_LINE_BYTES = 4096
MAX_BLF_OBJECT_BYTES = 16 * 1024 * 1024
MAX_BLF_CONTAINER_BYTES = 16 * 1024 * 1024
MAX_BLF_HEADER_BYTES = 64 * 1024
MAX_BAD_RUN = 100
MAX_DAMAGE_PER_FILE = 1000
DAMAGE_KEPT = 20  # damage reports kept per replay (all are counted)
PEEK_FRAMES = 10_000
_SCAN_CHUNK = 64 * 1024
_SKIPPED_KEPT = 64  # lines kept between two frames (a header, or lines ASC's reader skips)
_SIGNATURE = b"LOBJ"
_TORN = (struct.error, zlib.error, ValueError, IndexError, UnicodeDecodeError, EOFError)
_ASC_BENIGN = re.compile(
    r"^(?:|date\s.*|base\s.*|(?:no\s+)?internal\s+events\s+logged.*|//.*"
    r"|begin\s+triggerblock.*|end\s+triggerblock\s*"
    r"|\d+\.\d+\s+(?!\d|canfd\b)\S.*)$",
    re.IGNORECASE,
)
"""Lines an ASC file may hold besides frames: header, comments, trigger block, and events
(a time and a text that is no channel: "Start of measurement", the black box's anchor)."""


class LogPathError(ValueError):
    """A path replay cannot read as a log: the message says why (CLI exit 2)."""


@dataclass(frozen=True, slots=True)
class Damage:
    """A damaged record mid-file: ``where`` is "line N" or "byte N"; ``resynced``: reading
    went on at the next good record."""

    file: str
    where: str
    reason: str
    resynced: bool

    def describe(self) -> str:
        then = "resynchronised after it" if self.resynced else "cannot resynchronise"
        return f"{self.file}: {self.where}: {self.reason} ({then})"


class _UnresyncableError(Exception):
    """Reading this file cannot go on (the message says why)."""


class _BadLineError(ValueError):
    """One line that is not a record (too long)."""


# --------------------------------------------------------------------------- paths


def base_suffix(path: Path) -> str:
    """The format suffix, lower case, under a ``.gz``."""
    suffixes = [s.lower() for s in path.suffixes]
    if suffixes and suffixes[-1] == ".gz":
        suffixes = suffixes[:-1]
    return suffixes[-1] if suffixes else ""


def _kind(mode: int) -> str:
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    if stat.S_ISFIFO(mode):
        return "a FIFO"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"


def check_log_file(path: Path) -> None:
    """LogPathError unless ``path`` is a regular file of a readable format (never opened)."""
    try:
        mode = path.stat().st_mode
    except OSError as exc:
        raise LogPathError(f"{path}: {exc.strerror or exc}") from None
    if not stat.S_ISREG(mode):
        raise LogPathError(f"{path}: {_kind(mode)}, not a log file")
    if base_suffix(path) not in READABLE_SUFFIXES:
        raise LogPathError(
            f"{path}: unknown log format (use {' '.join(READABLE_SUFFIXES)}, or .gz of one)"
        )


def size_of(path: Path) -> int:
    try:
        return path.stat().st_size
    except OSError:
        return 0


@dataclass(slots=True)
class FilePlan:
    """The files of a recording in replay order. ``time_resets``: indices of files that do not
    continue the file before them (a new black-box session, or files missing: a gap, and the
    clock may start again lower); ``missing``: where black-box files are missing, and
    ``gaps_before`` their indices, ``new_sessions`` those of them that begin another session (the
    daemon restarted there, its state starts afresh). ``foreign``: log files of the
    directory left out, each with why."""

    files: list[Path]
    foreign: list[str] = field(default_factory=list)
    time_resets: set[int] = field(default_factory=set)
    missing: list[str] = field(default_factory=list)
    gaps_before: set[int] = field(default_factory=set)
    new_sessions: set[int] = field(default_factory=set)


def plan_files(
    path: Path, own_ids: frozenset[int], is_start: Callable[[Any], bool] | None = None
) -> FilePlan:
    """The recording at ``path`` (module docstring: Paths, Directories); LogPathError if there
    is none. ``own_ids``: the daemon's identifiers; ``is_start``: whether a frame is the
    daemon's start (DAEMON_START/START_FRESH), which a new black-box session begins with."""
    try:
        is_dir = path.is_dir()
    except OSError as exc:
        raise LogPathError(f"{path}: {exc}") from None
    if not is_dir:
        check_log_file(path)
        return FilePlan([path])
    candidates = _candidates(path)
    plan = FilePlan([])
    black_box = [p for p in candidates if NAME_RE.match(p.name)]
    keyed: list[tuple[float, str, Path]] = []
    for p in candidates:
        if black_box and p not in black_box:
            plan.foreign.append(f"{p.name}: not a black-box file of this recording")
            continue
        first_s, ours, empty = _peek(p, own_ids)
        if not ours and not (empty and p in black_box):  # an empty black-box file is torn
            plan.foreign.append(f"{p.name}: not a wheelassist recording (no daemon frame)")
            continue
        keyed.append((first_s if not black_box else 0.0, p.name, p))
    plan.files = [p for _, _, p in sorted(keyed)]
    if black_box:
        _check_sessions(plan, is_start)
    if not plan.files:
        raise LogPathError(f"{path}: no wheelassist recording in this directory")
    return plan


def _candidates(directory: Path) -> list[Path]:
    """The directory's regular files of a readable format, in name order."""
    found: list[Path] = []
    for p in sorted(directory.iterdir()):
        if base_suffix(p) not in READABLE_SUFFIXES:
            continue
        try:
            check_log_file(p)
        except LogPathError:
            continue
        found.append(p)
    if not found:
        raise LogPathError(f"{directory}: no log files in this directory")
    return found


def _check_sessions(plan: FilePlan, is_start: Callable[[Any], bool] | None) -> None:
    """Black-box files in name order. A file continues the one before it when it is of the
    same session (stamp) with the next sequence number. Where it does not, frames are missing
    or a new session begins: a new session opens with the daemon's start; one that does not
    had its first files deleted (the recorder deletes its oldest files to make room, keeping
    those with a stop longer, so any file may be missing). Either way the state is unknown
    there (replay re-establishes it, a gap) and the clock may start again lower."""
    for i in range(1, len(plan.files)):
        prev, p = plan.files[i - 1].name, plan.files[i].name
        if continues(prev, p):
            continue
        plan.time_resets.add(i)
        if is_start is None or not _opens_with(plan.files[i], is_start):
            plan.missing.append(f"before {p}: files missing (a gap: the state is re-established)")
            plan.gaps_before.add(i)
            if session_stamp(prev) != session_stamp(p):
                plan.new_sessions.add(i)


def _opens_with(path: Path, is_start: Callable[[Any], bool]) -> bool:
    frames = FileFrames(path)
    try:
        return any(is_start(m) for m in itertools.islice(frames, PEEK_FRAMES))
    finally:
        frames.close()


def _peek(path: Path, own_ids: frozenset[int]) -> tuple[float, bool, bool]:
    """The first frame's time, whether a daemon frame comes within ``PEEK_FRAMES``, and
    whether the file holds no frame at all."""
    first_s = float("inf")
    frames = FileFrames(path)
    for n, msg in enumerate(frames):
        if n == 0:
            first_s = msg.timestamp
        if msg.arbitration_id in own_ids and not msg.is_extended_id:
            frames.close()
            return first_s, True, False
        if n >= PEEK_FRAMES:
            break
    frames.close()
    return first_s, False, first_s == float("inf")


# --------------------------------------------------------------------------- files


def _open_binary(path: Path) -> BinaryIO:
    if path.suffix.lower() == ".gz":
        return cast(BinaryIO, gzip.GzipFile(path, "rb"))  # a BinaryIO in all but its stub
    return path.open("rb")


class _Lines:
    """A text log's lines for one of python-can's readers: numbered, each at most
    ``MAX_LINE_BYTES``, decoded as UTF-8; ``prefix`` lines (a header to restart a reader with)
    come first and are not counted. ``skipped`` keeps the lines read since ``mark()``."""

    def __init__(self, raw: BinaryIO) -> None:
        self.raw = raw
        self.lineno = 0
        self.prefix: list[str] = []
        self.skipped: list[tuple[int, str]] = []
        self.first_line = ""
        self._pushback = b""

    def __iter__(self) -> _Lines:
        return self

    def __next__(self) -> str:
        if self.prefix:
            return self.prefix.pop(0)
        line = self._pushback + self.raw.readline(MAX_LINE_BYTES + 1 - len(self._pushback))
        self._pushback = b""
        if not line:
            raise StopIteration
        self.lineno += 1
        if self.lineno == 1:
            self.first_line = line[:MAX_LINE_BYTES].decode("utf-8", "replace")
        if len(line) > MAX_LINE_BYTES and not line.endswith(b"\n"):
            self._skip_rest()
            raise _BadLineError(f"a line longer than {MAX_LINE_BYTES} bytes")
        if not line.endswith(b"\n") and self.at_end():
            # Every writer ends its lines: the last one without an end was cut off.
            raise _BadLineError("the last line has no line end (cut off)")
        text = line.decode("utf-8")
        if len(self.skipped) >= _SKIPPED_KEPT:  # bounded; the newest line is always kept
            del self.skipped[_SKIPPED_KEPT // 2]
        self.skipped.append((self.lineno, text))
        return text

    def _skip_rest(self) -> None:
        skipped = 0
        while True:
            chunk = self.raw.readline(MAX_LINE_BYTES)
            if not chunk or chunk.endswith(b"\n"):
                return
            skipped += len(chunk)
            if skipped > MAX_BAD_RUN * MAX_LINE_BYTES:
                raise _UnresyncableError(f"line {self.lineno}: no line end within {skipped} bytes")

    def mark(self) -> None:
        self.skipped.clear()

    def at_end(self) -> bool:
        if self.prefix or self._pushback:
            return False
        self._pushback = self.raw.read(1)
        return not self._pushback

    def close(self) -> None:
        """python-can's readers close their file at the end; the owner closes ``raw``."""


def _text_reader(suffix: str, lines: _Lines) -> Any:
    src: Any = lines
    if suffix == ".csv":
        return CSVReader(src)
    if suffix == ".asc":
        return ASCReader(src)
    if suffix == ".log":
        return CanutilsLogReader(src)
    return TRCReader(src)


class FileFrames:
    """The frames of one file (module docstring). After iteration ``why`` says why the file
    ended early (its tear, or that it could not be resynchronised; None: read to its end),
    ``unresynced`` whether damage stopped it, and ``damage`` lists its damaged records."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.why: str | None = None
        self.unresynced = False
        self.damage: list[Damage] = []
        self.damage_count = 0
        self.raw: BinaryIO | None = None
        self._closed = False
        self._blf_lost = False  # BLF: the last container was lost

    def close(self) -> None:
        self._closed = True
        if self.raw is not None:
            self.raw.close()
            self.raw = None

    def position(self) -> int:
        raw = self.raw
        if raw is None:
            return 0
        try:
            return raw.tell()
        except (OSError, ValueError):
            return 0

    def __iter__(self) -> Iterator[Any]:
        suffix = base_suffix(self.path)
        try:
            self.raw = _open_binary(self.path)
        except OSError as exc:
            self.why = f"cannot open ({exc.strerror or exc})"
            return
        try:
            if suffix == ".blf":
                yield from self._blf()
            elif suffix in (*LINE_FORMATS, ".trc"):
                yield from self._text(suffix)
            else:
                yield from self._other()
        except _UnresyncableError as exc:
            self._damaged(str(exc), "", resynced=False)
        except (OSError, EOFError, zlib.error) as exc:  # a gzip stream cut short, an I/O error
            self.why = f"unreadable ({type(exc).__name__}: {exc})"
        finally:
            self.close()

    def _damaged(self, where: str, reason: str, *, resynced: bool) -> None:
        self.damage_count += 1
        if len(self.damage) < DAMAGE_KEPT:
            self.damage.append(
                Damage(file=self.path.name, where=where, reason=reason, resynced=resynced)
            )
        if not resynced:
            self.unresynced = True
            self.why = f"cannot resynchronise ({where}{': ' if reason else ''}{reason})"
            return
        if self.damage_count > MAX_DAMAGE_PER_FILE:
            raise _UnresyncableError(f"more than {MAX_DAMAGE_PER_FILE} damaged records")

    # ------------------------------------------------------------------ text formats

    def _text(self, suffix: str) -> Iterator[Any]:
        assert self.raw is not None
        lines = _Lines(self.raw)
        header: list[str] = []  # what a restarted reader is given first
        bad_run = 0
        while True:
            reader = _text_reader(suffix, lines)
            lines.mark()
            try:
                for msg in reader:
                    if suffix == ".asc":
                        header = header or [t for _, t in lines.skipped[:-1]][:50]
                        self._asc_skipped(lines)
                    lines.mark()
                    bad_run = 0
                    yield msg
                self._text_end(suffix, lines)
                return
            except _TORN as exc:
                reason = f"{type(exc).__name__}: {exc}"
                if lines.at_end():
                    self.why = f"torn record at line {lines.lineno} ({reason})"
                    return
                if suffix not in LINE_FORMATS:
                    self._damaged(f"line {lines.lineno}", reason, resynced=False)
                    return
                bad_run += 1
                if bad_run > MAX_BAD_RUN:
                    raise _UnresyncableError(
                        f"line {lines.lineno}: {bad_run} bad lines in a row"
                    ) from None
                self._damaged(f"line {lines.lineno}", reason, resynced=True)
                if suffix == ".csv":
                    header = [lines.first_line]
                lines.prefix = list(header)

    def _asc_skipped(self, lines: _Lines) -> None:
        """Lines ASC's reader passed over without a frame since the last one: reported unless
        an ASC writer writes such lines."""
        for lineno, text in lines.skipped[:-1]:
            if not _ASC_BENIGN.match(text.strip()):
                self._damaged(
                    f"line {lineno}", f"not an ASC record: {text.strip()[:60]!r}", resynced=True
                )

    def _text_end(self, suffix: str, lines: _Lines) -> None:
        if suffix != ".asc":
            return
        texts = [t.strip() for _, t in lines.skipped]
        finished = bool(texts) and texts[-1].lower().startswith("end triggerblock")
        if not finished:
            self.why = "unfinished ASC (no End TriggerBlock)"
            return
        for lineno, text in lines.skipped[:-1]:
            if not _ASC_BENIGN.match(text.strip()):
                self._damaged(
                    f"line {lineno}", f"not an ASC record: {text.strip()[:60]!r}", resynced=True
                )

    # ---------------------------------------------------------------------- BLF

    def _blf(self) -> Iterator[Any]:
        raw = self.raw
        assert raw is not None
        head = raw.read(8)
        if len(head) < 8 or head[:4] != b"LOGG":
            self.why = "unreadable header (no BLF signature)"
            return
        header_size = struct.unpack_from("<I", head, 4)[0]
        if not 8 <= header_size <= MAX_BLF_HEADER_BYTES:
            self.why = f"unreadable header (a header of {header_size} bytes)"
            return
        raw.seek(0)
        try:
            reader = BLFReader(raw)
        except (*_TORN, BLFParseError) as exc:
            self.why = f"unreadable header ({exc})"
            return
        yield from self._blf_objects(BlfObjects(reader), raw)
        if self.why is None:
            self.why = _blf_unfinished(self.path, reader)

    def _blf_objects(self, objects: BlfObjects, raw: BinaryIO) -> Iterator[Any]:
        base = OBJ_HEADER_BASE_STRUCT
        while True:
            offset = raw.tell()
            data = raw.read(base.size)
            if not data:
                return
            if len(data) < base.size:
                self.why = f"torn object at byte {offset} (file ends in its header)"
                return
            signature, _, _, obj_size, obj_type = base.unpack(data)
            if signature != _SIGNATURE or not base.size <= obj_size <= MAX_BLF_OBJECT_BYTES:
                what = "no LOBJ signature" if signature != _SIGNATURE else f"size {obj_size}"
                self._blf_resync(raw, offset, what)
                continue
            body = raw.read(obj_size - base.size)
            if len(body) < obj_size - base.size:
                # The file ends inside this object: what of a container is there still inflates.
                if obj_type == LOG_CONTAINER:
                    yield from self._blf_container(objects, body, offset)
                self.why = (
                    f"torn object at byte {offset} ({len(body) + base.size} of {obj_size} bytes)"
                )
                return
            raw.read(obj_size % 4)
            if obj_type == LOG_CONTAINER:
                yield from self._blf_container(objects, body, offset)

    def _blf_container(self, objects: BlfObjects, body: bytes, offset: int) -> Iterator[Any]:
        """The frames of one container; damage loses the container's frames up to the next
        object in it that parses (or all of them, if it does not inflate)."""
        try:
            data = _inflate(body)
        except (*_TORN, BLFParseError) as exc:
            objects.drop_tail()
            self._blf_lost = True  # an object may continue from it into the next container
            self._damaged(
                f"byte {offset}", f"damaged container ({type(exc).__name__}: {exc})", resynced=True
            )
            return
        data = objects.take_tail() + data
        if self._blf_lost:  # skip the end of an object whose start was lost
            self._blf_lost = False
            data = data[max(0, data.find(_SIGNATURE)) :]
        while True:
            try:
                yield from objects.parse(data)
                return
            except (*_TORN, BLFParseError) as exc:
                at = objects.position
                objects.drop_tail()
                self._damaged(
                    f"byte {offset}",
                    f"damaged object {at} bytes into the container ({type(exc).__name__}: {exc})",
                    resynced=True,
                )
                found = data.find(_SIGNATURE, at + 1)
                if found < 0:
                    return
                data = data[found:]

    def _blf_resync(self, raw: BinaryIO, offset: int, what: str) -> None:
        """Skip to the next ``LOBJ`` after a bad object header at ``offset``."""
        raw.seek(offset + 1)
        tail = b""
        while True:
            pos = raw.tell() - len(tail)
            chunk = raw.read(_SCAN_CHUNK)
            if not chunk:
                raise _UnresyncableError(f"byte {offset}: {what}; no object after it")
            window = tail + chunk
            found = window.find(_SIGNATURE)
            if found >= 0:
                raw.seek(pos + found)
                self._damaged(
                    f"byte {offset}", f"{what}; {pos + found - offset} bytes skipped", resynced=True
                )
                return
            tail = window[-(len(_SIGNATURE) - 1) :]

    # ---------------------------------------------------------------- other formats

    def _other(self) -> Iterator[Any]:
        """MF4: python-can's reader, a damaged record ends the file."""
        try:
            reader = can.LogReader(str(self.path))
        except (*_TORN, BLFParseError) as exc:
            self.why = f"unreadable header ({exc})"
            return
        try:
            yield from reader
        except _TORN as exc:
            self.why = f"torn record ({type(exc).__name__}: {exc})"
        finally:
            reader.stop()


def _inflate(body: bytes) -> bytes:
    """A container's objects, bounded: ValueError for an unknown method or too much data."""
    method, _ = LOG_CONTAINER_STRUCT.unpack_from(body)
    payload = body[LOG_CONTAINER_STRUCT.size :]
    if method == NO_COMPRESSION:
        return payload[:MAX_BLF_CONTAINER_BYTES]
    if method != ZLIB_DEFLATE:
        raise ValueError(f"unknown compression method {method}")
    zobj = zlib.decompressobj()
    data = zobj.decompress(payload, MAX_BLF_CONTAINER_BYTES)
    if zobj.unconsumed_tail:
        raise ValueError(f"inflates beyond {MAX_BLF_CONTAINER_BYTES} bytes")
    return data


def _blf_unfinished(path: Path, reader: Any) -> str | None:
    """BLF completes its header (object count, file size) only when the writer stops:
    python-can reads a file without them, which therefore was never finished."""
    if getattr(reader, "object_count", None) == 0:
        return "unfinished BLF (its header was never completed)"
    declared = getattr(reader, "file_size", 0)
    gzipped = path.suffix.lower() == ".gz"  # its size on disk is not the BLF's
    if isinstance(declared, int) and not gzipped and declared > size_of(path):
        return f"truncated BLF ({size_of(path)} of {declared} bytes)"
    return None


# --------------------------------------------------------------------------- source


class LogSource:
    """The frames of a recording's files in order, with the byte position for progress.

    A file that ends in a tear keeps its frames before it and ``torn`` says where and why; if more
    files follow, ``gap`` (when given) is yielded between them, since frames are missing there, and
    likewise before a file the plan says has files missing before it (``gap_new_session`` then tells
    whether the daemon restarted there). ``damage`` collects every file's damaged records,
    ``unresynced`` the files reading could not finish. ``file_starts`` maps the frame count at which
    each file after the first began to its index in ``plan.files``.
    """

    def __init__(self, plan: FilePlan, gap: Any = None) -> None:
        self.plan = plan
        self.files = plan.files
        self.total_bytes = sum(size_of(p) for p in self.files)
        self.torn: list[str] = []
        self.damage: list[Damage] = []
        self.damage_count = 0
        self.unresynced: list[str] = []
        self.yielded = 0
        self.file_starts: dict[int, int] = {}
        self.current: Path | None = None
        self.last_s = 0.0
        self._gap = gap
        self.gap_new_session = False
        self._done_bytes = 0
        self._frames: FileFrames | None = None

    def position(self) -> int:
        pos = self._frames.position() if self._frames is not None else 0
        return min(self._done_bytes + pos, self.total_bytes)

    def __iter__(self) -> Iterator[Any]:
        for i, path in enumerate(self.files):
            frames = FileFrames(path)
            self._frames, self.current = frames, path
            if i:
                self.file_starts[self.yielded] = i
            for msg in frames:
                self.yielded += 1
                self.last_s = msg.timestamp
                yield msg
            self._frames = None
            self._done_bytes += size_of(path)
            self.damage_count += frames.damage_count
            room = DAMAGE_KEPT - len(self.damage)
            self.damage.extend(frames.damage[: max(0, room)])
            if frames.unresynced:
                self.unresynced.append(f"{path.name}: {frames.why}")
            elif frames.why is not None:
                self.torn.append(f"{path.name}: {frames.why}")
            missing = i + 1 in self.plan.gaps_before
            if (
                (frames.why is not None or missing)
                and self._gap is not None
                and (i + 1 < len(self.files))
            ):
                self.gap_new_session = i + 1 in self.plan.new_sessions
                self.yielded += 1
                self._gap.timestamp = self.last_s  # in time order, as every frame
                yield self._gap


__all__ = [
    "READABLE_SUFFIXES",
    "Damage",
    "FileFrames",
    "FilePlan",
    "LogPathError",
    "LogSource",
    "base_suffix",
    "check_log_file",
    "plan_files",
]
