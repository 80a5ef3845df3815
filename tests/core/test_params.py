"""Declared ranges read at run time (daemon.core.params.range_of) and the bounds that use them."""

from __future__ import annotations

import dataclasses

import pytest

from daemon.core.controller import ControllerParams
from daemon.core.params import range_of, spec_of
from daemon.core.safety import Limits, scale_limits


def test_range_of_reads_the_declaration() -> None:
    assert range_of(ControllerParams, "n") == (1.0, 25.5)
    for f in dataclasses.fields(Limits):
        spec = spec_of(f)
        assert spec is not None
        assert range_of(Limits, f.name) == (spec.lo, spec.hi)


def test_range_of_refuses_an_undeclared_field() -> None:
    with pytest.raises(KeyError):
        range_of(Limits, "no_such_field")


def test_a_profile_scales_accelerations_down_to_their_declared_floor() -> None:
    tiny = scale_limits(Limits(), speed=1.0, yaw=1.0, accel=1e-9)
    for name in (
        "max_linear_accel_mps2",
        "max_linear_decel_mps2",
        "max_angular_accel_radps2",
        "stop_decel_mps2",
    ):
        assert getattr(tiny, name) == range_of(Limits, name)[0]
