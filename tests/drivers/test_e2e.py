"""E2E protection: CRC-8 SAE J1850 check values, the alive counter's rules, and every corruption
class rejected by the Receiver with its own reason."""

from __future__ import annotations

import itertools

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from daemon.core.frames import Decoded, Rejected, RejectReason
from daemon.core.sections import Timing
from drivers.can.codec import Codec
from drivers.can.e2e import (
    DEFAULT_SYNC_STEPS,
    CounterChecker,
    CounterStatus,
    TxCounters,
    crc8_j1850,
    frame_crc,
    id_register,
)
from drivers.can.receiver import Receiver
from drivers.can.transmitter import Transmitter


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
    assert checker.reference("m") is None and checker.synchronising("m")
    resync = checker.check("m", 2)  # the new reference, whatever its counter: not accepted
    assert (resync.status, resync.new_reference) == (CounterStatus.SYNC, True)
    assert not resync.status.accepted and checker.reference("m") == 2
    assert checker.check("m", 3).status is CounterStatus.OK  # one confirmed step (default)
    assert not checker.synchronising("m")
    assert checker.check("m", 4).status is CounterStatus.OK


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
    checker.reset()  # a reset also ends b's re-synchronisation: the sender is known new
    assert checker.check("a", 0).status is CounterStatus.INITIAL
    assert checker.check("b", 0).status is CounterStatus.INITIAL


def test_the_sync_default_is_the_configured_one() -> None:
    assert Timing().counter_sync_steps == DEFAULT_SYNC_STEPS == CounterChecker().sync_steps


def statuses(checker: CounterChecker, counters: list[int]) -> list[CounterStatus]:
    return [checker.check("m", c % 16).status for c in counters]


@pytest.mark.parametrize("sync_steps", [1, 2, 3])
@pytest.mark.parametrize("jump", [4, 5, 8, 15])
def test_a_counter_that_always_jumps_gets_no_frame_through(sync_steps: int, jump: int) -> None:
    """Formerly the frame after each wrong sequence was the new reference and accepted, so such
    a sender got every second frame through (docs/safety.md's open point)."""
    checker = CounterChecker(max_gap=3, sync_steps=sync_steps)
    got = statuses(checker, [jump * i for i in range(200)])
    assert got[0] is CounterStatus.INITIAL
    assert not any(s.accepted for s in got[1:])
    assert set(got[1:]) == {CounterStatus.WRONG_SEQUENCE, CounterStatus.SYNC}


@pytest.mark.parametrize("sync_steps", [1, 2, 3])
@pytest.mark.parametrize("pattern", [(1, 5), (5, 1), (2, 5), (1, 4), (3, 9)])
def test_alternating_good_and_jumping_steps_get_no_frame_through(
    sync_steps: int, pattern: tuple[int, int]
) -> None:
    """A sender whose counter jumps every second frame: each good step lands on the frame that
    re-references, which is never accepted."""
    checker = CounterChecker(max_gap=3, sync_steps=sync_steps)
    counters = list(itertools.accumulate(itertools.islice(itertools.cycle(pattern), 200)))
    got = statuses(checker, [0, *counters])
    # Before the first jump the sequence is still good; from it on nothing is accepted.
    first_jump = next(i for i, s in enumerate(got) if s is CounterStatus.WRONG_SEQUENCE)
    assert first_jump <= 2
    assert not any(s.accepted for s in got[first_jump:])


