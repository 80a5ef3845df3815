"""The controller section's cross-field rules (daemon.config.controllerrules)."""

from __future__ import annotations

import dataclasses
import math

import pytest

from daemon.config.controllerrules import MAX_GENTLE_STEER_GAIN, gentle_steer_gain
from daemon.config.loader import ConfigError
from daemon.config.settings import load_config
from daemon.core.controller import (
    DEFAULT,
    DEFAULT_CONFIG,
    PAPER,
    PAPER_CONFIG,
    REMARK1,
    REMARK1_CONFIG,
    ControllerParams,
    ControllerState,
    controller_step,
)


def _problems(overrides: list[str]) -> list[str]:
    with pytest.raises(ConfigError) as info:
        load_config(None, overrides)
    return info.value.problems


def test_the_shipped_presets_pass_both_rules() -> None:
    assert load_config(None, []).controller.params == DEFAULT
    assert load_config(None, ["controller.preset=paper"]).controller.params == PAPER
    assert load_config(None, ["controller.preset=remark1"]).controller.params == REMARK1


@pytest.mark.parametrize(
    ("mu_r", "lambda_t"), [("0.1", "1.1"), ("0.05", "1.05"), ("1", "2"), ("2", "3"), ("1", "25")]
)
def test_lambda_t_of_exactly_one_plus_mu_r_or_more_is_accepted(mu_r: str, lambda_t: str) -> None:
    cfg = load_config(None, [f"controller.mu_r={mu_r}", f"controller.lambda_t={lambda_t}"])
    assert cfg.controller.params.lambda_t == float(lambda_t)


def test_lambda_t_below_one_plus_mu_r_is_refused_by_name() -> None:
    problems = _problems(["controller.mu_r=1", "controller.lambda_t=1.5"])
    assert len(problems) == 1
    assert problems[0].startswith("controller.lambda_t (1.5) must be at least 1 + controller.mu_r")
    assert "(2)" in problems[0] and "constraint (iii)" in problems[0]


def test_below_the_floor_the_controller_really_outruns_the_stick() -> None:
    """What the rule prevents: with lambda_t < 1 + mu_r the blend asks for more speed than the
    stick; at the floor it asks for exactly the stick's."""
    for lambda_t, faster in ((1.5, True), (2.0, False)):
        params = ControllerParams(mu_r=1.0, lambda_t=lambda_t)
        out = controller_step(
            0.5, 0.0, 0.0, 0.0, ControllerState(), params, DEFAULT_CONFIG, True, dt_s=0.01
        )
        assert (out.command.v_mps > out.user.v_mps + 1e-12) is faster


def test_heading_hold_off_with_the_remark1_mu_r_is_refused_with_the_gain() -> None:
    problems = _problems(["controller.preset=remark1", "controller.heading_hold=false"])
    assert len(problems) == 1
    assert problems[0].startswith("controller.heading_hold: false feeds the stick angle itself")
    assert "controller.mu_r = 1" in problems[0] and "keep heading_hold on" in problems[0]


def test_heading_hold_off_is_accepted_where_the_stick_is_not_amplified() -> None:
    cfg = load_config(None, ["controller.heading_hold=false"])
    assert cfg.controller.config.heading_hold is False and cfg.controller.params == DEFAULT
    assert load_config(None, ["controller.preset=paper"]).controller.config.heading_hold is False


def test_the_gain_is_the_controller_steps_own() -> None:
    """The rule's figure is what the step commands: the remark1 preset (mu_r = 1) without
    heading hold amplifies a gentle stick over ten times (the trap the rule closes); the paper
    preset and the default (mu_r = 0.05) stay within the bound; with heading hold on the
    question does not arise (the rule is not applied) and the first hold tick adds nothing to
    the stick."""
    assert gentle_steer_gain(REMARK1, dataclasses.replace(REMARK1_CONFIG, heading_hold=False)) > 10
    assert gentle_steer_gain(PAPER, PAPER_CONFIG) < 0.5
    no_hold = dataclasses.replace(DEFAULT_CONFIG, heading_hold=False)
    assert 1.0 < gentle_steer_gain(DEFAULT, no_hold) <= MAX_GENTLE_STEER_GAIN
    assert math.isfinite(gentle_steer_gain(REMARK1, REMARK1_CONFIG))
