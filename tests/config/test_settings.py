"""The whole configuration: the shipped file, presets, overrides and cross-field rules."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from daemon.config.loader import ConfigError
from daemon.config.settings import DEFAULT_CONFIG_PATH, Config, default_yaml, load_config
from daemon.core.controller import DEFAULT, PAPER, PAPER_CONFIG

REPO = Path(__file__).resolve().parents[2]


def _problems(*overrides: str) -> list[str]:
    with pytest.raises(ConfigError) as err:
        load_config(DEFAULT_CONFIG_PATH, overrides)
    return err.value.problems


def test_shipped_default_is_generated_and_loads_to_the_declared_defaults() -> None:
    assert DEFAULT_CONFIG_PATH.read_text() == default_yaml(), (
        "config/default.yaml is stale: run `make docs`"
    )
    assert load_config(DEFAULT_CONFIG_PATH) == Config()


def test_preset_selects_paper_parameters_and_switches() -> None:
    cfg = load_config(DEFAULT_CONFIG_PATH, ["controller.preset=paper"])
    assert cfg.controller.params == PAPER
    assert cfg.controller.config == PAPER_CONFIG
    assert cfg.controller.config.heading_hold is False


def test_override_on_top_of_preset() -> None:
    cfg = load_config(DEFAULT_CONFIG_PATH, ["controller.preset=paper", "controller.mu_r=0.2"])
    assert cfg.controller.params.mu_r == 0.2
    assert cfg.controller.params.lambda_t == PAPER.lambda_t
    cfg = load_config(DEFAULT_CONFIG_PATH, ["controller.n=3", "controller.hold_gain=0.1"])
    assert cfg.controller.params.n == 3.0 and cfg.controller.params.lambda_t == DEFAULT.lambda_t
    assert cfg.controller.config.hold_gain == 0.1 and cfg.controller.config.heading_hold


@pytest.mark.parametrize(
    ("override", "key", "fragment"),
    [
        ("controller.n=30", "controller.n", "allowed [1, 25.5]"),
        ("controller.n=0.5", "controller.n", "allowed [1, 25.5]"),
        ("controller.preset=fast", "controller.preset", "not one of paper, default"),
        ("controller.lamda_t=2", "controller.lamda_t", "unknown key"),
        ("controller.heading_hold=1", "controller.heading_hold", "expected true or false"),
        ("limits.max_forward_mps=9", "limits.max_forward_mps", "allowed [0, 1.6667] m/s"),
        ("limits.max_yaw_rate_radps=.nan", "limits.max_yaw_rate_radps", "not a finite number"),
        ("timing.tick_hz=fast", "timing.tick_hz", "expected a number"),
        ("bus.bitrate=2000000", "bus.bitrate", "out of range"),
        ("recording.format=mp4", "recording.format", "not one of"),
        ("nosuch.key=1", "nosuch", "unknown section"),
        ("profiles.active=5", "profiles.active", "there are 2 profiles"),
        ("limits.stop_decel_mps2=2.0", "limits", "stop_decel_mps2"),
        ("monitor.tilt_reduce_deg=20", "monitor.tilt_reduce_deg", "must be below"),
        # ACCEL_IMPLAUSIBLE's tolerance must exceed what the tilt compensation can be off,
        # also when a limit is raised (else real gravity could be taken for a sensor fault).
        (
            "monitor.accel_magnitude_tolerance_mps2=1.5",
            "monitor.accel_magnitude_tolerance_mps2",
            "must exceed 1.8",
        ),
        ("limits.max_linear_decel_mps2=2.0", "monitor.accel_magnitude_tolerance_mps2", "2.24"),
    ],
)
def test_refusals_name_the_key(override: str, key: str, fragment: str) -> None:
    problems = _problems(override)
    assert len(problems) == 1, problems
    assert problems[0].startswith(key), problems[0]
    assert fragment in problems[0]


def test_cli_check_config_exit_codes(tmp_path: Path) -> None:
    exe = [sys.executable, "-m", "daemon.cli", "check-config"]
    ok = subprocess.run([*exe, str(DEFAULT_CONFIG_PATH)], capture_output=True, text=True)
    assert ok.returncode == 0 and "ok" in ok.stdout
    bad = tmp_path / "bad.yaml"
    bad.write_text("controller:\n  n: 99\nlimits:\n  max_forward_mps: -1\n")
    res = subprocess.run([*exe, str(bad)], capture_output=True, text=True)
    assert res.returncode == 2
    assert "controller.n: 99 is out of range" in res.stderr
    assert "limits.max_forward_mps: -1 is out of range" in res.stderr
    assert "Traceback" not in res.stderr
    res = subprocess.run([*exe, str(tmp_path / "missing.yaml")], capture_output=True, text=True)
    assert res.returncode == 2 and "cannot read" in res.stderr
