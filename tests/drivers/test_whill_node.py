"""The simulated WHILL on the bus (``WhillNode``), on simulated time, no bus: a python Receiver
and Transmitter play the daemon. Frame rates and decoding, the schedule, the circle from the
decoded encoders and from truth, the chair's own timeout and brake, corrupt commands as
silence, the re-arm handshake, every frame tamper against the daemon's reject reasons, reboot,
clamping into the DBC ranges.

Expected values are closed forms written out here (circle radius, brake time, counts per
second from the stated rates, counter arithmetic), never the node's own output.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from daemon.core.frames import Decoded, Rejected, RejectReason
from daemon.core.safety import brake_deadline_s
from daemon.tools.sim.routes import ScriptedJoystick
from drivers.can.codec import Codec
from drivers.can.receiver import Receiver
from drivers.can.transmitter import Transmitter
from drivers.whill_sim.model import ErrorCode, WhillModel, WhillParams
from drivers.whill_sim.node import SENT_MESSAGES, WhillNode, WhillNodeParams
from drivers.whill_sim.stick import NEUTRAL, JoystickSample, PoseLike
from drivers.whill_sim.tamper import FrameFault

CODEC = Codec.from_dbc()
CHAIR_MESSAGES = CODEC.names(sender="Chair")
PERIOD_US = 10_000
STATUS_PERIOD_US = 100_000
CMD_PHASE_US = 3_000
"""The daemon's commands go out 3 ms after each 10 ms burst of the chair."""
R_M = 0.133
L_M = 0.5
TIMEOUT_US = 100_000
QUIET = WhillParams(
    encoder_noise_std_rad=0.0,
    wheel_speed_noise_std_radps=0.0,
    gyro_noise_std_radps=0.0,
    accel_noise_std_mps2=0.0,
    gyro_bias_z_radps=0.0,
)

Frame = tuple[int, bytes]


class Stick:
    """A joystick whose sample the test sets."""

    def __init__(self, sample: JoystickSample = NEUTRAL) -> None:
        self.value = sample

    def sample(self, t_us: int, truth: PoseLike) -> JoystickSample:
        return self.value


@dataclass
class Daemon:
    """The daemon's side: a receiver for the chair's frames, a transmitter for commands."""

    rx: Receiver = field(default_factory=lambda: Receiver(CODEC, accept=CHAIR_MESSAGES))
    tx: Transmitter = field(default_factory=lambda: Transmitter(CODEC))
    decoded: list[Decoded] = field(default_factory=list)
    rejected: list[Rejected] = field(default_factory=list)
    raw: list[tuple[int, int, bytes]] = field(default_factory=list)

    def hear(self, frames: list[Frame], t_us: int) -> None:
        for arbitration_id, data in frames:
            self.raw.append((t_us, arbitration_id, data))
            result = self.rx.receive(arbitration_id, data, t_us)
            if isinstance(result, Decoded):
                self.decoded.append(result)
            else:
                self.rejected.append(result)

    def of(self, name: str, since_us: int = -1, until_us: int | None = None) -> list[Decoded]:
        return [
            d
            for d in self.decoded
            if d.name == name and d.t_us > since_us and (until_us is None or d.t_us <= until_us)
        ]

    def command(self, left: float, right: float, enable: bool) -> Frame:
        return self.tx.next_frame(
            "WheelCommand",
            {"LeftWheelSpeed": left, "RightWheelSpeed": right, "Enable": int(enable)},
        )


Plan = Callable[[int], Frame | None]
"""What the daemon puts on the bus at a command time (None: nothing)."""


