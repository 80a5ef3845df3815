"""``wheelassist replay``: re-run a recorded log through the very ``tick`` the service runs.

A recording (``daemon.simulation``, ``daemon.service`` through the black box, or any python-can
log of the bus) is read in file order with ``can.LogReader`` (.blf .asc .log .csv .trc .mf4,
also gzipped; or a directory of black-box files, replayed as one recording in name order) and
fed to a ``daemon.core.DaemonCore`` under the given configuration, following the recording
protocol of ``daemon.core.TickFrames``:

- a received frame goes to ``core.on_frame(id, data, t_us)``: every received frame, whatever
  its identifier (the daemon's receiver judges it, as it did live);
- a sent ``WheelCommand`` marks a tick at its timestamp: ``core.run_tick(t_us, bus_ok=True)``;
  a ``LogEvent`` COMMAND_NOT_SENT/NOT_SENT_BUS_DOWN marks a tick with ``bus_ok=False``;
- ``LogEvent`` CONFIG_RELOAD (Code = profile, Value = n) is ``core.request_reload`` before the
  next tick; DAEMON_START/START_FRESH starts a fresh core, DAEMON_START/START_RECEIVER_RESET is
  ``core.peer_restarted()``; COMMAND_NOT_SENT/NOT_SENT_SEND_FAILED is rebuilt with
  ``core.log_event`` (it advances the LogEvent counter, as it did live);
- everything else the daemon sent (AssistStatus, AssistState, the fault LogEvents, the markers
  themselves) is output: with ``--compare`` it is compared byte for byte (data, Counter and Crc)
  with what the replayed core computes.

Time. ``tick`` uses timestamps only through differences, so every timestamp is shifted by the
first frame's (``t_us = round(ts * 1e6) - round(ts0 * 1e6)``), which makes replay independent of
how a format stores absolute time: BLF keeps the start only to the millisecond (and not at all
for non-Unix times such as the daemon's monotonic clock) but each frame's offset to the
nanosecond; ASC stores times relative to its start. Rounding each timestamp to the microsecond
first and subtracting integers keeps every difference exact; a constant shift of the whole log
replays to the same bits (tested).

Direction. BLF, ASC, candump .log, TRC and MF4 record rx/tx and are trusted. CSV records no
direction (python-can's reader calls every frame received), and neither does a candump file
written without it: then frames are classified by identifier, the daemon's own messages
(WheelCommand, AssistStatus, AssistState, LogEvent) being its output and every other frame
received. A log whose first 10,000 frames contain no sent frame is taken to be without
direction, and so is any ``.csv``. A *received* frame with one of the daemon's identifiers in a
log with direction (an echo, another node) is fed to the receiver, as it was live.

Logs that start mid-drive. A log with a DAEMON_START/START_FRESH before its first tick is
replayed from a state known exactly, and every tick is compared. A later file of a rotated
black box, or a recording of the bus by another tool, starts with the daemon's state unknown.
Replay then starts a fresh core at the first frame and compares only from a *re-establishment
point* R: the first tick k at which all of

  1. at least ``warmup_us`` of log lies before k (the longest window of any input-driven timer
     of ``tick``: input timeouts, the 1 s rejection window, IMU stuck/disagree, motor mismatch,
     the standstill hold, one status period, and 60 velocity-filter time constants, after which
     a difference in the wheel-speed low-pass has shrunk by 1e-23, far below double precision),
     so that every timer, window and latest-input value of the fresh core is a function of the
     log alone;
  2. the logged and the replayed WheelCommand of ticks k-1 and k (both with the bus up) have
     Enable = 0: the gate had completed a stop, so its state is exactly at rest in any daemon
     (command zero, and zero accelerations since the step k-1 -> k went from zero to zero);
  3. the replayed core's last Joystick frame is neutral and fresh: the heading-hold latch is
     released and a latch would clear;
  4. the log has an AssistStatus at k whose FaultBits equal the replayed fault bits, with no
     latching fault, and whose Mode is ASSIST or USER_ONLY (no stop in progress).

At R replay synchronises what the log carries and a fresh core cannot know: the alive counters
of WheelCommand, AssistStatus, AssistState and LogEvent are set to continue the log's (a fresh
transmitter starts at 0; if no LogEvent was logged before R, the first LogEvent after R is
compared without its Counter and Crc and sets the counter), and the profile and the assist
toggle are taken from the logged AssistStatus (buttons pressed before the log began). The phase
of the 10 Hz status schedule is not known either (it is anchored at the daemon's first tick, and
the service's ticks jitter): in such a log status is due exactly at the ticks at which the log
has status (each tick marker is held until the next frame shows whether a status follows it),
and its content is compared. The reliance n is configuration, not synchronised: a log recorded
after a reload needs ``--set controller.n=...``. Comparison starts at the tick after R.

What no log frame carries, and therefore is never re-established: the estimator's gyro bias
(learnt since power-up) and its fused and odometry headings. They reach the WheelCommand only
through heading hold, so in a log that started mid-drive a tick during which the replayed core
holds a heading is not compared, nor any tick after it until the next point satisfying 2-4
(the stop resets the gate). AssistState (Heading, and YawRate with the bias removed) is not
compared in such a log at all. Three filters have geometric memory and feed only threshold
decisions (the tilt low-pass, the motor model of the mismatch check, the IMU disagreement with
its bias): a difference there shows only if the two copies straddle a threshold. Anything that
still differs is reported; nothing is assumed equal without being compared.

Gaps. A file that ends torn or unfinished (a power loss, a file the black box abandoned) is
read up to its damage; if more files follow, frames are missing in between and the state counts
as unknown again, as at the start of a mid-drive log. The last tick of a log whose records were
cut off is not judged. Frames the black box could not record (its queue full, a failing disk, a
frame it could not encode, the end of its time at close) are marked where they are missing by a
``LogEvent`` RECORDING_GAP (Code = frames lost, Value = their time span, rounded up to 0.1 s;
``daemon.blackbox``). A marker is reported (``ReplayResult.recording_gaps``: where, how many)
and treated as such a gap: the missing frames may have been anything (inputs, ticks, the
daemon's LogEvents), so from the marker on the state is unknown and nothing is compared until
the next re-establishment point R (conditions 1-4 above, the warm-up counted from the gap);
those ticks are counted as ``ticks_gap_affected``, not as differences. At every gap the
replayed receiver takes its next frames as fresh counter references (the live daemon saw the
lost frames, so the chair's counters ran on without a jump for it), and the daemon's LogEvent
counter is taken afresh after R (LogEvents may be among the lost frames). A marker is the
recorder's record, not the daemon's: it is neither compared nor part of the daemon's LogEvent
counter sequence (its Counter is the recorder's own, see config/whill.dbc), and ``--out``
passes it on to ``replayed.blf``, which lacks the same frames. A log without gaps replays
exactly as it did before markers existed. Frames missing with no mark (a log cut by another
tool) still show as differences.

Exit status with ``--compare``: 0 if every compared frame is identical, 1 on the first
difference (reported with its frame index, time, both byte strings and their decoded values) or
if nothing could be compared. ``--set``/``--config`` replay under another configuration ("what
would the chair have done"); ``--out DIR`` writes ``DIR/replayed.blf`` (the log's received frames
with the replayed daemon's records in place of the logged ones: itself a recording, replayable)
and ``DIR/commands.csv``. ``--play`` sends the log's received frames (the chair's side) onto a
live bus in real time instead, so that a daemon under test sees the recorded drive; for plain
playback of a whole log, ``python -m can.player`` does the same.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import importlib
import io
import itertools
import math
import os
import struct
import sys
import time
import zlib
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, NamedTuple

import can
from can.io.blf import BLFParseError

from daemon.core import (
    GAP_FRAMES_MAX,
    NOT_SENT_BUS_DOWN,
    NOT_SENT_SEND_FAILED,
    RELOAD_NO_PROFILE,
    START_FRESH,
    START_RECEIVER_RESET,
    DaemonCore,
    LogKind,
    TickFrames,
)
from daemon.faults import LATCHING
from daemon.settings import Config
from daemon.tick import REJECT_WINDOW_US, Mode, Settings
from drivers.codec import Codec, Decoded, Transmitter
from drivers.e2e import COUNTER_MODULO

EXIT_OK = 0
EXIT_FAILURE = 1
EXIT_CONFIG = 2
EXIT_BUS = 3

OWN_MESSAGES = ("WheelCommand", "AssistStatus", "AssistState", "LogEvent")
READABLE_SUFFIXES = (".blf", ".asc", ".log", ".csv", ".trc", ".mf4")
DIRECTION_PEEK_FRAMES = 10_000
# The velocity low-pass contracts a difference by tau / (tau + dt) per frame: over 60 tau at the
# default 10 ms frames and tau = 50 ms by 1.2^-300 = 1.8e-24, far below double precision.
FILTER_SETTLE_TAUS = 60.0
_PROGRESS_EVERY = 0x3FFF  # frames between progress reports (a power of two minus one)
_LATCHING_MASK = sum(f.mask for f in LATCHING)
_UNIX_EPOCH_2000_S = 946_684_800.0
_TORN = (struct.error, zlib.error, ValueError, IndexError, UnicodeDecodeError, EOFError)

REPLACED = 1  # _Replay.output: the core was replaced (a DAEMON_START)
HELD = 2  # _Replay.output: a tick marker waits for the next frame
ProgressFn = Callable[[int, int], None]
"""Called with (bytes read, total bytes) every few thousand frames and once at the end."""


# --------------------------------------------------------------------------- results


class ReplayedTick(NamedTuple):
    """One replayed tick. ``wheel`` is the computed WheelCommand (built even while the bus was
    down, when it was not sent); ``logged_wheel`` the logged one (None while the bus was down).
    ``compared``: the tick's frames were compared (see the module docstring)."""

    t_us: int
    t_s: float
    bus_ok: bool
    wheel: bytes
    logged_wheel: bytes | None
    mode: Mode
    fault_bits: int
    compared: bool


