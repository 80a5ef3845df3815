"""E2E protection: CRC-8 SAE J1850 check values, the alive counter's rules, and every corruption
class rejected by the Receiver with its own reason."""

from __future__ import annotations

import itertools

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.codec import Codec, Decoded, Receiver, Rejected, RejectReason, Transmitter
from drivers.e2e import (
    CounterChecker,
    CounterStatus,
    TxCounters,
    crc8_j1850,
    frame_crc,
    id_register,
)


def crc8_bitwise(data: bytes, init: int = 0xFF, xor_out: int = 0xFF) -> int:
    """Textbook MSB-first shift register, written independently of the table-driven code."""
    reg = init
    for byte in data:
        for bit in range(7, -1, -1):
            feedback = ((reg >> 7) & 1) ^ ((byte >> bit) & 1)
            reg = (reg << 1) & 0xFF
            if feedback:
                reg ^= 0x1D
    return reg ^ xor_out


# ---- CRC ------------------------------------------------------------------------------------


def test_check_value_over_123456789() -> None:
    assert crc8_j1850(b"123456789") == 0x4B


@pytest.mark.parametrize(
    ("data", "expected"),
    [
        # AUTOSAR SWS CRC Library, CRC8 (SAE J1850) check values.
        (bytes([0x00, 0x00, 0x00, 0x00]), 0x59),
        (bytes([0xF2, 0x01, 0x83]), 0x37),
        (bytes([0x0F, 0xAA, 0x00, 0x55]), 0x79),
        (bytes([0x00, 0xFF, 0x55, 0x11]), 0xB8),
        (bytes([0x33, 0x22, 0x55, 0xAA, 0xBB, 0xCC, 0xDD, 0xEE, 0xFF]), 0xCB),
        (bytes([0x92, 0x6B, 0x55]), 0x8C),
        (bytes([0xFF, 0xFF, 0xFF, 0xFF]), 0x74),
    ],
)
def test_published_check_values(data: bytes, expected: int) -> None:
    assert crc8_j1850(data) == expected
    assert crc8_bitwise(data) == expected


def test_single_byte_by_hand() -> None:
    # 0x00 with init 0xFF: the register 0xFF is shifted 8 times, each shift out of a 1 XORs
    # 0x1D in: FF->E3->DB->AB->4B->96->31->62->C4; final XOR 0xFF gives 0x3B.
    assert crc8_j1850(b"\x00") == 0x3B
    # No data at all: init XOR final XOR = 0x00.
    assert crc8_j1850(b"") == 0x00


@given(st.binary(max_size=32))
@settings(max_examples=200)
def test_table_matches_bitwise_register(data: bytes) -> None:
    assert crc8_j1850(data) == crc8_bitwise(data)
    assert crc8_j1850(data, init=0x00, xor_out=0x00) == crc8_bitwise(data, 0x00, 0x00)


@given(st.integers(0, 0x7FF), st.binary(min_size=7, max_size=7))
@settings(max_examples=200)
def test_frame_crc_covers_id_little_endian_then_payload(
    arbitration_id: int, payload: bytes
) -> None:
    id_le = bytes([arbitration_id & 0xFF, arbitration_id >> 8])
    assert frame_crc(arbitration_id, payload) == crc8_bitwise(id_le + payload)


def test_id_register_is_the_register_after_the_id_bytes() -> None:
    # With xor_out 0 and init 0xFF, crc8 of the id bytes alone is the raw register.
    for arbitration_id in (0x080, 0x100, 0x7F0):
        id_le = arbitration_id.to_bytes(2, "little")
        assert id_register(arbitration_id) == crc8_bitwise(id_le, 0xFF, 0x00)


def test_frame_crc_refuses_wrong_sizes() -> None:
    with pytest.raises(ValueError):
        frame_crc(0x100, b"\x00" * 6)
    with pytest.raises(ValueError):
        frame_crc(0x800, b"\x00" * 7)


# ---- counter rules --------------------------------------------------------------------------


