"""The envelope's share of a drive: per-limit clip counts in SimResult and the sim summary."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from daemon.cli import main
from daemon.core.safety import EnvelopeLimit
from daemon.core.tick import Mode
from daemon.exitcodes import ExitCode
from daemon.tools.sim.simulation import driving_tick

LIMITS = {limit.value for limit in EnvelopeLimit}


def test_only_assist_and_user_only_without_a_stop_are_driving() -> None:
    assert driving_tick(Mode.ASSIST, stopping=False)
    assert driving_tick(Mode.USER_ONLY, stopping=False)
    assert not driving_tick(Mode.ASSIST, stopping=True)
    for mode in (Mode.WAITING_NEUTRAL, Mode.STOPPING, Mode.FAULT):
        assert not driving_tick(mode, stopping=False)


@pytest.mark.integration  # the demo's drive along the figure-eight
def test_the_demo_summary_says_which_limit_clipped_and_the_counts_add_up(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "demo.json"
    assert main(["sim", "--quiet", "--summary-json", str(path)]) == ExitCode.OK
    s = json.loads(path.read_text())
    assert s["finished"]
    assert set(s["clip_ticks"]) == LIMITS and set(s["clip_ticks_driving"]) == LIMITS
    # Every tick the daemon ran sent one command; the start-up wait and the final stop are
    # not driving.
    assert s["ticks"] == s["commands_sent"]
    assert 0 < s["ticks_driving"] < s["ticks"]
    for limit in LIMITS:
        assert 0 <= s["clip_ticks_driving"][limit] <= s["clip_ticks"][limit] <= s["ticks"]
    # A tick can clip several limits: the per-limit counts bracket the ticks with any clip.
    assert max(s["clip_ticks"].values()) <= s["envelope_clips"] <= sum(s["clip_ticks"].values())
    assert s["envelope_clips"] > 0
    # The human summary names the limits that clipped while driving.
    said = capsys.readouterr().out
    top = max(s["clip_ticks_driving"], key=lambda k: s["clip_ticks_driving"][k])
    assert f"{top} {s['clip_ticks_driving'][top]} (" in said