@dataclass(frozen=True, slots=True)
class Difference:
    """A logged frame and its replayed counterpart that are not identical.

    ``frame_index`` is the logged frame's position in the log (0-based; for a computed frame
    the log lacks, the position of the tick's marker), ``tick_index`` the tick's (0-based).
    """

    frame_index: int
    tick_index: int
    t_s: float
    message: str
    logged: bytes | None
    computed: bytes | None
    logged_values: dict[str, float] | str | None
    computed_values: dict[str, float] | str | None
    note: str = ""

    def describe(self) -> str:
        def show(data: bytes | None, values: dict[str, float] | str | None) -> str:
            if data is None:
                return "(none)"
            text = data.hex(" ")
            if isinstance(values, dict):
                text += "  " + ", ".join(f"{k}={_fmt(v)}" for k, v in values.items())
            elif values:
                text += f"  ({values})"
            return text

        lines = [
            f"first difference: {self.message} at frame {self.frame_index} "
            f"(tick {self.tick_index}), t = {self.t_s:.6f} s",
            f"  logged   {show(self.logged, self.logged_values)}",
            f"  replayed {show(self.computed, self.computed_values)}",
        ]
        if self.note:
            lines.append(f"  note: {self.note}")
        return "\n".join(lines)


@dataclass(frozen=True, slots=True)
class RecordingGap:
    """A RECORDING_GAP marker of the log: ``frames`` lost (``GAP_FRAMES_MAX``: that many or
    more) from ``t_s`` on, within ``span_s`` (rounded up to 0.1 s), marked at ``frame_index``."""

    frame_index: int
    t_s: float
    frames: int
    span_s: float

    def describe(self) -> str:
        more = " or more" if self.frames >= GAP_FRAMES_MAX else ""
        return (
            f"at {self.t_s:.3f} s (frame {self.frame_index}): {self.frames}{more} frames "
            f"within {self.span_s:.1f} s"
        )


