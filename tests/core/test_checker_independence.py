"""The checker stays independent of the gate it judges (daemon/core/safety/checker.py).

Every import of the checker, function-level ones included, is read from its source: it may use
the limits' declaration, the command and vehicle types and the standard library, never the gate,
the gate's helpers (axis, prepared) or the package ``daemon.core.safety`` (which re-exports the
gate). The project-wide import contract of ``make lint`` says the same; this test keeps the rule
next to the code it protects.
"""

from __future__ import annotations

import ast
from pathlib import Path

import daemon.core.safety.checker as checker

ALLOWED = {
    "__future__",
    "dataclasses",
    "math",
    "daemon.core.command",
    "daemon.core.vehicle",
    "daemon.core.safety.limits",
}


def imported_modules(source: str) -> set[str]:
    """Every module a source imports, at any depth of the tree (``from x import y`` gives x)."""
    found: set[str] = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module is not None:
            found.add("." * node.level + node.module)
        elif isinstance(node, ast.ImportFrom):
            found.add("." * node.level)
    return found


def forbidden(source: str) -> set[str]:
    return imported_modules(source) - ALLOWED


def test_the_checker_imports_neither_the_gate_nor_its_helpers() -> None:
    assert forbidden(Path(checker.__file__).read_text(encoding="utf-8")) == set()


def test_a_gate_import_would_be_caught() -> None:
    deliberate = (
        "import math\n"
        "from daemon.core.safety.limits import Limits\n"
        "def f():\n"
        "    from daemon.core.safety.gate import gate\n"
        "    from daemon.core.safety import envelope_target\n"
        "    from . import axis\n"
    )
    assert forbidden(deliberate) == {"daemon.core.safety.gate", "daemon.core.safety", "."}
