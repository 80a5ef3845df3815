"""The log-file suffix lists: each declared once, and each what its name says.

``daemon.runtime.recorder.LOG_SUFFIXES`` (+ ``MF4_SUFFIX``): what python-can writes (``--log``);
``daemon.tools.replay.read.READABLE_SUFFIXES``: what python-can reads (replay);
``daemon.runtime.blackbox_names.FORMATS``: what the black box writes (``recording.format``)."""

from __future__ import annotations

import dataclasses

from can.io import logger, player

from daemon import cliargs
from daemon.config.sections import Recording
from daemon.core.params import spec_of
from daemon.runtime.blackbox_names import FORMATS
from daemon.runtime.recorder import LOG_SUFFIXES, MF4_SUFFIX
from daemon.tools.replay.read import READABLE_SUFFIXES


def test_each_list_is_what_python_can_writes_or_reads() -> None:
    writers = set(logger.MESSAGE_WRITERS) - {".db"}  # SQLite: not offered
    readers = set(player.MESSAGE_READERS) - {".db"}
    assert {*LOG_SUFFIXES, MF4_SUFFIX} == writers
    assert set(READABLE_SUFFIXES) == readers
    assert ".txt" in LOG_SUFFIXES and ".txt" not in READABLE_SUFFIXES  # no reader for Printer


def test_the_black_box_writes_what_replay_reads_and_recording_format_declares() -> None:
    (field,) = [f for f in dataclasses.fields(Recording) if f.name == "format"]
    spec = spec_of(field)
    assert spec is not None and spec.choices == FORMATS
    assert {f".{fmt}" for fmt in FORMATS} <= set(READABLE_SUFFIXES) & set(LOG_SUFFIXES)


def test_the_cli_uses_the_recorder_s_list() -> None:
    assert cliargs.LOG_SUFFIXES is LOG_SUFFIXES
