from daemon.core.faults import (
    BRAKING,
    DEGRADING,
    LATCHING,
    TABLE,
    UNMAPPED_INJECTIONS,
    Fault,
    Kind,
    Stop,
    bits,
    from_bits,
)


def test_every_fault_has_a_row_whose_bit_matches() -> None:
    assert set(TABLE) == set(Fault)
    for fault, info in TABLE.items():
        assert info.bit == int(fault)
        assert 0 <= info.bit < 32, "FaultBits is a uint32"
        assert info.injected_by, f"{fault.name} names no fault-injection case"


def test_kinds_partition() -> None:
    assert LATCHING.isdisjoint(DEGRADING)
    assert set(Fault) == LATCHING | DEGRADING
    assert Fault.JOYSTICK_STALE in LATCHING and Fault.IMU_STALE in DEGRADING
    assert TABLE[Fault.TILT_SEVERE].kind is Kind.LATCHING
    assert TABLE[Fault.TILT].kind is Kind.DEGRADING


def test_bits_round_trip() -> None:
    active = {Fault.JOYSTICK_STALE, Fault.TILT, Fault.BUS_LOSS}
    value = bits(active)
    assert value == (1 << 1) | (1 << 22) | (1 << 11)
    assert from_bits(value) == active


def test_injected_by_names_cases_that_exist_and_every_case_has_a_row() -> None:
    from daemon.tools.sim.faultinject import CATALOGUE, INPUT_MESSAGES

    matrix_only = {
        "start-deflected",
        "tick-fuzz",
    }  # built by tests/integration/test_fault_matrix.py
    named: set[str] = set()
    for fault, info in TABLE.items():
        for injection in info.injected_by:
            kind, _, message = injection.partition(":")
            assert kind in CATALOGUE or kind in matrix_only, (fault.name, injection)
            if message:
                assert CATALOGUE[kind].takes_message and message in INPUT_MESSAGES, injection
            named.add(kind)
    for kind in CATALOGUE:
        assert (kind in named) != (kind in UNMAPPED_INJECTIONS), kind


def test_only_latching_faults_have_a_stop_and_the_new_bits_fit_their_groups() -> None:
    for fault, info in TABLE.items():
        if info.kind is Kind.DEGRADING:
            assert info.stop is Stop.CONTROLLED, f"{fault.name}: a degrading fault never stops"
    assert {Fault.YAW_RATE_MISMATCH} == BRAKING
    # Latching bits 0-15, degrading bits 16-31 (docs/faults.md).
    assert all(f < 16 for f in LATCHING) and all(16 <= f < 32 for f in DEGRADING)
    assert Fault.ACCEL_STALE in DEGRADING


def test_a_stuck_accelerometer_is_its_own_degrading_row_with_the_tilt_reaction() -> None:
    stuck, stale = TABLE[Fault.ACCEL_STUCK], TABLE[Fault.ACCEL_STALE]
    assert stuck.bit == 24 and Fault.ACCEL_STUCK in DEGRADING
    assert "monitor.accel_stuck_ms" in stuck.meaning
    assert "monitor.tilt_reduce_scale" in stuck.response and "clears" in stuck.response
    # Its own injection, and the IMU-wide freeze (which is not a dropout: that is ACCEL_STALE).
    assert set(stuck.injected_by) == {"accel-stuck", "imu-stuck"}
    assert set(stuck.injected_by).isdisjoint(stale.injected_by)
    assert "imu-stuck" in TABLE[Fault.IMU_STUCK].injected_by
    assert "accel-stuck" not in TABLE[Fault.IMU_STUCK].injected_by, "the gyro reads on"


def test_an_implausible_accelerometer_is_its_own_degrading_row_named_by_the_saturated_imu() -> None:
    implausible = TABLE[Fault.ACCEL_IMPLAUSIBLE]
    assert implausible.bit == 25 and Fault.ACCEL_IMPLAUSIBLE in DEGRADING
    for key in ("accel_saturation_mps2", "accel_magnitude_tolerance_mps2", "accel_implausible_ms"):
        assert f"monitor.{key}" in implausible.meaning, key
    assert "monitor.tilt_reduce_scale" in implausible.response and "clears" in implausible.response
    # A saturated IMU is this row (and IMU_SATURATED for the gyro), no longer TILT_SEVERE.
    assert implausible.injected_by == ("imu-saturated",)
    assert "imu-saturated" in TABLE[Fault.IMU_SATURATED].injected_by
    assert "imu-saturated" not in TABLE[Fault.TILT_SEVERE].injected_by
