"""The adapter over python-can's BLFReader internals (``daemon.tools.replay.blfobjects``) still
fits the installed python-can: this fails loudly if a release renames or changes them."""

from __future__ import annotations

import inspect
import io
import zlib
from pathlib import Path

import can
import pytest
from can.io.blf import (
    LOG_CONTAINER,
    LOG_CONTAINER_STRUCT,
    OBJ_HEADER_BASE_STRUCT,
    BLFReader,
    BLFWriter,
)

from daemon.tools.replay.blfobjects import REQUIRED, BlfObjects

DATA = Path(__file__).resolve().parents[1] / "data"


def test_the_reader_has_every_internal_the_adapter_uses() -> None:
    with (DATA / "default-route.blf").open("rb") as f:
        reader = BLFReader(f)
        missing = [name for name in REQUIRED if not hasattr(reader, name)]
        assert not missing, f"python-can {can.__version__} changed BLFReader: {missing}"
        params = list(inspect.signature(reader._parse_container).parameters)
        assert params == ["data"], params


def test_a_reader_without_them_is_refused_at_once() -> None:
    class Bare:
        pass

    with pytest.raises(RuntimeError, match="_tail"):
        BlfObjects(Bare())  # type: ignore[arg-type]


def _containers(blob: bytes) -> list[bytes]:
    """The inflated log containers of a BLF file (its header skipped)."""
    header_size = int.from_bytes(blob[4:8], "little")
    pos, out = header_size, []
    base = OBJ_HEADER_BASE_STRUCT
    while pos + base.size <= len(blob):
        _, _, _, size, obj_type = base.unpack_from(blob, pos)
        assert obj_type == LOG_CONTAINER
        body = blob[pos + base.size : pos + size]
        method, _ = LOG_CONTAINER_STRUCT.unpack_from(body)
        payload = body[LOG_CONTAINER_STRUCT.size :]
        out.append(zlib.decompress(payload) if method else payload)
        pos += size + size % 4
    return out


def test_objects_split_across_containers_parse_as_python_can_reads_them(tmp_path: Path) -> None:
    path = tmp_path / "split.blf"
    writer = BLFWriter(str(path), max_container_size=100)  # objects straddle containers
    sent = [
        can.Message(timestamp=1.0 + i * 0.01, arbitration_id=0x100 + i, data=bytes([i] * 8))
        for i in range(40)
    ]
    for msg in sent:
        writer.on_message_received(msg)
    writer.stop()
    blob = path.read_bytes()
    objects = BlfObjects(BLFReader(io.BytesIO(blob)))
    got = []
    for data in _containers(blob):
        got.extend(objects.parse(objects.take_tail() + data))
    assert [m.arbitration_id for m in got] == [m.arbitration_id for m in sent]
    assert [bytes(m.data) for m in got] == [bytes(m.data) for m in sent]
    assert isinstance(objects.position, int)
    objects.drop_tail()
    assert objects.take_tail() == b""