def test_counter_steps() -> None:
    checker = CounterChecker(max_gap=3)
    assert checker.check("m", 5).status is CounterStatus.INITIAL
    assert checker.check("m", 6).status is CounterStatus.OK
    assert checker.check("m", 6).status is CounterStatus.REPEATED
    assert checker.reference("m") == 6  # a repeat does not move the reference
    step2 = checker.check("m", 8)
    assert (step2.status, step2.lost) == (CounterStatus.OK_SOME_LOST, 1)
    step3 = checker.check("m", 11)
    assert (step3.status, step3.lost) == (CounterStatus.OK_SOME_LOST, 2)
    assert checker.check("m", 15).status is CounterStatus.WRONG_SEQUENCE  # step 4
    assert checker.reference("m") is None
    assert checker.check("m", 2).status is CounterStatus.INITIAL  # resynchronised
    assert checker.check("m", 3).status is CounterStatus.OK


def test_counter_wraps_and_keys_are_independent() -> None:
    checker = CounterChecker()
    for i in range(40):
        status = checker.check("a", i % 16).status
        assert status is (CounterStatus.INITIAL if i == 0 else CounterStatus.OK)
    assert checker.check("b", 15).status is CounterStatus.INITIAL
    assert checker.check("b", 1).status is CounterStatus.OK_SOME_LOST  # 15 -> 1 is a step of 2


def test_counter_reset() -> None:
    checker = CounterChecker()
    checker.check("a", 3)
    checker.check("b", 3)
    checker.reset("a")
    assert checker.check("a", 9).status is CounterStatus.INITIAL
    assert checker.check("b", 9).status is CounterStatus.WRONG_SEQUENCE
    checker.reset()
    assert checker.check("a", 0).status is CounterStatus.INITIAL


@given(st.integers(0, 15), st.integers(0, 15), st.integers(1, 15))
def test_counter_classification_matches_the_rule(first: int, second: int, max_gap: int) -> None:
    checker = CounterChecker(max_gap=max_gap)
    checker.check("m", first)
    step = (second - first) % 16
    result = checker.check("m", second)
    if step == 0:
        assert result.status is CounterStatus.REPEATED
    elif step == 1:
        assert (result.status, result.lost) == (CounterStatus.OK, 0)
    elif step <= max_gap:
        assert (result.status, result.lost) == (CounterStatus.OK_SOME_LOST, step - 1)
    else:
        assert result.status is CounterStatus.WRONG_SEQUENCE


@pytest.mark.parametrize("bad", [0, 16, -1])
def test_max_gap_bounds(bad: int) -> None:
    with pytest.raises(ValueError):
        CounterChecker(max_gap=bad)


def test_tx_counters() -> None:
    counters = TxCounters()
    assert [counters.next("a") for _ in range(18)] == [*range(16), 0, 1]
    assert counters.next("b") == 0
    counters.reset("a")
    assert counters.next("a") == 0


# ---- corruption classes at the receiver -----------------------------------------------------

JOY = {"Forward": 0.5, "Side": -0.25, "ForwardInv": -0.5, "SideInv": 0.25, "Buttons": 1}


@pytest.fixture(scope="module")
def codec() -> Codec:
    return Codec.from_dbc()


def raw_frame(arbitration_id: int, payload7: bytes) -> bytes:
    """A frame built by hand: the payload and its CRC, no codec involved."""
    assert len(payload7) == 7
    return payload7 + bytes([crc8_bitwise(arbitration_id.to_bytes(2, "little") + payload7)])


def joystick_raw(forward: int, side: int, forward_inv: int, side_inv: int, counter: int) -> bytes:
    payload = bytes(v & 0xFF for v in (forward, side, forward_inv, side_inv)) + bytes(
        [0, 0, counter]
    )
    return raw_frame(0x100, payload)


def test_hand_built_frame_is_accepted(codec: Codec) -> None:
    rx = Receiver(codec)
    result = rx.receive(0x100, joystick_raw(50, -25, -50, 25, 7), 1000)
    assert isinstance(result, Decoded)
    assert result.values == {
        "Forward": 0.5,
        "Side": -0.25,
        "ForwardInv": -0.5,
        "SideInv": 0.25,
        "Buttons": 0,
    }
    assert (result.counter, result.t_us) == (7, 1000)


