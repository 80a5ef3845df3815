"""Log replay (``daemon.tools.replay.run``): recordings re-run through the very tick the service
runs.

Every expectation here is independent of the replay's own output: identity is checked against
the frames the simulated daemon recorded, times against the log's own Joystick frames or the
fault schedule, and "not identical" against a configuration known to differ.
"""

from __future__ import annotations

import math
import random
import subprocess
import sys
from pathlib import Path
from typing import Any

import can
import pytest
from reference_logs import MAKER

from daemon.config.settings import Config, load_config
from daemon.core.faults import Fault
from daemon.protocol.framed import START_FRESH, DaemonCore, LogKind
from daemon.runtime.recorder import SyncRecorder
from daemon.tools.replay.cli import main as replay_main
from daemon.tools.replay.play import play
from daemon.tools.replay.result import ReplayResult
from daemon.tools.replay.resync import warmup_us
from daemon.tools.replay.run import replay
from daemon.tools.sim.simulation import route_simulation
from drivers.can.codec import Codec

DATA = Path(__file__).resolve().parents[1] / "data"
REFERENCE_LOGS = ("default-route.blf", "faults.blf", "middrive-stops.blf")
CODEC = Codec.from_dbc()
WHEEL = CODEC.arbitration_id("WheelCommand")
STATUS = CODEC.arbitration_id("AssistStatus")
LOG_EVENT = CODEC.arbitration_id("LogEvent")
JOYSTICK = CODEC.arbitration_id("Joystick")


@pytest.fixture(scope="module")
def cfg() -> Config:
    return load_config()


class _Tee:
    """One simulated drive recorded into several formats at once."""

    def __init__(self, paths: list[Path]) -> None:
        self.recorders = [SyncRecorder(p) for p in paths]

    def record(self, msg: can.Message) -> None:
        for r in self.recorders:
            r.record(msg)

    def close(self) -> None:
        for r in self.recorders:
            r.close()


@pytest.fixture(scope="module")
def route_logs(tmp_path_factory: pytest.TempPathFactory, cfg: Config) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("route")
    paths = {ext: d / f"route.{ext}" for ext in ("blf", "asc", "log", "csv")}
    route_simulation(cfg, recorder=_Tee(list(paths.values())), duration_s=12.0).run()
    return paths


def _frames(path: Path) -> list[Any]:
    return list(can.LogReader(str(path)))


def _logged_wheel(path: Path) -> list[bytes]:
    return [bytes(m.data) for m in _frames(path) if m.arbitration_id == WHEEL and not m.is_rx]


def _first_deflection_s(path: Path, deadband: float) -> float:
    for m in _frames(path):
        if m.arbitration_id == JOYSTICK:
            v = CODEC.decode_values("Joystick", m.data)
            assert isinstance(v, dict)
            if math.hypot(v["Forward"], v["Side"]) > deadband:
                return float(m.timestamp)
    raise AssertionError("the stick never deflects")


# ------------------------------------------------------------------- identical replays


@pytest.fixture(scope="module")
def route_replays(route_logs: dict[str, Path], cfg: Config) -> dict[str, ReplayResult]:
    return {ext: replay(p, cfg) for ext, p in route_logs.items()}


@pytest.mark.parametrize("ext", ["blf", "asc", "log", "csv"])
def test_recorded_route_replays_bit_identically(
    route_logs: dict[str, Path], route_replays: dict[str, ReplayResult], ext: str
) -> None:
    res = route_replays[ext]
    assert res.first_difference is None, res.first_difference.describe()
    assert res.identical and res.starts_fresh
    frames = _frames(route_logs["blf"])
    logged = _logged_wheel(route_logs["blf"])
    assert len(logged) == 1200 and res.ticks == 1200 == res.ticks_compared
    # Every daemon frame was compared: 1200 commands, the 10 Hz status pairs, every LogEvent.
    n_status = sum(1 for m in frames if m.arbitration_id == STATUS)
    n_events = sum(1 for m in frames if m.arbitration_id == LOG_EVENT)
    assert res.compared["WheelCommand"] == 1200
    assert res.compared["AssistStatus"] == res.compared["AssistState"] == n_status == 120
    assert res.compared["LogEvent"] == n_events >= 2  # the start, the start-up latch cleared
    assert [t.wheel for t in res.tick_log] == logged
    assert res.direction == ("by-id" if ext == "csv" else "recorded")


