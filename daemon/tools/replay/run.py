"""``wheelassist replay``: re-run a recorded log through the very ``tick`` the service runs.

A recording (``daemon.tools.sim.simulation``, ``daemon.runtime.service`` through the black box, or
any python-can
log of the bus) is read in file order by ``daemon.tools.replay.read`` (.blf .asc .log .csv .trc
.mf4,
also gzipped; or a directory, replayed as one recording: its black-box files in name order,
else its log files in the order of their first frame's time; every record read within bounds,
damaged records reported and skipped, foreign files reported and left out) and fed to a
``daemon.protocol.framed.DaemonCore`` under the given configuration, following the recording
protocol of
``daemon.protocol.framed.TickFrames``:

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
``daemon.runtime.blackbox``). A marker is reported (``ReplayResult.recording_gaps``: where, how
many)
and treated as such a gap: the missing frames may have been anything (inputs, ticks, the
daemon's LogEvents), so from the marker on the state is unknown and nothing is compared until
the next re-establishment point R (conditions 1-4 above, the warm-up counted from the gap);
those ticks are counted as ``ticks_gap_affected``, not as differences, and are not
verifiable. A marker is checked against the data around it, and is *suspect*
(``ReplayResult.suspect_gaps``) if it claims no frame, or one frame over a span, or more frames
than the bus could carry in its span plus 0.1 s (``MIN_FRAME_BITS`` per frame at the DBC's
bit rate), or if a frame after it was recorded within the span it claims was lost (its Value is
rounded up, so before ``t + Value - 0.1 s``: the recorder writes a marker before the frames
that follow the losses). A suspect marker is still a gap (state unknown), but the ticks it
would excuse count as ``ticks_gap_suspect``: verifiable and not compared. At every gap the
replayed receiver takes its next frames as fresh counter references (the live daemon saw the
lost frames, so the chair's counters ran on without a jump for it), and the daemon's LogEvent
counter is taken afresh after R (LogEvents may be among the lost frames). A marker is the
recorder's record, not the daemon's: it is neither compared nor part of the daemon's LogEvent
counter sequence (its Counter is the recorder's own, see config/whill.dbc), and ``--out``
passes it on to ``replayed.blf``, which lacks the same frames. A log without gaps replays
exactly as it did before markers existed. Frames missing with no mark (a log cut by another
tool) still show as differences.

Tampering. Every logged frame of the daemon's own messages (WheelCommand, AssistStatus,
AssistState and its LogEvents; a RECORDING_GAP marker only for its CRC) must pass its CRC and
continue its message's alive counter: +1 per frame, for WheelCommand +1 more per tick marked
COMMAND_NOT_SENT/BUS_DOWN since the last one (the frame was built, not sent), for the status
frames any step after a bus-down tick (their schedule ran on unsent). The sequences start
afresh at a DAEMON_START/START_FRESH and at every gap. A frame that fails is reported as
tampered (``ReplayResult.tampered``), compared or not.

Time. The log's time must not go back (at 1 us resolution), within a file or from one file of
a directory to the next, except at the first frame of a new black-box session (a new
daemon: its clock may start lower; this is a gap) and at a RECORDING_GAP marker (whose time is
its first lost frame's, which may lie before frames still readable in an abandoned file).

Verdict. The ticks of a log are: *compared*; *not verifiable*: before the state is first known
(a DAEMON_START or the first point R), heading hold in a mid-drive log (until the next R), and
after a trusted gap (a consistent marker, a torn file before the next one) until the next R;
and *verifiable but not compared*: after a suspect marker until the next R. ``--compare``
exits 0 ("identical: N frames compared, C of V verifiable ticks (P %)", "partial" when some
ticks were not verifiable) only if every compared frame is identical, at least one tick was
compared, at least ``MIN_COMPARED_SHARE`` (90 %) of the verifiable ticks were compared, no
logged daemon frame is tampered, the log's time never goes back, every file was read to its end
or its tear (resynchronised damage is reported, and lost frames show as differences), and a
directory holds no foreign file. It exits 1 otherwise: on the first difference (reported with
its frame index, time, both byte strings and their decoded values), or with a line "not
verified: ..." per failed condition.

``--set``/``--config`` replay under another configuration ("what would the chair have done");
``--out DIR`` writes ``DIR/replayed.blf`` (the log's received frames
with the replayed daemon's records in place of the logged ones: itself a recording, replayable)
and ``DIR/commands.csv``. ``--play`` sends the log's received frames (the chair's side) onto a
live bus in real time instead, so that a daemon under test sees the recorded drive; it reports
the log's tears, damaged records, foreign files and steps back in time (frames whose time goes
back are not sent) and then exits 1: the rig did not see the whole recorded drive. For plain
playback of a whole log, ``python -m can.player`` does the same. A path that is no log (a
device such as ``/dev/zero``, a FIFO, a directory without logs, an unknown suffix) exits 2 with
a message.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import importlib
import itertools
import math
import os
import sys
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, NamedTuple

import can

from daemon.config.settings import Config
from daemon.core.faults import LATCHING
from daemon.core.frames import Decoded
from daemon.core.tick import REJECT_WINDOW_US, Mode, Settings
from daemon.exitcodes import ExitCode
from daemon.protocol.framed import (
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
from daemon.tools.replay.read import Damage, LogSource, base_suffix, plan_files
from drivers.can.codec import Codec, Transmitter
from drivers.can.e2e import COUNTER_MODULO

OWN_MESSAGES = ("WheelCommand", "AssistStatus", "AssistState", "LogEvent")
DIRECTION_PEEK_FRAMES = 10_000
MIN_COMPARED_SHARE = 0.9  # --compare: of the verifiable ticks, at least this share compared
KEPT_REPORTS = 20  # reports of one kind kept in a ReplayResult (all are counted)
MIN_FRAME_BITS = 47  # the shortest CAN frame (standard, no data) without stuff bits
GAP_SLACK_S = 0.1  # a marker's Value is rounded up to this
GAP_TIME_TOLERANCE_S = 0.001  # formats store times to 1 us (ASC) or 1 ns (BLF)
# The velocity low-pass contracts a difference by tau / (tau + dt) per frame: over 60 tau at the
# default 10 ms frames and tau = 50 ms by 1.2^-300 = 1.8e-24, far below double precision.
FILTER_SETTLE_TAUS = 60.0
_PROGRESS_EVERY = 0x3FFF  # frames between progress reports (a power of two minus one)
_LATCHING_MASK = sum(f.mask for f in LATCHING)
_UNIX_EPOCH_2000_S = 946_684_800.0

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
    damaged: list[Damage] = field(default_factory=list)  # damaged records mid-file (kept)
    damaged_count: int = 0  # all of them
    unresynced: list[str] = field(default_factory=list)  # files reading could not finish
    foreign_files: list[str] = field(default_factory=list)  # of a directory, left out: why
    missing_files: list[str] = field(default_factory=list)  # black-box files deleted: where
    time_back: list[str] = field(default_factory=list)  # where the log's time went back (kept)
    time_back_count: int = 0
    tampered: list[str] = field(default_factory=list)  # the daemon's frames, invalid (kept)
    tampered_count: int = 0
    suspect_gaps: list[str] = field(default_factory=list)  # markers the data contradicts: why
    ticks_gap_suspect: int = 0  # after a suspect marker, until R: verifiable, not compared
    ticks_before_state: int = 0  # before the first DAEMON_START or point R
    duration_s: float = 0.0  # log time from the first to the last frame
    elapsed_s: float = 0.0  # wall-clock time of the replay
    tick_log: list[ReplayedTick] = field(default_factory=list)

    @property
    def frames_compared(self) -> int:
        return sum(self.compared.values())

    @property
    def identical(self) -> bool:
        return self.frames_compared > 0 and self.first_difference is None

    @property
    def ticks_verifiable(self) -> int:
        """Ticks with the state known (after a DAEMON_START or a point R), minus those not
        verifiable: heading hold in a mid-drive log, and the ticks after a trusted gap until the
        state is re-established (module docstring: Verdict)."""
        return self.ticks_compared + self.ticks_gap_suspect

    @property
    def compared_share(self) -> float:
        verifiable = self.ticks_verifiable
        return self.ticks_compared / verifiable if verifiable else 0.0

    @property
    def partial(self) -> bool:
        """Some ticks were not verifiable (a mid-drive log, heading hold, a gap)."""
        return self.ticks_compared < self.ticks

    def failures(self) -> list[str]:
        """Why ``--compare`` fails, besides a difference (module docstring: Verdict); empty if
        it passes."""
        why: list[str] = []
        if self.ticks_compared == 0:
            why.append("nothing compared: the daemon's state was never established in this log")
        elif self.compared_share < MIN_COMPARED_SHARE:
            why.append(
                f"only {self.ticks_compared} of {self.ticks_verifiable} verifiable ticks compared "
                f"({100 * self.compared_share:.1f} %, at least {100 * MIN_COMPARED_SHARE:.0f} % "
                "needed)"
            )
        if self.tampered_count:
            why.append(f"{self.tampered_count} logged daemon frame(s) tampered: {self.tampered[0]}")
        if self.time_back_count:
            why.append(f"the log's time goes back ({self.time_back_count}x): {self.time_back[0]}")
        why.extend(f"cannot read the whole log: {u}" for u in self.unresynced)
        why.extend(f"foreign file in the recording: {f}" for f in self.foreign_files)
        return why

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
        if self.ticks_before_state:
            lines.append(
                f"  state unknown   {self.ticks_before_state} ticks before the state was known "
                "(not verifiable)"
            )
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
        lines.extend(self._damage_lines())
        return "\n".join(lines)

    def _damage_lines(self) -> list[str]:
        lines = [f"  torn            {tear}" for tear in self.torn]
        lines += [f"  unreadable      {u}" for u in self.unresynced]
        if self.damaged_count:
            lines.append(f"  damaged records {self.damaged_count}")
            lines += [f"                  {d.describe()}" for d in self.damaged[:5]]
        lines += [f"  foreign file    {f}" for f in self.foreign_files]
        lines += [f"  missing files   {f}" for f in self.missing_files]
        if self.time_back_count:
            lines.append(f"  time goes back  {self.time_back_count} time(s)")
            lines += [f"                  {t}" for t in self.time_back[:5]]
        if self.tampered_count:
            lines.append(f"  tampered        {self.tampered_count} logged daemon frame(s)")
            lines += [f"                  {t}" for t in self.tampered[:5]]
        for g in self.suspect_gaps[:5]:
            lines.append(f"  suspect gap     {g}")
        if self.ticks_gap_suspect:
            lines.append(
                f"  not compared    {self.ticks_gap_suspect} ticks after a suspect gap marker "
                "(counted as verifiable)"
            )
        return lines


# ------------------------------------------------------------------------ reading logs


def log_files(path: Path) -> list[Path]:
    """The files of the recording at ``path`` in replay order (``daemon.tools.replay.read``)."""
    codec = Codec.from_dbc()
    return plan_files(path, _own_ids(codec), _start_test(codec)).files


def _own_ids(codec: Codec) -> frozenset[int]:
    return frozenset(codec.arbitration_id(n) for n in OWN_MESSAGES)


def _start_test(codec: Codec) -> Callable[[Any], bool]:
    """Whether a logged frame is the daemon's DAEMON_START/START_FRESH LogEvent."""
    log_id = codec.arbitration_id("LogEvent")

    def is_start(msg: Any) -> bool:
        if msg.arbitration_id != log_id or msg.is_extended_id:  # CSV: every frame is "rx"
            return False
        decoded = codec.decode(log_id, bytes(msg.data), 0)
        return (
            isinstance(decoded, Decoded)
            and int(decoded.values["Kind"]) == LogKind.DAEMON_START
            and int(decoded.values["Code"]) == START_FRESH
        )

    return is_start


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
        self.gap_suspect = False  # the gap since the last point R is one the data contradicts
        self.gap_until_s = -math.inf  # no recorded frame may come before this (a marker's span)
        self.gap_at: RecordingGap | None = None  # the marker that set gap_until_s
        self.alive: dict[str, int] = {}  # the last logged Counter of each daemon message
        self.bus_down_ticks = 0  # bus-down ticks since the last logged WheelCommand
        self.status_bus_down: set[str] = set()  # status messages with a bus-down tick since
        bitrate = codec.bitrate or 1_000_000
        self.max_frames_per_s = bitrate / MIN_FRAME_BITS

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
        name = self.names.get(arb)
        if name in OWN_MESSAGES and not msg.is_extended_id:
            self._check_logged(name, arb, data, index, msg.timestamp)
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

    def _check_logged(self, name: str, arb: int, data: bytes, index: int, t_s: float) -> None:
        """A logged frame of the daemon's must carry a valid CRC and continue its message's
        alive counter (module docstring: Tampering); else it is reported as tampered."""
        decoded = self.codec.decode(arb, data, 0)
        if not isinstance(decoded, Decoded):
            self._tampered(f"{name} at frame {index}, t = {t_s:.6f} s: {decoded.reason}")
            return
        if name == "LogEvent":
            kind, code = int(decoded.values["Kind"]), int(decoded.values["Code"])
            if kind == LogKind.RECORDING_GAP:
                return  # the recorder's own counter
            if kind == LogKind.DAEMON_START and code == START_FRESH:
                self.alive.clear()  # a fresh transmitter: every counter starts at 0
        last = self.alive.get(name)
        self.alive[name] = decoded.counter
        if last is None:
            return
        step = (decoded.counter - last) % COUNTER_MODULO
        if name == "WheelCommand":
            expected: int | None = (1 + self.bus_down_ticks) % COUNTER_MODULO
        elif name == "LogEvent":
            expected = 1
        else:  # status: its schedule runs on while the bus is down, by an unknown count
            expected = None if name in self.status_bus_down else 1
            self.status_bus_down.discard(name)
        if expected is not None and step != expected:
            self._tampered(
                f"{name} at frame {index}, t = {t_s:.6f} s: alive counter {decoded.counter} "
                f"after {last} (expected {(last + expected) % COUNTER_MODULO})"
            )

    def _tampered(self, what: str) -> None:
        res = self.result
        res.tampered_count += 1
        if len(res.tampered) < KEPT_REPORTS:
            res.tampered.append(what)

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
                self.after_gap = self.gap_suspect = False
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
            core.schedule_status(t_us if status_due else t_us + 1)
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
        elif self.gap_suspect:
            res.ticks_gap_suspect += 1
        elif self.after_gap:
            res.ticks_gap_affected += 1
        else:
            res.ticks_before_state += 1
        if bus_ok:
            self.bus_down_ticks = 0
        else:
            self.bus_down_ticks += 1
            self.status_bus_down.update(("AssistStatus", "AssistState"))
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
        self.tainted = self.after_gap = self.gap_suspect = False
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
        # Logged counters jump over the lost frames: each sequence is checked afresh.
        self.alive.clear()

    def new_session(self) -> None:
        """After a gap where another black-box session begins without its start (its first
        files deleted to make room): the daemon restarted there, so its state starts afresh,
        unknown until re-established mid-drive."""
        self.core = self._new_core()
        self.shutdown = False

    def recording_gap(
        self, data: bytes, frames: int, span_s: float, t_s: float, index: int
    ) -> None:
        """A RECORDING_GAP marker: reported, checked against the data around it (module
        docstring: Gaps), then a gap like any other."""
        marker = RecordingGap(index, t_s, frames, span_s)
        self.result.recording_gaps.append(marker)
        self.gap()
        capacity = math.ceil((span_s + GAP_SLACK_S) * self.max_frames_per_s)
        if frames == 0:
            self.suspect_gap(marker, "it claims no frame lost")
        elif frames == 1 and span_s > 0.0:
            self.suspect_gap(marker, f"one frame cannot span {span_s:.1f} s")
        elif frames > capacity:
            self.suspect_gap(
                marker,
                f"{frames} frames cannot have been sent within {span_s:.1f} s "
                f"(at most {capacity} at the bus's bit rate)",
            )
        if span_s > GAP_SLACK_S and not self.gap_suspect:
            # Value is rounded up to 0.1 s: the lost frames span more than span_s - 0.1, and
            # every frame recorded after the marker came after the last of them.
            self.gap_until_s = t_s + span_s - GAP_SLACK_S - GAP_TIME_TOLERANCE_S
            self.gap_at = marker
        # The replayed recording lacks the same frames: it keeps the mark.
        self._record(t_s, ((self.log_id, data),))

    def suspect_gap(self, marker: RecordingGap, why: str) -> None:
        """A marker the data contradicts: reported, and the ticks it would excuse count as
        verifiable but not compared."""
        self.result.suspect_gaps.append(f"{marker.describe()}: {why}")
        self.gap_suspect = True

    def frame_inside_gap(self, index: int, t_s: float) -> None:
        """A recorded frame within the span a marker claims was lost."""
        marker = self.gap_at
        self.gap_until_s = -math.inf
        self.gap_at = None
        if marker is not None:
            self.suspect_gap(
                marker,
                f"frame {index} at {t_s:.3f} s was recorded within the {marker.span_s:.1f} s "
                "it claims were lost",
            )

    def time_back(self, index: int, t_s: float, last_s: float, file: str) -> None:
        """The log's time went back at frame ``index``."""
        res = self.result
        res.time_back_count += 1
        if len(res.time_back) < KEPT_REPORTS:
            res.time_back.append(f"frame {index} ({file}): {t_s:.6f} s after {last_s:.6f} s")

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
    (trust rx/tx) or ``"by-id"``. Raises ``daemon.tools.replay.read.LogPathError`` (a ValueError)
    for a path that is no log (an unknown format, a device, a directory without logs).
    """
    started = time.perf_counter()
    codec = codec if codec is not None else Codec.from_dbc()
    plan = plan_files(Path(path), _own_ids(codec), _start_test(codec))
    files = plan.files
    gap = can.Message(arbitration_id=codec.arbitration_id("LogEvent"), is_rx=False, data=b"")
    source = LogSource(plan, gap)
    result = ReplayResult(path=str(path))
    result.foreign_files = list(plan.foreign)
    result.missing_files = list(plan.missing)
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
    result.damaged, result.damaged_count = source.damage, source.damage_count
    result.unresynced = source.unresynced
    result.elapsed_s = time.perf_counter() - started
    if progress is not None:
        progress(source.total_bytes, source.total_bytes)
    return result


def _direction(choice: str, files: list[Path], head: list[Any]) -> str:
    if choice in ("recorded", "by-id"):
        return choice
    if choice != "auto":
        raise ValueError(f"direction {choice!r}: auto, recorded or by-id")
    if any(base_suffix(p) == ".csv" for p in files):
        return "by-id"
    return "recorded" if any(not m.is_rx for m in head) else "by-id"


def _run(
    state: _Replay,
    frames: Iterator[Any],
    source: LogSource,
    progress: ProgressFn | None,
    gap: Any,
) -> None:
    """The per-frame loop, kept lean: a received frame costs its time checks and ``on_frame``."""
    res = state.result
    own = frozenset(state.codec.arbitration_id(n) for n in OWN_MESSAGES)
    by_direction = res.direction == "recorded"
    out = state.out
    write_input = out.frame if out is not None else None
    on_frame = state.core.on_frame
    total = source.total_bytes
    base_us: int | None = None
    t_us = last_us = 0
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
            first_s = last_s = ts
        t_us = round(ts * 1e6) - base_us
        if t_us < last_us and _went_back(state, source, msg, index, last_s):
            pass  # a marker's time, before frames of an abandoned file: not the log's time
        else:
            last_us = t_us
        if ts < state.gap_until_s and msg is not gap:
            state.frame_inside_gap(index, ts)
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
                if source.gap_new_session:
                    state.new_session()
                    on_frame = state.core.on_frame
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
        last_s = max(last_s, ts)
    state.finish()
    res.frames = index + 1
    res.frames_received = received
    res.duration_s = last_s - first_s


def _went_back(state: _Replay, source: LogSource, msg: Any, index: int, last_s: float) -> bool:
    """The log's time went back at ``msg``: reported, unless at the first frame of a new
    black-box session (a gap: frames between two sessions are missing). True if ``msg`` is a
    RECORDING_GAP marker, whose time may lie before frames of the file its losses abandoned
    (``daemon.runtime.blackbox``), and which therefore does not set the log's time."""
    file_index = source.file_starts.get(index)
    if file_index is not None and file_index in source.plan.time_resets:
        state.gap()
        return False
    if msg.arbitration_id == state.log_id and not msg.is_rx:
        decoded = state.codec.decode(state.log_id, bytes(msg.data), 0)
        if isinstance(decoded, Decoded) and int(decoded.values["Kind"]) == LogKind.RECORDING_GAP:
            return True
    name = source.current.name if source.current is not None else "?"
    state.time_back(index, msg.timestamp, last_s, name)
    return False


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


