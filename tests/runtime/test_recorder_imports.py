"""The recorders' dependencies point one way: the service uses the black box, never the reverse,
and replay reads black-box files without loading the black-box writer."""

from __future__ import annotations

import subprocess
import sys

import pytest


def _loads(module: str, other: str) -> bool:
    code = f"import sys, {module}; print({other!r} in sys.modules)"
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=60
    )
    return out.stdout.strip() == "True"


@pytest.mark.parametrize(
    ("module", "other"),
    [
        ("daemon.runtime.blackbox", "daemon.runtime.service"),
        ("daemon.runtime.deferred", "daemon.runtime.service"),
        ("daemon.runtime.recorder", "can"),
        ("daemon.tools.replay.cli", "daemon.runtime.blackbox"),
        ("daemon.runtime.blackbox_read", "daemon.runtime.blackbox"),
    ],
)
def test_importing_one_does_not_load_the_other(module: str, other: str) -> None:
    assert not _loads(module, other), f"importing {module} loads {other}"