def test_the_formats_give_the_same_commands(route_replays: dict[str, ReplayResult]) -> None:
    reference = [(t.t_us, t.wheel, t.mode, t.fault_bits) for t in route_replays["blf"].tick_log]
    for ext, res in route_replays.items():
        assert [(t.t_us, t.wheel, t.mode, t.fault_bits) for t in res.tick_log] == reference, ext


def test_a_log_shifted_in_time_replays_to_the_same_bits(
    route_logs: dict[str, Path],
    route_replays: dict[str, ReplayResult],
    cfg: Config,
    tmp_path: Path,
) -> None:
    base = route_replays["blf"]
    for ext, offset_s in (("blf", 12345.678901), ("log", 1.7e9 + 0.123457), ("asc", 77.000321)):

        def shift(m: Any, offset_s: float = offset_s) -> Any:
            m.timestamp += offset_s
            return m

        shifted = MAKER.rewrite(route_logs["blf"], tmp_path / f"shifted.{ext}", shift)
        res = replay(shifted, cfg)
        assert res.identical, (ext, res.first_difference)
        assert [(t.t_us, t.wheel) for t in res.tick_log] == [
            (t.t_us, t.wheel) for t in base.tick_log
        ], ext


# ------------------------------------------------------------------ differences found


def test_a_changed_controller_parameter_fails_at_the_first_deflection(
    route_logs: dict[str, Path],
) -> None:
    path = route_logs["blf"]
    what_if = load_config(None, ["controller.mu_r=0.04"])  # lambda_t 1.05 >= 1 + mu_r
    res = replay(path, what_if)
    d = res.first_difference
    assert d is not None and not res.identical
    assert d.message == "WheelCommand"
    t_stick = _first_deflection_s(path, what_if.controller.config.stick_deadband)
    # mu_r only shapes the assistive command: nothing can differ before the stick moves, and
    # the first moving commands already do (within the first few ticks of ramp-up).
    assert t_stick <= d.t_s <= t_stick + 0.3
    assert d.logged is not None and d.computed is not None and d.logged != d.computed
    assert d.logged == _logged_wheel(path)[d.tick_index]
    assert isinstance(d.logged_values, dict) and isinstance(d.computed_values, dict)
    assert (d.logged_values["LeftWheelSpeed"], d.logged_values["RightWheelSpeed"]) != (
        d.computed_values["LeftWheelSpeed"],
        d.computed_values["RightWheelSpeed"],
    )
    # The commands differ first. Later the replayed daemon judges the logged wheels against its
    # own, different commands, so its motor monitors may see a wheel "not following" and the
    # status frames and fault LogEvents then differ too (any threshold trips in a long what-if).
    assert "WheelCommand" in res.differing
    assert set(res.differing) <= {"WheelCommand", "AssistStatus", "LogEvent"}
    assert f"frame {d.frame_index}" in d.describe() and "LeftWheelSpeed" in d.describe()


def test_a_changed_n_shows_first_in_the_heartbeat(route_logs: dict[str, Path]) -> None:
    res = replay(route_logs["blf"], load_config(None, ["controller.n=3"]))
    d = res.first_difference
    assert d is not None and d.message == "AssistStatus" and d.tick_index == 0
    assert isinstance(d.logged_values, dict) and isinstance(d.computed_values, dict)
    assert (d.logged_values["Reliance"], d.computed_values["Reliance"]) == (2.0, 3.0)
    assert res.differing["WheelCommand"] > 0


# ----------------------------------------------------------- inputs the log carries


def test_a_config_reload_is_followed_from_its_log_event(cfg: Config, tmp_path: Path) -> None:
    path = MAKER.record(
        tmp_path / "reload.blf", cfg, duration_s=10.0, hooks=[(6_000_000, MAKER.reload_n4)]
    )
    res = replay(path, cfg)
    assert res.identical, res.first_difference

    # Without its CONFIG_RELOAD record the same log no longer replays: replay acted on it.
    def is_reload(m: Any) -> bool:
        if m.arbitration_id != LOG_EVENT:
            return False
        v = CODEC.decode_values("LogEvent", m.data)
        return isinstance(v, dict) and v["Kind"] == LogKind.CONFIG_RELOAD

    reloads = [m for m in _frames(path) if is_reload(m)]
    assert len(reloads) == 1 and reloads[0].timestamp == pytest.approx(6.003, abs=0.011)
    value = CODEC.decode_values("LogEvent", reloads[0].data)
    assert isinstance(value, dict) and value["Value"] == 4.0
    stripped = MAKER.rewrite(path, tmp_path / "stripped.blf", lambda m: None if is_reload(m) else m)
    bad = replay(stripped, cfg)
    assert bad.first_difference is not None
    assert bad.first_difference.t_s == pytest.approx(reloads[0].timestamp, abs=0.011)


