"""SIGHUP's config load, in a child process: ``python -m daemon.runtime.reloader``.

Reading and validating a config costs about 20 ms for the shipped file and seconds for a
large or hostile one (a 1 MB file stalled the control loop 740 ms; a recursive anchor, 2.8 s).
None of that may happen on the loop, and a thread would not do either: the parse holds the
GIL. So the service (:class:`Reloader`) keeps one child ready ("warm"), started ahead of the
SIGHUP because starting Python and importing the config code takes about half a second here
(more in a slow guest), which a reload should not wait for. The child

1. sets its own limits first: the idle scheduling class (``CHILD_BOOTSTRAP``; nice 19
   where that is refused), address space ``--memory-mb``, no
   core file; then imports the config code and waits for one request on stdin (JSON:
   ``config``, ``overrides``, ``cpu_s``), or for EOF (the daemon gone) to exit;
2. limits its CPU to ``cpu_s`` more seconds (SIGXCPU past it) and loads with
   ``daemon.config.settings.load_config(config, overrides)``, exactly as at start-up;
3. writes one pickle to stdout: ``("ok", Config, notes)`` or ``("refused", [problem, ...],
   notes)`` (notes: a limit it was not allowed to set), and exits 0. A problem it can name
   (a ConfigError's, a memory limit, a recursion) is a refusal, never a traceback.

The parent kills it at a wall-clock deadline from the request and reads at most
``MAX_OUTPUT_BYTES``; its stderr goes to /dev/null; it gets no ``$NOTIFY_SOCKET`` (only the
control loop speaks to systemd). The pickle is read back with an unpickler that builds only
this package's classes. Each child serves one request; the next is started after it.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import io
import json
import os
import pickle
import signal
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from daemon.exitcodes import ExitCode

MEMORY_LIMIT_MB = 256
CPU_LIMIT_S = 3
"""CPU seconds a request may use in the child (its import before the request not counted)."""
CHILD_NICE = 19
CHILD_BOOTSTRAP = (
    "import os\n"
    "try:\n"
    "    os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))\n"
    "except (AttributeError, OSError):\n"
    "    pass\n"
    "from daemon.runtime.reloader import child_main\n"
    "os._exit(child_main())\n"
)
"""The child's first act, before it imports anything: the idle scheduling class, so that it
only ever runs on CPU time the control loop leaves (on a one-CPU computer, and in the
one-CPU test guest, a warm-up at nice 5 took whole ticks from the loop)."""
MAX_OUTPUT_BYTES = 1 << 20
MAX_REQUEST_BYTES = 1 << 16
_NOTIFY_ENV = ("NOTIFY_SOCKET", "WATCHDOG_USEC", "WATCHDOG_PID")


@dataclass(frozen=True, slots=True)
class ReloadResult:
    """What the child found: a validated config, or why not (``problems``, never empty)."""

    config: Any = None  # daemon.config.settings.Config, typed loosely: this module stays light
    problems: tuple[str, ...] = ()
    notes: tuple[str, ...] = ()
    """What the child could not do but loaded without (a limit it was not allowed to set)."""

    @property
    def ok(self) -> bool:
        return self.config is not None and not self.problems


# ------------------------------------------------------------------------------- child


def _lower(which: int, soft: int, hard: int) -> None:
    """Never above a hard limit the daemon was started with (raising it would be refused)."""
    import resource

    _cur, cur_hard = resource.getrlimit(which)
    if cur_hard != resource.RLIM_INFINITY:
        soft, hard = min(soft, cur_hard), min(hard, cur_hard)
    resource.setrlimit(which, (soft, hard))


def _limit_memory(memory_mb: int) -> None:
    import resource

    as_bytes = memory_mb * 1024 * 1024
    _lower(resource.RLIMIT_AS, as_bytes, as_bytes)
    _lower(resource.RLIMIT_CORE, 0, 0)


def _limit_cpu(more_s: int) -> None:
    """``more_s`` CPU seconds from now (RLIMIT_CPU counts the process's whole CPU time)."""
    import math
    import resource

    usage = resource.getrusage(resource.RUSAGE_SELF)
    soft = math.ceil(usage.ru_utime + usage.ru_stime) + max(1, more_s)
    _lower(resource.RLIMIT_CPU, soft, soft + 1)


def _warm_up(memory_mb: int) -> str | None:
    """Import what loading needs; the problem if it cannot be."""
    try:
        import daemon.config.settings  # noqa: F401 - imported now, so that a request finds it loaded
    except MemoryError:
        return f"the reloader ran out of memory (limit {memory_mb} MiB)"
    except Exception as exc:
        return f"the reloader cannot load the config code ({type(exc).__name__}: {exc})"
    return None


def _load(path: str | None, overrides: Sequence[str], memory_mb: int) -> tuple[str, Any]:
    from daemon.config.loader import MAX_PROBLEMS, ConfigError
    from daemon.config.settings import load_config

    # At most MAX_PROBLEMS lines in the answer (a hostile file can have hundreds of thousands),
    # the last one saying how many more there were.
    try:
        return "ok", load_config(path, overrides)
    except ConfigError as err:
        problems = list(err.problems)
    except MemoryError:
        problems = [f"the reloader ran out of memory (limit {memory_mb} MiB)"]
    except RecursionError:
        problems = ["the config nests too deeply to be loaded"]
    except Exception as exc:  # the parent reports it; a child traceback would go nowhere
        problems = [f"the config could not be loaded ({type(exc).__name__}: {exc})"]
    if len(problems) > MAX_PROBLEMS:
        more = len(problems) - (MAX_PROBLEMS - 1)
        problems = [*problems[: MAX_PROBLEMS - 1], f"... and {more} more problems"]
    return "refused", problems


def _request() -> tuple[str | None, list[str], int] | None:
    """The one request on stdin; None at EOF (the daemon has gone) or if malformed."""
    raw = sys.stdin.buffer.read(MAX_REQUEST_BYTES)
    if not raw:
        return None
    try:
        req = json.loads(raw)
        path = req["config"]
        overrides = [str(o) for o in req["overrides"]]
        cpu_s = int(req["cpu_s"])
    except (ValueError, KeyError, TypeError):
        return None
    return (None if path is None else str(path)), overrides, cpu_s


def _answer(result: tuple[Any, ...]) -> None:
    try:
        payload = pickle.dumps(result, protocol=pickle.HIGHEST_PROTOCOL)
    except Exception as exc:  # MemoryError included
        payload = pickle.dumps(("refused", [f"the answer could not be encoded ({exc!r})"]))
    sys.stdout.buffer.write(payload)
    sys.stdout.buffer.flush()
    # EOF now: the parent reads to EOF, and the interpreter's exit takes 100 ms and more.
    sys.stdout.close()


def child_main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m daemon.runtime.reloader")
    parser.add_argument("--memory-mb", type=int, default=MEMORY_LIMIT_MB)
    args = parser.parse_args(argv)
    with contextlib.suppress(OSError):
        os.nice(CHILD_NICE)  # where SCHED_IDLE was refused: the control loop comes first
    # A limit the kernel or a seccomp filter refuses (the unit's ~@resources may) is noted in
    # the answer, and the parent's deadline remains the bound: no reload is lost to it.
    notes: list[str] = []
    try:
        _limit_memory(args.memory_mb)
    except (ValueError, OSError) as exc:
        notes.append(f"the reloader runs without its memory limit ({exc})")
    problem = _warm_up(args.memory_mb)
    try:
        request = _request()
    except MemoryError:
        request = (None, [], CPU_LIMIT_S)
        problem = problem or f"the reloader ran out of memory (limit {args.memory_mb} MiB)"
    if request is None:
        return ExitCode.OK
    path, overrides, cpu_s = request
    if problem is not None:
        _answer(("refused", [problem], notes))
        return ExitCode.OK
    try:
        _limit_cpu(cpu_s)
    except (ValueError, OSError) as exc:
        notes.append(f"the reloader runs without its CPU limit ({exc})")
    _answer((*_load(path, overrides, args.memory_mb), notes))
    return ExitCode.OK


# ------------------------------------------------------------------------------ parent


class _PackageUnpickler(pickle.Unpickler):
    """Builds only ``daemon``/``drivers`` classes (a Config is made of nothing else)."""

    def find_class(self, module: str, name: str) -> Any:
        if module.split(".")[0] in ("daemon", "drivers"):
            return super().find_class(module, name)
        raise pickle.UnpicklingError(f"{module}.{name} is not part of a config")


def decode(payload: bytes) -> ReloadResult:
    """The child's answer as a ReloadResult; anything malformed is a refusal."""
    try:
        answer = _PackageUnpickler(io.BytesIO(payload)).load()
        kind, body, *rest = answer
        notes = tuple(str(n) for n in rest[0]) if rest else ()
    except Exception as exc:
        return ReloadResult(problems=(f"unreadable answer from the reloader ({exc})",))
    if kind == "ok" and body is not None:
        return ReloadResult(config=body, notes=notes)
    if kind == "refused" and isinstance(body, list) and body:
        return ReloadResult(problems=tuple(str(p) for p in body), notes=notes)
    return ReloadResult(problems=("unreadable answer from the reloader",))


def child_argv() -> list[str]:
    # -P: the working directory is not put on sys.path (a stray daemon/ there is not run).
    return [sys.executable, "-P", "-c", CHILD_BOOTSTRAP, "--memory-mb", str(MEMORY_LIMIT_MB)]


def child_env() -> dict[str, str]:
    """The parent's environment without systemd's notify variables, and with this very
    package first on the path (the child runs the code the parent runs)."""
    env = {k: v for k, v in os.environ.items() if k not in _NOTIFY_ENV}
    root = str(Path(__file__).resolve().parents[2])
    env["PYTHONPATH"] = os.pathsep.join(p for p in (root, env.get("PYTHONPATH")) if p)
    return env


def _idle(pid: int) -> None:
    """The child in the idle scheduling class from its first instruction on, its interpreter's
    start included (``CHILD_BOOTSTRAP`` does the same from inside, where this came too late)."""
    with contextlib.suppress(AttributeError, OSError):
        os.sched_setscheduler(pid, os.SCHED_IDLE, os.sched_param(0))


def _died(returncode: int) -> str:
    if returncode == -signal.SIGXCPU:
        return "the reloader exceeded its CPU limit"
    if returncode < 0:
        return f"the reloader died of {signal.Signals(-returncode).name}"
    return f"the reloader failed (exit status {returncode})"


async def _read_bounded(stream: asyncio.StreamReader, limit: int) -> bytes | None:
    """All of ``stream`` up to ``limit`` bytes; None if there was more."""
    chunks: list[bytes] = []
    total = 0
    while chunk := await stream.read(65536):
        total += len(chunk)
        if total > limit:
            return None
        chunks.append(chunk)
    return b"".join(chunks)


class Reloader:
    """Runs one reload at a time, each in a child started ahead (``warm``)."""

    def __init__(self, argv: Sequence[str] | None = None) -> None:
        self._argv = list(argv) if argv is not None else child_argv()
        self._proc: asyncio.subprocess.Process | None = None
        self.spawn_error: str | None = None

    async def warm(self) -> None:
        """Have a child ready for the next request (one that has died is replaced)."""
        if self._proc is not None and self._proc.returncode is None:
            return
        try:
            self._proc = await asyncio.create_subprocess_exec(
                *self._argv,
                stdin=asyncio.subprocess.PIPE,
                stdout=asyncio.subprocess.PIPE,
                stderr=asyncio.subprocess.DEVNULL,
                env=child_env(),
                start_new_session=True,  # a Ctrl-C on the terminal is the daemon's alone
            )
            self.spawn_error = None
            _idle(self._proc.pid)
        except OSError as exc:
            self._proc = None
            self.spawn_error = f"the reloader could not be started ({exc.strerror or exc})"

    async def load(
        self, path: str | None, overrides: Sequence[str], *, timeout_s: float
    ) -> ReloadResult:
        """Load and validate in the warm child, answering within about ``timeout_s``.

        Never raises for what the child does (a crash, a limit, a timeout: ``problems``);
        cancelled, it kills the child.
        """
        await self.warm()
        proc, self._proc = self._proc, None
        if proc is None:
            return ReloadResult(problems=(self.spawn_error or "the reloader could not start",))
        request = {"config": path, "overrides": list(overrides), "cpu_s": CPU_LIMIT_S}
        try:
            async with asyncio.timeout(timeout_s):
                await _send(proc, json.dumps(request).encode())
                assert proc.stdout is not None
                payload = await _read_bounded(proc.stdout, MAX_OUTPUT_BYTES)
                returncode = await proc.wait()
        except TimeoutError:
            return ReloadResult(problems=(f"timeout (no answer within {timeout_s:g} s)",))
        finally:
            await _reap(proc)
        if payload is None:
            return ReloadResult(problems=("the reloader's answer was too large",))
        if returncode != 0 or not payload:
            return ReloadResult(problems=(_died(returncode),))
        return decode(payload)

    async def close(self) -> None:
        proc, self._proc = self._proc, None
        if proc is not None:
            await _reap(proc)


async def _send(proc: asyncio.subprocess.Process, request: bytes) -> None:
    """The request, then EOF; a child already gone is found out by its exit status."""
    stdin = proc.stdin
    if stdin is None:
        return
    with contextlib.suppress(BrokenPipeError, ConnectionResetError):
        stdin.write(request)
        await stdin.drain()
    stdin.close()


async def _reap(proc: asyncio.subprocess.Process) -> None:
    """Kill the child if it still runs, and wait (briefly) for it to be gone."""
    if proc.returncode is None:
        with contextlib.suppress(ProcessLookupError):
            proc.kill()
    with contextlib.suppress(TimeoutError, asyncio.CancelledError):
        await asyncio.wait_for(proc.wait(), 1.0)


if __name__ == "__main__":
    # The answer is out and nothing else is owed: no interpreter exit (module teardown) to
    # wait for.
    os._exit(child_main())