@dataclass(slots=True)
class ReplayResult:
    """What a replay found. ``identical``: something was compared and nothing differed."""

    path: str
    direction: str = "recorded"  # "recorded" (rx/tx from the log) or "by-id"
    frames: int = 0
    frames_received: int = 0
    ticks: int = 0
    ticks_bus_down: int = 0
    ticks_compared: int = 0
    starts_fresh: bool = False  # a DAEMON_START/START_FRESH before the first tick
    daemon_starts: int = 0
    reestablished_s: list[float] = field(default_factory=list)  # mid-drive: each point R
    ticks_unverifiable: int = 0  # mid-drive: heading hold, until the next point R
    recording_gaps: list[RecordingGap] = field(default_factory=list)  # the recorder's markers
    ticks_gap_affected: int = 0  # after a gap (marked or a torn file), until the next point R
    compared: dict[str, int] = field(default_factory=dict)
    differing: dict[str, int] = field(default_factory=dict)
    first_difference: Difference | None = None
    corrupt_records: int = 0  # daemon records (LogEvent) that fail their CRC or range
    foreign_sent: int = 0  # sent frames that are none of the daemon's messages
    torn: list[str] = field(default_factory=list)  # files that ended in a torn record: why
    duration_s: float = 0.0  # log time from the first to the last frame
    elapsed_s: float = 0.0  # wall-clock time of the replay
    tick_log: list[ReplayedTick] = field(default_factory=list)

    @property
    def frames_compared(self) -> int:
        return sum(self.compared.values())

    @property
    def identical(self) -> bool:
        return self.frames_compared > 0 and self.first_difference is None

    def summary(self) -> str:
        rate = self.frames / self.elapsed_s if self.elapsed_s > 0 else 0.0
        lines = [
            f"replay of {self.path}",
            f"  frames          {self.frames} ({self.frames_received} received, "
            f"direction {self.direction}), {self.duration_s:.1f} s of log, "
            f"{self.elapsed_s:.2f} s ({rate:,.0f} frames/s)",
            f"  ticks           {self.ticks} ({self.ticks_bus_down} with the bus down)",
        ]
        if self.starts_fresh:
            lines.append("  state           known from the daemon's start (DAEMON_START)")
        elif self.reestablished_s:
            pts = ", ".join(f"{t:.2f}" for t in self.reestablished_s[:5])
            more = " ..." if len(self.reestablished_s) > 5 else ""
            lines.append(f"  state           log starts mid-drive; re-established at {pts}{more} s")
        else:
            lines.append("  state           log starts mid-drive; never re-established")
        if self.ticks_unverifiable:
            lines.append(
                f"  not verifiable  {self.ticks_unverifiable} ticks (heading hold in a log "
                "without the daemon's start)"
            )
        if self.recording_gaps:
            gaps = self.recording_gaps
            lost = sum(g.frames for g in gaps)
            more = "+" if any(g.frames >= GAP_FRAMES_MAX for g in gaps) else ""
            lines.append(
                f"  recording gaps  {len(gaps)} marked by the recorder, {lost}{more} frames lost"
            )
            lines.extend(f"                  {g.describe()}" for g in gaps[:5])
            if len(gaps) > 5:
                lines.append("                  ...")
        if self.ticks_gap_affected:
            lines.append(
                f"  gap-affected    {self.ticks_gap_affected} ticks not compared (after a gap in "
                "the recording, until the state was re-established)"
            )
        if self.compared:
            per = ", ".join(
                f"{name} {n}"
                + (f" ({self.differing[name]} differ)" if name in self.differing else "")
                for name, n in sorted(self.compared.items())
            )
            lines.append(f"  compared        {self.ticks_compared} of {self.ticks} ticks: {per}")
        else:
            lines.append(f"  compared        nothing (0 of {self.ticks} ticks)")
        if self.corrupt_records:
            lines.append(f"  corrupt records {self.corrupt_records}")
        for tear in self.torn:
            lines.append(f"  torn            {tear}")
        return "\n".join(lines)


# ------------------------------------------------------------------------ reading logs


def log_files(path: Path) -> list[Path]:
    """The files of ``path``: itself, or a directory's black-box files in recording order
    (any other log files of the directory in name order if it holds no black-box file)."""
    if not path.is_dir():
        if _base_suffix(path) not in READABLE_SUFFIXES:
            raise ValueError(
                f"{path}: unknown log format (use {' '.join(READABLE_SUFFIXES)}, or .gz of one)"
            )
        return [path]
    from daemon.blackbox import recording_files

    files = recording_files(path)
    if not files:
        files = sorted(
            p for p in path.iterdir() if p.is_file() and _base_suffix(p) in READABLE_SUFFIXES
        )
    if not files:
        raise ValueError(f"{path}: no log files in this directory")
    return files


def _base_suffix(path: Path) -> str:
    suffixes = [s.lower() for s in path.suffixes]
    if suffixes and suffixes[-1] == ".gz":
        suffixes = suffixes[:-1]
    return suffixes[-1] if suffixes else ""


class _LogSource:
    """The frames of one or more files in order, with the byte position for progress.

    A file cut short by a power loss ends in a torn record: its frames before the tear are
    kept and ``torn`` says where and why. If more files follow, ``gap`` (when given) is yielded
    between them, since frames are missing there and the daemon's state is no longer known.
    """

    def __init__(self, files: list[Path], gap: Any = None) -> None:
        self.files = files
        self.total_bytes = sum(_size(p) for p in files)
        self.torn: list[str] = []
        self._gap = gap
        self._done_bytes = 0
        self._reader: Any = None

    def position(self) -> int:
        reader = self._reader
        pos = 0
        if reader is not None:
            try:
                pos = os.lseek(reader.file.fileno(), 0, os.SEEK_CUR)
            except (AttributeError, OSError, ValueError, io.UnsupportedOperation):
                pos = 0
        return min(self._done_bytes + pos, self.total_bytes)

    def __iter__(self) -> Iterator[Any]:
        for i, path in enumerate(self.files):
            tear = _FileFrames(self, path)
            yield from tear
            if tear.why is not None:
                self.torn.append(f"{path.name}: {tear.why}")
                if self._gap is not None and i + 1 < len(self.files):
                    yield self._gap


class _FileFrames:
    """The frames of one file; ``why`` is set once iteration ended at a tear."""

    def __init__(self, source: _LogSource, path: Path) -> None:
        self.source = source
        self.path = path
        self.why: str | None = None

    def __iter__(self) -> Iterator[Any]:
        try:
            reader = can.LogReader(str(self.path))
        except (*_TORN, BLFParseError) as exc:
            self.why = f"unreadable header ({exc})"
            return
        self.source._reader = reader
        try:
            yield from reader
            self.why = _unfinished(self.path, reader)
        except (*_TORN, BLFParseError) as exc:
            self.why = f"torn record ({type(exc).__name__}: {exc})"
        finally:
            self.source._reader = None
            reader.stop()
            self.source._done_bytes += _size(self.path)


def _unfinished(path: Path, reader: Any) -> str | None:
    """Why a file read to its end without an error was still never finished, or None.

    BLF completes its header (object count, file size) only when the writer stops, and ASC ends with
    ``End TriggerBlock``; python-can reads either without complaint when they are missing (an
    ASC reader even skips a torn last line). candump and CSV readers raise at a torn line.
    """
    suffix = path.suffix.lower()
    if suffix == ".blf":
        if getattr(reader, "object_count", None) == 0:
            return "unfinished BLF (its header was never completed)"
        declared = getattr(reader, "file_size", 0)
        if isinstance(declared, int) and declared > _size(path):
            return f"truncated BLF ({_size(path)} of {declared} bytes)"
    if suffix == ".asc":
        try:
            with path.open("rb") as f:
                f.seek(max(0, _size(path) - 256))
                tail = f.read().decode("ascii", "replace").strip()
        except OSError:
            return None
        if not tail.endswith("End TriggerBlock"):
            return "unfinished ASC (no End TriggerBlock)"
    return None


