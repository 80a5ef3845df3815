from daemon.faults import DEGRADING, LATCHING, TABLE, Fault, Kind, bits, from_bits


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
