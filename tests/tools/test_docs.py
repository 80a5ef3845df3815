"""The document generator (``daemon.tools.docs``): blocks replaced byte for byte, stale files
named with the command to run, nothing written by a check."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from daemon.tools.docs.blocks import read_block, with_block
from daemon.tools.docs.generate import (
    DEFAULT_YAML,
    FAULTS_MD,
    REPO,
    Output,
    stale,
    table_outputs,
    write,
)

DOC = "head\n<!-- x:begin -->\nold\n<!-- x:end -->\ntail\n"


def test_a_block_is_replaced_and_the_rest_kept() -> None:
    assert read_block(DOC, "x") == "old"
    assert with_block(DOC, "x", "new\ntext") == (
        "head\n<!-- x:begin -->\nnew\ntext\n<!-- x:end -->\ntail\n"
    )
    assert read_block(with_block(DOC, "x", "new"), "x") == "new"
    with pytest.raises(ValueError, match="y:begin"):
        with_block(DOC, "y", "new")


def test_stale_names_the_file_the_block_and_the_command(tmp_path: Path) -> None:
    (tmp_path / "a.md").write_text(DOC)
    (tmp_path / "b.txt").write_text("same")
    outputs = [
        Output(path="a.md", block="x", text="new"),
        Output(path="b.txt", text="same"),
    ]
    assert stale(outputs, tmp_path) == ["a.md (block `x`) is stale: run `make docs`"]
    assert (tmp_path / "a.md").read_text() == DOC
    assert write(outputs, tmp_path) == ["a.md"]
    assert stale(outputs, tmp_path) == []
    assert write(outputs, tmp_path) == []


def test_two_blocks_of_one_file_are_both_written(tmp_path: Path) -> None:
    (tmp_path / "a.md").write_text(DOC + "<!-- y:begin -->\n<!-- y:end -->\n")
    write([Output(path="a.md", block="x", text="1"), Output(path="a.md", block="y", text="2")],
          tmp_path)  # fmt: skip
    doc = (tmp_path / "a.md").read_text()
    assert (read_block(doc, "x"), read_block(doc, "y")) == ("1", "2")


def test_the_table_outputs_are_current_and_reproducible() -> None:
    assert stale(table_outputs()) == []
    assert table_outputs() == table_outputs()
    assert {o.path for o in table_outputs()} == {FAULTS_MD, DEFAULT_YAML}


def test_check_writes_nothing_and_fails_naming_the_stale_file(tmp_path: Path) -> None:
    for rel in (FAULTS_MD, DEFAULT_YAML):
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(REPO / rel, tmp_path / rel)
    (tmp_path / DEFAULT_YAML).write_text("# edited by hand\n")
    argv = [sys.executable, "-m", "daemon.tools.docs", "--only", "table", "--root", str(tmp_path)]
    proc = subprocess.run([*argv, "--check"], capture_output=True, text=True, check=False)
    assert proc.returncode == 1
    assert f"{DEFAULT_YAML} is stale: run `make docs`" in proc.stdout
    assert FAULTS_MD not in proc.stdout
    assert (tmp_path / DEFAULT_YAML).read_text() == "# edited by hand\n"
    proc = subprocess.run(argv, capture_output=True, text=True, check=False)
    assert proc.returncode == 0, proc.stderr
    assert f"wrote {DEFAULT_YAML}" in proc.stdout
    assert (tmp_path / DEFAULT_YAML).read_text() == (REPO / DEFAULT_YAML).read_text()