def _size(path: Path) -> int:
    try:
        return path.stat().st_size
    except OSError:
        return 0


# ---------------------------------------------------------------------------- replay


@dataclass(slots=True)
class _Candidate:
    """Tick k, a possible re-establishment point, waiting for its logged status frames."""

    t_us: int
    fault_bits: int
    wheel_counter: int


def warmup_us(settings: Settings) -> int:
    """Condition 1 of the module docstring: the longest input-driven window of ``tick``."""
    tm, mon, est = settings.timing, settings.monitor, settings.estimator
    windows_ms = (
        tm.joystick_timeout_ms,
        tm.encoder_timeout_ms,
        tm.imu_timeout_ms,
        tm.chair_status_timeout_ms,
        mon.imu_stuck_ms,
        mon.accel_stuck_ms,
        mon.accel_implausible_ms,
        mon.imu_disagree_ms,
        mon.motor_mismatch_ms,
        mon.yaw_mismatch_ms,
        1000.0 / tm.status_hz,
        REJECT_WINDOW_US / 1000.0,
        est.standstill_hold_s * 1000.0,
        est.max_encoder_gap_s * 1000.0,
        FILTER_SETTLE_TAUS * est.velocity_filter_tau_s * 1000.0,
    )
    return math.ceil(max(windows_ms) * 1000.0)


def _fmt(value: float) -> str:
    return f"{value:g}" if isinstance(value, float) else str(value)