def test_a_shutdown_mid_drive_is_followed_from_its_log_event(cfg: Config, tmp_path: Path) -> None:
    def term(sim: Any, t: int) -> None:
        sim.shutdown_requested = True

    path = MAKER.record(tmp_path / "term.blf", cfg, duration_s=10.0, hooks=[(7_000_000, term)])
    res = replay(path, cfg)
    assert res.identical, res.first_difference

    def is_shutdown(m: Any) -> bool:
        if m.arbitration_id != LOG_EVENT:
            return False
        v = CODEC.decode_values("LogEvent", m.data)
        return isinstance(v, dict) and v["Kind"] == LogKind.SHUTDOWN

    marks = [m for m in _frames(path) if is_shutdown(m)]
    assert len(marks) == 1 and marks[0].timestamp == pytest.approx(7.003, abs=0.011)
    stripped = MAKER.rewrite(
        path, tmp_path / "no-term.blf", lambda m: None if is_shutdown(m) else m
    )
    bad = replay(stripped, cfg)
    assert bad.first_difference is not None, "without the record, the stop cannot be followed"


def test_faults_and_a_bus_off_replay_identically(cfg: Config, tmp_path: Path) -> None:
    path = MAKER.record(
        tmp_path / "faults.blf", cfg, faults=("joystick-dropout@4:1", "bus-off@8:1")
    )
    res = replay(path, cfg)
    assert res.identical, res.first_difference
    # bus-off for 1 s at 100 Hz: that many ticks were recorded as COMMAND_NOT_SENT markers.
    assert res.ticks_bus_down == pytest.approx(100, abs=1)
    down = [t for t in res.tick_log if not t.bus_ok]
    assert down[0].t_s == pytest.approx(8.0, abs=0.011) and down[-1].t_s < 9.01
    # The faults' events (raised, cleared) were compared too, not only the markers.
    events = []
    for m in _frames(path):
        if m.arbitration_id == LOG_EVENT:
            v = CODEC.decode_values("LogEvent", m.data)
            assert isinstance(v, dict)
            events.append((int(v["Kind"]), int(v["Code"])))
    raised = {Fault(code) for kind, code in events if kind == LogKind.FAULT_RAISED}
    assert {Fault.JOYSTICK_STALE, Fault.BUS_LOSS} <= raised
    assert res.compared["LogEvent"] == len(events)


@pytest.mark.parametrize("spec", ["bad-crc@3:1", "garbage-flood@3:0.5", "daemon-stall@3:0.3"])
def test_rejected_frames_foreign_traffic_and_a_stall_replay_identically(
    cfg: Config, tmp_path: Path, spec: str
) -> None:
    path = MAKER.record(tmp_path / "f.blf", cfg, duration_s=5.0, faults=(spec,))
    res = replay(path, cfg)
    assert res.identical, res.first_difference


def _jittered(src: Path, dst: Path, cfg: Config, seed: int, offset_s: float) -> Path:
    """A service-like recording: the simulated chair's frames, the daemon's ticks on a jittered
    clock (0-2.5 ms late, as a loaded loop), recorded in the service's order."""
    rng = random.Random(seed)
    rx = [m for m in _frames(src) if m.is_rx]
    core = DaemonCore(cfg.tick_settings())
    out: list[can.Message] = []

    def rec(t_us: int, arb: int, data: bytes, is_rx: bool) -> None:
        out.append(
            can.Message(
                timestamp=t_us / 1e6 + offset_s,
                arbitration_id=arb,
                data=data,
                is_extended_id=False,
                is_rx=is_rx,
            )
        )

    rec(0, *core.log_event(LogKind.DAEMON_START, START_FRESH, 0.0), False)
    i, k = 0, 0
    end_us = round(rx[-1].timestamp * 1e6)
    while (t_tick := 3000 + 10_000 * k + rng.randint(0, 2500)) <= end_us:
        while i < len(rx) and round(rx[i].timestamp * 1e6) <= t_tick:
            t_us = round(rx[i].timestamp * 1e6)
            rec(t_us, rx[i].arbitration_id, bytes(rx[i].data), True)
            core.on_frame(rx[i].arbitration_id, rx[i].data, t_us)
            i += 1
        for arb, data in core.run_tick(t_tick).records:
            rec(t_tick, arb, data, False)
        k += 1
    writer = can.Logger(str(dst))
    for m in out:
        writer.on_message_received(m)
    writer.stop()
    return dst