@pytest.mark.parametrize("sync_steps", [1, 2, 3, 4])
def test_a_jump_every_k_frames_lets_through_only_what_follows_the_confirmation(
    sync_steps: int,
) -> None:
    """Period k: one jump, then k-1 steps of one. The jump's successor re-references, then
    sync_steps confirming steps, so k - 1 - sync_steps frames of each period get through."""
    for period in range(2, 9):
        checker = CounterChecker(max_gap=3, sync_steps=sync_steps)
        steps = ([7] + [1] * (period - 1)) * 20
        got = statuses(checker, [0, *itertools.accumulate(steps)])[1 + period :]
        accepted = sum(s.accepted for s in got)
        assert accepted == max(0, period - 1 - sync_steps) * (len(got) // period), period


@pytest.mark.parametrize("sync_steps", [1, 2, 3, 4])
@pytest.mark.parametrize("lost", [3, 4, 7, 10, 14])
def test_a_lost_burst_beyond_the_gap_recovers_after_sync_steps_more_frames(
    sync_steps: int, lost: int
) -> None:
    """A healthy sender, `lost` frames in a row missing (a step of lost + 1 > max_gap 3): the
    first frame back is the wrong sequence, the next the reference, then sync_steps confirming
    frames; the last of them is accepted. At 100 Hz: (sync_steps + 1) * 10 ms after the first
    frame back, 20 ms with the default (it was 10 ms when the reference was accepted)."""
    checker = CounterChecker(max_gap=3, sync_steps=sync_steps)
    assert statuses(checker, list(range(10))).count(CounterStatus.OK) == 9
    back = 10 + lost
    got = statuses(checker, list(range(back, back + 10)))
    assert got[0] is CounterStatus.WRONG_SEQUENCE
    assert got[1 : 1 + sync_steps] == [CounterStatus.SYNC] * sync_steps
    assert got[1 + sync_steps :] == [CounterStatus.OK] * (9 - sync_steps)


def test_sync_steps_may_lose_frames_within_the_gap() -> None:
    """A confirming step is any step the steady-state rule accepts (1..max_gap): on a lossy bus
    recovery stays bounded; a step beyond the gap while re-synchronising starts over."""
    checker = CounterChecker(max_gap=3, sync_steps=2)
    assert statuses(checker, [0, 9, 4, 6, 7]) == [
        CounterStatus.INITIAL,
        CounterStatus.WRONG_SEQUENCE,
        CounterStatus.SYNC,  # reference 4
        CounterStatus.SYNC,  # +2, one lost: first confirmation
        CounterStatus.OK,  # second confirmation: accepted
    ]
    result = checker.check("m", 10)
    assert (result.status, result.lost) == (CounterStatus.OK_SOME_LOST, 2)
    again = CounterChecker(max_gap=3, sync_steps=2)
    assert statuses(again, [0, 9, 4, 5, 12, 13, 14, 15]) == [
        CounterStatus.INITIAL,
        CounterStatus.WRONG_SEQUENCE,
        CounterStatus.SYNC,
        CounterStatus.SYNC,
        CounterStatus.WRONG_SEQUENCE,  # 5 -> 12 during sync: the confirmation starts over
        CounterStatus.SYNC,
        CounterStatus.SYNC,
        CounterStatus.OK,
    ]


def test_a_repeat_neither_starts_nor_advances_a_resynchronisation() -> None:
    """A repeated frame keeps the reference, so nothing repeated is accepted, and the CAN double
    reception of a good frame (error in the last end-of-frame bit) costs no good frame after it."""
    checker = CounterChecker(max_gap=3, sync_steps=1)
    assert statuses(checker, [0, 1, 1, 2, 2, 2, 3]) == [
        CounterStatus.INITIAL,
        CounterStatus.OK,
        CounterStatus.REPEATED,
        CounterStatus.OK,
        CounterStatus.REPEATED,
        CounterStatus.REPEATED,
        CounterStatus.OK,
    ]
    assert statuses(checker, [10, 11, 11, 12]) == [
        CounterStatus.WRONG_SEQUENCE,
        CounterStatus.SYNC,
        CounterStatus.REPEATED,  # not a confirming step, and the sync goes on from 11
        CounterStatus.OK,
    ]
    stuck = CounterChecker()
    assert statuses(stuck, [6] * 50)[1:] == [CounterStatus.REPEATED] * 49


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


@pytest.mark.parametrize("bad", [0, 16, -1])
def test_sync_steps_bounds(bad: int) -> None:
    with pytest.raises(ValueError):
        CounterChecker(sync_steps=bad)
    with pytest.raises(TypeError):
        CounterChecker(sync_steps=True)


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
    # The next frame with a good CRC is the new reference, whatever its counter, but it is
    # rejected (counted under the wrong sequence) until a step from it confirms the sequence.
    resync = rx.receive(0x100, codec.encode("Joystick", JOY, 11), 2)
    assert isinstance(resync, Rejected) and resync.reason is RejectReason.WRONG_SEQUENCE
    assert "re-synchronising" in resync.detail
    confirmed = rx.receive(0x100, codec.encode("Joystick", JOY, 13), 3)
    assert isinstance(confirmed, Decoded) and confirmed.lost == 1
    assert isinstance(rx.receive(0x100, codec.encode("Joystick", JOY, 14), 4), Decoded)
    stats = rx.stats.messages["Joystick"]
    assert (stats.accepted, stats.references, stats.lost) == (3, 2, 1)
    assert stats.rejected[RejectReason.WRONG_SEQUENCE] == 2


@pytest.mark.parametrize("sync_steps", [1, 2])
def test_receiver_passes_nothing_of_a_jumping_sender(codec: Codec, sync_steps: int) -> None:
    rx = Receiver(codec, max_gap=3, sync_steps=sync_steps)
    results = [rx.receive(0x100, codec.encode("Joystick", JOY, 5 * i % 16), i) for i in range(100)]
    assert isinstance(results[0], Decoded)
    assert all(isinstance(r, Rejected) for r in results[1:])
    assert rx.stats.rejected[RejectReason.WRONG_SEQUENCE] == 99
    # Alternate +1/+5 from a fresh receiver: one good frame, then nothing.
    rx = Receiver(codec, max_gap=3, sync_steps=sync_steps)
    counters = [0, *itertools.accumulate(itertools.islice(itertools.cycle((1, 5)), 99))]
    got = [
        rx.receive(0x100, codec.encode("Joystick", JOY, c % 16), i) for i, c in enumerate(counters)
    ]
    assert [isinstance(r, Decoded) for r in got[:3]] == [True, True, False]
    assert all(isinstance(r, Rejected) for r in got[2:])


def test_receiver_recovers_from_a_lost_burst_at_100_hz(codec: Codec) -> None:
    """A 100 Hz stream with 5 frames lost (step 6): accepted again 20 ms after the first frame
    back, the data 80 ms old then, under the 100 ms input timeout."""
    rx = Receiver(codec, max_gap=3)
    period_us = 10_000
    sent = [i for i in range(40) if not 10 <= i < 15]
    accepted = [
        i * period_us
        for i in sent
        if isinstance(
            rx.receive(0x100, codec.encode("Joystick", JOY, i % 16), i * period_us), Decoded
        )
    ]
    assert accepted[:10] == [i * period_us for i in range(10)]
    assert accepted[10] == 17 * period_us  # frames 15 (wrong sequence) and 16 (reference) lost
    assert accepted[10] - 15 * period_us == 20_000
    assert accepted[10] - accepted[9] == 80_000
    assert accepted[10:] == [i * period_us for i in range(17, 40)]


def test_bad_crc_does_not_resynchronise(codec: Codec) -> None:
    rx = Receiver(codec)
    rx.receive(0x100, codec.encode("Joystick", JOY, 0), 0)
    rx.receive(0x100, codec.encode("Joystick", JOY, 9), 1)  # wrong sequence: reference cleared
    corrupted = bytearray(codec.encode("Joystick", JOY, 10))
    corrupted[0] ^= 0x01
    bad = rx.receive(0x100, bytes(corrupted), 2)
    assert isinstance(bad, Rejected) and bad.reason is RejectReason.BAD_CRC
    ref = rx.receive(0x100, codec.encode("Joystick", JOY, 5), 3)
    # The first good frame after the jump sets the reference (rejected), not the corrupted one.
    assert isinstance(ref, Rejected) and ref.reason is RejectReason.WRONG_SEQUENCE
    assert isinstance(rx.receive(0x100, codec.encode("Joystick", JOY, 6), 4), Decoded)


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


@settings(max_examples=300, deadline=None)
@given(
    st.lists(st.tuples(st.integers(0, 2), st.integers(-40, 40)), max_size=80),
    st.integers(1, 15),
    st.integers(1, 4),
)
def test_counter_checker_with_sync_follows_its_definition(
    steps: list[tuple[int, int]], max_gap: int, sync_steps: int
) -> None:
    """The verdicts recomputed from the rule, re-synchronisation included: after a wrong
    sequence the next frame is the reference (SYNC) and sync_steps steps of 1..max_gap must
    follow; a repeat changes nothing; nothing is accepted in between."""
    checker = CounterChecker(max_gap, sync_steps)
    reference: dict[int, int | None] = dict.fromkeys(range(3))
    pending: dict[int, int | None] = dict.fromkeys(range(3))
    for key, counter in steps:
        got = checker.check(key, counter)
        last, c = reference[key], counter % 16
        if last is None:
            expected = CounterStatus.INITIAL if pending[key] is None else CounterStatus.SYNC
            assert (got.status, got.new_reference) == (expected, True)
            reference[key] = c
            continue
        step = (c - last) % 16
        assert not got.new_reference
        if step == 0:
            assert got.status is CounterStatus.REPEATED
        elif step <= max_gap:
            reference[key] = c
            remaining = pending[key]
            if remaining is not None and remaining > 1:
                pending[key] = remaining - 1
                assert got.status is CounterStatus.SYNC
            else:
                pending[key] = None
                assert got.status in (CounterStatus.OK, CounterStatus.OK_SOME_LOST)
                assert got.lost == step - 1
        else:
            assert got.status is CounterStatus.WRONG_SEQUENCE
            reference[key], pending[key] = None, sync_steps
        assert got.status.accepted is (
            pending[key] is None and got.status is not CounterStatus.REPEATED
        )
        assert checker.synchronising(key) is (pending[key] is not None)
        assert checker.reference(key) == reference[key]
