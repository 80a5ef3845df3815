"""Validation of the ``wheelassist`` command line: argparse ``type=`` validators for numbers and
names (a bus channel) and the checks of output paths, shared by every subcommand's parser in
``daemon.cli``.

Every value is judged when the command line is parsed, before anything runs: a bad one is an
``argparse.ArgumentTypeError`` that names what was expected and what came, which argparse
prints with the option's name and the usage line, exiting 2 (``ExitCode.USAGE``):

    wheelassist sim: error: argument --duration: expected a finite number of seconds > 0
    (at most 86400), got 'inf'

Numbers: non-finite values are refused everywhere, as are zero or negative ones where they mean
nothing, and values past a bound no use needs (a day of driving, a thousand seeds), which are
typos. Output paths: a file's directory must exist and be writable, its suffix one the writer
knows; a directory is created by its subcommand (replay, evaluate), so its nearest existing
ancestor must be a writable directory. The checks are repeated by nothing later: the writers
still handle an OSError (the disk can fill during the run), without a traceback.

Optional extras (``Extra``: matplotlib for plots, asammdf for MF4 logs) are checked the same
way, before the job starts, by importing them (``extra_problem``): a job that needs one and
cannot have it is refused with the pip command that installs it, never a traceback after the
work.
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import os
import stat
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from daemon.runtime.recorder import LOG_SUFFIXES, MF4_SUFFIX
from daemon.tools.evaluate.units import SPEED_UNITS
from daemon.tools.sim.bounds import MAX_DURATION_S

MAX_SEED = 2**32 - 1
MAX_SEEDS = 1000
"""Seeds per route and v_m in ``evaluate`` (each is two drives): past this, hours of runs."""
SUMMARY_SUFFIXES = (".json",)


def _float(text: str) -> float | None:
    try:
        return float(text)
    except ValueError:
        return None


def _int(text: str) -> int | None:
    try:
        return int(text)
    except ValueError:
        return None


def seconds(text: str) -> float:
    """A duration or a time in a run: finite, > 0, at most ``MAX_DURATION_S``."""
    value = _float(text)
    if value is None or not (math.isfinite(value) and 0.0 < value <= MAX_DURATION_S):
        raise argparse.ArgumentTypeError(
            f"expected a finite number of seconds > 0 (at most {MAX_DURATION_S:g}), got {text!r}"
        )
    return value


def _int_in(text: str, lo: int, hi: int, what: str) -> int:
    value = _int(text)
    if value is None or not lo <= value <= hi:
        raise argparse.ArgumentTypeError(f"expected {what} from {lo} to {hi}, got {text!r}")
    return value


def seed(text: str) -> int:
    """A noise seed: an integer from 0 to ``MAX_SEED`` (numpy refuses negative ones)."""
    return _int_in(text, 0, MAX_SEED, "an integer seed")


def seed_count(text: str) -> int:
    """How many seeds: an integer from 1 to ``MAX_SEEDS``."""
    return _int_in(text, 1, MAX_SEEDS, "a whole number of seeds")


def v_m_mps(text: str) -> float:
    """The paper's v_m, in the units ``evaluate --speed-units`` reads it in: a finite number
    > 0, at most the ceiling the offline tools may lift ``limits.max_forward_mps`` to in m/s
    (the envelope the m/s reading lifts to v_m cannot go further; the paper's top, 3.5, is
    also its top in km/h, and ``evaluate`` refuses a km/h v_m above the chair's limit)."""
    hi = _max_forward_hi_mps()
    value = _float(text)
    if value is None or not (math.isfinite(value) and 0.0 < value <= hi):
        raise argparse.ArgumentTypeError(
            f"expected a finite v_m > 0 in m/s or km/h (at most {hi:g}, the simulation's "
            f"ceiling of limits.max_forward_mps in m/s), got {text!r}"
        )
    return value


MAX_ROUTE_SCALE = 10.0


def route_scale(text: str) -> float:
    """``evaluate --route-scale``: a finite factor > 0, at most ``MAX_ROUTE_SCALE``."""
    value = _float(text)
    if value is None or not (math.isfinite(value) and 0.0 < value <= MAX_ROUTE_SCALE):
        raise argparse.ArgumentTypeError(
            f"expected a finite route scale > 0 (at most {MAX_ROUTE_SCALE:g}), got {text!r}"
        )
    return value


def full_grid_clash(args: argparse.Namespace) -> str | None:
    """``evaluate --full`` runs every route, v_m and reading: a flag that picks some is a
    contradiction, refused before the first drive."""
    if not getattr(args, "full", False):
        return None
    given = [
        flag
        for flag, value in (
            ("--route", args.route),
            ("--route-file", args.route_file),
            ("--v-m", args.v_m),
            ("--speed-units", args.speed_units),
        )
        if value
    ]
    if not given:
        return None
    return (
        f"--full runs every route, v_m and speed reading: drop {', '.join(given)} "
        "(or drop --full to run only those)"
    )


def _max_forward_hi_mps() -> float:
    import dataclasses

    from daemon.core.params import spec_of, widest_hi
    from daemon.core.safety import Limits

    for f in dataclasses.fields(Limits):
        spec = spec_of(f)
        hi = widest_hi(spec) if spec is not None else None
        if f.name == "max_forward_mps" and hi is not None:
            return hi
    raise AssertionError("limits.max_forward_mps declares no maximum")


def cross_slope_deg(text: str) -> float:
    """``sim --cross-slope-deg``: a finite angle in degrees from 0 to the simulated ground's
    declared maximum inclination (``WhillParams.ground_slope_rad``, 0.35 rad = 20 degrees)."""
    hi = max_cross_slope_deg()
    value = _float(text)
    if value is None or not (math.isfinite(value) and 0.0 <= value <= hi):
        raise argparse.ArgumentTypeError(
            f"expected a cross-slope in degrees from 0 to {hi:.4g} (the simulated ground's "
            f"steepest), got {text!r}"
        )
    return value


def max_cross_slope_deg() -> float:
    """``WhillParams.ground_slope_rad``'s declared maximum, in degrees."""
    import dataclasses

    from daemon.core.params import spec_of
    from drivers.whill_sim.model import WhillParams

    for f in dataclasses.fields(WhillParams):
        spec = spec_of(f)
        if f.name == "ground_slope_rad" and spec is not None and spec.hi is not None:
            return math.degrees(spec.hi)
    raise AssertionError("WhillParams.ground_slope_rad declares no maximum")


def fault_spec(text: str) -> str:
    """A ``--fault NAME[/MESSAGE]@SECONDS[:DURATION]``, checked whole (name, message, times)."""
    from daemon.tools.sim.faultinject import parse_spec

    try:
        parse_spec(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def fault_code(text: str) -> str:
    """An ``--expect-fault`` code (``daemon.core.faults.Fault``), as its canonical name."""
    from daemon.tools.sim.expect import fault_name

    try:
        return fault_name(text).name
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def chair_fault_spec(text: str) -> str:
    """A ``responder --fault``: as ``fault_spec``, and acting on the chair's side of the bus
    (the responder cannot reach the daemon's port or process)."""
    from daemon.tools.sim.faultinject import parse_spec

    try:
        parse_spec(text, chair_side_only=True)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


# ------------------------------------------------------------------------------ input paths


def unreadable_file(text: str) -> str | None:
    """Why the file at ``text`` cannot be read (missing, not a regular file, not readable by
    this user), or None. Checked without opening it: a FIFO would block an open."""
    try:
        info = os.stat(text)
    except FileNotFoundError:
        return "no such file"
    except (OSError, ValueError) as exc:  # ValueError: a NUL byte in the name
        return f"cannot read it ({getattr(exc, 'strerror', None) or exc})"
    if not stat.S_ISREG(info.st_mode):
        return "not a regular file"
    if not os.access(text, os.R_OK):
        return f"not readable by this user (uid {os.getuid()})"
    return None


# ------------------------------------------------------------------------------ run --channel


def bus_channel(text: str) -> str:
    """A ``run --channel``: a name without blanks or control characters (can0, vcan0, a
    serial port for slcan). Its length is judged with the config (``bus.channel``)."""
    if not text or any(ch.isspace() or not ch.isprintable() for ch in text):
        raise argparse.ArgumentTypeError(
            f"expected a channel name without blanks or control characters, got {text!r}"
        )
    return text


def channel_override(channel: str) -> str:
    """The ``--set`` that puts ``channel`` in ``bus.channel``: a quoted YAML string, so that a
    name YAML would read as a number or a boolean (``0``, ``on``) stays the name."""
    return f"bus.channel={json.dumps(channel)}"


# --------------------------------------------------------------------------- optional extras


@dataclass(frozen=True, slots=True)
class Extra:
    """An optional dependency: the module imported, what needs it, how to install it."""

    module: str
    needed: str
    """What it is needed for, as the message says it: ``for the plots``."""
    install: str


PLOTS = Extra(
    module="matplotlib",
    needed="for the plots",
    install="pip install 'wheelassist[plots]'",
)
"""The ``plots`` extra of pyproject.toml (evaluate's figures, bench's scaling figure)."""
MF4 = Extra(
    module="asammdf",
    needed="to write an MF4 log (.mf4)",
    install="pip install 'python-can[mf4]'",
)
"""python-can writes and reads MF4 only with asammdf (python-can's own ``mf4`` extra)."""


def extra_problem(extra: Extra) -> str | None:
    """Why ``extra`` cannot be used here, or None. Imported, not merely looked up, so that a
    broken install is found now as well (a missing module, or one that fails as it loads)."""
    try:
        importlib.import_module(extra.module)
    except ImportError as exc:  # ModuleNotFoundError, and a module blocked in sys.modules
        why = f"is not installed here ({exc})"
    except Exception as exc:  # a broken install: whatever its import raises
        why = f"cannot be imported here ({type(exc).__name__}: {exc})"
    else:
        return None
    return f"{extra.module} is needed {extra.needed} and {why}: {extra.install}"


# ----------------------------------------------------------------------------- output paths


def log_suffixes() -> tuple[str, ...]:
    """What ``--log`` can write here: python-can's formats (``daemon.runtime.recorder``),
    ``.mf4`` only where asammdf imports (``log_file`` says what is missing)."""
    if extra_problem(MF4) is None:
        return (*LOG_SUFFIXES, MF4_SUFFIX)
    return LOG_SUFFIXES


def log_file(text: str) -> str:
    """An argparse ``type=`` for ``--log``: any python-can format; ``.mf4`` is refused with
    the missing extra named where asammdf cannot be imported."""
    if Path(text).suffix.lower() == MF4_SUFFIX:
        problem = extra_problem(MF4)
        if problem is not None:
            raise argparse.ArgumentTypeError(f"{text}: {problem} (or record .blf instead)")
    problem = output_file_problem(text, (*LOG_SUFFIXES, MF4_SUFFIX))
    if problem is not None:
        raise argparse.ArgumentTypeError(problem)
    return text


def _writable_dir(path: Path) -> str | None:
    """Why ``path`` cannot take new files, or None."""
    if not path.is_dir():
        return f"{path} is not a directory"
    if not os.access(path, os.W_OK | os.X_OK):
        return f"directory {path} is not writable"
    return None


def output_file_problem(text: str, suffixes: tuple[str, ...]) -> str | None:
    """Why a file cannot be written at ``text`` (format by suffix), or None."""
    if not text:
        return "expected a file name, got ''"
    path = Path(text)
    if path.suffix.lower() not in suffixes:
        known = " ".join(suffixes)
        return f"{text}: unknown format {path.suffix!r} (expected {known})"
    if path.is_dir():
        return f"{text} is a directory"
    parent = path.parent
    if not parent.exists():
        return f"{text}: directory {parent} does not exist"
    problem = _writable_dir(parent)
    if problem is None and path.exists() and not os.access(path, os.W_OK):
        problem = f"{text} exists and is not writable"
    return None if problem is None else f"{text}: {problem}"


def output_dir_problem(text: str) -> str | None:
    """Why a directory cannot be written (created if missing, with its parents), or None."""
    if not text:
        return "expected a directory, got ''"
    path = Path(text)
    existing = path
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    problem = _writable_dir(existing)
    if problem is None:
        return None
    return f"{text}: {problem}" if existing == path else f"{text} cannot be created: {problem}"


def output_file(suffixes: tuple[str, ...] | Callable[[], tuple[str, ...]]) -> Callable[[str], str]:
    """An argparse ``type=`` for an output file of one of ``suffixes``."""

    def check(text: str) -> str:
        known = suffixes() if callable(suffixes) else suffixes
        problem = output_file_problem(text, known)
        if problem is not None:
            raise argparse.ArgumentTypeError(problem)
        return text

    return check


def json_output(text: str) -> str:
    """An argparse ``type=`` for a JSON summary: ``-`` (stdout) or a ``.json`` file."""
    if text == "-":
        return text
    return output_file(SUMMARY_SUFFIXES)(text)


def status_socket(text: str) -> str:
    """An argparse ``type=`` for ``run --status-socket``: a socket can be created there."""
    from daemon.runtime.statusserver import path_problem

    problem = "expected a path, got ''" if not text else path_problem(Path(text))
    if problem is not None:
        raise argparse.ArgumentTypeError(problem)
    return text


def output_dir(text: str) -> str:
    """An argparse ``type=`` for an output directory its subcommand creates."""
    problem = output_dir_problem(text)
    if problem is not None:
        raise argparse.ArgumentTypeError(problem)
    return text


__all__ = [
    "LOG_SUFFIXES",
    "MAX_DURATION_S",
    "MAX_SEED",
    "MAX_SEEDS",
    "MF4",
    "MF4_SUFFIX",
    "PLOTS",
    "SPEED_UNITS",
    "SUMMARY_SUFFIXES",
    "Extra",
    "bus_channel",
    "chair_fault_spec",
    "channel_override",
    "extra_problem",
    "fault_code",
    "fault_spec",
    "full_grid_clash",
    "json_output",
    "log_file",
    "log_suffixes",
    "output_dir",
    "output_dir_problem",
    "output_file",
    "output_file_problem",
    "route_scale",
    "seconds",
    "seed",
    "seed_count",
    "status_socket",
    "unreadable_file",
    "v_m_mps",
]
