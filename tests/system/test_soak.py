"""Soak: hours of driving on simulated time with random faults, the black box recording.

The soak itself (the driver, the recorder's counting, the schedule, the checks) is
``daemon.tools.sim.soak``; see its docstring for what is checked. The suite runs the short soak
(``SHORT_S`` simulated) and compares its line with the ``soak`` block of docs/safety.md
(``make docs`` regenerates it; this test writes nothing); the figures that depend on the machine
(memory, files, wall time) are printed. ``pytest -m soak`` runs the equivalent of 8 hours
(``SOAK_HOURS`` overrides), which takes minutes to tens of minutes; at 8 hours it compares the
``soak-long`` block (``python -m daemon.tools.docs --long-soak`` regenerates it).
"""

from __future__ import annotations

import itertools
import os
import time
from pathlib import Path

import pytest

from daemon.tools.docs.generate import soak_output, stale
from daemon.tools.sim.soak import (
    FAULT_EVERY_S,
    LONG_HOURS,
    LONG_SEED,
    SHORT_S,
    SHORT_SEED,
    SHORT_WINDOWS_S,
    SOAK_FAULTS,
    check_soak,
    long_windows,
    machine_report,
    run_soak,
    schedule,
    soak_line,
)

SOAK_HOURS = float(os.environ.get("SOAK_HOURS", str(LONG_HOURS)))


def test_short_soak(tmp_path: Path) -> None:
    start = time.monotonic()
    directory = tmp_path / "blackbox"
    log, result, recorder = run_soak(SHORT_S, directory, SHORT_WINDOWS_S, seed=SHORT_SEED)
    line = soak_line("Short", SHORT_SEED, log, result, recorder, directory)
    print(f"{line} {machine_report(log, recorder)} ({time.monotonic() - start:.0f} s wall)")
    check_soak(log, result, recorder, directory)
    messages = stale([soak_output(line)])
    assert messages == [], "; ".join(messages)


@pytest.mark.soak
@pytest.mark.timeout(0)
def test_eight_hour_soak(tmp_path: Path) -> None:
    start = time.monotonic()
    directory = tmp_path / "blackbox"
    windows = long_windows(SOAK_HOURS)
    log, result, recorder = run_soak(SOAK_HOURS * 3600.0, directory, windows, seed=LONG_SEED)
    line = soak_line("Long", LONG_SEED, log, result, recorder, directory)
    wall_min = (time.monotonic() - start) / 60
    print(f"{line} {machine_report(log, recorder)}, {wall_min:.0f} min wall")
    check_soak(log, result, recorder, directory)
    if SOAK_HOURS == LONG_HOURS:
        messages = stale([soak_output(line, long=True)])
        assert messages == [], "; ".join(messages).replace(
            "make docs", "python -m daemon.tools.docs --long-soak"
        )


def test_the_schedule_covers_the_catalogue() -> None:
    """Over 8 hours every fault of the catalogue but daemon-kill comes up, many times."""
    specs = schedule(8 * 3600.0, seed=8)
    names = [s.name for s in specs]
    assert set(names) == set(SOAK_FAULTS)
    assert min(names.count(n) for n in SOAK_FAULTS) >= 20
    gaps = [b.t_s - a.t_s for a, b in itertools.pairwise(specs)]
    assert min(gaps) >= FAULT_EVERY_S - 5.0