class _Replay:
    """The state machine of one replay (the module docstring is its specification)."""

    def __init__(
        self,
        cfg: Config,
        codec: Codec,
        result: ReplayResult,
        *,
        keep_ticks: bool,
        out: _Output | None,
    ) -> None:
        self.settings = cfg.tick_settings()
        self.codec = codec
        self.result = result
        self.keep_ticks = keep_ticks
        self.out = out
        self.wheel_id = codec.arbitration_id("WheelCommand")
        self.status_id = codec.arbitration_id("AssistStatus")
        self.state_id = codec.arbitration_id("AssistState")
        self.log_id = codec.arbitration_id("LogEvent")
        self.names = {lay.arbitration_id: name for name, lay in codec.layouts.items()}
        self.warmup_us = warmup_us(self.settings)
        self.levels = len(self.settings.profiles.levels)
        self.deadband = self.settings.controller_config.stick_deadband
        self.joystick_timeout_us = self.settings.timing.joystick_timeout_ms * 1000.0
        self.core = self._new_core()
        self.exact = False  # the state is known from a DAEMON_START
        self.shutdown = False  # a SHUTDOWN LogEvent was seen: every later tick stops
        self.established = False  # frames are compared (exact, or past a point R)
        self.tainted = False  # mid-drive: heading hold since the last point R
        self.after_gap = False  # frames went missing since the last point R (a gap)
        self.logevent_sync = False  # mid-drive: the LogEvent counter is still unknown
        self.first_t_us: int | None = 0  # warm-up start: the first frame, or after a gap
        self.tick_index = -1
        self.tick_t_us: int | None = None
        self.tick_compared = False
        self.tick_frame = 0
        self.tick_t_s = 0.0
        self.prev_both_stopped = False
        self.candidate: _Candidate | None = None
        self.logged_status: bytes | None = None
        self.logged_state: bytes | None = None
        self.expected_status: list[tuple[int, bytes]] = []
        self.pending: list[bytes] = []  # logged LogEvents of the coming tick
        self.last_log_counter: int | None = None
        self.seen_tick = False
        self.held: tuple[int, bytes, float, int] | None = None

    def _new_core(self) -> DaemonCore:
        return DaemonCore(self.settings, self.codec)

    @property
    def tx(self) -> Transmitter:
        return self.core.transmitter

    # ---------------------------------------------------------------- the daemon's records

    def output(self, msg: Any, index: int, t_us: int) -> int:
        """A frame the daemon sent or recorded: ``REPLACED`` if the core was replaced,
        ``HELD`` if it is a tick marker held back until the next frame (``release``)."""
        arb = msg.arbitration_id
        data = bytes(msg.data)
        if arb == self.wheel_id:
            if not self.exact:
                self.held = (t_us, data, msg.timestamp, index)
                return HELD
            self._tick(t_us, True, data, msg.timestamp, index)
        elif arb == self.status_id or arb == self.state_id:
            self._status(arb, data, index)
        elif arb == self.log_id:
            return REPLACED if self._log_event(data, t_us, msg.timestamp, index) else 0
        else:
            self.result.foreign_sent += 1
            if self.out is not None:
                self.out.frame(msg)
        return 0

    def release(self, status_follows: bool) -> None:
        """Run the held tick; ``status_follows``: the next frame is its logged AssistStatus."""
        held, self.held = self.held, None
        if held is not None:
            t_us, data, t_s, index = held
            self._tick(t_us, True, data, t_s, index, status_due=status_follows)

    def _log_event(self, data: bytes, t_us: int, t_s: float, index: int) -> bool:
        decoded = self.codec.decode(self.log_id, data, t_us)
        if not isinstance(decoded, Decoded):
            self.result.corrupt_records += 1
            return False
        v = decoded.values
        kind, code, value = int(v["Kind"]), int(v["Code"]), float(v["Value"])
        if kind == LogKind.RECORDING_GAP:
            # The recorder's, not the daemon's: outside its counter sequence, never compared.
            self.recording_gap(data, code, value, t_s, index)
            return False
        self.last_log_counter = decoded.counter
        core = self.core
        if kind == LogKind.DAEMON_START:
            self._finish_tick()
            if code == START_FRESH:
                self.result.daemon_starts += 1
                if not self.seen_tick:
                    self.result.starts_fresh = True
                self.core = self._new_core()
                self.shutdown = False
                self.exact = self.established = True
                self.tainted = self.logevent_sync = self.tick_compared = False
                self.after_gap = False
                self.prev_both_stopped = False
                self.candidate = None
                self.pending.clear()
                ev = self.core.log_event(LogKind.DAEMON_START, START_FRESH, 0.0)
                self._record(t_s, (ev,))
                self._compare("LogEvent", data, ev[1], index, t_s)
                return True
            if code == START_RECEIVER_RESET:
                ev = core.peer_restarted()
                self._record(t_s, (ev,))
                if self.established and not self.tainted:
                    self._compare_logs([data], [ev[1]], index, t_s)
            else:
                self.result.corrupt_records += 1
        elif kind == LogKind.COMMAND_NOT_SENT:
            if code == NOT_SENT_BUS_DOWN:
                self._tick(t_us, False, data, t_s, index, status_due=None if self.exact else False)
            elif code == NOT_SENT_SEND_FAILED:
                ev = core.log_event(LogKind.COMMAND_NOT_SENT, NOT_SENT_SEND_FAILED, 0.0)
                self._record(t_s, (ev,))
                if self.tick_compared:
                    self._compare_logs([data], [ev[1]], index, t_s)
            else:
                self.result.corrupt_records += 1
        elif kind == LogKind.CONFIG_RELOAD:
            # The request as made: n at its 0.1 resolution (0: none), the profile or none.
            core.request_reload(
                n=round(value * 10.0) / 10.0 if value > 0.0 else None,
                profile=None if code == RELOAD_NO_PROFILE else code,
            )
            self.pending.append(data)
        elif kind == LogKind.SHUTDOWN:
            self.shutdown = True
            self.pending.append(data)
        elif kind in (LogKind.FAULT_RAISED, LogKind.FAULT_CLEARED):
            self.pending.append(data)
        else:
            self.result.corrupt_records += 1
        return False

    def _status(self, arb: int, data: bytes, index: int) -> None:
        if arb == self.status_id:
            self.logged_status = data
        else:
            self.logged_state = data
        computed: bytes | None = None
        for i, (c_arb, c_data) in enumerate(self.expected_status):
            if c_arb == arb:
                computed = c_data
                del self.expected_status[i]
                break
        if self.tick_compared and (self.exact or arb == self.status_id):
            self._compare(self.names[arb], data, computed, index, self.tick_t_s)

    # ------------------------------------------------------------------------- ticks

    def _tick(
        self,
        t_us: int,
        bus_ok: bool,
        marker: bytes,
        t_s: float,
        index: int,
        *,
        status_due: bool | None = None,
    ) -> None:
        self._finish_tick()
        res = self.result
        self.seen_tick = True
        self.tick_index += 1
        self.tick_t_us = t_us
        self.tick_frame, self.tick_t_s = index, t_s
        core = self.core
        if status_due is not None:
            # Mid-drive the schedule's phase is unknown: status where the log has status.
            core.state.next_status_us = t_us if status_due else t_us + 1
        tf = core.run_tick(t_us, bus_ok=bus_ok, shutdown=self.shutdown)
        out = tf.output
        res.ticks += 1
        if not bus_ok:
            res.ticks_bus_down += 1
        if not self.exact and core.state.controller.psi_ref_rad is not None:
            # The command depends on the heading, which a mid-drive log cannot re-establish.
            self.tainted = True
        compared = self.established and not self.tainted
        self.tick_compared = compared
        if compared:
            res.ticks_compared += 1
            self._compare_events(tf, index, t_s)
            n_logs = len(tf.log_events)
            computed_marker = tf.records[n_logs][1]
            if bus_ok:
                self._compare("WheelCommand", marker, computed_marker, index, t_s)
            else:
                self._compare_logs([marker], [computed_marker], index, t_s)
        elif self.established:
            res.ticks_unverifiable += 1
        elif self.after_gap:
            res.ticks_gap_affected += 1
        self.pending.clear()
        self.expected_status = list(tf.status) if bus_ok and tf.status else []
        if self.out is not None:
            self.out.tick(t_s, tf, bus_ok, marker if bus_ok else None)
        if self.keep_ticks:
            res.tick_log.append(
                ReplayedTick(
                    t_us,
                    t_s,
                    bus_ok,
                    tf.wheel_command[1],
                    marker if bus_ok else None,
                    out.mode,
                    out.fault_bits,
                    compared,
                )
            )
        if not self.exact and (not self.established or self.tainted):
            self._consider(t_us, bus_ok, marker, tf)

    def _consider(self, t_us: int, bus_ok: bool, marker: bytes, tf: TickFrames) -> None:
        """Conditions 1-3 of a re-establishment point at this tick (4 needs its status)."""
        out = tf.output
        logged_stopped = False
        wheel_counter = 0
        if bus_ok:
            values = _payload(self.codec, "WheelCommand", marker)
            if values is not None:
                logged_stopped = values["Enable"] == 0
                wheel_counter = self._counter("WheelCommand", marker)
        both_stopped = bus_ok and logged_stopped and not out.enable
        self.candidate = None
        state = self.core.state
        if self.first_t_us is None:
            self.first_t_us = t_us
        if (
            both_stopped
            and self.prev_both_stopped
            and t_us - self.first_t_us >= self.warmup_us
            and not state.latched
            and out.mode in (Mode.ASSIST, Mode.USER_ONLY)
            and self._stick_neutral(t_us)
        ):
            self.candidate = _Candidate(t_us, out.fault_bits, wheel_counter)
        self.prev_both_stopped = both_stopped

    def _counter(self, name: str, data: bytes) -> int:
        layout = self.codec.layouts[name]
        if len(data) <= layout.counter_byte:
            return 0
        return (data[layout.counter_byte] >> layout.counter_shift) & 0x0F

    def _stick_neutral(self, now_us: int) -> bool:
        j = self.core.state.joystick
        if j is None or now_us - j.t_us > self.joystick_timeout_us:
            return False
        return math.hypot(j.forward, j.side) <= self.deadband

    def _finish_tick(self) -> None:
        """The previous tick is complete: computed status frames the log lacks, and whether it
        was a re-establishment point."""
        if self.tick_compared:
            for arb, data in self.expected_status:
                if self.exact or arb == self.status_id:
                    self._compare(self.names[arb], None, data, self.tick_frame, self.tick_t_s)
        self.expected_status = []
        cand, self.candidate = self.candidate, None
        status = self.logged_status
        if cand is not None and status is not None:
            values = _payload(self.codec, "AssistStatus", status)
            if (
                values is not None
                and int(values["FaultBits"]) == cand.fault_bits
                and not int(values["FaultBits"]) & _LATCHING_MASK
                and int(values["Mode"]) in (Mode.ASSIST, Mode.USER_ONLY)
            ):
                self._establish(cand, values)
        self.logged_status = None
        self.logged_state = None

    def _establish(self, cand: _Candidate, status: dict[str, float]) -> None:
        tx = self.tx
        tx.set_counter("WheelCommand", (cand.wheel_counter + 1) % COUNTER_MODULO)
        if self.logged_status is not None:
            tx.set_counter(
                "AssistStatus",
                (self._counter("AssistStatus", self.logged_status) + 1) % COUNTER_MODULO,
            )
        if self.logged_state is not None:
            tx.set_counter(
                "AssistState",
                (self._counter("AssistState", self.logged_state) + 1) % COUNTER_MODULO,
            )
        if self.pending:
            tx.set_counter("LogEvent", self._counter("LogEvent", self.pending[0]) % COUNTER_MODULO)
        elif self.last_log_counter is not None:
            tx.set_counter("LogEvent", (self.last_log_counter + 1) % COUNTER_MODULO)
        else:
            self.logevent_sync = True
        state = self.core.state
        profile = int(status["Profile"])
        if 0 <= profile < self.levels:
            state.profile = profile
        mode = int(status["Mode"])
        if mode == Mode.ASSIST:
            state.assist_on = True
        elif mode == Mode.USER_ONLY and state.n > 1.0:
            state.assist_on = False
        self.established = True
        self.tainted = self.after_gap = False
        self.result.reestablished_s.append(self.tick_t_s)

    def gap(self) -> None:
        """Frames are missing here (a torn file before the next one, or a recording gap
        marker): state unknown again."""
        self.release(False)
        # What the last tick still expected may be among the missing frames: not a difference.
        self.expected_status = []
        self.tick_compared = False
        self._finish_tick()
        self.exact = self.established = self.tainted = self.logevent_sync = False
        self.tick_compared = self.prev_both_stopped = False
        self.candidate = None
        self.pending.clear()
        self.first_t_us = None
        self.after_gap = True
        # The live daemon saw the missing frames: no counter jump for it, so none here either.
        self.core.receiver.reset()
        # Daemon LogEvents may be among them: their counter is taken afresh after R.
        self.last_log_counter = None

    def recording_gap(
        self, data: bytes, frames: int, span_s: float, t_s: float, index: int
    ) -> None:
        """A RECORDING_GAP marker: reported, then a gap like any other."""
        self.result.recording_gaps.append(RecordingGap(index, t_s, frames, span_s))
        self.gap()
        # The replayed recording lacks the same frames: it keeps the mark.
        self._record(t_s, ((self.log_id, data),))

    def finish(self) -> None:
        """The log ended: a last tick whose records were cut off (a power loss can end a file
        between a tick's marker and its status frames) is not held against the replay."""
        self.release(False)
        self.expected_status = []
        self.pending.clear()
        self._finish_tick()

    # -------------------------------------------------------------------- comparing

    def _compare_events(self, tf: TickFrames, index: int, t_s: float) -> None:
        if tf.log_events or self.pending:
            self._compare_logs(self.pending, [data for _, data in tf.log_events], index, t_s)

    def _compare_logs(
        self, logged: list[bytes], computed: list[bytes], index: int, t_s: float
    ) -> None:
        """LogEvents of one step, pairwise; the first pair after R in a mid-drive log without
        an earlier LogEvent sets the counter (module docstring)."""
        if self.logevent_sync and computed and logged:
            c = self._counter
            shift = (c("LogEvent", logged[0]) - c("LogEvent", computed[0])) % COUNTER_MODULO
            computed = [
                _with_counter(self.codec, d, (c("LogEvent", d) + shift) % COUNTER_MODULO)
                for d in computed
            ]
            self.tx.set_counter("LogEvent", (self.tx.counter("LogEvent") + shift) % COUNTER_MODULO)
            self.logevent_sync = False
        for i in range(max(len(computed), len(logged))):
            self._compare(
                "LogEvent",
                logged[i] if i < len(logged) else None,
                computed[i] if i < len(computed) else None,
                index,
                t_s,
            )

    def _compare(
        self, name: str, logged: bytes | None, computed: bytes | None, index: int, t_s: float
    ) -> None:
        res = self.result
        res.compared[name] = res.compared.get(name, 0) + 1
        if logged == computed:
            return
        res.differing[name] = res.differing.get(name, 0) + 1
        if res.first_difference is None:
            res.first_difference = Difference(
                frame_index=index,
                tick_index=self.tick_index,
                t_s=t_s,
                message=name,
                logged=logged,
                computed=computed,
                logged_values=self._values(name, logged),
                computed_values=self._values(name, computed),
                note=self._hint(name) or self._gap_hint(),
            )

    def _values(self, name: str, data: bytes | None) -> dict[str, float] | str | None:
        if data is None:
            return None
        try:
            values = self.codec.decode_cantools(self.codec.arbitration_id(name), data)
        except Exception as exc:  # a corrupt logged frame is reported, not raised
            return f"undecodable: {exc}"
        return {k: float(v) if isinstance(v, float) else v for k, v in values.items()}

    def _gap_hint(self) -> str:
        gaps = self.result.recording_gaps
        if not gaps:
            return ""
        return (
            f"the log has {len(gaps)} recording gap(s) before this point (the first "
            f"{gaps[0].describe()}); compared again only after the state was re-established"
        )

    def _hint(self, name: str) -> str:
        status = self.logged_status
        if status is None or name not in ("WheelCommand", "AssistStatus"):
            return ""
        values = _payload(self.codec, "AssistStatus", status)
        if (
            values is not None
            and int(values["Mode"]) == Mode.STOPPING
            and not int(values["FaultBits"]) & _LATCHING_MASK
        ):
            return (
                "the log shows a controlled stop without a latched fault: a shutdown "
                "(SIGTERM), which recordings do not mark, so replay cannot follow it"
            )
        return ""

    # ------------------------------------------------------------------------- output

    def _record(self, t_s: float, records: Iterable[tuple[int, bytes]]) -> None:
        if self.out is not None:
            self.out.records(t_s, records)