# -------------------------------------------------------------------- mid-drive logs


@pytest.fixture(scope="module")
def stops_log(tmp_path_factory: pytest.TempPathFactory, cfg: Config) -> Path:
    d = tmp_path_factory.mktemp("stops")
    path: Path = MAKER.record(
        d / "stops.blf", cfg, trace=MAKER.STOPS_TRACE, duration_s=MAKER.STOPS_DURATION_S
    )
    return path


def test_a_mid_drive_log_is_compared_from_its_re_establishment_point(
    stops_log: Path, cfg: Config, tmp_path: Path
) -> None:
    assert replay(stops_log, cfg).identical
    cut_s = 2.0
    cut = MAKER.cut(stops_log, tmp_path / "cut.blf", cut_s)
    res = replay(cut, cfg)
    assert not res.starts_fresh
    assert res.first_difference is None, res.first_difference.describe()
    assert res.identical
    # The first point R: in the first stop (stick neutral from 4.8 s, the stop takes < 1 s),
    # after the warm-up; the cut log's times start at its first frame.
    t0 = _frames(cut)[0].timestamp
    r1 = res.reestablished_s[0] - t0 + cut_s
    assert cut_s + warmup_us(cfg.tick_settings()) / 1e6 <= r1
    assert 4.8 < r1 < 7.5
    compared = [t for t in res.tick_log if t.compared]
    assert compared[0].t_s > res.reestablished_s[0]
    # Heading hold runs whenever the chair drives assisted, so only the three stops after
    # the warm-up are verifiable (about 4 s of the 15 s after the cut).
    assert len(compared) > 350
    # The profile button at 1.2 s (before the cut) changed the profile; a fresh core starts in
    # the configured one, so identity after R needs the profile taken from the log.
    assert cfg.profiles.active == 1
    first_status = next(m for m in _frames(cut) if m.arbitration_id == STATUS)
    v = CODEC.decode_values("AssistStatus", first_status.data)
    assert isinstance(v, dict) and v["Profile"] == 0


def test_heading_hold_in_a_mid_drive_log_is_not_verifiable_and_really_differs(
    stops_log: Path, cfg: Config, tmp_path: Path
) -> None:
    res = replay(MAKER.cut(stops_log, tmp_path / "cut.blf", 2.0), cfg)
    assert res.identical and len(res.reestablished_s) == 3  # one in each stop
    r1, r2, r3 = res.reestablished_s
    held = [t for t in res.tick_log if r1 < t.t_s <= r2 and not t.compared]
    # The curve after the second stop is held as well (the hold follows the stick).
    curve_held = [t for t in res.tick_log if r2 < t.t_s <= r3 and not t.compared]
    assert len(held) > 200 and len(curve_held) > 150
    assert res.ticks_unverifiable == len(held) + len(curve_held)

    # The straight run after the first stop depends on the gyro bias and heading the daemon
    # learnt before the cut: the recomputed speeds really do differ there (counters agree).
    def decoded(data: bytes | None) -> dict[str, float]:
        assert data is not None
        return CODEC.decode_cantools(WHEEL, data)

    pairs = [(decoded(t.wheel), decoded(t.logged_wheel)) for t in held]
    speeds = ("LeftWheelSpeed", "RightWheelSpeed")
    differ = sum(any(a[k] != b[k] for k in speeds) for a, b in pairs)
    assert differ > len(held) // 4
    assert all(a["Counter"] == b["Counter"] for a, b in pairs)
    # After the last stop everything is compared again.
    assert any(t.compared and t.t_s > r3 for t in res.tick_log)


def test_service_like_jittered_logs_replay_in_full_and_from_mid_drive(
    stops_log: Path, cfg: Config, tmp_path: Path
) -> None:
    jittered = _jittered(stops_log, tmp_path / "jit.blf", cfg, seed=7, offset_s=5000.0)
    res = replay(jittered, cfg)
    assert res.identical and res.starts_fresh, res.first_difference
    # BLF keeps no absolute start for a non-Unix time: the times read back begin near 0.
    t0 = _frames(jittered)[0].timestamp
    assert t0 < 1.0
    cut = MAKER.cut(jittered, tmp_path / "jitcut.blf", t0 + 2.0)
    mid = replay(cut, cfg)
    assert mid.identical, mid.first_difference
    assert mid.compared["AssistStatus"] > 30  # the status ticks follow the log's own jitter


