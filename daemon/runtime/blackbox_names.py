"""The black box's file names, shared by its writer and its reader (and replay).

A black-box file is named ``wheelassist-YYYYmmdd-HHMMSS-NNNNNN[-stop].<fmt>``: the session's
start time in UTC, a sequence number within the session, the optional tag of a file that holds
a stop or a latching fault, and the format. A sort by name is the order of recording (the tag
comes after the fixed-width number and cannot change that order). ``NAME_RE`` matches exactly
these names; ``scan_own_files`` lists the regular files so named (never following a symlink).
The formats are the ones ``recording.format`` declares (``daemon.config.sections.Recording``).

This module neither writes nor reads a recording: it only names and lists files.
"""

from __future__ import annotations

import dataclasses
import os
import re
import stat
from dataclasses import dataclass
from pathlib import Path

from daemon.config.sections import Recording
from daemon.core.params import spec_of


def _declared_formats() -> tuple[str, ...]:
    for f in dataclasses.fields(Recording):
        spec = spec_of(f) if f.name == "format" else None
        if spec is not None and spec.choices:
            return spec.choices
    raise AssertionError("recording.format declares no choices")


FORMATS = _declared_formats()
"""The formats the black box writes (python-can writers it can make durable as it goes)."""
FILE_PREFIX = "wheelassist"
SEQ_DIGITS = 6
STOP_TAG = "-stop"
# Groups: 1 the session's stamp, 2 the sequence number, 3 the stop tag (or None), 4 the format.
NAME_RE = re.compile(
    rf"^{FILE_PREFIX}-(\d{{8}}-\d{{6}})-(\d{{{SEQ_DIGITS}}})({STOP_TAG})?\.({'|'.join(FORMATS)})$"
)


@dataclass(slots=True)
class OwnFile:
    """One of the recorder's finished files, a candidate for deletion."""

    name: str
    size: int
    ino: int | None  # deleted only while the name is still this inode (None: any regular file)
    stop: bool  # holds a stop or a latching fault: kept within the reserved share


def scan_own_files(directory: Path) -> list[OwnFile]:
    """The regular files named by ``NAME_RE`` in ``directory``, by name. Raises ``OSError`` if
    the directory cannot be read; an entry that vanishes while it is looked at is skipped."""
    found: list[OwnFile] = []
    with os.scandir(directory) as entries:
        for entry in entries:
            m = NAME_RE.match(entry.name)
            if m is None:
                continue
            try:
                st = entry.stat(follow_symlinks=False)
            except OSError:
                continue
            if stat.S_ISREG(st.st_mode):
                found.append(
                    OwnFile(
                        name=entry.name,
                        size=st.st_size,
                        ino=st.st_ino,
                        stop=m.group(3) is not None,
                    )
                )
    found.sort(key=lambda f: f.name)
    return found


def stop_name(name: str) -> str | None:
    """``name`` with the stop tag (None if it has it already or is not one of ours)."""
    m = NAME_RE.match(name)
    if m is None or m.group(3) is not None:
        return None
    return f"{name[: m.end(2)]}{STOP_TAG}.{m.group(4)}"


def session_stamp(name: str) -> str | None:
    """The session's start stamp in a black-box file name (None if it is not one)."""
    m = NAME_RE.match(name)
    return m.group(1) if m else None


def continues(prev: str, name: str) -> bool:
    """``name`` is the next file of ``prev``'s session (same stamp, next sequence number)."""
    a, b = NAME_RE.match(prev), NAME_RE.match(name)
    if a is None or b is None:
        return False
    return a.group(1) == b.group(1) and int(b.group(2)) == int(a.group(2)) + 1


__all__ = [
    "FILE_PREFIX",
    "FORMATS",
    "NAME_RE",
    "SEQ_DIGITS",
    "STOP_TAG",
    "OwnFile",
    "continues",
    "scan_own_files",
    "session_stamp",
    "stop_name",
]