class PlayResult(NamedTuple):
    """What ``--play`` did: ``sent`` frames; ``problems``: the log's tears, damaged records,
    foreign files and steps back in time (``--play`` exits 1 if there is any)."""

    sent: int
    problems: list[str]


def play(
    path: str | os.PathLike[str],
    cfg: Config,
    *,
    interface: str | None = None,
    channel: str | None = None,
    direction: str = "auto",
    bus: can.BusABC | None = None,
) -> int:
    """``play_log`` (same arguments), returning the number of frames sent."""
    return play_log(
        path, cfg, interface=interface, channel=channel, direction=direction, bus=bus
    ).sent


def play_log(
    path: str | os.PathLike[str],
    cfg: Config,
    *,
    interface: str | None = None,
    channel: str | None = None,
    direction: str = "auto",
    bus: can.BusABC | None = None,
) -> PlayResult:
    """Send the log's received frames (the chair's side) onto a live bus, in real time.

    The daemon's own frames (WheelCommand, status, LogEvent) are never sent, so the daemon
    under test, not the recording, commands the chair. A frame whose time goes back is not
    sent (``can.MessageSync`` would send it at once, out of the recorded timing). Raises
    ``drivers.can.bus.BusOpenError`` if the bus cannot be opened, LogPathError for no log.
    """
    from drivers.can.bus import open_bus

    codec = Codec.from_dbc()
    own = _own_ids(codec)
    plan = plan_files(Path(path), own, _start_test(codec))
    source = LogSource(plan)
    frames = iter(source)
    head = list(itertools.islice(frames, DIRECTION_PEEK_FRAMES))
    by_direction = _direction(direction, plan.files, head) == "recorded"
    back: list[str] = []

    def chair_side() -> Iterator[Any]:
        last_s = -math.inf
        for msg in itertools.chain(head, frames):
            if msg.arbitration_id in own:
                continue
            if by_direction and not msg.is_rx:
                continue
            if msg.timestamp < last_s:
                back.append(f"{msg.timestamp:.6f} s after {last_s:.6f} s")
                continue
            last_s = msg.timestamp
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
    return PlayResult(sent, _play_problems(source, back))