def test_every_single_and_double_bit_flip_is_a_bad_crc(codec: Codec) -> None:
    good = codec.encode("Joystick", JOY, 4)
    bits = range(64)
    flips = [(b,) for b in bits] + list(itertools.combinations(bits, 2))
    for flip in flips:
        corrupted = bytearray(good)
        for bit in flip:
            corrupted[bit // 8] ^= 1 << (bit % 8)
        rx = Receiver(codec)
        result = rx.receive(0x100, bytes(corrupted), 0)
        assert isinstance(result, Rejected) and result.reason is RejectReason.BAD_CRC, flip
        assert rx.stats.messages["Joystick"].rejected[RejectReason.BAD_CRC] == 1


def test_frame_under_a_wrong_id_fails_its_crc(codec: Codec) -> None:
    # WheelSpeeds and WheelEncoders share DLC and a valid payload layout; only the CRC, which
    # covers the identifier, tells a frame delivered under the other one apart.
    speeds = codec.encode("WheelSpeeds", {"LeftSpeed": 0.0, "RightSpeed": 0.0}, 0)
    result = Receiver(codec).receive(0x110, speeds, 0)
    assert isinstance(result, Rejected) and result.reason is RejectReason.BAD_CRC
    assert result.name == "WheelEncoders"


def test_repeated_counter(codec: Codec) -> None:
    rx = Receiver(codec)
    frame = codec.encode("Joystick", JOY, 3)
    assert isinstance(rx.receive(0x100, frame, 0), Decoded)
    second = rx.receive(0x100, frame, 10_000)
    assert isinstance(second, Rejected) and second.reason is RejectReason.REPEATED_COUNTER
    assert rx.stats.rejected[RejectReason.REPEATED_COUNTER] == 1
    assert isinstance(rx.receive(0x100, codec.encode("Joystick", JOY, 4), 20_000), Decoded)


def test_wrong_sequence_then_resynchronisation(codec: Codec) -> None:
    rx = Receiver(codec, max_gap=3)
    assert isinstance(rx.receive(0x100, codec.encode("Joystick", JOY, 0), 0), Decoded)
    jump = rx.receive(0x100, codec.encode("Joystick", JOY, 4), 1)
    assert isinstance(jump, Rejected) and jump.reason is RejectReason.WRONG_SEQUENCE
    # The next frame with a good CRC is the new reference, whatever its counter.
    resync = rx.receive(0x100, codec.encode("Joystick", JOY, 11), 2)
    assert isinstance(resync, Decoded) and resync.lost == 0
    assert isinstance(rx.receive(0x100, codec.encode("Joystick", JOY, 12), 3), Decoded)
    stats = rx.stats.messages["Joystick"]
    assert (stats.accepted, stats.references, stats.lost) == (3, 2, 0)


def test_bad_crc_does_not_resynchronise(codec: Codec) -> None:
    rx = Receiver(codec)
    rx.receive(0x100, codec.encode("Joystick", JOY, 0), 0)
    rx.receive(0x100, codec.encode("Joystick", JOY, 9), 1)  # wrong sequence: reference cleared
    corrupted = bytearray(codec.encode("Joystick", JOY, 10))
    corrupted[0] ^= 0x01
    bad = rx.receive(0x100, bytes(corrupted), 2)
    assert isinstance(bad, Rejected) and bad.reason is RejectReason.BAD_CRC
    ok = rx.receive(0x100, codec.encode("Joystick", JOY, 5), 3)
    assert isinstance(ok, Decoded)  # the first good frame after the jump sets the reference


def test_lost_frames_are_counted(codec: Codec) -> None:
    rx = Receiver(codec, max_gap=3)
    results = [rx.receive(0x100, codec.encode("Joystick", JOY, c), c) for c in (0, 2, 5, 6)]
    assert all(isinstance(r, Decoded) for r in results)
    assert [r.lost for r in results if isinstance(r, Decoded)] == [0, 1, 2, 0]
    assert rx.stats.messages["Joystick"].lost == 3
    assert rx.stats.lost_total == 3


@pytest.mark.parametrize("length", [0, 1, 7, 9, 64])
def test_wrong_dlc(codec: Codec, length: int) -> None:
    rx = Receiver(codec)
    result = rx.receive(0x100, bytes(length), 0)
    assert isinstance(result, Rejected) and result.reason is RejectReason.WRONG_DLC


def test_out_of_range(codec: Codec) -> None:
    cases = [
        # Forward 101 counts (1.01), ForwardInv agreeing, so only the range can reject it.
        (0x100, joystick_raw(101, 0, -101, 0, 0)),
        # Reliance raw 5 is n = 0.5 < 1.
        (0x300, raw_frame(0x300, bytes([0x01, 5, 0, 0, 0, 0, 0]))),
        # Mode 5 is no mode (the nibble next to it, Profile, is fine).
        (0x300, raw_frame(0x300, bytes([0x05, 10, 0, 0, 0, 0, 0]))),
        # Buttons bit 2 is reserved.
        (0x100, joystick_raw(0, 0, 0, 0, 0)[:4] + b"\x04"),
        # int16 -32768 is outside the symmetric range of every 16-bit signed signal.
        (0x111, raw_frame(0x111, (-32768).to_bytes(2, "little", signed=True) + bytes(5))),
        # A wheel angle past pi: raw 31417.
        (0x110, raw_frame(0x110, (31417).to_bytes(2, "little", signed=True) + bytes(5))),
        # A battery at 101 %.
        (0x310, raw_frame(0x310, bytes([101, 1, 0, 0, 0, 0, 0]))),
    ]
    for arbitration_id, frame in cases:
        if len(frame) == 5:  # the Buttons case: rebuild its tail and CRC
            frame = raw_frame(0x100, frame + bytes([0, 0]))
        rx = Receiver(codec)
        result = rx.receive(arbitration_id, frame, 0)
        assert isinstance(result, Rejected), frame.hex()
        assert result.reason is RejectReason.OUT_OF_RANGE, (frame.hex(), result)
        assert rx.stats.rejected[RejectReason.OUT_OF_RANGE] == 1
    # The same frames with in-range values pass, so the rejections above are the range's.
    assert isinstance(Receiver(codec).receive(0x100, joystick_raw(100, 0, -100, 0, 0), 0), Decoded)
    ok_status = raw_frame(0x300, bytes([0x04, 10, 0, 0, 0, 0, 0]))
    assert isinstance(Receiver(codec).receive(0x300, ok_status, 0), Decoded)


@pytest.mark.parametrize(
    ("fwd", "side", "fwd_inv", "side_inv", "accepted"),
    [
        (50, -20, -50, 20, True),
        (50, -20, -51, 20, True),  # one count apart: tolerated
        (50, -20, -49, 21, True),
        (50, -20, -52, 20, False),  # two counts
        (50, -20, 50, 20, False),  # not inverted at all
        (50, -20, -50, 22, False),
        (0, 0, 0, 2, False),
        (100, 100, -100, -99, True),
    ],
)
def test_joystick_channels(
    codec: Codec, fwd: int, side: int, fwd_inv: int, side_inv: int, accepted: bool
) -> None:
    rx = Receiver(codec)
    result = rx.receive(0x100, joystick_raw(fwd, side, fwd_inv, side_inv, 0), 0)
    if accepted:
        assert isinstance(result, Decoded)
    else:
        assert isinstance(result, Rejected) and result.reason is RejectReason.CHANNEL_MISMATCH


def test_valid_stream_with_wraparound(codec: Codec) -> None:
    rx = Receiver(codec)
    tx = Transmitter(codec)
    for i in range(50):
        arbitration_id, data = tx.next_frame("Joystick", JOY)
        result = rx.receive(arbitration_id, data, i * 10_000)
        assert isinstance(result, Decoded) and result.counter == i % 16 and result.lost == 0
    assert rx.stats.accepted == 50 and rx.stats.rejected_total == 0


def test_reset_after_peer_reboot(codec: Codec) -> None:
    rx = Receiver(codec)
    for c in range(5):
        rx.receive(0x100, codec.encode("Joystick", JOY, c), c)
    rx.reset("Joystick")
    # The rebooted chair starts again at 0: a repeat of nothing, and a reference.
    result = rx.receive(0x100, codec.encode("Joystick", JOY, 0), 10)
    assert isinstance(result, Decoded)
