"""The three internals of python-can's ``BLFReader`` that damage-tolerant BLF reading needs.

``daemon.tools.replay.read`` walks a BLF file's outer objects itself (so that it can skip a
damaged one), and hands each inflated log container to python-can's own object parser, which
keeps, between containers, the partial object a container ended in. python-can has no public
API for that, so this adapter is the one place that touches the reader's private names:

- ``BLFReader._parse_container(data)``: yields the frames of one inflated container;
- ``BLFReader._tail``: the bytes of an object continued in the next container;
- ``BLFReader._pos``: where in the container the parser stood (where a damaged object began).

Checked against python-can 4.4.2 and 4.6.1 (pyproject allows ``>=4.4,<5``);
``tests/tools/test_replay_blfobjects.py`` fails loudly if a python-can release changes them.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

from can.io.blf import BLFReader

REQUIRED = ("_tail", "_pos", "_parse_container")
"""The private names of a ``BLFReader`` this adapter uses."""


class BlfObjects:
    """Parses inflated BLF containers with python-can's parser, continuing objects across them."""

    def __init__(self, reader: BLFReader) -> None:
        missing = [name for name in REQUIRED if not hasattr(reader, name)]
        if missing:
            raise RuntimeError(
                f"python-can's BLFReader lacks {', '.join(missing)}: "
                "daemon.tools.replay.blfobjects needs checking against this python-can"
            )
        self._reader = reader

    def take_tail(self) -> bytes:
        """The partial object the previous container ended in (then forgotten)."""
        tail: bytes = self._reader._tail
        self._reader._tail = b""
        return tail

    def drop_tail(self) -> None:
        """Forget a partial object (its container was damaged)."""
        self._reader._tail = b""

    def parse(self, data: bytes) -> Iterator[Any]:
        """The frames of one inflated container (``data``, a kept tail in front); raises where
        an object does not parse, ``position`` then saying where it began."""
        yield from self._reader._parse_container(data)

    @property
    def position(self) -> int:
        """The offset in the last container at which the parser stood."""
        pos: int = self._reader._pos
        return pos


__all__ = ["REQUIRED", "BlfObjects"]
