"""The tick's contract, one test per stage of its pipeline (``daemon.core.tick``).

A newcomer's map: ingest (start-up waits for every input), monitor (a stale input raises its
row's fault, an E2E burst is told from silence, a stalled wheel brakes), latch (a latching
fault stops the chair and needs a neutral stick to clear; a degrading one drives on and clears
by itself), command (buttons, reloads within n's declared range, NaN), status (10 Hz), and the
tables the monitors are declared in. Pure tick, simulated time, a chair that follows its command.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from dataclasses import dataclass

import pytest

from daemon.config.settings import load_config
from daemon.core.controller import ControllerParams
from daemon.core.faults import LATCHING, TABLE, Fault
from daemon.core.frames import BUTTON_ASSIST_TOGGLE, Decoded, Rejected, RejectReason
from daemon.core.monitors import FRESHNESS, MONITORS, Freshness, never_heard
from daemon.core.params import spec_of
from daemon.core.sections import Timing
from daemon.core.tick import (
    N_RANGE,
    Mode,
    Reload,
    Settings,
    TickInputs,
    TickOutput,
    initial_state,
    tick,
)
from daemon.core.units import wrap_angle_rad

TICK_US = 10_000
FRAME_LEAD_US = 5_000  # frames arrive between ticks, this long before the next one
ALL = frozenset({"Joystick", "WheelEncoders", "WheelSpeeds", "ImuGyro", "ImuAccel", "ChairStatus"})


def _settings() -> Settings:
    return load_config().tick_settings()


@dataclass
class Chair:
    """A chair whose wheels follow the last command at once, and its sensors."""

    settings: Settings
    now_us: int = 1_000_000
    left_rad: float = 0.0
    right_rad: float = 0.0
    left_radps: float = 0.0
    right_radps: float = 0.0
    stall_left: bool = False
    forward: float = 0.0
    side: float = 0.0
    gyro_follows_wheels: bool = False  # else the gyro reads no turn at all
    skid_radps: float = 0.0  # a turn the gyro sees and the wheels do not make
    buttons: int = 0
    battery: float = 80.0
    safe_state: bool = False
    frozen_accel: bool = False
    ticks: int = 0

    def __post_init__(self) -> None:
        self.state = initial_state(self.settings)

    def frames(self, present: frozenset[str]) -> list[Decoded | Rejected]:
        t, k = self.now_us - FRAME_LEAD_US, self.ticks
        noise = 0.001 * (k % 7)  # a real sensor never repeats all three axes
        a = 0.0 if self.frozen_accel else noise
        values: dict[str, dict[str, float]] = {
            "Joystick": {
                "Forward": self.forward,
                "Side": self.side,
                "Buttons": float(self.buttons),
            },
            "WheelEncoders": {  # wheel angles modulo 2 pi, as on the bus
                "LeftAngle": math.remainder(self.left_rad, math.tau),
                "RightAngle": math.remainder(self.right_rad, math.tau),
            },
            "WheelSpeeds": {"LeftSpeed": self.left_radps, "RightSpeed": self.right_radps},
            "ImuGyro": {"GyroX": noise, "GyroY": -noise, "GyroZ": self.gyro_z_radps()},
            "ImuAccel": {"AccelX": a, "AccelY": -a, "AccelZ": 9.81 - a},
            "ChairStatus": {
                "SafeState": 1.0 if self.safe_state else 0.0,
                "BatteryPercent": self.battery,
            },
        }
        return [Decoded(name, 0, t, values[name], k % 16) for name in sorted(present)]

    def gyro_z_radps(self) -> float:
        if not self.gyro_follows_wheels:
            return self.skid_radps
        v = self.settings.vehicle
        rim = self.right_radps * v.right_radius_m - self.left_radps * v.left_radius_m
        return rim / v.track_m + self.skid_radps

    def step(
        self,
        present: frozenset[str] = ALL,
        *,
        extra: tuple[Decoded | Rejected, ...] = (),
        reload: Reload | None = None,
        shutdown: bool = False,
    ) -> TickOutput:
        events = [*self.frames(present), *extra]
        out = tick(
            self.state, TickInputs(events=events, reload=reload, shutdown=shutdown), self.now_us
        )
        # The wheels follow the command sent (the stalled one stands still).
        self.left_radps = 0.0 if self.stall_left else out.left_radps
        self.right_radps = out.right_radps
        self.left_rad += self.left_radps * TICK_US / 1e6
        self.right_rad += self.right_radps * TICK_US / 1e6
        self.now_us += TICK_US
        self.ticks += 1
        return out

    def run(self, n: int, present: frozenset[str] = ALL) -> list[TickOutput]:
        return [self.step(present) for _ in range(n)]


def _armed() -> Chair:
    """A chair past start-up: every input in, stick neutral."""
    chair = Chair(_settings())
    chair.run(20)
    assert not chair.state.latched
    return chair


def _driving(forward: float = 0.5) -> Chair:
    chair = _armed()
    chair.forward = forward
    outs = chair.run(100)
    assert outs[-1].enable and outs[-1].left_radps > 0.5
    return chair


def _bits(out: TickOutput) -> frozenset[Fault]:
    return frozenset(f for f in Fault if out.fault_bits & f.mask)


# ----------------------------------------------------------------------------- 1. ingest


def test_start_up_waits_for_every_input_and_a_neutral_stick() -> None:
    chair = Chair(_settings())
    outs = chair.run(20, ALL - {"ChairStatus"})
    # The chair status never heard from: its stale bit names it, the latch holds as well.
    assert all(o.mode is Mode.FAULT and not o.enable for o in outs)
    assert all({Fault.STARTUP_NOT_NEUTRAL, Fault.CHAIR_STATUS_STALE} <= _bits(o) for o in outs)
    assert [o.raised for o in outs] == [(Fault.CHAIR_STATUS_STALE,)] + [()] * 19, "raised once"
    out = chair.step()
    assert {Fault.STARTUP_NOT_NEUTRAL, Fault.CHAIR_STATUS_STALE} <= set(out.cleared)
    assert out.mode is Mode.ASSIST  # n = 2 by default, assist on at start


@pytest.mark.parametrize("row", FRESHNESS, ids=lambda r: r.message)
def test_an_input_never_heard_from_is_stale_from_the_first_tick(row: Freshness) -> None:
    """One rule for every input: no frame since start-up is no fresh data, from the first
    tick on (latching or degrading as its fault is); its first frame ends it."""
    chair = Chair(_settings())
    assert {r.message for r in never_heard(chair.state)} == {r.message for r in FRESHNESS}
    silent = ALL - {row.message}
    outs = chair.run(30, silent)
    assert all(row.fault in _bits(o) for o in outs), "stale from the first tick"
    assert [f for o in outs for f in o.raised] == [row.fault], "raised once, nothing else"
    assert [r.message for r in never_heard(chair.state)] == [row.message]
    held = Fault.STARTUP_NOT_NEUTRAL in _bits(outs[-1])
    assert held is row.holds_startup, "only the stick, encoders and chair status hold start-up"
    later = chair.run(3)
    assert all(row.fault not in _bits(o) for o in later[1:]), "its first frames clear it"
    assert row.fault in {f for o in later for f in o.cleared}
    assert never_heard(chair.state) == ()
    assert not chair.state.latched, "start-up proceeds once it is in"


def test_an_encoder_frame_ends_the_silence_but_start_up_waits_for_a_measured_speed() -> None:
    """The encoders' first frame only references their angles: it ends "never heard" (no
    ENCODER_STALE), but the start-up latch holds until a second frame measures a speed."""
    chair = Chair(_settings())
    first = chair.step()
    assert Fault.ENCODER_STALE not in _bits(first)
    assert Fault.STARTUP_NOT_NEUTRAL in _bits(first)
    assert chair.state.estimator.encoders.measured_t_us is None
    # One encoder frame, then none: stale once its timeout has passed since that frame.
    timeout_ticks = round(chair.settings.timing.encoder_timeout_ms * 1e3 / TICK_US)
    outs = chair.run(timeout_ticks + 2, ALL - {"WheelEncoders"})
    assert Fault.ENCODER_STALE not in _bits(outs[timeout_ticks - 2])
    assert Fault.ENCODER_STALE in _bits(outs[-1])
    assert Fault.STARTUP_NOT_NEUTRAL in _bits(outs[-1])


def test_start_up_with_the_stick_deflected_holds_until_it_is_neutral() -> None:
    chair = Chair(_settings())
    chair.forward = 0.6
    outs = chair.run(50)
    assert all(not o.enable and o.left_radps == 0.0 for o in outs)
    chair.forward = 0.0
    assert Fault.STARTUP_NOT_NEUTRAL in chair.step().cleared


# ---------------------------------------------------------------------------- 3. monitor


@pytest.mark.parametrize("row", FRESHNESS, ids=lambda r: r.message)
def test_a_stale_input_raises_its_rows_fault_after_its_timeout(row: Freshness) -> None:
    chair = _driving()
    timeout_ticks = round(row.timeout_ms(chair.settings.timing) * 1e3 / TICK_US)
    silent = ALL - {row.message}
    before = chair.run(timeout_ticks - 1, silent)
    assert all(row.fault not in _bits(o) for o in before)
    after = chair.run(3, silent)
    assert row.fault in _bits(after[-1])
    assert row.fault in {f for o in after for f in o.raised}
    if row.fault in LATCHING:
        assert after[-1].stopping and after[-1].mode is Mode.STOPPING
    else:
        assert after[-1].enable and not after[-1].stopping


@pytest.mark.parametrize(
    ("message", "fault"), [("ImuAccel", Fault.ACCEL_STALE), ("ImuGyro", Fault.IMU_STALE)]
)
def test_an_imu_never_heard_from_degrades_and_does_not_hold_start_up(
    message: str, fault: Fault
) -> None:
    """The IMU's staleness only degrades: never heard from, it is stale from the first tick
    (else its judgement would be undone with no bit to say so), but start-up proceeds."""
    row = next(r for r in FRESHNESS if r.message == message)
    assert row.fault is fault and not row.holds_startup
    chair = Chair(_settings())
    outs = chair.run(20, ALL - {message})
    assert all(fault in _bits(o) for o in outs)
    assert Fault.STARTUP_NOT_NEUTRAL in {f for o in outs for f in o.cleared}
    assert not chair.state.latched and outs[-1].mode is Mode.ASSIST


def _bad(name: str, t_us: int, reason: RejectReason = RejectReason.BAD_CRC) -> Rejected:
    return Rejected(reason, 0, t_us, "", name)


def test_rejected_stick_frames_while_fresh_are_an_e2e_burst_not_silence() -> None:
    chair = _driving()
    silent = ALL - {"Joystick"}
    outs = [
        chair.step(silent, extra=(_bad("Joystick", chair.now_us - FRAME_LEAD_US),))
        for _ in range(15)
    ]
    assert Fault.JOYSTICK_E2E_BURST in _bits(outs[-1])
    assert Fault.JOYSTICK_STALE not in _bits(outs[-1])
    assert Fault.FRAMES_REJECTED in _bits(outs[-1])


def test_a_stick_silent_for_disagreeing_channels_is_the_mismatch_alone() -> None:
    chair = _driving()
    silent = ALL - {"Joystick"}
    mismatch = RejectReason.CHANNEL_MISMATCH
    outs = [
        chair.step(silent, extra=(_bad("Joystick", chair.now_us - FRAME_LEAD_US, mismatch),))
        for _ in range(15)
    ]
    bits = _bits(outs[-1])
    assert Fault.JOYSTICK_MISMATCH in bits
    assert not bits & {Fault.JOYSTICK_STALE, Fault.JOYSTICK_E2E_BURST}


def test_a_stalled_wheel_brakes_at_once() -> None:
    chair = _driving()
    chair.stall_left = True
    for _ in range(30):
        out = chair.step()
        if Fault.YAW_RATE_MISMATCH in out.raised:
            break
    else:
        pytest.fail("a stalled wheel raised no YAW_RATE_MISMATCH in 300 ms")
    assert TABLE[Fault.YAW_RATE_MISMATCH].stop.value == "brake"
    assert not out.enable and out.left_radps == 0.0 and out.right_radps == 0.0


def test_a_frozen_accelerometer_is_stuck_after_its_window() -> None:
    chair = _armed()
    chair.frozen_accel = True
    window = round(chair.settings.monitor.accel_stuck_ms * 1e3 / TICK_US)
    outs = chair.run(window + 3)
    assert all(Fault.ACCEL_STUCK not in _bits(o) for o in outs[: window - 1])
    assert Fault.ACCEL_STUCK in _bits(outs[-1]) and outs[-1].mode is Mode.ASSIST  # degrading
    chair.frozen_accel = False
    assert Fault.ACCEL_STUCK in chair.step().cleared


def test_nan_from_the_stick_latches_non_finite() -> None:
    chair = _driving()
    chair.forward = math.nan
    out = chair.step()
    assert Fault.NON_FINITE in out.raised
    assert out.stopping


# ------------------------------------------------------------------------------ 4. latch


def test_a_latching_fault_stops_and_clears_only_on_a_neutral_stick() -> None:
    chair = _driving()
    chair.safe_state = True
    out = chair.step()
    assert Fault.CHAIR_SAFE_STATE in out.raised and out.stopping
    chair.safe_state = False
    outs = chair.run(200)  # cause gone, stick still deflected: still latched, at rest
    assert all(Fault.CHAIR_SAFE_STATE in _bits(o) for o in outs)
    assert outs[-1].mode is Mode.FAULT and not outs[-1].enable
    chair.forward = 0.0
    assert Fault.CHAIR_SAFE_STATE in chair.step().cleared
    assert not chair.state.latched


def test_a_degrading_fault_drives_on_slower_and_clears_by_itself() -> None:
    chair, full = _driving(forward=1.0), _driving(forward=1.0)
    chair.battery = 10.0
    out = chair.step()
    assert Fault.LOW_BATTERY in out.raised
    outs = chair.run(300)
    assert all(o.enable for o in outs)
    s = chair.settings
    slow = s.profiles.levels[s.profiles.low_battery].speed_scale * s.limits.max_forward_mps
    assert outs[-1].command.v_mps <= slow + 1e-9
    assert full.run(301)[-1].command.v_mps > slow + 0.1  # the normal profile's is faster
    chair.battery = 80.0
    assert Fault.LOW_BATTERY in chair.step().cleared


# ---------------------------------------------------------------------------- 5. command


def test_the_assist_button_acts_on_its_rising_edge_only() -> None:
    chair = _armed()
    assert chair.step().mode is Mode.ASSIST
    chair.buttons = BUTTON_ASSIST_TOGGLE
    outs = chair.run(10)  # held: one toggle
    assert [o.mode for o in outs] == [Mode.USER_ONLY] * 10
    chair.buttons = 0
    chair.step()
    chair.buttons = BUTTON_ASSIST_TOGGLE
    assert chair.step().mode is Mode.ASSIST


def test_a_button_pressed_during_a_fault_does_not_act_when_it_clears() -> None:
    chair = _armed()
    chair.safe_state = True
    chair.step()
    chair.buttons = BUTTON_ASSIST_TOGGLE
    chair.run(5)
    chair.safe_state = False
    out = chair.step()
    assert not chair.state.latched and out.mode is Mode.ASSIST


def test_a_reload_sets_n_only_within_its_declared_range() -> None:
    declared = spec_of(next(f for f in dataclasses.fields(ControllerParams) if f.name == "n"))
    assert declared is not None and (declared.lo, declared.hi) == N_RANGE
    lo, hi = N_RANGE
    chair = _armed()
    assert chair.step(reload=Reload(n=hi)).n == hi
    for bad in (hi + 0.1, lo - 0.1, math.nan, math.inf):
        assert chair.step(reload=Reload(n=bad)).n == hi
    assert chair.step(reload=Reload(n=lo)).mode is Mode.USER_ONLY  # n = 1: the user alone


def test_a_shutdown_resets_the_heading_hold() -> None:
    chair = _driving()
    assert chair.state.drive.controller.psi_ref_rad is not None  # holding while driving
    chair.step(shutdown=True)
    assert chair.state.drive.controller.psi_ref_rad is None


def test_a_latched_fault_resets_the_heading_hold() -> None:
    chair = _driving()
    chair.safe_state = True
    chair.step()
    assert chair.state.drive.controller.psi_ref_rad is None
    chair.run(5)
    assert chair.state.drive.controller.psi_ref_rad is None


def test_a_shutdown_stops_the_chair_and_says_when_it_is_done() -> None:
    chair = _driving()
    outs = [chair.step(shutdown=True) for _ in range(300)]
    assert all(o.stopping for o in outs)
    assert outs[-1].shutdown_done and not outs[-1].enable
    assert not outs[0].shutdown_done


# ----------------------------------------------------------------------------- 7. status


def test_status_is_due_at_status_hz() -> None:
    chair = _armed()
    outs = chair.run(100)
    due = [i for i, o in enumerate(outs) if o.status_due]
    per_tick = round(chair.settings.timing.tick_hz / chair.settings.timing.status_hz)
    assert len(due) == 10
    assert all(b - a == per_tick for a, b in itertools.pairwise(due))


def test_the_same_inputs_give_the_same_outputs() -> None:
    a, b = _driving(), _driving()
    assert a.run(50) == b.run(50)


# ------------------------------------------------------------------------------ the tables


def test_every_fault_but_non_finite_is_raised_by_exactly_one_monitor() -> None:
    raised = [f for row in MONITORS for f in row.raises]
    assert len(raised) == len(set(raised))
    assert set(raised) == set(Fault) - {Fault.NON_FINITE}


def test_every_freshness_row_names_a_timing_parameter_and_its_faults() -> None:
    timing = {f.name for f in dataclasses.fields(Timing)}
    for row in FRESHNESS:
        assert row.timeout in timing and row.timeout.endswith("_timeout_ms")
        assert row.message in TABLE[row.fault].meaning or row.fault is Fault.IMU_STALE
        if row.masked_by is not None:
            assert row.masked_by not in (row.fault, row.burst)


def test_a_stick_first_heard_deflected_shows_the_start_up_hold_not_a_silence() -> None:
    """The chair switched on after the daemon, its stick already deflected: once every input
    is heard, the never-heard silences clear (start-up still holds the chair until the stick is
    neutral), so the chair shows WAITING_NEUTRAL with STARTUP_NOT_NEUTRAL alone, not a stale
    stick; nothing moves until the stick is seen neutral."""
    chair = Chair(_settings())
    before = chair.run(10, frozenset())
    assert {Fault.JOYSTICK_STALE, Fault.ENCODER_STALE, Fault.CHAIR_STATUS_STALE} <= _bits(
        before[-1]
    )
    chair.forward = 0.7
    heard = chair.run(30)
    assert _bits(heard[-1]) == {Fault.STARTUP_NOT_NEUTRAL}
    assert heard[-1].mode is Mode.WAITING_NEUTRAL
    assert not any(o.enable for o in before + heard), "held throughout"
    assert {Fault.JOYSTICK_STALE, Fault.CHAIR_STATUS_STALE} <= {f for o in heard for f in o.cleared}
    chair.forward = 0.0
    released = chair.run(3)
    assert Fault.STARTUP_NOT_NEUTRAL in {f for o in released for f in o.cleared}
    assert released[-1].mode is Mode.ASSIST


def test_a_silence_after_start_up_still_waits_for_the_neutral_stick() -> None:
    """Outside start-up a stick that went silent and came back deflected stays latched: only
    the start-up hold releases a silence without the neutral stick."""
    chair = Chair(_settings())
    assert chair.run(5)[-1].mode is Mode.ASSIST
    timeout_ticks = round(chair.settings.timing.joystick_timeout_ms * 1e3 / TICK_US)
    chair.run(timeout_ticks + 3, ALL - {"Joystick"})
    chair.forward = 0.7
    back = chair.run(20)
    assert Fault.JOYSTICK_STALE in _bits(back[-1]) and back[-1].mode is not Mode.ASSIST


# ------------------------------------------------------------------ 5. command: heading hold


def test_heading_hold_measures_the_gyro_and_turns_back() -> None:
    """A turn the wheels do not make (a skid, a cross-slope's veer) is in the heading hold
    measures, and the command turns against it; the fused heading's pull toward odometry
    does not take it out."""
    chair = _driving()
    chair.gyro_follows_wheels = True
    chair.run(20)
    before = chair.state.drive.hold_heading_rad
    chair.skid_radps = 0.2
    outs = chair.run(100)
    turned = wrap_angle_rad(chair.state.drive.hold_heading_rad - before)
    assert 0.05 < turned < 0.2  # the skid's turn, less what the command took back
    assert outs[-1].command.omega_radps < -0.05  # turning back to the right
    ref = chair.state.drive.controller.psi_ref_rad
    assert ref is not None and abs(wrap_angle_rad(ref - before)) < 1e-6  # stick straight


def test_without_a_trusted_gyro_the_yaw_rate_is_the_users() -> None:
    chair = _driving()
    no_imu = ALL - {"ImuGyro", "ImuAccel"}
    chair.side = 0.2
    outs = chair.run(150, no_imu)
    assert Fault.IMU_STALE in _bits(outs[-1])
    user_omega = -0.2 * chair.settings.controller_config.omega_max_radps
    # The controller's target (before the gate, which may scale it) has the user's yaw rate.
    assert chair.state.drive.controller.last_valid.omega_radps == pytest.approx(user_omega)
    assert chair.state.drive.controller.psi_ref_rad is None


def test_a_yaw_clip_bounds_the_heading_reference() -> None:
    """Full forward, a firm right turn: the lateral bound clips the yaw rate; the reference
    advances by no more than the gated yaw rate (anti-windup), so it stays with the chair."""
    chair = _driving(forward=1.0)
    chair.gyro_follows_wheels = True
    chair.side = 0.6
    for _ in range(300):
        allowed = abs(chair.state.drive.gate.command.omega_radps)
        limited = chair.state.drive.yaw_limited
        ref0 = chair.state.drive.controller.psi_ref_rad
        chair.step()
        ref1 = chair.state.drive.controller.psi_ref_rad
        if limited and ref0 is not None and ref1 is not None:
            assert abs(wrap_angle_rad(ref1 - ref0)) <= allowed * TICK_US / 1e6 + 1e-12
    assert chair.state.drive.yaw_limited
    ref = chair.state.drive.controller.psi_ref_rad
    assert ref is not None
    err = wrap_angle_rad(ref - chair.state.drive.hold_heading_rad)
    assert abs(err) <= chair.settings.controller_config.hold_max_error_rad + 1e-12
    # Nothing wound up: with the stick straight again the chair turns on by no more than the
    # error it was held at (it settles on the reference, not on the stick's unclipped turn)
    # and then holds its heading.
    chair.side = 0.0
    start = chair.state.drive.hold_heading_rad
    chair.run(300)
    turned = wrap_angle_rad(chair.state.drive.hold_heading_rad - start)
    assert abs(turned) <= abs(err) + 0.02, (turned, err)
    assert abs(chair.state.drive.gate.command.omega_radps) < 0.02