def _payload(codec: Codec, name: str, data: bytes) -> dict[str, float] | None:
    """The payload values of a logged frame, None if it is not a well-formed ``name`` frame."""
    if len(data) != codec.layouts[name].length:
        return None
    values = codec.decode_values(name, data)
    return values if isinstance(values, dict) else None


def _with_counter(codec: Codec, data: bytes, counter: int) -> bytes:
    values = _payload(codec, "LogEvent", data)
    if values is None:
        return data
    return codec.encode("LogEvent", values, counter)


# --------------------------------------------------------------------------- output


class _Output:
    """``--out DIR``: ``replayed.blf`` (a recording of the replayed daemon) and ``commands.csv``."""

    CSV_HEADER = (
        "t_s",
        "bus_ok",
        "left_radps",
        "right_radps",
        "enable",
        "mode",
        "fault_bits",
        "logged_left_radps",
        "logged_right_radps",
        "logged_enable",
    )

    def __init__(self, directory: Path, codec: Codec) -> None:
        directory.mkdir(parents=True, exist_ok=True)
        self.codec = codec
        self.log_path = directory / "replayed.blf"
        self.csv_path = directory / "commands.csv"
        self._writer: Any = None
        self._csv_file: IO[str] = self.csv_path.open("w", newline="", encoding="utf-8")
        self._csv = csv.writer(self._csv_file)
        self._csv.writerow(self.CSV_HEADER)

    def _log(self, t_s: float) -> Any:
        if self._writer is None:
            from can.io.blf import BLFWriter

            self._writer = BLFWriter(str(self.log_path))
            if t_s < _UNIX_EPOCH_2000_S:
                # Not a Unix time (a monotonic clock): BLF could keep it only relative to a
                # start it cannot store, so start at 0 and keep every time absolute.
                self._writer.start_timestamp = 0.0
        return self._writer

    def frame(self, msg: Any) -> None:
        self._log(msg.timestamp).on_message_received(msg)

    def records(self, t_s: float, records: Iterable[tuple[int, bytes]]) -> None:
        log = self._log(t_s)
        for arb, data in records:
            log.on_message_received(
                can.Message(
                    timestamp=t_s, arbitration_id=arb, data=data, is_extended_id=False, is_rx=False
                )
            )

    def tick(self, t_s: float, tf: TickFrames, bus_ok: bool, logged: bytes | None) -> None:
        self.records(t_s, tf.records)
        out = tf.output
        row: list[object] = [f"{t_s:.6f}", int(bus_ok)]
        row += self._wheel(tf.wheel_command[1])
        row += [out.mode.name, out.fault_bits]
        row += self._wheel(logged)
        self._csv.writerow(row)

    def _wheel(self, data: bytes | None) -> list[object]:
        values = None if data is None else _payload(self.codec, "WheelCommand", data)
        if values is None:
            return ["", "", ""]
        return [
            _fmt(values["LeftWheelSpeed"]),
            _fmt(values["RightWheelSpeed"]),
            int(values["Enable"]),
        ]

    def close(self) -> None:
        if self._writer is not None:
            self._writer.stop()
        self._csv_file.close()


