"""The import contract of docs/architecture.md: the layers, the pure core, the private tools, the
independent safety checker, the leaf modules and no import cycle.

import-linter (``lint-imports``, configured in pyproject.toml) checks the contracts it can
express; this file adds what it cannot: that the core imports the standard library only (an
allow-list, not a list of packages to forbid), and that the module graph has no cycle at all
(strongly connected components of grimp's graph, function-level imports included). Each check
is also run on a copy of the tree with a deliberate violation, to show that it fails and names
what broke."""

from __future__ import annotations

import ast
import shutil
import subprocess
import sys
import tomllib
from collections.abc import Iterable, Iterator
from pathlib import Path

import grimp
import pytest

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("daemon", "drivers")
LINT_IMPORTS = Path(sys.executable).with_name("lint-imports")

STDLIB_ONLY = {
    "daemon.core": frozenset(),
    "daemon.exitcodes": frozenset(),
    "daemon.controller": frozenset(),
}
"""Packages that may import the standard library and nothing else of the outside world."""


def run_contract(root: Path) -> subprocess.CompletedProcess[str]:
    """``lint-imports`` as ``make lint`` runs it, on the tree at ``root`` (nothing written)."""
    return subprocess.run(
        [str(LINT_IMPORTS), "--no-cache", "--no-logo"],
        cwd=root,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )


def build_graph(root: Path) -> grimp.ImportGraph:
    """grimp's graph of the tree at ``root`` (function-level and TYPE_CHECKING imports in it)."""
    sys.path.insert(0, str(root))
    saved = {name: sys.modules.pop(name) for name in list(sys.modules) if name in PACKAGES}
    try:
        return grimp.build_graph(*PACKAGES, include_external_packages=True, cache_dir=None)
    finally:
        sys.path.remove(str(root))
        sys.modules.update(saved)


def ignored_imports(root: Path) -> set[tuple[str, str]]:
    """The imports the acyclic contract in pyproject.toml ignores (the same list for both)."""
    config = tomllib.loads((root / "pyproject.toml").read_text(encoding="utf-8"))
    for contract in config["tool"]["importlinter"]["contracts"]:
        if contract["id"] == "acyclic":
            pairs = (line.split("->") for line in contract.get("ignored_imports", ()))
            return {(a.strip(), b.strip()) for a, b in pairs}
    raise AssertionError("pyproject.toml has no contract with id 'acyclic'")


