"""The replay oracle cannot pass falsely (``daemon.tools.replay.run``,
``daemon.tools.replay.read``).

Each bad log is built in tmp_path from a reference log, the way an adversarial tester built
it: time reversed, one line, a garbage line mid-file, a forged gap with bit-flipped commands, a
directory whose time goes back, a foreign file between two drives, a torn file played, a
device. Each expectation is judged from the log as built (its frames, its lines), never from
the replay's own output alone.
"""

from __future__ import annotations

import itertools
import os
import random
import shutil
import struct
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import can
import pytest
from reference_logs import MAKER

from daemon.config.settings import Config, load_config
from daemon.protocol.framed import LogKind
from daemon.runtime.blackbox import gap_value_s
from daemon.tools.replay.cli import main as replay_main
from daemon.tools.replay.play import play_log
from daemon.tools.replay.read import MAX_LINE_BYTES
from daemon.tools.replay.run import replay
from drivers.can.codec import Codec

DATA = Path(__file__).resolve().parents[1] / "data"
ROUTE = DATA / "default-route.blf"
CODEC = Codec.from_dbc()
WHEEL = CODEC.arbitration_id("WheelCommand")
LOG_EVENT = CODEC.arbitration_id("LogEvent")
BB = "wheelassist-20260101-000000-{:06d}.blf"


@pytest.fixture(scope="module")
def cfg() -> Config:
    return load_config()


def _frames(path: Path) -> list[Any]:
    return list(can.LogReader(str(path)))


def _write(path: Path, frames: list[Any]) -> Path:
    writer = can.Logger(str(path))
    if path.suffix == ".blf":
        writer.start_timestamp = 0.0  # times kept absolute, as the black box keeps them
    try:
        for m in frames:
            writer.on_message_received(m)
    finally:
        writer.stop()
    return path


def _copy(m: Any, **changes: Any) -> can.Message:
    kw: dict[str, Any] = {
        "timestamp": m.timestamp,
        "arbitration_id": m.arbitration_id,
        "is_extended_id": m.is_extended_id,
        "is_rx": m.is_rx,
        "data": bytes(m.data),
        "channel": m.channel,
    }
    kw.update(changes)
    return can.Message(**kw)


def _args(log: Path, **kw: Any) -> Any:
    from daemon.cli import build_parser

    argv = ["replay", str(log), "--no-progress"]
    for key, value in kw.items():
        argv += [f"--{key}"] if value is True else [f"--{key}", str(value)]
    return build_parser().parse_args(argv)


