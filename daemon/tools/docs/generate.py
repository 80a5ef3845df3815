"""What each generated file should hold, whether the committed one does, and writing it.

An ``Output`` is a whole file or one block of a file, with its expected text. ``stale`` reads
and never writes (the tests use it); ``write`` rewrites only files whose bytes change.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from daemon.config.settings import Config, default_yaml
from daemon.tools.docs.blocks import read_block, with_block
from daemon.tools.docs.faults import render_faults_md
from daemon.tools.docs.hazards import render_hazards
from daemon.tools.docs.matrix import render_matrix
from daemon.tools.sim.faultmatrix import Verdict

REPO = Path(__file__).resolve().parents[3]
"""The checkout this package runs from (an editable install)."""
COMMAND = "make docs"
FAULTS_MD = "docs/faults.md"
MATRIX_MD = "docs/fault-matrix.md"
SAFETY_MD = "docs/safety.md"
DEFAULT_YAML = "config/default.yaml"


@dataclass(frozen=True, slots=True)
class Output:
    """Expected ``text`` of the file ``path`` (relative to the checkout), or of its ``block``."""

    path: str
    text: str
    block: str | None = None

    @property
    def where(self) -> str:
        return self.path if self.block is None else f"{self.path} (block `{self.block}`)"


def table_outputs() -> list[Output]:
    """The outputs that need no drive: the fault table and the default configuration."""
    return [
        Output(path=FAULTS_MD, block="fault-table", text=render_faults_md()),
        Output(path=DEFAULT_YAML, text=default_yaml()),
    ]


def matrix_outputs(verdicts: list[Verdict], cfg: Config) -> list[Output]:
    """The outputs of the fault-injection matrix's runs (in the order of its cases)."""
    return [
        Output(path=MATRIX_MD, text=render_matrix(verdicts, cfg)),
        Output(path=SAFETY_MD, block="hazards", text=render_hazards(verdicts)),
    ]


def soak_output(line: str, *, long: bool = False) -> Output:
    """The soak's line (``daemon.tools.sim.soak.soak_line``) in docs/safety.md."""
    return Output(path=SAFETY_MD, block="soak-long" if long else "soak", text=line)


def _apply(doc: str, out: Output) -> str:
    return out.text if out.block is None else with_block(doc, out.block, out.text)


def _current(doc: str, out: Output) -> bool:
    if out.block is None:
        return doc == out.text
    try:
        return read_block(doc, out.block) == out.text
    except ValueError:
        return False


def stale(outputs: Iterable[Output], root: Path = REPO) -> list[str]:
    """One message per output the committed file does not match (empty: all current)."""
    return [
        f"{out.where} is stale: run `{COMMAND}`"
        for out in outputs
        if not _current((root / out.path).read_text(encoding="utf-8"), out)
    ]


def write(outputs: Iterable[Output], root: Path = REPO) -> list[str]:
    """Bring the files up to date; the paths whose bytes changed."""
    docs: dict[str, str] = {}
    for out in outputs:
        doc = docs.get(out.path)
        if doc is None:
            doc = (root / out.path).read_text(encoding="utf-8")
        docs[out.path] = _apply(doc, out)
    changed = []
    for path, doc in docs.items():
        if (root / path).read_text(encoding="utf-8") != doc:
            (root / path).write_text(doc, encoding="utf-8")
            changed.append(path)
    return changed
