"""The hot path builds a few frozen dataclasses positionally (a keyword call costs about 50 ns
an argument, and these are built every tick): their fields must stay in the order those calls
assume. Reordering, renaming or adding a field fails here first; then update the positional
calls (marked "positional, in field order") in the module named below."""

from __future__ import annotations

import dataclasses

import pytest

from daemon.core.controller import ControllerOutput, ControllerState
from daemon.core.estimator import EncoderTrack, Estimate, GyroTrack
from daemon.core.safety import GateResult, GateState, MonitorState

FIELD_ORDER: dict[type, tuple[str, ...]] = {
    # daemon/core/estimator.py
    Estimate: (
        "speed_mps",
        "yaw_rad",
        "yaw_rate_radps",
        "gyro_used",
        "left_wheel_radps",
        "right_wheel_radps",
        "odometry_yaw_rad",
        "odometry_yaw_rate_radps",
        "gyro_yaw_rate_radps",
        "gyro_reading_radps",
        "gyro_odometry_disagreement_radps",
        "gyro_bias_radps",
        "gyro_bias_observed_s",
        "encoder_age_us",
        "gyro_age_us",
        "standstill",
    ),
    EncoderTrack: (
        "t_us",
        "left_rad",
        "right_rad",
        "primed",
        "measured_t_us",
        "left_radps",
        "right_radps",
        "speed_mps",
        "yaw_rate_radps",
        "yaw_rad",
        "standstill_from_us",
        "standstill_until_us",
    ),
    GyroTrack: (
        "t_us",
        "raw_radps",
        "filtered_radps",
        "bias_radps",
        "bias_samples",
        "bias_observed_s",
        "yaw_rad",
        "odo_yaw_at_update_rad",
    ),
    # daemon/core/controller.py
    ControllerOutput: (
        "command",
        "state",
        "user",
        "assist",
        "neutral",
        "fault",
        "phi_rad",
        "dpsi_rad",
        "n_eff",
        "holding",
        "fault_reason",
    ),
    ControllerState: ("psi_ref_rad", "last_valid"),
    # daemon/core/safety.py (the gate, and the checker's history)
    GateResult: (
        "command",
        "left_radps",
        "right_radps",
        "state",
        "clips",
        "fault",
        "stopped",
        "dt_used_s",
    ),
    GateState: ("command", "accel_mps2", "alpha_radps2", "fault"),
    MonitorState: ("previous", "accel_mps2", "alpha_radps2", "limits", "recovering"),
}


@pytest.mark.parametrize("cls", list(FIELD_ORDER), ids=lambda c: c.__name__)
def test_positionally_built_classes_keep_their_field_order(cls: type) -> None:
    assert tuple(f.name for f in dataclasses.fields(cls)) == FIELD_ORDER[cls]