def simulate(node: WhillNode, daemon: Daemon, until_us: int, plan: Plan | None = None) -> None:
    """Step event by event: the chair's frames at its due times, the daemon's commands every
    10 ms at CMD_PHASE_US. Phase ends are whole 10 ms, never a command time."""
    t_cmd = (node.now_us // PERIOD_US) * PERIOD_US + CMD_PHASE_US
    if t_cmd <= node.now_us:
        t_cmd += PERIOD_US
    while True:
        t = node.next_due_us() if plan is None else min(node.next_due_us(), t_cmd)
        if t > until_us:
            break
        if node.next_due_us() == t:
            daemon.hear(node.poll(t), t)
        if plan is not None and t == t_cmd:
            frame = plan(t)
            if frame is not None:
                node.on_frame(frame[0], frame[1], t)
            t_cmd += PERIOD_US
    node.step(until_us)


def steady(daemon: Daemon, left: float, right: float, enable: bool = True) -> Plan:
    return lambda t: daemon.command(left, right, enable)


def make_node(
    params: WhillParams = QUIET,
    stick: Stick | ScriptedJoystick | None = None,
    *,
    node_params: WhillNodeParams | None = None,
    seed: int = 0,
) -> WhillNode:
    model = WhillModel(params, rng=np.random.default_rng(seed))
    return WhillNode(model, stick if stick is not None else Stick(), CODEC, params=node_params)


def armed(params: WhillParams = QUIET) -> tuple[WhillNode, Daemon, int]:
    """A node re-armed by the handshake (Enable = 0 with zeros, then zeros) at t = 50 ms."""
    node = make_node(params)
    daemon = Daemon()
    simulate(node, daemon, 50_000, steady(daemon, 0.0, 0.0, False))
    assert not node.model.truth().safe_state
    return node, daemon, 50_000


def last_sent_before(t_us: int) -> int:
    """The last command time at or before t_us."""
    return (t_us - CMD_PHASE_US) // PERIOD_US * PERIOD_US + CMD_PHASE_US


# --------------------------------------------------------------------------- params


def test_node_params_are_declared_and_checked() -> None:
    from daemon.core.params import spec_of

    for f in WhillNodeParams.__dataclass_fields__.values():
        spec = spec_of(f)
        assert spec is not None and spec.doc, f.name
    with pytest.raises(ValueError, match="sensor_offset_us"):
        make_node(node_params=WhillNodeParams(sensor_offset_us=10_000))
    with pytest.raises(ValueError, match="command_max_gap"):
        make_node(node_params=WhillNodeParams(command_max_gap=0))


# ------------------------------------------------------------------------- schedule


def test_frames_arrive_at_the_stated_rates_and_decode() -> None:
    stick = ScriptedJoystick([(0.0, 0.5, -0.25, 1)])
    node = make_node(WhillParams(), stick)
    daemon = Daemon()
    simulate(node, daemon, 2_000_000)
    assert daemon.rejected == []
    expected = {name: 200 for name in CHAIR_MESSAGES} | {"ChairStatus": 20}
    for name, count in expected.items():
        frames = daemon.of(name)
        assert abs(len(frames) - count) <= 1, name
        gaps = {b.t_us - a.t_us for a, b in itertools.pairwise(frames)}
        assert gaps == {STATUS_PERIOD_US if name == "ChairStatus" else PERIOD_US}, name
        steps = {(b.counter - a.counter) % 16 for a, b in itertools.pairwise(frames)}
        assert steps == {1}, name
        assert node.stats.frames_sent[name] == len(frames)
    joy = daemon.of("Joystick")[-1].values
    assert joy == {"Forward": 0.5, "Side": -0.25, "ForwardInv": -0.5, "SideInv": 0.25, "Buttons": 1}
    status = daemon.of("ChairStatus")[-1].values
    # Never armed: the power-up SafeState with its own error code, full battery, mode 2.
    assert status["SafeState"] == 1 and status["ErrorCode"] == ErrorCode.NOT_ARMED_AFTER_BOOT
    assert status["PowerOn"] == 1 and status["BatteryPercent"] == 99 and status["SpeedMode"] == 2
    assert daemon.of("ImuAccel")[-1].values["AccelZ"] == pytest.approx(9.80665, abs=0.1)


def test_offsets_stagger_the_schedule() -> None:
    node = make_node(node_params=WhillNodeParams(sensor_offset_us=2_000, status_offset_us=5_000))
    daemon = Daemon()
    simulate(node, daemon, 300_000)
    assert {d.t_us % PERIOD_US for d in daemon.of("WheelSpeeds")} == {2_000}
    assert [d.t_us for d in daemon.of("ChairStatus")] == [5_000, 105_000, 205_000]


def test_stepping_to_next_due_gives_the_frames_of_fine_polling() -> None:
    coarse, fine = make_node(WhillParams(), seed=7), make_node(WhillParams(), seed=7)
    got_coarse: list[tuple[int, int, bytes]] = []
    while (t := coarse.next_due_us()) <= 500_000:
        got_coarse += [(t, a, d) for a, d in coarse.poll(t)]
    got_fine: list[tuple[int, int, bytes]] = []
    for t in range(0, 500_001, 100):
        got_fine += [(t, a, d) for a, d in fine.poll(t)]
    # 0 to 500 ms inclusive: 51 bursts of five, ChairStatus at 0, 100, ..., 500 ms.
    assert got_coarse == got_fine and len(got_coarse) == 51 * 5 + 6


def test_a_late_poll_sends_each_message_once_and_skips_the_missed_slots() -> None:
    node = make_node()
    assert len(node.poll(0)) == 6 and node.next_due_us() == PERIOD_US
    frames = node.poll(35_000)  # due at 10, 20 and 30 ms: sent once, two slots skipped
    assert sorted(CODEC.by_id[a].name for a, _ in frames) == sorted(SENT_MESSAGES[:-1])
    assert node.stats.missed_slots == 2 * 5
    assert node.next_due_us() == 40_000
    assert node.poll(20_000) == []  # time going backwards sends nothing


def test_other_identifiers_are_ignored_and_bad_command_frames_counted() -> None:
    node = make_node()
    joystick_id = CODEC.arbitration_id("Joystick")
    command_id = CODEC.arbitration_id("WheelCommand")
    node.on_frame(joystick_id, bytes(8), 1_000)
    node.on_frame(0x7FF, bytes(8), 2_000)
    node.on_frame(command_id, bytes(8), 3_000, is_extended=True)  # a 29-bit id, not ours
    node.on_frame(command_id, bytes(8), 4_000, is_error=True)
    node.on_frame(command_id, bytes(8), 5_000, is_remote=True)
    node.on_frame(command_id, bytes(5), 6_000)
    assert node.stats.frames_ignored == 4
    assert node.stats.commands_rejected[RejectReason.REMOTE_FRAME] == 1
    assert node.stats.commands_rejected[RejectReason.WRONG_DLC] == 1
    assert node.model.truth().invalid_commands == 2


# --------------------------------------------------------------------- driving


def test_constant_commands_drive_the_closed_form_circle() -> None:
    wl, wr = 4.0, 6.0
    radius_m = L_M / 2.0 * (wr + wl) / (wr - wl)  # 1.25 m (Eq:Kinematicofvehicle)
    node, daemon, t = armed(WhillParams())
    simulate(node, daemon, 1_500_000, steady(daemon, wl, wr))  # settled: e^(-14) of the lag
    positions: list[tuple[float, float]] = []
    while (t := node.next_due_us()) <= 4_500_000:
        daemon.hear(node.poll(t), t)
        node.on_frame(*daemon.command(wl, wr, True), t + CMD_PHASE_US)
        positions.append((node.model.truth().x_m, node.model.truth().y_m))
    enc = daemon.of("WheelEncoders", since_us=1_500_000)
    turned = {side: 0.0 for side in ("LeftAngle", "RightAngle")}
    for a, b in itertools.pairwise(enc):
        for side in turned:
            step = b.values[side] - a.values[side]
            turned[side] += math.atan2(math.sin(step), math.cos(step))  # unwrap
    from_encoders = L_M / 2.0 * (turned["RightAngle"] + turned["LeftAngle"])
    from_encoders /= turned["RightAngle"] - turned["LeftAngle"]
    assert from_encoders == pytest.approx(radius_m, rel=5e-3)
    # Truth: an algebraic least-squares circle through the chair's path.
    xy = np.array(positions)
    design = np.column_stack((2.0 * xy[:, 0], 2.0 * xy[:, 1], np.ones(len(xy))))
    (cx, cy, c), *_ = np.linalg.lstsq(design, (xy**2).sum(axis=1), rcond=None)
    assert math.sqrt(c + cx * cx + cy * cy) == pytest.approx(radius_m, rel=1e-4)
    speeds = daemon.of("WheelSpeeds", since_us=1_500_000)
    assert np.mean([s.values["LeftSpeed"] for s in speeds]) == pytest.approx(wl, abs=0.01)
    assert np.mean([s.values["RightSpeed"] for s in speeds]) == pytest.approx(wr, abs=0.01)
    yaw_radps = R_M * (wr - wl) / L_M + WhillParams().gyro_bias_z_radps
    gyro = np.mean([g.values["GyroZ"] for g in daemon.of("ImuGyro", since_us=1_500_000)])
    assert gyro == pytest.approx(yaw_radps, abs=0.002)


def test_silence_brakes_within_the_responder_deadline_and_reports_safe_state() -> None:
    wl, wr = 4.0, 6.0
    node, daemon, _ = armed(WhillParams())
    simulate(node, daemon, 1_500_000, steady(daemon, wl, wr))
    last_us = last_sent_before(1_500_000)
    speed_mps = node.model.truth().v_mps
    simulate(node, daemon, 3_000_000)  # the daemon falls silent
    (event,) = node.events
    assert event.reason is ErrorCode.COMMAND_TIMEOUT and event.last_command_us == last_us
    assert last_us + TIMEOUT_US <= event.entered_us < last_us + TIMEOUT_US + 1_000
    p = node.model.params
    deadline_us = brake_deadline_s(speed_mps, p.brake_decel_mps2, p.motor_tau_s) * 1e6
    assert event.standstill_us is not None
    assert event.standstill_us - last_us <= deadline_us
    # Not faster than the brake: the faster rim (6 rad/s) decelerates at brake_decel.
    brake_us = wr * R_M / p.brake_decel_mps2 * 1e6
    assert event.standstill_us - event.entered_us >= brake_us - 2 * p.substep_us
    statuses = daemon.of("ChairStatus", since_us=200_000)
    armed_part = [s for s in statuses if s.t_us <= last_us]
    assert armed_part and all(s.values["SafeState"] == 0 for s in armed_part)
    safe = [s for s in statuses if s.values["SafeState"] == 1]
    assert safe and all(s.values["ErrorCode"] == ErrorCode.COMMAND_TIMEOUT for s in safe)
    assert event.entered_us <= safe[0].t_us <= event.entered_us + STATUS_PERIOD_US
    assert all(s.t_us > last_us for s in safe)
    still = daemon.of("WheelSpeeds", since_us=event.standstill_us)
    assert still and all(s.values == {"LeftSpeed": 0.0, "RightSpeed": 0.0} for s in still)
    angles = {tuple(e.values.values()) for e in daemon.of("WheelEncoders", event.standstill_us)}
    assert len(angles) == 1  # brake and hold: the wheels do not creep


def corrupt_crc(frame: Frame) -> Frame:
    return frame[0], frame[1][:7] + bytes([frame[1][7] ^ 0x01])


def out_of_range(frame: Frame) -> Frame:
    """LeftWheelSpeed raw -32768 (outside [-32767, 32767]) with a good Crc."""
    from drivers.can.e2e import frame_crc

    body = bytearray(frame[1])
    body[0:2] = (-32768).to_bytes(2, "little", signed=True)
    body[7] = frame_crc(frame[0], bytes(body[:7]))
    return frame[0], bytes(body)


@pytest.mark.parametrize(
    ("reason", "make_bad"),
    [
        (RejectReason.BAD_CRC, lambda d, f: corrupt_crc(f)),
        (RejectReason.WRONG_DLC, lambda d, f: (f[0], f[1][:6])),
        (RejectReason.OUT_OF_RANGE, lambda d, f: out_of_range(f)),
    ],
)
def test_a_run_of_corrupt_commands_is_silence(
    reason: RejectReason, make_bad: Callable[[Daemon, Frame], Frame]
) -> None:
    node, daemon, _ = armed()
    simulate(node, daemon, 1_000_000, steady(daemon, 5.0, 5.0))
    last_good_us = last_sent_before(1_000_000)
    # The daemon keeps sending at 100 Hz, but every frame is bad.
    simulate(node, daemon, 1_500_000, lambda t: make_bad(daemon, daemon.command(5.0, 5.0, True)))
    (event,) = node.events
    assert event.reason is ErrorCode.COMMAND_TIMEOUT and event.last_command_us == last_good_us
    assert last_good_us + TIMEOUT_US <= event.entered_us < last_good_us + TIMEOUT_US + 1_000
    assert node.stats.commands_rejected[reason] == 50
    assert node.stats.commands_rejected_total == 50 and node.model.truth().invalid_commands == 50


def test_a_daemon_repeating_its_last_frame_is_silence() -> None:
    node, daemon, _ = armed()
    simulate(node, daemon, 1_000_000, steady(daemon, 5.0, 5.0))
    stuck = daemon.command(5.0, 5.0, True)  # sent once, then repeated: the counter stands
    simulate(node, daemon, 1_500_000, lambda t: stuck)
    (event,) = node.events
    first_us = last_sent_before(1_000_000) + PERIOD_US
    assert event.last_command_us == first_us
    assert node.stats.commands_rejected[RejectReason.REPEATED_COUNTER] == 49


@pytest.mark.parametrize(
    ("bad_in_a_row", "times_out"), [(1, False), (2, False), (3, False), (6, False), (7, True)]
)
def test_isolated_corrupt_commands_do_not_trigger_the_timeout(
    bad_in_a_row: int, times_out: bool
) -> None:
    """n bad frames in a row leave a gap of (n + 1) * 10 ms between good ones while the next
    good frame's counter step n + 1 is within the chair's max_gap of 3. From n = 3 it is not:
    that frame is rejected as a wrong sequence, the one after it becomes the new reference but
    is rejected too (counted as a wrong sequence, re-synchronising), and the one after that
    confirms the sequence and is accepted, so the gap is (n + 3) * 10 ms and reaches the
    100 ms timeout at n = 7."""
    node, daemon, _ = armed()
    simulate(node, daemon, 500_000, steady(daemon, 5.0, 5.0))
    bad_left = [bad_in_a_row]

    def plan(t: int) -> Frame:
        frame = daemon.command(5.0, 5.0, True)
        if bad_left[0] > 0:
            bad_left[0] -= 1
            return corrupt_crc(frame)
        return frame

    simulate(node, daemon, 1_000_000, plan)
    rejected = node.stats.commands_rejected
    assert rejected[RejectReason.BAD_CRC] == bad_in_a_row
    assert rejected[RejectReason.WRONG_SEQUENCE] == (2 if bad_in_a_row >= 3 else 0)
    assert (node.model.truth().timeouts == 1) is times_out
    assert node.model.truth().safe_state is times_out


def test_rearm_needs_enable_zero_then_zero_commands() -> None:
    node, daemon, _ = armed()
    simulate(node, daemon, 600_000, steady(daemon, 4.0, 6.0))
    simulate(node, daemon, 2_000_000)  # timeout, brake, hold
    (event,) = node.events
    assert event.standstill_us is not None and event.cleared_us is None
    x_m = node.model.truth().x_m
    simulate(node, daemon, 2_200_000, steady(daemon, 4.0, 6.0))  # driving: ignored
    simulate(node, daemon, 2_300_000, steady(daemon, 0.0, 0.0, True))  # zeros, never Enable=0
    assert node.model.truth().safe_state and node.model.truth().x_m == x_m
    handshake = iter([(0.0, 0.0, False), (0.0, 0.0, True), (0.0, 0.0, True)])
    simulate(node, daemon, 2_320_000, lambda t: daemon.command(*next(handshake)))
    assert node.model.truth().safe_state  # two of the three
    simulate(node, daemon, 2_330_000, lambda t: daemon.command(*next(handshake)))
    assert not node.model.truth().safe_state
    assert node.events[0].cleared_us == 2_323_000
    simulate(node, daemon, 2_600_000, steady(daemon, 4.0, 6.0))
    assert node.model.truth().x_m != x_m  # drives again
    after = daemon.of("ChairStatus", since_us=2_323_000)
    assert after and after[0].t_us <= 2_323_000 + STATUS_PERIOD_US
    assert all(s.values["SafeState"] == 0 and s.values["ErrorCode"] == 0 for s in after)


# ----------------------------------------------------------------------- tamper


TAMPER_CASES = [
    (FrameFault.BAD_CRC, "Joystick"),
    (FrameFault.BAD_CRC, "ChairStatus"),
    (FrameFault.REPEATED_COUNTER, "WheelEncoders"),
    (FrameFault.WRONG_SEQUENCE, "ImuGyro"),
    (FrameFault.WRONG_DLC, "WheelSpeeds"),
    (FrameFault.CHANNEL_MISMATCH, "Joystick"),
    *[(FrameFault.OUT_OF_RANGE, name) for name in SENT_MESSAGES],
]


@pytest.mark.parametrize(("kind", "message"), TAMPER_CASES)
def test_each_tamper_kind_shows_its_reject_reason(kind: FrameFault, message: str) -> None:
    node = make_node(WhillParams(), ScriptedJoystick([(0.0, 0.3, 0.6)]))
    daemon = Daemon()
    simulate(node, daemon, 300_000)
    assert daemon.rejected == []
    node.tamper.set(message, kind)
    assert node.tamper.active(message) == {kind}
    simulate(node, daemon, 800_000)
    window = [r for r in daemon.rejected if r.t_us > 300_000]
    sent = node.stats.frames_tampered[message]
    assert sent == (5 if message == "ChairStatus" else 50)
    assert {(r.name, r.reason) for r in window} == {(message, kind.reject_reason)}
    # Wrong sequence included: the frame after one is the new reference but is rejected too,
    # and the next jumps again before it could confirm the sequence, so none gets through.
    assert len(window) == sent
    node.tamper.set(message, kind, False)
    simulate(node, daemon, 1_300_000)
    after = [r for r in daemon.rejected if r.t_us > 800_000]
    # Frames that never reached the counter check leave the reference behind by up to 51
    # counts, so the first frame after may be a wrong sequence (51 % 16 = 3 here: lost; a
    # ChairStatus bad-crc leaves it 6 behind), and the new reference after it is rejected too.
    assert all(r.name == message and r.reason is RejectReason.WRONG_SEQUENCE for r in after)
    assert len(after) <= 2
    resumed = daemon.of(message, since_us=800_000)
    assert len(resumed) == (5 if message == "ChairStatus" else 50) - len(after)
    others = {r.name for r in daemon.rejected} - {message}
    assert others == set()


def test_dropout_silences_one_message_and_it_resumes_in_sequence() -> None:
    node = make_node(WhillParams())
    daemon = Daemon()
    simulate(node, daemon, 300_000)
    before = daemon.of("Joystick")[-1]
    node.tamper.set("Joystick", "dropout")
    simulate(node, daemon, 800_000)
    assert daemon.of("Joystick", since_us=300_000) == []
    assert len(daemon.of("WheelEncoders", since_us=300_000)) == 50
    assert node.stats.frames_dropped["Joystick"] == 50
    node.tamper.clear()
    simulate(node, daemon, 900_000)
    first = daemon.of("Joystick", since_us=800_000)[0]
    assert first.counter == (before.counter + 1) % 16 and first.lost == 0
    assert daemon.rejected == []


def test_a_tamper_can_be_limited_to_a_number_of_frames() -> None:
    node = make_node(WhillParams())
    daemon = Daemon()
    simulate(node, daemon, 100_000)
    node.tamper.set("WheelSpeeds", FrameFault.OUT_OF_RANGE, frames=3)
    simulate(node, daemon, 600_000)
    assert [r.reason for r in daemon.rejected] == [RejectReason.OUT_OF_RANGE] * 3
    assert node.tamper.active("WheelSpeeds") == frozenset()


def test_tamper_refuses_what_it_cannot_do() -> None:
    node = make_node()
    with pytest.raises(ValueError, match="not sent by the chair"):
        node.tamper.set("WheelCommand", FrameFault.BAD_CRC)
    with pytest.raises(ValueError, match="redundant"):
        node.tamper.set("WheelSpeeds", FrameFault.CHANNEL_MISMATCH)
    with pytest.raises(ValueError):
        node.tamper.set("Joystick", "no-such-fault")
    with pytest.raises(ValueError, match="positive"):
        node.tamper.set("Joystick", FrameFault.BAD_CRC, frames=0)
    assert not node.tamper.any_active()


def test_fault_values_name_the_receiver_reasons() -> None:
    for kind in FrameFault:
        if kind is not FrameFault.DROPOUT:
            assert kind.reject_reason is RejectReason(kind.value)


# ----------------------------------------------------------------------- reboot


def test_reboot_resets_counters_receiver_and_sets_safe_state() -> None:
    node, daemon, _ = armed()
    simulate(node, daemon, 505_000, steady(daemon, 5.0, 5.0))
    counters_before = {d.name: d.counter for d in daemon.decoded}
    assert any(c != 15 for c in counters_before.values())
    frame = daemon.command(5.0, 5.0, True)
    assert isinstance(node.on_frame(*frame, 506_000), Decoded)
    repeated = node.on_frame(*frame, 507_000)
    assert isinstance(repeated, Rejected) and repeated.reason is RejectReason.REPEATED_COUNTER
    node.reboot(508_000)
    assert isinstance(node.on_frame(*frame, 509_000), Decoded)  # the reference was forgotten
    n_raw = len(daemon.raw)
    simulate(node, daemon, 1_500_000)
    first: dict[str, int] = {}
    for _, arbitration_id, data in daemon.raw[n_raw:]:
        first.setdefault(CODEC.by_id[arbitration_id].name, data[6] & 0x0F)
    assert first == dict.fromkeys(SENT_MESSAGES, 0)
    status = daemon.of("ChairStatus", since_us=508_000)
    assert status and all(s.values["SafeState"] == 1 for s in status)
    assert all(s.values["ErrorCode"] == ErrorCode.NOT_ARMED_AFTER_BOOT for s in status)
    (event,) = node.events
    assert event.reason is ErrorCode.NOT_ARMED_AFTER_BOOT and event.entered_us == 508_000
    assert event.standstill_us is not None  # the rebooted controller brakes and holds


def test_reboot_with_a_boot_time_is_silent_both_ways() -> None:
    node, daemon, _ = armed()
    simulate(node, daemon, 305_000, steady(daemon, 1.0, 1.0))
    node.reboot(305_000, silence_us=300_000)
    assert node.on_frame(*daemon.command(0.0, 0.0, False), 400_000) is None
    simulate(node, daemon, 1_000_000)
    after = [t for t, _, _ in daemon.raw if t > 305_000]
    assert min(after) == 610_000  # the first grid point after the boot
    assert node.stats.frames_ignored == 1


# ---------------------------------------------------------------- values and ranges


def test_wheel_speed_readings_beyond_the_dbc_range_are_clamped() -> None:
    params = WhillParams(
        max_wheel_speed_radps=32.0, wheel_speed_noise_std_radps=1.0, max_wheel_accel_radps2=200.0
    )
    node, daemon, _ = armed(params)
    simulate(node, daemon, 1_500_000, steady(daemon, 32.767, 32.767))
    assert daemon.rejected == []
    values = [v for s in daemon.of("WheelSpeeds", since_us=1_000_000) for v in s.values.values()]
    assert max(values) == 32.767 and min(values) < 32.0  # 32 rad/s +- 1 rad/s of noise
    every = [v for s in daemon.of("WheelSpeeds") for v in s.values.values()]
    assert node.stats.values_clamped["WheelSpeeds"] == sum(1 for v in every if v == 32.767)


@settings(max_examples=150, deadline=None)
@given(
    forward=st.floats(allow_nan=True, allow_infinity=True, width=64),
    side=st.one_of(st.floats(-1.5, 1.5), st.just(math.nan)),
    buttons=st.integers(0, 255),
)
def test_joystick_frames_carry_the_clamped_quantised_stick(
    forward: float, side: float, buttons: int
) -> None:
    node = make_node(stick=Stick(JoystickSample(forward, side, buttons)))
    daemon = Daemon()
    daemon.hear(node.poll(0), 0)
    joy = daemon.of("Joystick")
    assert daemon.rejected == []
    if not (math.isfinite(forward) and math.isfinite(side)):
        assert joy == [] and node.stats.frames_unencodable["Joystick"] == 1
        return
    (frame,) = joy
    v = frame.values
    for name, raw in (("Forward", forward), ("Side", side)):
        clamped = min(1.0, max(-1.0, raw))
        assert abs(v[name] - clamped) <= 0.005 + 1e-12  # half a count
        assert v[name + "Inv"] == -v[name]
    assert v["Buttons"] == buttons & 0x03
