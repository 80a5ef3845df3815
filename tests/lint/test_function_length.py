"""The function-length rule: no function in ``daemon/`` or ``drivers/`` longer than 100 lines, so
that each fits on a screen or two. A function's length is its ``def`` line to its last line
(decorators not counted). The frozen benchmark baseline is excepted: it is kept as it was
measured (docs/bench.md)."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("daemon", "drivers")
MAX_LINES = 100
EXCEPTED = frozenset({Path("daemon/tools/bench/baseline.py")})


def function_lengths(root: Path, packages: tuple[str, ...] = PACKAGES) -> list[tuple[int, str]]:
    """(lines, "path:line name") of every function and method under ``packages`` of ``root``."""
    rows = []
    for package in packages:
        for path in sorted((root / package).rglob("*.py")):
            rel = path.relative_to(root)
            if rel in EXCEPTED:
                continue
            for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
                if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                    assert node.end_lineno is not None
                    rows.append(
                        (node.end_lineno - node.lineno + 1, f"{rel}:{node.lineno} {node.name}")
                    )
    return rows


def test_no_function_is_longer_than_100_lines() -> None:
    offenders = sorted((row for row in function_lengths(ROOT) if row[0] > MAX_LINES), reverse=True)
    assert not offenders, "functions over 100 lines (split them):\n" + "\n".join(
        f"  {lines} lines  {where}" for lines, where in offenders
    )


def test_the_rule_names_an_offender(tmp_path: Path) -> None:
    body = "".join(f"    x{i} = {i}\n" for i in range(MAX_LINES))
    (tmp_path / "daemon").mkdir()
    (tmp_path / "daemon" / "long.py").write_text(f"def too_long() -> None:\n{body}")
    (tmp_path / "daemon" / "short.py").write_text("def fine() -> None:\n    pass\n")
    rows = function_lengths(tmp_path, ("daemon",))
    assert [row for row in rows if row[0] > MAX_LINES] == [(101, "daemon/long.py:1 too_long")]