def _play_problems(source: LogSource, back: list[str]) -> list[str]:
    problems = [f"torn: {t}" for t in source.torn]
    problems += [f"unreadable: {u}" for u in source.unresynced]
    problems += [f"damaged record: {d.describe()}" for d in source.damage]
    if source.damage_count > len(source.damage):
        problems.append(f"... {source.damage_count} damaged records in all")
    problems += [f"foreign file (not played): {f}" for f in source.plan.foreign]
    if back:
        problems.append(f"time goes back {len(back)}x (not played), first at {back[0]}")
    return problems


# ----------------------------------------------------------------------------- CLI


def main(args: argparse.Namespace) -> int:
    """``wheelassist replay LOG [--config F] [--set K=V] [--compare] [--out DIR] [--play]``."""
    from daemon.config.settings import load_config

    cfg = load_config(args.config, args.overrides, simulation=True)
    path = Path(args.log)
    if not path.exists():
        print(f"wheelassist replay: {path}: no such file or directory", file=sys.stderr)
        return ExitCode.CONFIG
    if args.play:
        if args.compare or args.out:
            print(
                "wheelassist replay: --play sends the log; not with --compare/--out",
                file=sys.stderr,
            )
            return ExitCode.CONFIG
        from drivers.can.bus import BusOpenError

        try:
            played = play_log(path, cfg, interface=args.interface, channel=args.channel)
        except BusOpenError as exc:
            print(f"wheelassist replay: {exc}", file=sys.stderr)
            return ExitCode.BUS
        except (ValueError, NotImplementedError) as exc:
            print(f"wheelassist replay: {exc}", file=sys.stderr)
            return ExitCode.CONFIG
        except can.CanError as exc:
            print(f"wheelassist replay: sending failed: {exc}", file=sys.stderr)
            return ExitCode.FAILURE
        print(f"played {played.sent} frames of {path}")
        for problem in played.problems:
            print(f"  {problem}")
        if played.problems:
            print("not played in full: the log is damaged (see above)")
            return ExitCode.FAILURE
        return ExitCode.OK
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
        return ExitCode.CONFIG
    except OSError as exc:
        print(f"wheelassist replay: {exc}", file=sys.stderr)
        return ExitCode.CONFIG
    print(result.summary())
    if args.out:
        out = Path(args.out)
        print(f"  wrote           {out / 'replayed.blf'}, {out / 'commands.csv'}")
    if not args.compare:
        return ExitCode.OK
    return _verdict(result)


def _verdict(result: ReplayResult) -> int:
    """``--compare``'s exit status and last lines (module docstring: Verdict)."""
    if result.first_difference is not None:
        print(result.first_difference.describe())
        return ExitCode.FAILURE
    failures = result.failures()
    for why in failures:
        print(f"not verified: {why}")
    if failures:
        return ExitCode.FAILURE
    share = (
        f"{result.ticks_compared} of {result.ticks_verifiable} verifiable ticks "
        f"({100 * result.compared_share:.1f} %)"
    )
    partial = ""
    if result.partial:
        partial = (
            f"; partial: {result.ticks - result.ticks_compared} of {result.ticks} ticks not "
            "verifiable (see above)"
        )
    gaps = len(result.recording_gaps)
    also = f" ({gaps} recording gap(s) not judged, see above)" if gaps else ""
    print(f"identical: {result.frames_compared} frames compared, {share}{partial}{also}")
    return ExitCode.OK


__all__ = [
    "Difference",
    "PlayResult",
    "RecordingGap",
    "ReplayResult",
    "ReplayedTick",
    "log_files",
    "main",
    "make_progress",
    "play",
    "play_log",
    "replay",
    "warmup_us",
]