def test_a_log_never_at_rest_is_not_claimed_identical(
    route_logs: dict[str, Path], cfg: Config, tmp_path: Path
) -> None:
    cut = MAKER.cut(route_logs["blf"], tmp_path / "cut.blf", 3.0)
    res = replay(cut, cfg)
    assert res.reestablished_s == [] and res.frames_compared == 0 and not res.identical
    assert replay_main(_args(cut, compare=True)) == 1


# ----------------------------------------------------------------- reference logs, CLI


@pytest.mark.parametrize("name", REFERENCE_LOGS)
def test_reference_logs_replay_identically(name: str, cfg: Config) -> None:
    path = DATA / name
    assert path.stat().st_size < 200 * 1024
    res = replay(path, cfg)
    assert res.first_difference is None, (
        f"{name}: the daemon's behaviour changed; if intended, regenerate with "
        f"tests/data/make_reference_logs.py\n{res.first_difference.describe()}"
    )
    assert res.identical and res.ticks >= 1000


def test_cli_replay_compare_exits_0() -> None:
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "daemon.cli",
            "replay",
            str(DATA / "default-route.blf"),
            "--compare",
            "--no-progress",
        ],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "identical" in proc.stdout


def _args(log: Path, **kw: Any) -> Any:
    from daemon.cli import build_parser

    argv = ["replay", str(log), "--no-progress"]
    for key, value in kw.items():
        if value is True:
            argv.append(f"--{key}")
        elif isinstance(value, list):
            for v in value:
                argv += [f"--{key}", v]
        else:
            argv += [f"--{key}", str(value)]
    return build_parser().parse_args(argv)


