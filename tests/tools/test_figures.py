"""``wheelassist figures``: docs/remark1.md's figures are drawn, and refused without matplotlib.

The figures are drawn into tmp_path (never docs/img) and judged as images: each is a PNG of a
real size with more than a blank canvas in it. The refusal without the ``plots`` extra goes
through the same check as ``evaluate`` (``daemon.cliargs.extra_problem``), simulated by
blocking the import as tests/cli/test_cli_extras.py does.
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from daemon.cli import main
from daemon.exitcodes import ExitCode
from daemon.tools.docs import figures

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def test_every_figure_is_drawn(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("matplotlib", reason="the figures need the plots extra (matplotlib)")
    import matplotlib.image

    out = tmp_path / "img"
    assert main(["figures", "--out", str(out)]) == ExitCode.OK
    written = sorted(p.name for p in out.iterdir())
    assert written == sorted(figures.FIGURES)
    said = capsys.readouterr().out
    for name in figures.FIGURES:
        path = out / name
        assert f"wrote {path}" in said
        assert path.read_bytes()[:8] == PNG_SIGNATURE
        assert path.stat().st_size > 20_000, f"{name} is nearly empty"
        pixels = matplotlib.image.imread(path)
        height, width = pixels.shape[:2]
        assert width >= 600 and height >= 400, (name, width, height)
        # Curves, axes and text: many distinct colours, not a blank canvas.
        flat = pixels.reshape(-1, pixels.shape[-1])
        distinct = {tuple(row) for row in flat[:: max(1, len(flat) // 20_000)].tolist()}
        assert len(distinct) > 50, name


def test_the_figures_are_the_same_bytes_each_time(tmp_path: Path) -> None:
    pytest.importorskip("matplotlib", reason="the figures need the plots extra (matplotlib)")
    first = figures.write_figures(tmp_path / "a")
    second = figures.write_figures(tmp_path / "b")
    for a, b in zip(first, second, strict=True):
        assert a.read_bytes() == b.read_bytes(), a.name


def test_the_old_default_is_drawn_beside_the_presets() -> None:
    sets = figures.compared_presets()
    assert set(figures.PRESETS) <= set(sets)
    assert figures.OLD_DEFAULT in sets.values()
    assert len(set(sets.values())) == len(sets), "no parameter set drawn twice"


def test_without_matplotlib_the_command_is_refused_before_drawing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    out = tmp_path / "img"
    status = main(["figures", "--out", str(out)])
    captured = capsys.readouterr()
    assert status == ExitCode.USAGE, captured.err
    assert "Traceback" not in captured.err
    assert "usage: wheelassist figures" in captured.err
    assert "error: matplotlib is needed for the plots and is not installed here" in captured.err
    assert "pip install 'wheelassist[plots]'" in captured.err
    assert captured.out == ""
    assert not out.exists(), "nothing was created"


def test_an_unwritable_output_is_refused_when_parsed(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("not a directory", encoding="utf-8")
    status = main(["figures", "--out", str(blocker / "img")])
    captured = capsys.readouterr()
    assert status == ExitCode.USAGE
    assert "argument --out" in captured.err and "Traceback" not in captured.err