# ------------------------------------------------------------------------ entry points


def replay(
    path: str | os.PathLike[str],
    cfg: Config,
    *,
    progress: ProgressFn | None = None,
    keep_ticks: bool = True,
    out_dir: str | os.PathLike[str] | None = None,
    direction: str = "auto",
    codec: Codec | None = None,
) -> ReplayResult:
    """Replay the log at ``path`` (a file, or a directory of black-box files) under ``cfg``.

    Always compares (see the module docstring; comparing costs one bytes comparison per
    daemon frame); ``keep_ticks`` keeps every tick in ``result.tick_log``; ``out_dir`` writes
    ``replayed.blf`` and ``commands.csv`` there; ``direction`` is ``"auto"``, ``"recorded"``
    (trust rx/tx) or ``"by-id"``. Raises ValueError for an unknown log format.
    """
    started = time.perf_counter()
    codec = codec if codec is not None else Codec.from_dbc()
    files = log_files(Path(path))
    gap = can.Message(arbitration_id=codec.arbitration_id("LogEvent"), is_rx=False, data=b"")
    source = _LogSource(files, gap)
    result = ReplayResult(path=str(path))
    out = _Output(Path(out_dir), codec) if out_dir is not None else None
    try:
        frames = iter(source)
        head = list(itertools.islice(frames, DIRECTION_PEEK_FRAMES))
        result.direction = _direction(direction, files, head)
        if head:
            state = _Replay(cfg, codec, result, keep_ticks=keep_ticks, out=out)
            _run(state, itertools.chain(head, frames), source, progress, gap)
    finally:
        if out is not None:
            out.close()
    result.torn = source.torn
    result.elapsed_s = time.perf_counter() - started
    if progress is not None:
        progress(source.total_bytes, source.total_bytes)
    return result


def _direction(choice: str, files: list[Path], head: list[Any]) -> str:
    if choice in ("recorded", "by-id"):
        return choice
    if choice != "auto":
        raise ValueError(f"direction {choice!r}: auto, recorded or by-id")
    if any(_base_suffix(p) == ".csv" for p in files):
        return "by-id"
    return "recorded" if any(not m.is_rx for m in head) else "by-id"


def _run(
    state: _Replay,
    frames: Iterator[Any],
    source: _LogSource,
    progress: ProgressFn | None,
    gap: Any,
) -> None:
    """The per-frame loop, kept lean: a received frame costs one check and ``on_frame``."""
    res = state.result
    own = frozenset(state.codec.arbitration_id(n) for n in OWN_MESSAGES)
    by_direction = res.direction == "recorded"
    out = state.out
    write_input = out.frame if out is not None else None
    on_frame = state.core.on_frame
    total = source.total_bytes
    base_us: int | None = None
    t_us = 0
    first_s = last_s = 0.0
    received = 0
    index = -1
    status_id = state.status_id
    held = False
    for index, msg in enumerate(frames):
        ts = msg.timestamp
        if base_us is None:
            if msg is gap:  # the first file yielded nothing before its tear
                continue
            base_us = round(ts * 1e6)
            first_s = ts
        t_us = round(ts * 1e6) - base_us
        arb = msg.arbitration_id
        if msg.is_rx if by_direction else arb not in own:
            if held:
                state.release(False)
                held = False
            received += 1
            if msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame:
                on_frame(
                    arb,
                    msg.data,
                    t_us,
                    is_extended=msg.is_extended_id,
                    is_remote=msg.is_remote_frame,
                    is_error=msg.is_error_frame,
                )
            else:
                on_frame(arb, msg.data, t_us)
            if write_input is not None:
                write_input(msg)
        else:
            if msg is gap:
                state.gap()
                held = False
                continue
            if held:
                state.release(arb == status_id)
            flags = state.output(msg, index, t_us)
            if flags & REPLACED:
                on_frame = state.core.on_frame
            held = bool(flags & HELD)
        if not index & _PROGRESS_EVERY and progress is not None:
            progress(source.position(), total)
        last_s = ts
    state.finish()
    res.frames = index + 1
    res.frames_received = received
    res.duration_s = last_s - first_s


