"""SIGHUP's config load, in a child process: ``python -m daemon.reloader``.

Reading and validating a config costs about 20 ms for the shipped file and seconds for a
large or hostile one (a 1 MB file stalled the control loop 740 ms; a recursive anchor, 2.8 s).
None of that may happen on the loop, and a thread would not do either: the parse holds the
GIL. So the service (``load_in_child``) starts this module as a child that

1. sets its own limits first: address space ``MEMORY_LIMIT_MB``, CPU ``--cpu-s`` seconds
   (SIGXCPU past it), no core file;
2. loads with ``daemon.settings.load_config(path, overrides)``, exactly as at start-up;
3. writes one pickle to stdout: ``("ok", Config)`` or ``("refused", [problem, ...])``, and
   exits 0. A problem it can name (a ConfigError's, a memory limit, a recursion) is a refusal,
   never a traceback.

The parent kills it at a wall-clock deadline and reads at most ``MAX_OUTPUT_BYTES``; its
stderr goes to /dev/null; it gets no ``$NOTIFY_SOCKET`` (only the control loop speaks to
systemd). The pickle is read back with an unpickler that builds only this package's classes.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import io
import os
import pickle
import signal
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

MEMORY_LIMIT_MB = 256
CPU_LIMIT_S = 3
MAX_OUTPUT_BYTES = 1 << 20
MAX_PROBLEMS = 50
"""The child reports at most this many problems (a hostile file can have hundreds of
thousands); the last one says how many more there were."""
_NOTIFY_ENV = ("NOTIFY_SOCKET", "WATCHDOG_USEC", "WATCHDOG_PID")


@dataclass(frozen=True, slots=True)
class ReloadResult:
    """What the child found: a validated config, or why not (``problems``, never empty)."""

    config: Any = None  # daemon.settings.Config, typed loosely: this module stays light
    problems: tuple[str, ...] = ()

    @property
    def ok(self) -> bool:
        return self.config is not None and not self.problems


# ------------------------------------------------------------------------------- child


def _set_limits(memory_mb: int, cpu_s: int) -> None:
    import resource

    def lower(which: int, soft: int, hard: int) -> None:
        """Never above a hard limit the daemon was started with (that would be refused)."""
        _cur, cur_hard = resource.getrlimit(which)
        if cur_hard != resource.RLIM_INFINITY:
            soft, hard = min(soft, cur_hard), min(hard, cur_hard)
        resource.setrlimit(which, (soft, hard))

    as_bytes = memory_mb * 1024 * 1024
    lower(resource.RLIMIT_AS, as_bytes, as_bytes)
    lower(resource.RLIMIT_CPU, cpu_s, cpu_s + 1)
    lower(resource.RLIMIT_CORE, 0, 0)


def _load(path: str | None, overrides: Sequence[str], memory_mb: int) -> tuple[str, Any]:
    from daemon.config import ConfigError
    from daemon.settings import load_config

    try:
        return "ok", load_config(path, overrides)
    except ConfigError as err:
        problems = list(err.problems)
    except MemoryError:
        problems = [f"loading needed more than the reloader's {memory_mb} MiB memory limit"]
    except RecursionError:
        problems = ["the config nests too deeply to be loaded"]
    except Exception as exc:  # the parent reports it; a child traceback would go nowhere
        problems = [f"the config could not be loaded ({type(exc).__name__}: {exc})"]
    if len(problems) > MAX_PROBLEMS:
        more = len(problems) - (MAX_PROBLEMS - 1)
        problems = [*problems[: MAX_PROBLEMS - 1], f"... and {more} more problems"]
    return "refused", problems


def child_main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m daemon.reloader")
    parser.add_argument("--config", default=None)
    parser.add_argument("--set", dest="overrides", action="append", default=[])
    parser.add_argument("--memory-mb", type=int, default=MEMORY_LIMIT_MB)
    parser.add_argument("--cpu-s", type=int, default=CPU_LIMIT_S)
    args = parser.parse_args(argv)
    try:
        _set_limits(args.memory_mb, args.cpu_s)
    except (ValueError, OSError) as exc:  # limits above the hard ones: load nothing unbounded
        result: tuple[str, Any] = ("refused", [f"the reloader cannot limit itself ({exc})"])
        sys.stdout.buffer.write(pickle.dumps(result))
        return 0
    try:
        result = _load(args.config, args.overrides, args.memory_mb)
        payload = pickle.dumps(result, protocol=pickle.HIGHEST_PROTOCOL)
    except MemoryError:
        problem = f"the reloader ran out of memory (limit {args.memory_mb} MiB)"
        payload = pickle.dumps(("refused", [problem]))
    sys.stdout.buffer.write(payload)
    sys.stdout.buffer.flush()
    return 0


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
        kind, body = answer
    except Exception as exc:
        return ReloadResult(problems=(f"unreadable answer from the reloader ({exc})",))
    if kind == "ok" and body is not None:
        return ReloadResult(config=body)
    if kind == "refused" and isinstance(body, list) and body:
        return ReloadResult(problems=tuple(str(p) for p in body))
    return ReloadResult(problems=("unreadable answer from the reloader",))


def child_argv(path: str | None, overrides: Sequence[str], cpu_s: int) -> list[str]:
    # -P: the working directory is not put on sys.path (a stray daemon/ there is not run).
    argv = [sys.executable, "-P", "-m", "daemon.reloader", "--cpu-s", str(cpu_s)]
    if path is not None:
        argv += ["--config", str(path)]
    for item in overrides:
        argv += ["--set", item]
    return argv


def child_env() -> dict[str, str]:
    """The parent's environment without systemd's notify variables, and with this very
    package first on the path (the child runs the code the parent runs)."""
    env = {k: v for k, v in os.environ.items() if k not in _NOTIFY_ENV}
    root = str(Path(__file__).resolve().parent.parent)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (root, env.get("PYTHONPATH")) if p)
    return env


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


async def load_in_child(
    path: str | None,
    overrides: Sequence[str],
    *,
    timeout_s: float,
    argv: Sequence[str] | None = None,
) -> ReloadResult:
    """Load and validate in a child process, answering within about ``timeout_s``.

    Never raises for what the child does (a crash, a limit, a timeout: ``problems``);
    cancelled, it kills the child.
    """
    cmd = list(argv) if argv is not None else child_argv(path, overrides, CPU_LIMIT_S)
    try:
        proc = await asyncio.create_subprocess_exec(
            *cmd,
            stdin=asyncio.subprocess.DEVNULL,
            stdout=asyncio.subprocess.PIPE,
            stderr=asyncio.subprocess.DEVNULL,
            env=child_env(),
            start_new_session=True,  # a Ctrl-C on the terminal is the daemon's, not the child's
        )
    except OSError as exc:
        return ReloadResult(problems=(f"the reloader could not be started ({exc.strerror})",))
    try:
        assert proc.stdout is not None
        async with asyncio.timeout(timeout_s):
            payload = await _read_bounded(proc.stdout, MAX_OUTPUT_BYTES)
            returncode = await proc.wait()
    except TimeoutError:
        return ReloadResult(problems=("timeout",))
    finally:
        await _reap(proc)
    if payload is None:
        return ReloadResult(problems=("the reloader's answer was too large",))
    if returncode != 0 or not payload:
        return ReloadResult(problems=(_died(returncode),))
    return decode(payload)


async def _reap(proc: asyncio.subprocess.Process) -> None:
    """Kill the child if it still runs, and wait (briefly) for it to be gone."""
    if proc.returncode is None:
        with contextlib.suppress(ProcessLookupError):
            proc.kill()
    with contextlib.suppress(TimeoutError, asyncio.CancelledError):
        await asyncio.wait_for(proc.wait(), 1.0)


if __name__ == "__main__":
    sys.exit(child_main())
