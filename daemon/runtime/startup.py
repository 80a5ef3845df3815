"""Signals of ``wheelassist run`` from its first line to its last: :class:`SignalGate`.

The gate is installed by ``daemon.cli.main`` before anything else of ``run`` is imported, and
never removed, so that the process cannot be stopped half-way through its cleanup (which would
leave an unfinished black-box file). A signal's effect depends on the phase: STARTING (a stop
raises :class:`StopDuringStartup`, the caller exits 0 with a message), DEFERRED (noted only,
while asyncio starts), RUNNING (the service's stop or reload, through
``loop.call_soon_threadsafe``), STOPPING (counted and ignored). docs/runtime.md gives each phase
in full and what a signal before ``daemon.cli.main`` still does.

This module is imported on the path of every ``wheelassist run`` before anything heavy: it
imports only light modules of the standard library (and the exit codes). The gate is
process-wide state by nature (signal dispositions are), hence the one module-level instance.
"""

from __future__ import annotations

import asyncio
import contextlib
import enum
import signal
import sys
from collections.abc import Callable, Sequence
from types import FrameType
from typing import Any

from daemon.exitcodes import ExitCode

HANDLED = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


class StopDuringStartup(BaseException):
    """SIGINT/SIGTERM arrived before the control loop ran. A BaseException, like
    KeyboardInterrupt, so that no ``except Exception`` of the start-up path swallows it."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal_name(signum))
        self.signum = signum


class Phase(enum.Enum):
    STARTING = "starting"
    DEFERRED = "deferred"
    RUNNING = "running"
    STOPPING = "stopping"


def signal_name(signum: int) -> str:
    try:
        return signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"


StopCallback = Callable[[int], None]
HupCallback = Callable[[], None]


class SignalGate:
    """Python-level handlers for INT/TERM/HUP whose effect follows the process's phase."""

    def __init__(self) -> None:
        self.phase = Phase.STARTING
        self.stop_signal: int | None = None
        """The first SIGINT/SIGTERM seen (None: no stop asked for)."""
        self.hups_pending = 0
        self.ignored: list[int] = []
        """Signals that arrived while STOPPING (kept to the first 100)."""
        self.ignored_total = 0
        self._previous: dict[int, Any] = {}
        self._loop: asyncio.AbstractEventLoop | None = None
        self._on_stop: StopCallback | None = None
        self._on_hup: HupCallback | None = None

    # --------------------------------------------------------------------- installing

    def install(self) -> bool:
        """Take over INT/TERM/HUP; False (nothing changed) outside the main thread."""
        try:
            for sig in HANDLED:
                self._previous[sig] = signal.signal(sig, self._handle)
        except ValueError:  # not the main thread: signals cannot be handled here
            self.restore()
            return False
        return True

    @property
    def installed(self) -> bool:
        return bool(self._previous) and all(signal.getsignal(s) == self._handle for s in HANDLED)

    def restore(self) -> None:
        """Give the signals back their earlier handlers (for callers other than ``run``)."""
        previous, self._previous = self._previous, {}
        for sig, handler in previous.items():
            with contextlib.suppress(ValueError, TypeError):
                signal.signal(sig, handler if handler is not None else signal.SIG_DFL)

    # ------------------------------------------------------------------------ phases

    def defer(self) -> None:
        """From now on signals are only noted (asyncio is about to start)."""
        if self.phase is Phase.STARTING:
            self.phase = Phase.DEFERRED

    def attach(
        self, loop: asyncio.AbstractEventLoop, on_stop: StopCallback, on_hup: HupCallback
    ) -> int | None:
        """The loop runs: hand signals to it. Returns the stop signal noted before (the
        caller stops at once), and schedules one reload if SIGHUPs were queued."""
        self._loop, self._on_stop, self._on_hup = loop, on_stop, on_hup
        self.phase = Phase.RUNNING
        if self.hups_pending:
            self.hups_pending = 0
            loop.call_soon(on_hup)
        return self.stop_signal

    def detach(self) -> None:
        """The loop is done: from now on signals are counted and ignored."""
        self.phase = Phase.STOPPING
        self._loop = self._on_stop = self._on_hup = None

    # ----------------------------------------------------------------------- handler

    def seal(self) -> None:
        """The very end of the process: INT/TERM/HUP ignored from here on, so that the
        interpreter's exit cannot be cut short. (It gives a signal with a Python handler its
        default action back before it is done, but leaves an ignored one ignored; blocking
        would not do, since a mask is per thread and any other thread could take it.)"""
        self.detach()
        for sig in HANDLED:
            with contextlib.suppress(ValueError, OSError):
                signal.signal(sig, signal.SIG_IGN)

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        phase = self.phase
        if phase is Phase.STOPPING:
            self.ignored_total += 1
            if len(self.ignored) < 100:
                self.ignored.append(signum)
            return
        if signum == signal.SIGHUP:
            if phase is Phase.RUNNING and self._on_hup is not None:
                self._call(self._on_hup)
            else:
                self.hups_pending += 1
            return
        if self.stop_signal is None:
            self.stop_signal = signum
        if phase is Phase.STARTING:
            self.phase = Phase.STOPPING  # the cleanup that follows is not interrupted again
            raise StopDuringStartup(signum)
        on_stop = self._on_stop
        if phase is Phase.RUNNING and on_stop is not None:
            self._call(lambda: on_stop(signum))

    def _call(self, fn: Callable[[], None]) -> None:
        loop = self._loop
        if loop is not None:
            with contextlib.suppress(RuntimeError):  # the loop closed meanwhile
                loop.call_soon_threadsafe(fn)


_gate: SignalGate | None = None


def current_gate() -> SignalGate | None:
    """The gate ``install_gate`` put in place, if its handlers are still the ones in force."""
    return _gate if _gate is not None and _gate.installed else None


def install_gate() -> SignalGate:
    """A fresh gate in the STARTING phase, installed (the process's one gate from now on)."""
    global _gate
    gate = SignalGate()
    if gate.install():
        _gate = gate
    return gate


def is_run_command(argv: Sequence[str]) -> bool:
    return len(argv) > 0 and argv[0] == "run"


def guarded(fn: Callable[[], int]) -> int:
    """Run ``wheelassist run``'s ``fn`` under a fresh gate: a stop before the loop ran ends
    it with status 0 and a message, never a traceback."""
    gate = install_gate()
    try:
        return fn()
    except StopDuringStartup as stop:
        with contextlib.suppress(OSError, ValueError):
            print(
                f"wheelassist: stop requested during start-up ({stop}): exiting",
                file=sys.stderr,
                flush=True,
            )
        return ExitCode.OK
    finally:
        gate.seal()
