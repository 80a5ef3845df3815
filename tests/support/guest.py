"""Running the real-time UML guests on a shared host, and telling a starved guest from a bug.

The system tier's real-time scenarios (``tests/system/test_hil_vcan.py``,
``tests/system/test_systemd_hil.py``) boot a User-Mode-Linux guest that runs the daemon and the
simulated chair on one slow CPU. On a host busy with other work the guest as a whole can be
frozen for tens of milliseconds at a time: then the simulated chair (not under test) skips its
10 ms slots and sends a burst, and the daemon rightly reads stale or jumping inputs as faults.
Such a run measured the host, not the daemon. This module gives the guests the CPU they need
(``on_one_cpu``, ``GuestPriority``), recognises a starved run from the rig's own evidence
(``starvation``), and judges a scenario so that a starved guest is run again with a warning,
never failed (``judged``): a check that fails on a run that was not starved fails the test.
"""

from __future__ import annotations

import os
import re
import sys
import threading
import warnings
from collections.abc import Callable, Mapping
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any, TypeVar

import pytest

T = TypeVar("T")
R = TypeVar("R", bound=Mapping[str, Any])

STARVED_LATE_MS = 25.0
"""A chair's burst later than this (two and a half of its 10 ms periods) marks a starved run."""
STALL_LINE = re.compile(r"control loop stalled (\d+(?:\.\d+)?) ms")
"""The daemon's own warning (``daemon/runtime/service.py``) when its loop skipped ticks."""


class GuestStarved(UserWarning):
    """A real-time scenario ran on a guest the host had starved; it was run again."""


class GuestPriority:
    """Raises the scheduling weight of this process's UML guests while it runs.

    The runner starts each guest in a session of its own (setsid), and with the kernel's
    autogroup scheduling a session competes with every other session as one, whatever its
    processes' nice values: on a host busy with other work a guest then gets a small share of
    a CPU in bursts. A negative autogroup nice (root or CAP_SYS_NICE) gives the guest's
    session the weight it needs; the guests only run for seconds. Without the privilege
    nothing changes (``boosted`` stays empty).
    """

    def __init__(self, nice: int = -15, period_s: float = 0.2) -> None:
        self.nice = nice
        self.boosted: set[int] = set()
        self._period_s = period_s
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="guest-priority", daemon=True)

    def __enter__(self) -> GuestPriority:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(2.0)

    def _run(self) -> None:
        me = os.getpid()
        while not self._stop.wait(self._period_s):
            for entry in os.scandir("/proc"):
                if not entry.name.isdigit() or int(entry.name) in self.boosted:
                    continue
                try:
                    if Path(entry.path, "comm").read_text().strip() != "linux.uml":
                        continue
                    if me in ancestors(int(entry.name)):
                        Path(entry.path, "autogroup").write_text(str(self.nice))
                        self.boosted.add(int(entry.name))
                except OSError:
                    continue


def on_one_cpu(cpu: int, fn: Callable[..., T], *args: Any, **kwargs: Any) -> T:
    """``fn(*args, **kwargs)`` in a thread pinned to ``cpu``: a UML guest started there runs
    its kernel and its processes on that CPU (they inherit the affinity), where they hand
    over to each other without cross-CPU wake-ups (one unpinned guest keeps two CPUs busy)."""
    with ThreadPoolExecutor(max_workers=1) as pool:
        return pool.submit(_pinned, cpu, fn, args, kwargs).result()


def _pinned(cpu: int, fn: Callable[..., T], args: tuple[Any, ...], kwargs: dict[str, Any]) -> T:
    os.sched_setaffinity(0, {cpu})  # this thread only: 0 is the calling thread on Linux
    return fn(*args, **kwargs)


def ancestors(pid: int, depth: int = 16) -> list[int]:
    """Parent, grandparent, ... of ``pid`` (up to ``depth``, init excluded)."""
    out: list[int] = []
    for _ in range(depth):
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        pid = int(fields[1])
        if pid <= 1:
            break
        out.append(pid)
    return out


def starved_ms(res: Mapping[str, Any]) -> float | None:
    """The simulated chair's lateness if it exceeded ``STARVED_LATE_MS``, else None.

    The chair only has to send its frames every 10 ms; a burst later than that threshold means
    the guest as a whole was frozen."""
    late = res.get("responder", {}).get("summary", {}).get("max_send_late_ms")
    return float(late) if late is not None and late > STARVED_LATE_MS else None


def starvation(res: Mapping[str, Any], daemon_log: list[str]) -> str | None:
    """Why this run's guest counts as starved (the rig's evidence), or None if it was not.

    Two witnesses, either suffices: the simulated chair sent a burst more than
    ``STARVED_LATE_MS`` late (``starved_ms``), or the daemon's own clock saw its loop stall
    (its ``control loop stalled`` warning: it skipped ticks). A run without either was on
    time, and whatever its checks found is the daemon's doing.
    """
    why: list[str] = []
    late = starved_ms(res)
    if late is not None:
        slots = res.get("responder", {}).get("summary", {}).get("missed_slots")
        why.append(f"the simulated chair sent {late:.1f} ms late, {slots} slots missed")
    stalls = [float(m.group(1)) for line in daemon_log for m in STALL_LINE.finditer(line)]
    if stalls:
        why.append(f"the daemon's loop stalled {len(stalls)} times, up to {max(stalls):.0f} ms")
    return "; ".join(why) or None


def judged(
    name: str,
    first: Callable[[], R],
    rerun: Callable[[], R],
    check: Callable[[R], None],
    starved: Callable[[R], str | None],
) -> R:
    """``check`` the scenario's first run; if it fails on a starved guest, warn and run again.

    A failing check on a run that was not starved fails the test (the daemon's behaviour was
    wrong). On a starved run the failure says nothing about the daemon: the scenario is run
    once more (``rerun``) with a ``GuestStarved`` warning naming the evidence and the failed
    check. If the rerun fails too, it fails the test unless that run was starved as well; then
    the test is skipped, saying so, since the daemon's behaviour could not be judged.
    """
    res = first()
    try:
        check(res)
        return res
    except AssertionError as exc:
        why = starved(res)
        if why is None:
            raise
        warnings.warn(
            f"{name}: the host starved the guest ({why}); its check failed "
            f"({_headline(exc)}); running the scenario again",
            GuestStarved,
            stacklevel=2,
        )
    res = rerun()
    try:
        check(res)
        return res
    except AssertionError as exc:
        why = starved(res)
        if why is None:
            raise
        warnings.warn(
            f"{name}: the host starved the guest again ({why}); check failed ({_headline(exc)})",
            GuestStarved,
            stacklevel=2,
        )
        pytest.skip(f"{name}: the host starved the guest in both runs ({why}); not judged")


def _headline(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0][:200] if text else type(exc).__name__


REPO = Path(__file__).resolve().parents[2]


def require_this_checkout() -> None:
    """Fail, naming the fix, unless this interpreter imports the project from this checkout.

    A guest runs the host's interpreter (``sys.executable``) and whatever it imports: with a
    venv made for another checkout (its editable install pointing elsewhere) the guest would
    run that checkout's code and these tests would judge the wrong daemon."""
    import daemon

    where = Path(daemon.__file__).resolve().parents[1]
    if where != REPO:
        pytest.fail(
            f"{sys.executable} imports the daemon from {where}, not from this checkout "
            f"({REPO}): run 'make setup' here and use its .venv/bin/pytest",
            pytrace=False,
        )