def cycles(graph: grimp.ImportGraph, ignored: set[tuple[str, str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan, iterative)."""
    own = sorted(m for m in graph.modules if m.split(".")[0] in PACKAGES)
    edges = {
        m: sorted(
            i
            for i in graph.find_modules_directly_imported_by(m)
            if i.split(".")[0] in PACKAGES and (m, i) not in ignored
        )
        for m in own
    }
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []
    for start in own:
        if start in index:
            continue
        work: list[tuple[str, Iterator[str]]] = [(start, iter(edges[start]))]
        index[start] = low[start] = len(index)
        stack.append(start)
        on_stack.add(start)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = len(index)
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(edges[child])))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                component = []
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.append(member)
                    if member == node:
                        break
                if len(component) > 1:
                    found.append(sorted(component))
    return sorted(found)


def outside_imports(graph: grimp.ImportGraph, package: str) -> dict[str, set[str]]:
    """What ``package`` imports from outside the project and the standard library: {module: by}."""
    importers = [m for m in graph.modules if m == package or m.startswith(package + ".")]
    found: dict[str, set[str]] = {}
    for importer in importers:
        for imported in graph.find_modules_directly_imported_by(importer):
            top = imported.split(".")[0]
            if top in PACKAGES or top in sys.stdlib_module_names or top == "__future__":
                continue
            if top not in STDLIB_ONLY[package]:
                found.setdefault(imported, set()).add(importer)
    return found


def copy_tree(tmp_path: Path) -> Path:
    for package in PACKAGES:
        shutil.copytree(ROOT / package, tmp_path / package, ignore=shutil.ignore_patterns("*.pyc"))
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    return tmp_path


def append(path: Path, lines: Iterable[str]) -> None:
    path.write_text(path.read_text(encoding="utf-8") + "\n" + "\n".join(lines) + "\n")


# ------------------------------------------------------------------------------ the real tree


def test_the_tree_keeps_the_import_contract() -> None:
    result = run_contract(ROOT)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "0 broken" in result.stdout, result.stdout


def test_the_tree_has_no_import_cycle() -> None:
    assert cycles(build_graph(ROOT), ignored_imports(ROOT)) == []


@pytest.mark.parametrize("package", sorted(STDLIB_ONLY))
def test_stdlib_only_packages_import_nothing_from_outside(package: str) -> None:
    assert outside_imports(build_graph(ROOT), package) == {}


def test_the_controller_shim_imports_the_core_controller_only() -> None:
    imported = build_graph(ROOT).find_modules_directly_imported_by("daemon.controller")
    assert imported == {"daemon.core.controller"}


def test_the_checker_contract_names_modules_that_exist() -> None:
    """A forbidden contract on modules that do not exist judges nothing: every module it names
    must be a file of the envelope's package."""
    safety = ROOT / "daemon" / "core" / "safety"
    for name in ("checker", "gate", "axis", "prepared"):
        assert (safety / f"{name}.py").is_file(), name


# ------------------------------------------------------------------ deliberate violations fail


def test_the_core_importing_the_codec_breaks_the_contract(tmp_path: Path) -> None:
    tree = copy_tree(tmp_path)
    # Inside a function, where a grep for top-level imports would not look.
    append(tree / "daemon/core/units.py", ["def _late() -> None:", "    import drivers.can.codec"])
    result = run_contract(tree)
    assert result.returncode != 0
    assert "Layers: imports point down only BROKEN" in result.stdout
    assert "The core imports nothing else of the project BROKEN" in result.stdout
    assert "daemon.core.units -> drivers.can.codec" in result.stdout
    assert outside_imports(build_graph(tree), "daemon.core") == {}  # codec is ours, not outside


def test_the_core_importing_numpy_is_named(tmp_path: Path) -> None:
    tree = copy_tree(tmp_path)
    append(tree / "daemon/core/units.py", ["def _late() -> None:", "    import numpy"])
    assert outside_imports(build_graph(tree), "daemon.core") == {"numpy": {"daemon.core.units"}}


def test_a_tool_imported_below_the_cli_breaks_the_contract(tmp_path: Path) -> None:
    tree = copy_tree(tmp_path)
    append(tree / "daemon/runtime/notify.py", ["import daemon.tools.sim.bounds  # noqa"])
    result = run_contract(tree)
    assert result.returncode != 0
    assert "Nothing but the CLI imports the tools BROKEN" in result.stdout
    assert "daemon.runtime.notify -> daemon.tools.sim.bounds" in result.stdout


def test_the_checker_importing_the_gate_breaks_the_contract(tmp_path: Path) -> None:
    """Through a helper too: the checker importing a new module that imports the gate."""
    tree = copy_tree(tmp_path)
    safety = tree / "daemon/core/safety"
    (safety / "helper.py").write_text("from daemon.core.safety import gate  # noqa\n")
    append(safety / "checker.py", ["def _late() -> None:", "    import daemon.core.safety.helper"])
    result = run_contract(tree)
    assert result.returncode != 0
    assert "The safety checker never imports the gate BROKEN" in result.stdout
    assert "daemon.core.safety.checker -> daemon.core.safety.helper" in result.stdout


def test_the_checker_importing_the_gates_axis_step_breaks_the_contract(tmp_path: Path) -> None:
    tree = copy_tree(tmp_path)
    append(
        tree / "daemon/core/safety/checker.py", ["from daemon.core.safety.axis import axis_step"]
    )
    result = run_contract(tree)
    assert result.returncode != 0
    assert "The safety checker never imports the gate BROKEN" in result.stdout


def test_an_import_cycle_breaks_the_contract(tmp_path: Path) -> None:
    tree = copy_tree(tmp_path)
    # daemon.config.settings imports daemon.config.sections; the reverse closes a cycle.
    lines = ["def _late() -> None:", "    import daemon.config.settings"]
    append(tree / "daemon/config/sections.py", lines)
    result = run_contract(tree)
    assert result.returncode != 0
    assert "No cycle between sibling packages or modules BROKEN" in result.stdout
    found = cycles(build_graph(tree), ignored_imports(tree))
    assert any({"daemon.config.settings", "daemon.config.sections"} <= set(c) for c in found), found


def test_the_packages_never_load_code_from_tests() -> None:
    """The installed packages work without a checkout: no import of ``tests`` or its helpers,
    no module loaded by file path."""
    helpers = {p.stem for p in (ROOT / "tests" / "support").glob("*.py")} | {"tests", "conftest"}
    offenders = []
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
                names: list[str] = []
                if isinstance(node, ast.Import):
                    names = [alias.name for alias in node.names]
                elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                    names = [node.module]
                elif isinstance(node, ast.Attribute) and node.attr == "spec_from_file_location":
                    names = ["importlib.util.spec_from_file_location"]
                bad = [n for n in names if n.split(".")[0] in helpers or "file_location" in n]
                offenders += [f"{path.relative_to(ROOT)}:{node.lineno} {n}" for n in bad]
    assert offenders == [], "\n".join(offenders)
