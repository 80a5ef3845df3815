"""The reference-log maker (tests/data/make_reference_logs.py) as a module, for the tests that
record, rewrite and cut logs with it. It is a script in tests/data, not a package module, so it
is loaded from its path."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from types import ModuleType

DATA = Path(__file__).resolve().parents[1] / "data"


def _load_maker() -> ModuleType:
    spec = importlib.util.spec_from_file_location(
        "make_reference_logs", DATA / "make_reference_logs.py"
    )
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


MAKER = _load_maker()
