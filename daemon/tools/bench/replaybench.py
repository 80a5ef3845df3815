"""Replay throughput on a recorded drive, against python-can's ``LogReader`` reading it alone.

The drive is generated once by the one-process simulator
(``daemon.tools.sim.simulation.Simulation``,
the daemon's own ``DaemonCore`` against the simulated WHILL on simulated time) and recorded to
BLF, the black box's default format. A full benchmark records one hour as two half-hour
sessions simulated in parallel on the machine's two cores (so it reads like a black box after
a power cycle: two files, each starting with its DAEMON_START); ``--quick`` records two 10 s
sessions. Recordings are cached (see ``cache_dir``): generating an hour takes minutes, replaying
it seconds.

``replay_tool`` is ``wheelassist replay`` itself (``daemon.tools.replay.run.replay``).
``replay_wheelassist``
is the bare core of it: every received frame of the log into ``DaemonCore.on_frame`` in log
order, ``run_tick`` at each recorded tick (the daemon's WheelCommand), a fresh core at each
DAEMON_START, the computed WheelCommand bit-compared with the recorded one; so the difference
between the two is what the replay tool adds. ``replay_baseline`` drives
``daemon.tools.bench.baseline``
like the bare core. Timing is the process's CPU time (``time.process_time``) around the whole
pass, file reading included, as for the bare ``LogReader`` pass it is compared with: CPU time,
unlike wall time, does not count the time other processes on a shared machine held the CPU.
"""

from __future__ import annotations

import hashlib
import math
import os
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import can

GENERATOR_VERSION = "1"
SESSION_SEED = (11, 12)


@dataclass(frozen=True, slots=True)
class ReplayResult:
    frames: int
    seconds: float
    ticks: int
    mismatches: int

    @property
    def frames_per_s(self) -> float:
        return self.frames / self.seconds if self.seconds > 0 else math.nan


def cache_dir() -> Path:
    """``$WHEELASSIST_BENCH_CACHE``, else ``$XDG_CACHE_HOME/wheelassist-bench`` (~/.cache)."""
    explicit = os.environ.get("WHEELASSIST_BENCH_CACHE")
    if explicit:
        return Path(explicit)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "wheelassist-bench"


def drive_script(duration_s: float, seed: int) -> list[tuple[float, float, float]]:
    """A stick trace for a long drive: neutral start, then seeded legs of cruising, turning,
    slowing and stopping (the stick back to neutral now and then, as a user does)."""
    import numpy as np

    rng = np.random.default_rng(seed)
    rows: list[tuple[float, float, float]] = [(0.0, 0.0, 0.0), (1.0, 0.0, 0.0)]
    t = 1.0
    while t < duration_s:
        leg_s = float(rng.uniform(2.0, 12.0))
        kind = rng.random()
        if kind < 0.12:
            forward, side = 0.0, 0.0
        elif kind < 0.2:
            forward, side = float(rng.uniform(-0.5, -0.1)), float(rng.uniform(-0.2, 0.2))
        else:
            forward, side = float(rng.uniform(0.2, 1.0)), float(rng.uniform(-0.6, 0.6))
        t += float(rng.uniform(0.3, 1.0))
        rows.append((t, forward, side))
        t += leg_s
        rows.append((t, forward, side))
    rows.append((t + 1.0, 0.0, 0.0))
    return rows


def _code_digest() -> str:
    """The DBC and every source file of the two packages: a recording is bit-compared on
    replay, so any change of the daemon's behaviour (a preset, a monitor) must regenerate it."""
    import daemon
    import drivers
    from drivers.can.dbc import DBC_PATH

    digest = hashlib.sha256(DBC_PATH.read_bytes())
    for package in (daemon, drivers):
        root = Path(str(package.__file__)).parent
        for source in sorted(root.rglob("*.py")):
            digest.update(str(source.relative_to(root)).encode())
            digest.update(source.read_bytes())
    return digest.hexdigest()[:12]


def recording_paths(session_s: float) -> list[Path]:
    key = f"v{GENERATOR_VERSION}-{_code_digest()}-{int(session_s)}s"
    return [cache_dir() / f"drive-{key}-{i}.blf" for i in range(len(SESSION_SEED))]


def generate_session(path: Path, duration_s: float, seed: int) -> None:
    """Simulate one session of ``duration_s`` and record every frame to ``path`` (BLF)."""
    from daemon.config.settings import load_config
    from daemon.runtime.recorder import SyncRecorder
    from daemon.tools.sim.routes import ScriptedJoystick
    from daemon.tools.sim.simulation import Simulation

    cfg = load_config(None, ["recording.enabled=false"])
    tmp = path.with_suffix(".part.blf")
    recorder = SyncRecorder(tmp)
    sim = Simulation(
        cfg,
        ScriptedJoystick(drive_script(duration_s, seed)),
        seed=seed,
        duration_s=duration_s,
        recorder=recorder,
    )
    sim.run()
    tmp.replace(path)


