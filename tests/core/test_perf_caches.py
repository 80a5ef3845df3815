"""The hot path's caches and rebuilt representations give exactly what they replace.

- ``controller.with_reliance``: the value of ``dataclasses.replace``, validated the same
  way, built once;
- the gate's check of limits and vehicle (``prepared.usable_prepared``): only a pair found usable is
  remembered, and only by identity; any other object is validated in full;
- the estimator's re-reference builds its tracks field by field: the same as
  ``dataclasses.replace``.
"""

from __future__ import annotations

import dataclasses
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from daemon.core import estimator as est
from daemon.core.command import Command
from daemon.core.controller import (
    DEFAULT,
    PAPER,
    ControllerParams,
    with_reliance,
)
from daemon.core.safety import GateState, Limits, SafetyFault, gate, prepared
from daemon.core.vehicle import Vehicle

# ---- controller parameters -------------------------------------------------------------------


@pytest.mark.parametrize("params", [DEFAULT, PAPER])
@pytest.mark.parametrize("n", [1.0, 1.5, 2.0, 3.7, 25.5])
def test_with_reliance_is_replace(params: ControllerParams, n: float) -> None:
    built = with_reliance(params, n)
    assert built == dataclasses.replace(params, n=n)
    assert with_reliance(params, n) is built  # built once, then reused
    if n == params.n:
        assert built is params


@pytest.mark.parametrize("n", [0.5, 26.0, math.nan, math.inf])
def test_with_reliance_validates_like_replace(n: float) -> None:
    with pytest.raises(ValueError) as expected:
        dataclasses.replace(DEFAULT, n=n)
    with pytest.raises(ValueError) as got:
        with_reliance(DEFAULT, n)
    assert str(got.value) == str(expected.value)


# ---- the gate's checked limits ---------------------------------------------------------------


def _count_validations(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    calls = [0]
    original = prepared.limits_usable

    def counting(limits: Limits) -> bool:
        calls[0] += 1
        return original(limits)

    monkeypatch.setattr(prepared, "limits_usable", counting)
    monkeypatch.setattr(prepared, "_last_checked", [None])
    return calls


def test_usable_limits_are_validated_once_per_object(monkeypatch: pytest.MonkeyPatch) -> None:
    calls = _count_validations(monkeypatch)
    limits, vehicle = Limits(), Vehicle()
    state = GateState()
    for _ in range(5):
        state = gate(Command(0.5, 0.1), state, 0.01, limits, vehicle).state
    assert calls[0] == 1
    equal = dataclasses.replace(limits)  # equal values, another object: validated again
    gate(Command(0.5, 0.1), state, 0.01, equal, vehicle)
    assert calls[0] == 2
    gate(Command(0.5, 0.1), state, 0.01, equal, Vehicle())  # another vehicle too
    assert calls[0] == 3


@pytest.mark.parametrize(
    "bad",
    [
        dataclasses.replace(Limits(), max_forward_mps=math.nan),
        dataclasses.replace(Limits(), max_linear_jerk_mps3=0.0),
        dataclasses.replace(Limits(), stop_decel_mps2=2.0),
    ],
)
def test_unusable_limits_are_never_remembered(monkeypatch: pytest.MonkeyPatch, bad: Limits) -> None:
    calls = _count_validations(monkeypatch)
    state = GateState()
    for k in range(3):
        result = gate(Command(0.5, 0.0), state, 0.01, bad, Vehicle())
        assert result.fault is SafetyFault.INVALID_LIMITS
        assert calls[0] >= k + 1  # judged again every tick
    assert prepared._last_checked[0] is None or prepared._last_checked[0].limits is not bad


commands = st.builds(
    Command, st.floats(-3.0, 3.0, allow_nan=False), st.floats(-4.0, 4.0, allow_nan=False)
)


@settings(max_examples=150, deadline=None)
@given(targets=st.lists(commands, min_size=1, max_size=40), dt_s=st.sampled_from([0.01, 0.002]))
def test_the_remembered_pair_changes_no_result(targets: list[Command], dt_s: float) -> None:
    """The same sequence through the gate with the memo kept and with it emptied each tick."""
    limits, vehicle = Limits(), Vehicle()
    kept, fresh = GateState(), GateState()
    for target in targets:
        a = gate(target, kept, dt_s, limits, vehicle)
        prepared._last_checked[0] = None
        b = gate(target, fresh, dt_s, limits, vehicle)
        assert a == b
        kept, fresh = a.state, b.state


# ---- the estimator's re-reference ------------------------------------------------------------

finite = st.floats(-10.0, 10.0, allow_nan=False)
maybe_t = st.none() | st.integers(0, 10**9)


@settings(max_examples=200, deadline=None)
@given(
    enc=st.builds(
        est.EncoderTrack,
        t_us=maybe_t,
        left_rad=finite,
        right_rad=finite,
        primed=st.booleans(),
        measured_t_us=maybe_t,
        left_radps=finite,
        right_radps=finite,
        speed_mps=finite,
        yaw_rate_radps=finite,
        yaw_rad=finite,
        standstill_from_us=maybe_t,
        standstill_until_us=maybe_t,
    ),
    gyro=st.builds(
        est.GyroTrack,
        t_us=maybe_t,
        raw_radps=finite,
        filtered_radps=finite,
        bias_radps=finite,
        bias_samples=st.integers(0, 100),
        bias_observed_s=finite,
        yaw_rad=finite,
        odo_yaw_at_update_rad=finite,
    ),
    left=finite,
    right=finite,
    t_us=st.integers(0, 10**9),
)
def test_rereference_equals_the_replace_it_stands_for(
    enc: est.EncoderTrack,
    gyro: est.GyroTrack,
    left: float,
    right: float,
    t_us: int,
) -> None:
    state = est.EstimatorState(encoders=enc, gyro=gyro)
    reported = est._bridged_yaw_rad(gyro, enc.yaw_rad)
    shift = est.wrap_angle_rad(reported - enc.yaw_rad)
    expected = est.EstimatorState(
        encoders=dataclasses.replace(
            enc,
            t_us=t_us,
            left_rad=left,
            right_rad=right,
            primed=False,
            yaw_rad=reported,
            standstill_from_us=None,
            standstill_until_us=None,
        ),
        gyro=dataclasses.replace(
            gyro, odo_yaw_at_update_rad=est.wrap_angle_rad(gyro.odo_yaw_at_update_rad + shift)
        ),
    )
    got = est._rereference(state, left, right, t_us)
    assert got == expected