def test_what_if_writes_commands_and_a_replayable_recording(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    log = DATA / "default-route.blf"
    out = tmp_path / "out"
    rc = replay_main(_args(log, compare=True, set=["controller.n=4"], out=out))
    assert rc == 1
    text = capsys.readouterr().out
    assert "first difference" in text and "logged" in text and "replayed" in text
    rows = (out / "commands.csv").read_text().splitlines()
    header = rows[0].split(",")
    assert header[:3] == ["t_s", "bus_ok", "left_radps"] and "logged_left_radps" in header
    logged = _logged_wheel(log)
    assert len(rows) - 1 == len(logged)
    body = [dict(zip(header, r.split(","), strict=True)) for r in rows[1:]]
    for row, data in zip(body, logged, strict=True):
        v = CODEC.decode_values("WheelCommand", data)
        assert isinstance(v, dict)
        assert float(row["logged_left_radps"]) == pytest.approx(v["LeftWheelSpeed"], abs=1e-9)
    assert any(r["left_radps"] != r["logged_left_radps"] for r in body)
    # The what-if recording is itself a recording of a daemon with n = 4: it replays
    # identically under that configuration, and not under the default one.
    what_if = load_config(None, ["controller.n=4"])
    assert replay(out / "replayed.blf", what_if).identical
    assert not replay(out / "replayed.blf", load_config()).identical


def test_cli_usage_errors(tmp_path: Path) -> None:
    assert replay_main(_args(tmp_path / "missing.blf", compare=True)) == 2
    (tmp_path / "x.txt").write_text("nothing")
    assert replay_main(_args(tmp_path / "x.txt", compare=True)) == 2


def test_a_torn_log_replays_up_to_the_tear(
    route_logs: dict[str, Path], cfg: Config, tmp_path: Path
) -> None:
    # A file cut by a power loss in the middle of a record: the frames before it still count.
    text = route_logs["log"].read_bytes()
    torn = tmp_path / "torn.log"
    torn.write_bytes(text[: len(text) // 2 + 7])
    res = replay(torn, cfg)
    whole = len(_logged_wheel(route_logs["blf"]))
    assert whole // 2 - 50 < res.ticks < whole // 2 + 50
    assert res.first_difference is None and res.identical


# ----------------------------------------------------------------------------- play


def test_play_sends_only_the_chair_side_in_real_time(tmp_path: Path, cfg: Config) -> None:
    short = MAKER.rewrite(
        DATA / "default-route.blf",
        tmp_path / "short.blf",
        lambda m: m if m.timestamp < 0.3 else None,
    )
    expected = [(m.arbitration_id, bytes(m.data)) for m in _frames(short) if m.is_rx]
    channel = f"replay-play-{random.getrandbits(32):08x}"
    tx = can.Bus(interface="virtual", channel=channel)
    rx = can.Bus(interface="virtual", channel=channel)
    try:
        sent = play(short, cfg, bus=tx)
        got: list[tuple[int, bytes]] = []
        stamps: list[float] = []
        while (m := rx.recv(timeout=0.05)) is not None:
            got.append((m.arbitration_id, bytes(m.data)))
            stamps.append(m.timestamp)
    finally:
        tx.shutdown()
        rx.shutdown()
    assert sent == len(expected) and got == expected
    assert all(arb not in (WHEEL, STATUS, LOG_EVENT) for arb, _ in got)
    assert stamps[-1] - stamps[0] == pytest.approx(0.29, abs=0.1)


# ------------------------------------------------------------------ black-box directories


@pytest.fixture(scope="module")
def black_box(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    """The default-route reference drive through the service's recorder, rotated into files."""
    from daemon.config.sections import Recording
    from daemon.runtime.blackbox import BlackBoxRecorder
    from daemon.runtime.blackbox_read import recording_files

    d = tmp_path_factory.mktemp("blackbox")
    rec = BlackBoxRecorder(
        Recording(directory=str(d), format="blf", max_file_mb=0.1, max_total_mb=100.0)
    )
    for m in _frames(DATA / "default-route.blf"):
        rec.record(m)
    rec.close()
    assert rec.stats.dropped_queue_full == 0
    files = recording_files(d)
    assert len(files) >= 3
    return files


def test_a_black_box_directory_replays_as_one_recording(black_box: list[Path], cfg: Config) -> None:
    whole = replay(black_box[0].parent, cfg)
    assert whole.identical and whole.starts_fresh and whole.ticks == whole.ticks_compared == 1200
    assert [t.wheel for t in whole.tick_log] == _logged_wheel(DATA / "default-route.blf")
    # A later file alone starts mid-drive; the route never rests again, so nothing in it can be
    # verified, and replay says so rather than comparing against a guessed state.
    later = replay(black_box[1], cfg)
    assert not later.starts_fresh and later.reestablished_s == [] and later.frames_compared == 0


@pytest.mark.parametrize("damage", ["chopped", "unfinished"])
def test_a_damaged_file_inside_a_directory_makes_the_state_unknown(
    black_box: list[Path], cfg: Config, tmp_path: Path, damage: str
) -> None:
    import shutil

    from can.io.blf import BLFWriter

    d = tmp_path / "bb"
    d.mkdir()
    for p in black_box:
        shutil.copy(p, d / p.name)
    second = d / black_box[1].name
    if damage == "chopped":  # cut in the middle of a container
        data = second.read_bytes()
        second.write_bytes(data[: len(data) * 2 // 3])
    else:  # a power cut: data flushed, the writer never stopped (header never completed)
        frames = _frames(black_box[1])
        second.unlink()
        writer = BLFWriter(str(second))
        writer.start_timestamp = 0.0
        for m in frames:
            writer.on_message_received(m)
        writer._flush()
        writer.file.close()
    res = replay(d, cfg)
    assert len(res.torn) == 1 and black_box[1].name in res.torn[0]
    first_ticks = replay(black_box[0], cfg).ticks
    assert res.first_difference is None
    # Compared: the first file and the second up to where it ends; nothing after the gap.
    assert first_ticks <= res.ticks_compared < res.ticks
    assert not any(t.compared for t in res.tick_log[res.ticks_compared :])


def test_progress_only_on_a_terminal_and_not_when_disabled(cfg: Config) -> None:
    import io

    from daemon.tools.replay.progress import make_progress

    class Tty(io.StringIO):
        def isatty(self) -> bool:
            return True

    assert make_progress(True, io.StringIO()) is None  # not a terminal: no bar
    assert make_progress(False, Tty()) is None  # --no-progress
    stream = Tty()
    show = make_progress(True, stream)
    assert show is not None
    res = replay(DATA / "default-route.blf", cfg, progress=show, keep_ticks=False)
    assert res.identical
    final = stream.getvalue().rstrip().split("\r")[-1]
    assert final.replace(" ", "").startswith("replay") and "100%" in final.replace(" ", "")