def ensure_recording(session_s: float) -> list[Path]:
    """The cached recording of ``len(SESSION_SEED)`` sessions, generated where missing (the
    sessions in parallel processes, one per core)."""
    paths = recording_paths(session_s)
    missing = [(p, s) for p, s in zip(paths, SESSION_SEED, strict=True) if not p.is_file()]
    if missing:
        cache_dir().mkdir(parents=True, exist_ok=True)
        procs = [
            subprocess.Popen(
                [
                    sys.executable,
                    "-c",
                    "import sys; from pathlib import Path; "
                    "from daemon.tools.bench.replaybench import "
                    "generate_session; generate_session(Path(sys.argv[1]), float(sys.argv[2]), "
                    "int(sys.argv[3]))",
                    str(p),
                    str(session_s),
                    str(seed),
                ],
                env=_child_env(),
            )
            for p, seed in missing
        ]
        failed = [p.args for p in procs if p.wait() != 0]
        if failed:
            raise RuntimeError(f"generating the recorded drive failed: {failed}")
    return paths


def _child_env() -> dict[str, str]:
    root = str(Path(__file__).resolve().parents[3])
    env = dict(os.environ)
    env["PYTHONPATH"] = root + os.pathsep + env.get("PYTHONPATH", "")
    return env


def read_only(paths: Sequence[Path]) -> ReplayResult:
    """python-can's LogReader alone: every message of every file, nothing done with it."""
    frames = 0
    start = time.process_time()
    for path in paths:
        for _msg in can.LogReader(str(path)):
            frames += 1
    return ReplayResult(frames, time.process_time() - start, 0, 0)


def replay_tool(paths: Sequence[Path]) -> ReplayResult:
    """``wheelassist replay`` itself (``daemon.tools.replay.run.replay``, which also compares every
    frame
    the daemon sent byte for byte), file by file; mismatches are its differing frames."""
    from daemon.config.settings import load_config
    from daemon.tools.replay.run import replay
    from drivers.can.codec import Codec

    cfg = load_config(None, ["recording.enabled=false"])
    codec = Codec.from_dbc()
    frames = ticks = mismatches = 0
    start = time.process_time()
    for path in paths:
        result = replay(path, cfg, keep_ticks=False, codec=codec)
        frames += result.frames
        ticks += result.ticks
        mismatches += sum(result.differing.values()) + (0 if result.identical else 1)
    return ReplayResult(frames, time.process_time() - start, ticks, mismatches)


def replay_wheelassist(paths: Sequence[Path]) -> ReplayResult:
    from daemon.config.settings import load_config
    from daemon.protocol.framed import START_FRESH, DaemonCore, LogKind
    from drivers.can.codec import Codec

    settings = load_config(None, ["recording.enabled=false"]).tick_settings()
    codec = Codec.from_dbc()
    wheel_id = codec.arbitration_id("WheelCommand")
    log_id = codec.arbitration_id("LogEvent")
    frames = ticks = mismatches = 0
    core: DaemonCore | None = None
    start = time.process_time()
    for path in paths:
        for msg in can.LogReader(str(path)):
            frames += 1
            arb = msg.arbitration_id
            if msg.is_rx:
                if core is not None:
                    core.on_frame(
                        arb,
                        msg.data,
                        round(msg.timestamp * 1e6),
                        is_extended=msg.is_extended_id,
                        is_remote=msg.is_remote_frame,
                        is_error=msg.is_error_frame,
                    )
            elif arb == wheel_id:
                if core is not None:
                    tf = core.run_tick(round(msg.timestamp * 1e6))
                    ticks += 1
                    if tf.wheel_command[1] != msg.data:
                        mismatches += 1
            elif arb == log_id and msg.data[0] == LogKind.DAEMON_START:
                if msg.data[1] | msg.data[2] << 8 == START_FRESH:
                    core = DaemonCore(settings, codec)
                elif core is not None:
                    core.peer_restarted()
    return ReplayResult(frames, time.process_time() - start, ticks, mismatches)


def replay_baseline(paths: Sequence[Path]) -> ReplayResult:
    from daemon.config.settings import load_config
    from daemon.protocol.framed import START_FRESH, LogKind
    from daemon.tools.bench.baseline import BaselineDaemon
    from drivers.can.codec import Codec

    cfg = load_config(None, ["recording.enabled=false"])
    codec = Codec.from_dbc()
    wheel_id = codec.arbitration_id("WheelCommand")
    log_id = codec.arbitration_id("LogEvent")
    frames = ticks = mismatches = 0
    daemon: BaselineDaemon | None = None
    start = time.process_time()
    for path in paths:
        for msg in can.LogReader(str(path)):
            frames += 1
            arb = msg.arbitration_id
            if msg.is_rx:
                if daemon is not None:
                    daemon.handle(msg, round(msg.timestamp * 1e6))
            elif arb == wheel_id:
                if daemon is not None:
                    t_us = round(msg.timestamp * 1e6)
                    daemon.tick_once(t_us, t_us)
                    ticks += 1
                    if daemon.last_wheel_command != msg.data:
                        mismatches += 1
            elif arb == log_id and msg.data[0] == LogKind.DAEMON_START:
                if msg.data[1] | msg.data[2] << 8 == START_FRESH:
                    daemon = BaselineDaemon(cfg, None)
                elif daemon is not None:
                    daemon.counters.reset()
    return ReplayResult(frames, time.process_time() - start, ticks, mismatches)