def _compare(log: Path, capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    rc = replay_main(_args(log, compare=True))
    return rc, capsys.readouterr().out


def _gap_marker(t_s: float, frames: int, span_s: float) -> can.Message:
    data = CODEC.encode(
        "LogEvent", {"Kind": int(LogKind.RECORDING_GAP), "Code": frames, "Value": span_s}, 0
    )
    return can.Message(
        timestamp=t_s, arbitration_id=LOG_EVENT, data=data, is_rx=False, is_extended_id=False
    )


def _insert_at(frames: list[Any], t_s: float, extra: can.Message) -> list[Any]:
    i = next(k for k, m in enumerate(frames) if m.timestamp >= t_s)
    return [*frames[:i], extra, *frames[i:]]


# ------------------------------------------------------------------ nothing compared


@pytest.mark.parametrize("variant", ["order-reversed", "mirrored"])
def test_a_time_reversed_log_fails(
    variant: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    frames = _frames(ROUTE)
    end_s = frames[-1].timestamp
    log = tmp_path / "reversed.log"
    if variant == "order-reversed":  # the lines backwards, each with its own time
        forward = _write(tmp_path / "forward.log", frames).read_text().splitlines(keepends=True)
        log.write_text("".join(reversed(forward)))
    else:  # time runs forwards, the drive backwards: the daemon's start comes last
        _write(log, [_copy(m, timestamp=end_s - m.timestamp) for m in reversed(frames)])
    rc, out = _compare(log, capsys)
    assert rc == 1, out
    assert "identical" not in out
    if variant == "order-reversed":
        assert "time goes back" in out
        times = [round(m.timestamp * 1e6) for m in _frames(log)]
        steps_back = sum(1 for a, b in itertools.pairwise(times) if b < a)
        assert steps_back > 1000
        assert replay(log, load_config()).time_back_count == steps_back
    else:
        assert "nothing compared" in out


def test_a_one_line_log_fails(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    first = _frames(ROUTE)[0]
    assert first.arbitration_id == LOG_EVENT and not first.is_rx  # the daemon's start
    log = _write(tmp_path / "one.log", [first])
    assert len(log.read_text().splitlines()) == 1
    rc, out = _compare(log, capsys)
    assert rc == 1 and "nothing compared" in out and "identical" not in out


# ------------------------------------------------------------------ damaged records


@pytest.fixture(scope="module")
def route_text(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("route-text")
    return {ext: MAKER.rewrite(ROUTE, d / f"route.{ext}", lambda m: m) for ext in ("csv", "asc")}


def _line_at(lines: list[str], t_s: float, ext: str) -> int:
    """The index of the first frame line at or after ``t_s`` (parsed from the line itself)."""
    for i, line in enumerate(lines):
        head = line.split(",")[0] if ext == "csv" else (line.split() or [""])[0]
        try:
            if float(head) >= t_s:
                return i
        except ValueError:
            continue
    raise AssertionError("no such line")


GARBAGE = {
    "csv": ["1,2,3,4,5,6,7,8,9"],  # too many values to unpack
    "asc": [
        "   5.100000 1  1A0             Rx   d 8 ZZ 00 00 00 00 00 00 00",  # raises in the reader
        "garbage that the ASC reader would skip without a word",
    ],
}


@pytest.mark.parametrize(("ext", "at_s"), [("csv", 0.4), ("asc", 5.1)])
def test_a_garbage_line_mid_file_is_reported_and_reading_goes_on(
    route_text: dict[str, Path],
    cfg: Config,
    tmp_path: Path,
    ext: str,
    at_s: float,
    capsys: pytest.CaptureFixture[str],
) -> None:
    lines = route_text[ext].read_text().splitlines(keepends=True)
    i = _line_at(lines, at_s, ext)
    bad = [g + "\n" for g in GARBAGE[ext]]
    log = tmp_path / f"garbage.{ext}"
    log.write_text("".join([*lines[:i], *bad, *lines[i:]]))
    res = replay(log, cfg)
    # Every line number named is one of the inserted lines (1-based), and all were found.
    assert [d.where for d in res.damaged] == [f"line {i + 1 + k}" for k in range(len(bad))]
    assert all(d.resynced and d.file == log.name for d in res.damaged)
    assert res.damaged_count == len(bad) and res.torn == [] and res.unresynced == []
    # Nothing was lost: the whole drive is read and compared.
    assert res.ticks == res.ticks_compared == 1200 and res.identical
    assert res.duration_s == pytest.approx(11.99, abs=0.02)
    rc, out = _compare(log, capsys)
    assert rc == 0 and "damaged records" in out and f"line {i + 1}" in out


def test_a_file_of_garbage_cannot_be_resynchronised_and_fails(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    log = tmp_path / "noise.log"
    rng = random.Random(7)
    log.write_text("".join(f"noise {rng.random()}\n" for _ in range(500)))
    res = replay(log, load_config())
    assert res.frames == 0 and len(res.unresynced) == 1 and "in a row" in res.unresynced[0]
    rc, out = _compare(log, capsys)
    assert rc == 1 and "cannot read the whole log" in out


def _blf_objects(path: Path) -> list[tuple[int, int]]:
    """(offset, size) of each top-level object of a BLF file, read from its own headers."""
    data = path.read_bytes()
    pos = struct.unpack_from("<I", data, 4)[0]
    objects = []
    while pos + 16 <= len(data):
        assert data[pos : pos + 4] == b"LOBJ"
        size = struct.unpack_from("<I", data, pos + 8)[0]
        objects.append((pos, size))
        pos += size + size % 4
    return objects


def test_foreign_bytes_between_blf_objects_are_skipped(cfg: Config, tmp_path: Path) -> None:
    objects = _blf_objects(ROUTE)
    assert len(objects) >= 3
    cut = objects[1][0]
    data = ROUTE.read_bytes()
    log = tmp_path / "spliced.blf"
    log.write_bytes(data[:cut] + b"\x00junk" * 20 + data[cut:])
    res = replay(log, cfg)
    assert [d.where for d in res.damaged] == [f"byte {cut}"] and res.damaged[0].resynced
    assert res.identical and res.ticks == res.ticks_compared == 1200


def test_a_damaged_blf_container_is_reported_and_the_next_one_read(
    cfg: Config, tmp_path: Path
) -> None:
    objects = _blf_objects(ROUTE)
    offset, size = objects[1]
    data = bytearray(ROUTE.read_bytes())
    data[offset + 40 : offset + size - 8] = bytes(size - 48)  # its compressed frames zeroed
    log = tmp_path / "damaged.blf"
    log.write_bytes(bytes(data))
    res = replay(log, cfg)
    assert [d.where for d in res.damaged] == [f"byte {offset}"]
    # The frames of the following containers are read: the log still ends where it ended.
    assert res.duration_s == pytest.approx(replay(ROUTE, cfg).duration_s)
    assert not res.identical  # frames were lost unmarked: they show as differences


def test_a_blf_without_an_object_after_its_damage_fails(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    objects = _blf_objects(ROUTE)
    data = ROUTE.read_bytes()
    log = tmp_path / "junk-tail.blf"
    log.write_bytes(data[: objects[1][0]] + b"\xa5" * 100_000)  # no LOBJ anywhere in the rest
    res = replay(log, load_config())
    assert len(res.unresynced) == 1 and f"byte {objects[1][0]}" in res.unresynced[0]
    rc, out = _compare(log, capsys)
    assert rc == 1 and "cannot read the whole log" in out


# ------------------------------------------------------------ tampering and forged gaps


def _flip(m: Any) -> can.Message:
    data = bytearray(m.data)
    data[0] ^= 0x01
    return _copy(m, data=bytes(data))


def test_a_forged_gap_does_not_hide_bit_flipped_commands(
    cfg: Config, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    frames = _insert_at(_frames(ROUTE), 0.5, _gap_marker(0.5, 1, 0.0))
    bad = [_flip(m) if m.arbitration_id == WHEEL and m.timestamp > 0.5 else m for m in frames]
    flipped = sum(1 for a, b in zip(frames, bad, strict=True) if a is not b)
    log = _write(tmp_path / "forged.blf", bad)
    res = replay(log, cfg)
    assert res.tampered_count == flipped > 1000
    assert "WheelCommand" in res.tampered[0] and "crc" in res.tampered[0].lower()
    rc, out = _compare(log, capsys)
    assert rc == 1 and "tampered" in out and "identical" not in out


def test_a_broken_alive_counter_is_tampering_even_where_nothing_is_compared(
    cfg: Config, tmp_path: Path
) -> None:
    # A rotated file of the route (it never rests again): nothing can be compared, and a
    # WheelCommand whose counter skips (its CRC valid) is still found.
    frames = [m for m in _frames(ROUTE) if m.timestamp >= 5.0]
    k = next(i for i, m in enumerate(frames) if m.arbitration_id == WHEEL and m.timestamp > 7)
    values = CODEC.decode_values("WheelCommand", frames[k].data)
    assert isinstance(values, dict)
    counter = (frames[k].data[6] & 0x0F) + 2
    frames[k] = _copy(frames[k], data=CODEC.encode("WheelCommand", values, counter % 16))
    res = replay(_write(tmp_path / "skip.blf", frames), cfg)
    assert res.ticks_compared == 0
    # The skipped frame, and the one after it (which continues the original sequence).
    assert res.tampered_count == 2 and "alive counter" in res.tampered[0]


def _gap_log(tmp_path: Path, at_s: float, frames: int, span_s: float) -> Path:
    marked = _insert_at(_frames(ROUTE), at_s, _gap_marker(at_s, frames, span_s))
    return _write(tmp_path / f"gap-{at_s}.blf", marked)


@pytest.mark.parametrize(
    ("frames", "span_s", "why"),
    [
        (500, 2.0, "was recorded within"),  # the frames after it are all still there
        (60_000, 0.1, "cannot have been sent"),  # more than the bus can carry in 0.2 s
        (1, 0.5, "one frame cannot span"),
        (0, 0.0, "no frame lost"),
    ],
)
def test_a_gap_marker_the_data_contradicts_is_suspect_and_excuses_nothing(
    cfg: Config,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    frames: int,
    span_s: float,
    why: str,
) -> None:
    log = _gap_log(tmp_path, 0.5, frames, span_s)
    res = replay(log, cfg)
    assert len(res.suspect_gaps) == 1 and why in res.suspect_gaps[0]
    assert res.ticks_gap_affected == 0 and res.ticks_gap_suspect > 1000
    assert res.ticks_verifiable == 1200 and res.compared_share < 0.1
    rc, out = _compare(log, capsys)
    assert rc == 1 and "verifiable ticks compared" in out and "suspect gap" in out


def test_the_90_percent_rule_both_ways(
    cfg: Config, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # The same suspect marker near the end excuses only the last ticks: over 90 % compared.
    late = _gap_log(tmp_path, 11.5, 500, 2.0)
    res = replay(late, cfg)
    assert len(res.suspect_gaps) == 1 and 40 <= res.ticks_gap_suspect <= 60
    assert 0.9 < res.compared_share < 1.0
    rc, out = _compare(late, capsys)
    assert rc == 0 and "identical: " in out and "partial" in out and "suspect gap" in out
    # ... and at 10.5 s it leaves 150 of 1200 ticks uncompared: under 90 %.
    early = _gap_log(tmp_path, 10.5, 500, 2.0)
    res = replay(early, cfg)
    assert 140 <= res.ticks_gap_suspect <= 160 and res.compared_share < 0.9
    rc, out = _compare(early, capsys)
    assert rc == 1 and "identical" not in out


def test_a_consistent_gap_still_excuses_the_ticks_after_it(cfg: Config, tmp_path: Path) -> None:
    # A real loss: the frames of 0.50-0.70 s gone, one marker in their place.
    frames = _frames(ROUTE)
    lost = [m for m in frames if 0.5 <= m.timestamp <= 0.7]
    kept = [m for m in frames if not 0.5 <= m.timestamp <= 0.7]
    span_s = gap_value_s(lost[0].timestamp, lost[-1].timestamp)
    marker = _gap_marker(lost[0].timestamp, len(lost), span_s)
    log = _write(tmp_path / "lost.blf", _insert_at(kept, 0.5, marker))
    res = replay(log, cfg)
    assert res.suspect_gaps == [] and res.tampered_count == 0
    # The route never rests after it: the rest is not verifiable, and the share holds.
    assert res.ticks_gap_affected > 1000 and res.ticks_compared == 50
    assert res.failures() == [] and res.compared_share == 1.0 and res.partial


def test_the_mid_drive_reference_log_is_partial_and_passes(
    capsys: pytest.CaptureFixture[str],
) -> None:
    log = DATA / "middrive-stops.blf"
    res = replay(log, load_config())
    assert res.ticks_compared == res.ticks_verifiable and res.partial
    assert res.ticks == (res.ticks_compared + res.ticks_unverifiable + res.ticks_before_state)
    rc, out = _compare(log, capsys)
    assert rc == 0 and "partial" in out
    assert f"identical: {res.frames_compared} frames compared" in out


@pytest.mark.parametrize("name", ["default-route.blf", "faults.blf", "middrive-stops.blf"])
def test_every_reference_log_still_passes_the_compare(
    name: str, capsys: pytest.CaptureFixture[str]
) -> None:
    rc, out = _compare(DATA / name, capsys)
    assert rc == 0 and "identical: " in out and "(100.0 %)" in out, out


# ------------------------------------------------------------------------ directories


def _shifted(path: Path, dt_s: float, keep: Callable[[Any], bool] = lambda m: True) -> list[Any]:
    return [_copy(m, timestamp=m.timestamp + dt_s) for m in _frames(path) if keep(m)]


def test_a_directory_whose_time_goes_back_fails(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    d = tmp_path / "mixed"
    d.mkdir()
    shutil.copy(ROUTE, d / "a.blf")
    shutil.copy(DATA / "faults.blf", d / "b.blf")  # its time starts at 0 again
    rc, out = _compare(d, capsys)
    assert rc == 1 and "time goes back" in out and "b.blf" in out


def test_the_files_of_a_directory_are_ordered_by_time(cfg: Config, tmp_path: Path) -> None:
    frames = _frames(ROUTE)
    d = tmp_path / "halves"
    d.mkdir()
    _write(d / "z-first.blf", [m for m in frames if m.timestamp < 6.0])
    _write(d / "a-second.blf", [m for m in frames if m.timestamp >= 6.0])
    res = replay(d, cfg)
    assert res.time_back_count == 0 and res.identical
    assert res.ticks == res.ticks_compared == 1200


def test_a_foreign_file_between_two_drives_is_reported_and_fails(
    cfg: Config, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    d = tmp_path / "bb"
    d.mkdir()
    _write(d / BB.format(0), _frames(ROUTE))
    _write(d / BB.format(2), _shifted(DATA / "faults.blf", 30.0))
    # Bus traffic of another tool, timed between the two drives, under either kind of name.
    traffic = _shifted(ROUTE, 15.0, lambda m: m.is_rx)
    _write(d / "other-tool.blf", traffic)
    _write(d / BB.format(1), traffic)
    res = replay(d, cfg)
    assert sorted(f.split(":")[0] for f in res.foreign_files) == sorted(
        ["other-tool.blf", BB.format(1)]
    )
    assert res.ticks == res.ticks_compared == 2400  # both drives, nothing of the foreign ones
    rc, out = _compare(d, capsys)
    assert rc == 1 and "foreign file" in out and "other-tool.blf" in out


def test_a_new_session_opens_with_the_daemons_start_or_follows_missing_files(
    cfg: Config, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    faults = _frames(DATA / "faults.blf")
    assert faults[0].arbitration_id == LOG_EVENT  # it opens with the daemon's start
    # A later session: the daemon restarted, its clock from 0 again. That is no time going back.
    d = tmp_path / "sessions"
    d.mkdir()
    _write(d / BB.format(0), _frames(ROUTE))
    later = "wheelassist-20260102-000000-000001.blf"
    _write(d / later, faults)
    res = replay(d, cfg)
    assert res.failures() == [] and res.time_back_count == 0 and res.missing_files == []
    assert res.ticks == res.ticks_compared == 2400 and res.daemon_starts == 2
    # The same session without its start: its first files were deleted to make room (the
    # black box keeps the newest, and an older file holding a stop longer). A gap, not a
    # foreign file: the state is re-established in it, and its time may be lower.
    # (middrive-stops.blf: a drive recorded from its middle, the daemon's start not in it.)
    shutil.copy(DATA / "middrive-stops.blf", d / later)
    res = replay(d, cfg)
    assert res.foreign_files == [] and res.time_back_count == 0
    assert [f.split(":")[0] for f in res.missing_files] == [f"before {later}"]
    assert res.daemon_starts == 1 and res.identical and res.ticks_compared > 1200
    rc, out = _compare(d, capsys)
    assert rc == 0 and "missing files" in out and "partial" in out, out
    # A file missing within a session (sequence 1, then 3) is a gap too, not time going back.
    d2 = tmp_path / "hole"
    d2.mkdir()
    route = _frames(ROUTE)
    _write(d2 / BB.format(0), [m for m in route if m.timestamp < 4.0])
    _write(d2 / BB.format(2), [m for m in route if m.timestamp >= 6.0])
    res = replay(d2, cfg)
    assert res.failures() == [] and len(res.missing_files) == 1, res.failures()


# --------------------------------------------------------------------------- play


def test_play_of_a_torn_file_says_so_and_exits_1(
    cfg: Config, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    short = _write(tmp_path / "short.log", [m for m in _frames(ROUTE) if m.timestamp < 0.4])
    text = short.read_bytes()
    torn = tmp_path / "torn.log"
    torn.write_bytes(text[: len(text) - 9])  # the last line cut in its data
    whole_lines = text[: len(text) - 9].count(b"\n")
    channel = f"replay-torn-{random.getrandbits(32):08x}"
    listener = can.Bus(interface="virtual", channel=channel)
    try:
        played = play_log(torn, cfg, bus=can.Bus(interface="virtual", channel=channel))
        rc = replay_main(_args(torn, play=True, interface="virtual", channel=channel))
    finally:
        listener.shutdown()
    rx_lines = sum(1 for m in _frames(short)[:whole_lines] if m.is_rx)
    assert played.sent == rx_lines
    assert len(played.problems) == 1 and "torn" in played.problems[0]
    out = capsys.readouterr().out
    assert rc == 1 and "torn" in out and "not played in full" in out


# ------------------------------------------------------------------------ bad paths


def _cli(path: Path, timeout_s: float = 120.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "daemon.cli", "replay", str(path), "--compare", "--no-progress"],
        capture_output=True,
        text=True,
        timeout=timeout_s,
        check=False,
    )


def test_a_device_or_fifo_gets_a_clear_message_and_exit_2(tmp_path: Path) -> None:
    os.symlink("/dev/zero", tmp_path / "zero.log")
    os.symlink("/dev/zero", tmp_path / "zero.blf")
    os.mkfifo(tmp_path / "pipe.log")  # opening it would block: it must not be opened
    for path, kind in [
        (Path("/dev/zero"), "a device"),
        (tmp_path / "zero.log", "a device"),
        (tmp_path / "zero.blf", "a device"),
        (tmp_path / "pipe.log", "a FIFO"),
    ]:
        proc = _cli(path)
        assert proc.returncode == 2, proc.stderr
        assert kind in proc.stderr and "Traceback" not in proc.stderr + proc.stdout


def test_no_logs_or_an_unknown_suffix_exit_2(tmp_path: Path) -> None:
    (tmp_path / "empty").mkdir()
    (tmp_path / "notes.txt").write_text("not a log\n")
    for path, says in [
        (tmp_path / "empty", "no log files"),
        (tmp_path / "notes.txt", "unknown log format"),
    ]:
        rc = replay_main(_args(path, compare=True))
        assert rc == 2, says


@pytest.mark.parametrize("suffix", [".log", ".csv", ".asc", ".blf"])
def test_a_regular_file_of_zeros_is_read_within_bounds(
    tmp_path: Path, suffix: str, capsys: pytest.CaptureFixture[str]
) -> None:
    log = tmp_path / f"zeros{suffix}"
    log.write_bytes(bytes(3 * 1024 * 1024))  # no line end, no signature
    res = replay(log, load_config())
    assert res.frames == 0 and (res.torn or res.unresynced)
    rc, out = _compare(log, capsys)
    assert rc == 1 and "Traceback" not in out
    assert MAX_LINE_BYTES < 3 * 1024 * 1024
