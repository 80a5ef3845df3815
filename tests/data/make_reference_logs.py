"""Regenerate the reference logs that ``tests/integration/test_replay.py`` replays (``--compare``).

    .venv/bin/python tests/data/make_reference_logs.py

This is the project's process replay (in the manner of openpilot's): each log is a recording of
the simulated drive by the daemon as it is now, under the default configuration, and the test
suite replays it through today's ``tick`` and requires every WheelCommand, AssistStatus,
AssistState and LogEvent to come out bit for bit as recorded. A test failure therefore means the
daemon's behaviour changed. If the change is a bug, fix the code. If it is intended (a retuned
controller, a new fault rule, a changed frame), regenerate the logs with this script, look at
what changed (``wheelassist replay OLD.blf --compare`` against the old file names the first
differing frame), and commit the new logs together with the change that explains them.

The logs (BLF, each under 200 kB):

- ``default-route.blf``: the default route (viviani), 12 s from the daemon's start: waiting for
  neutral, start-up, assisted driving.
- ``faults.blf``: the same drive with a 1 s joystick dropout at 5 s (a latching stop, fault
  LogEvents, release through neutral) and a 1 s bus-off at 8 s (ticks recorded as
  COMMAND_NOT_SENT markers).
- ``middrive-stops.blf``: a scripted drive with stops, a profile button press, straight runs
  (heading hold) and a reload to n = 4, of which the first 2 s are cut away: a log that begins
  mid-drive, as a rotated black-box file does (no DAEMON_START); replay compares it from its
  re-establishment points (see ``daemon.tools.replay.run``).

The helpers (``record``, ``cut``, ``STOPS_TRACE``) are also used by the tests.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import can

from daemon.config.settings import Config, load_config
from daemon.runtime.recorder import SyncRecorder
from daemon.tools.sim.faultinject import hooks_from_specs
from daemon.tools.sim.routes import ScriptedJoystick
from daemon.tools.sim.simulation import Simulation, route_simulation

DATA_DIR = Path(__file__).resolve().parent

# (t_s, forward, side[, buttons]): start-up at rest; a profile step (button bit 1) while at rest
# at 1.2 s; straight 1.5-4.5 s; stop; straight again 8-10.5 s (heading hold); stop; a curve
# 13.4-15.5 s; stop. The reload (n = 4) comes at 12.2 s, at rest.
STOPS_TRACE: tuple[tuple[float, ...], ...] = (
    (0.0, 0.0, 0.0),
    (1.2, 0.0, 0.0, 2),
    (1.3, 0.0, 0.0, 0),
    (1.5, 0.6, 0.0),
    (4.5, 0.6, 0.0),
    (4.8, 0.0, 0.0),
    (7.5, 0.0, 0.0),
    (8.0, 0.6, 0.0),
    (10.5, 0.6, 0.0),
    (10.8, 0.0, 0.0),
    (13.0, 0.0, 0.0),
    (13.4, 0.5, 0.4),
    (15.5, 0.5, 0.4),
    (15.8, 0.0, 0.0),
)
STOPS_DURATION_S = 17.0
STOPS_RELOAD_US = 12_200_000
MIDDRIVE_CUT_S = 2.0

Hook = Callable[[Simulation, int], None]


def reload_n4(sim: Simulation, t_us: int) -> None:
    sim.core.request_reload(n=4.0)


def record(
    path: Path,
    cfg: Config,
    *,
    trace: Sequence[Sequence[float]] | None = None,
    duration_s: float = 12.0,
    faults: Sequence[str] = (),
    hooks: Sequence[tuple[int, Hook]] = (),
) -> Path:
    """Record one simulated drive to ``path`` (format by suffix): the default route, or the
    scripted stick ``trace``; ``faults`` as ``wheelassist sim --fault``."""
    if path.exists():
        path.unlink()
    fault_hooks, _ = hooks_from_specs(list(faults))
    kwargs: dict[str, Any] = {
        "recorder": SyncRecorder(path),
        "duration_s": duration_s,
        "hooks": [*fault_hooks, *hooks],
    }
    if trace is None:
        route_simulation(cfg, **kwargs).run()
    else:
        Simulation(cfg, ScriptedJoystick(trace), **kwargs).run()
    return path


def rewrite(src: Path, dst: Path, keep: Callable[[Any], Any | None]) -> Path:
    """Copy ``src`` to ``dst`` frame by frame through ``keep`` (None drops the frame)."""
    if dst.exists():
        dst.unlink()
    frames = list(can.LogReader(str(src)))
    writer = can.Logger(str(dst))
    try:
        for msg in frames:
            kept = keep(msg)
            if kept is not None:
                writer.on_message_received(kept)
    finally:
        writer.stop()
    return dst


def cut(src: Path, dst: Path, t0_s: float) -> Path:
    """The recording without its frames before ``t0_s``: a log that starts mid-drive."""
    return rewrite(src, dst, lambda m: m if m.timestamp >= t0_s else None)


def make_all(directory: Path = DATA_DIR) -> list[Path]:
    cfg = load_config()
    made = [
        record(directory / "default-route.blf", cfg),
        record(directory / "faults.blf", cfg, faults=("joystick-dropout@5:1", "bus-off@8:1")),
    ]
    full = record(
        directory / "stops-full.tmp.blf",
        cfg,
        trace=STOPS_TRACE,
        duration_s=STOPS_DURATION_S,
        hooks=[(STOPS_RELOAD_US, reload_n4)],
    )
    made.append(cut(full, directory / "middrive-stops.blf", MIDDRIVE_CUT_S))
    full.unlink()
    return made


if __name__ == "__main__":
    for p in make_all(Path(sys.argv[1]) if len(sys.argv) > 1 else DATA_DIR):
        print(f"{p}: {p.stat().st_size / 1024:.0f} kB")