# ------------------------------------------------------------------------ progress


class _Percent:
    """The fallback progress line (no tqdm): a percentage on stderr, at most 4 times a second."""

    def __init__(self, stream: IO[str]) -> None:
        self.stream = stream
        self._last = 0.0
        self._shown = -1

    def __call__(self, done: int, total: int) -> None:
        now = time.monotonic()
        pct = 100 * done // total if total > 0 else 100
        if pct == self._shown or (now - self._last < 0.25 and done < total):
            return
        self._last, self._shown = now, pct
        end = "\n" if done >= total else ""
        self.stream.write(f"\rreplay {pct:3d} %{end}")
        self.stream.flush()


class _Tqdm:
    """tqdm's bar over the bytes of the log."""

    def __init__(self, tqdm: Any, stream: IO[str]) -> None:
        self.bar: Any = None
        self.tqdm = tqdm
        self.stream = stream

    def __call__(self, done: int, total: int) -> None:
        if self.bar is None:
            self.bar = self.tqdm(
                total=total, unit="B", unit_scale=True, desc="replay", file=self.stream
            )
        self.bar.update(done - self.bar.n)
        if done >= total:
            self.bar.close()


def make_progress(enabled: bool = True, stream: IO[str] | None = None) -> ProgressFn | None:
    """A progress display on ``stream`` (stderr): tqdm's bar if installed, else a percentage;
    None when disabled or when the stream is not a terminal."""
    s = stream if stream is not None else sys.stderr
    if not enabled or not s.isatty():
        return None
    try:
        tqdm = importlib.import_module("tqdm").tqdm
    except ImportError:
        return _Percent(s)
    return _Tqdm(tqdm, s)


# ---------------------------------------------------------------------------- play


def play(
    path: str | os.PathLike[str],
    cfg: Config,
    *,
    interface: str | None = None,
    channel: str | None = None,
    direction: str = "auto",
    bus: can.BusABC | None = None,
) -> int:
    """Send the log's received frames (the chair's side) onto a live bus, in real time.

    The daemon's own frames (WheelCommand, status, LogEvent) are never sent, so the daemon
    under test, not the recording, commands the chair. Returns the number of frames sent.
    Raises ``drivers.bus.BusOpenError`` if the bus cannot be opened.
    """
    from drivers.bus import open_bus

    codec = Codec.from_dbc()
    own = frozenset(codec.arbitration_id(n) for n in OWN_MESSAGES)
    files = log_files(Path(path))
    source = _LogSource(files)
    frames = iter(source)
    head = list(itertools.islice(frames, DIRECTION_PEEK_FRAMES))
    by_direction = _direction(direction, files, head) == "recorded"

    def chair_side() -> Iterator[Any]:
        for msg in itertools.chain(head, frames):
            if msg.arbitration_id in own:
                continue
            if by_direction and not msg.is_rx:
                continue
            yield msg

    opened = bus is None
    if bus is None:
        bus_cfg = dataclasses.replace(
            cfg.bus,
            interface=interface if interface is not None else cfg.bus.interface,
            channel=channel if channel is not None else cfg.bus.channel,
        )
        bus = open_bus(bus_cfg)
    sent = 0
    try:
        for msg in can.MessageSync(chair_side(), timestamps=True):
            bus.send(
                can.Message(
                    arbitration_id=msg.arbitration_id,
                    data=msg.data,
                    is_extended_id=msg.is_extended_id,
                    is_remote_frame=msg.is_remote_frame,
                    dlc=msg.dlc,
                )
            )
            sent += 1
    finally:
        if opened:
            bus.shutdown()
    return sent


# ----------------------------------------------------------------------------- CLI


def main(args: argparse.Namespace) -> int:
    """``wheelassist replay LOG [--config F] [--set K=V] [--compare] [--out DIR] [--play]``."""
    from daemon.settings import load_config

    cfg = load_config(args.config, args.overrides, simulation=True)
    path = Path(args.log)
    if not path.exists():
        print(f"wheelassist replay: {path}: no such file or directory", file=sys.stderr)
        return EXIT_CONFIG
    if args.play:
        if args.compare or args.out:
            print(
                "wheelassist replay: --play sends the log; not with --compare/--out",
                file=sys.stderr,
            )
            return EXIT_CONFIG
        from drivers.bus import BusOpenError

        try:
            sent = play(path, cfg, interface=args.interface, channel=args.channel)
        except BusOpenError as exc:
            print(f"wheelassist replay: {exc}", file=sys.stderr)
            return EXIT_BUS
        except (ValueError, NotImplementedError) as exc:
            print(f"wheelassist replay: {exc}", file=sys.stderr)
            return EXIT_CONFIG
        except can.CanError as exc:
            print(f"wheelassist replay: sending failed: {exc}", file=sys.stderr)
            return EXIT_FAILURE
        print(f"played {sent} frames of {path}")
        return EXIT_OK
    if args.interface is not None or args.channel is not None:
        print("wheelassist replay: --interface/--channel apply only with --play", file=sys.stderr)
    try:
        result = replay(
            path,
            cfg,
            progress=make_progress(not args.no_progress),
            keep_ticks=False,
            out_dir=args.out,
        )
    except (ValueError, NotImplementedError) as exc:  # unknown format, no MF4 support
        print(f"wheelassist replay: {exc}", file=sys.stderr)
        return EXIT_CONFIG
    except OSError as exc:
        print(f"wheelassist replay: {exc}", file=sys.stderr)
        return EXIT_CONFIG
    print(result.summary())
    if args.out:
        out = Path(args.out)
        print(f"  wrote           {out / 'replayed.blf'}, {out / 'commands.csv'}")
    if not args.compare:
        return EXIT_OK
    if result.first_difference is not None:
        print(result.first_difference.describe())
        return EXIT_FAILURE
    if result.frames_compared == 0:
        print("nothing compared: the daemon's state was never established in this log")
        return EXIT_FAILURE
    gaps = len(result.recording_gaps)
    also = f" ({gaps} recording gap(s) not judged, see above)" if gaps else ""
    print(f"identical: {result.frames_compared} frames compared{also}")
    return EXIT_OK


__all__ = [
    "Difference",
    "RecordingGap",
    "ReplayResult",
    "ReplayedTick",
    "log_files",
    "main",
    "make_progress",
    "play",
    "replay",
    "warmup_us",
]
