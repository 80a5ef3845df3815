"""A scripted stick from CSV: ``responder --script`` and ``sim --stick-script``.

The format (docs/simulated-chair.md): a header ``t_s,forward,side`` or
``t_s,forward,side,buttons``, then one row per point of the trace, times not decreasing,
deflections in [-1, 1] (clamped), buttons bit 0 (assist) and bit 1 (profile); blank lines are
skipped. Between rows the stick moves linearly (``linear``) or holds the earlier row
(``step``); before the first row it is neutral, after the last it holds the last row
(``routes.ScriptedJoystick``). Every refusal is a ConfigError naming the file and, for a
row, its line, so the CLI exits 2 with it before anything runs.
"""

from __future__ import annotations

import csv
from collections.abc import Sequence
from pathlib import Path

from daemon.config.loader import ConfigError
from daemon.tools.sim.bounds import STICK_INTERPOLATIONS
from daemon.tools.sim.routes import ScriptedJoystick

HEADERS = (("t_s", "forward", "side"), ("t_s", "forward", "side", "buttons"))


def _read_rows(path: str | Path, flag: str) -> list[list[str]]:
    try:
        with open(path, newline="", encoding="utf-8") as handle:
            return list(csv.reader(handle))
    except OSError as exc:
        raise ConfigError([f"{flag} {path}: cannot read ({exc.strerror})"]) from None
    except (UnicodeDecodeError, csv.Error) as exc:
        raise ConfigError([f"{flag} {path}: not a text CSV file ({exc})"]) from None


def _parse_trace(
    rows: Sequence[Sequence[str]], path: str | Path, flag: str
) -> list[tuple[int, list[float]]]:
    """(line number, values) of every non-blank data row, each checked on its own and
    against the row before it by ``ScriptedJoystick`` itself (one definition of the rules)."""
    header = tuple(h.strip() for h in rows[0]) if rows else ()
    if header not in HEADERS:
        raise ConfigError([f"{flag} {path}:1: expected the header t_s,forward,side[,buttons]"])
    trace: list[tuple[int, list[float]]] = []
    for line_no, row in enumerate(rows[1:], start=2):
        if not row or all(not cell.strip() for cell in row):
            continue
        if len(row) != len(header):
            raise ConfigError([f"{flag} {path}:{line_no}: expected {len(header)} columns"])
        try:
            values = [float(cell) for cell in row]
        except ValueError:
            raise ConfigError([f"{flag} {path}:{line_no}: not a number"]) from None
        previous = [trace[-1][1]] if trace else []
        try:
            ScriptedJoystick([*previous, values])
        except ValueError as exc:
            raise ConfigError([f"{flag} {path}:{line_no}: {exc}"]) from None
        trace.append((line_no, values))
    if not trace:
        raise ConfigError([f"{flag} {path}: no rows after the header"])
    return trace


def read_script_csv(path: str | Path, *, flag: str = "--script") -> list[list[float]]:
    """The rows of the CSV stick script ``path`` (t_s, forward, side[, buttons]), checked;
    ``flag`` is the option named in errors (``--script``, ``--stick-script``).

    ConfigError for an unreadable file, another header, no rows, or a row that is refused
    (with ``file:line``).
    """
    return [values for _, values in _parse_trace(_read_rows(path, flag), path, flag)]


def scripted_joystick(rows: Sequence[Sequence[float]], interp: str = "linear") -> ScriptedJoystick:
    """The stick of checked ``rows`` (``read_script_csv``), ``interp`` one of
    ``bounds.STICK_INTERPOLATIONS`` (ConfigError else)."""
    if interp not in STICK_INTERPOLATIONS:
        raise ConfigError([f"--stick-interp {interp!r}: expected linear or step"])
    return ScriptedJoystick(rows, linear=interp == "linear")


def load_script_csv(
    path: str | Path, *, interp: str = "linear", flag: str = "--script"
) -> ScriptedJoystick:
    """``scripted_joystick(read_script_csv(path, flag=flag), interp)``."""
    return scripted_joystick(read_script_csv(path, flag=flag), interp)


__all__ = ["HEADERS", "load_script_csv", "read_script_csv", "scripted_joystick"]
