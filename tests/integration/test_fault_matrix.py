"""The fault-injection matrix: every fault of ``wheelassist sim --fault``, mid-drive.

Each case drives the default route (the Viviani figure-eight) on simulated time and injects
one fault at ``INJECT_S`` (the chair then runs at about 1.1 m/s; one case, a common-mode stall,
at ``STRAIGHT_S``, on the route's straight). What each case must show is
written down here, per fault, before any run: the fault bits that must appear on
``AssistStatus`` (rows of ``daemon.core.faults.TABLE``), the bits that may appear as a consequence,
whether the chair must come to rest (latching) or drive on (degrading), a bound on the
detection time computed from the configuration's timeouts, and the recovery: latching faults
clear only after the cause is gone and with the stick seen neutral (the simulated driver lets
go when the chair stops answering), degrading ones clear by themselves within ``clear_s`` of
the cause's end. Every stop is checked against its deadline (controller-notes.md choice 5),
every command against the envelope (``safety.violations``, through the tick's monitor).

The drives run two at a time in a process pool; the module fixture runs them all once and
writes ``docs/fault-matrix.md`` from the results (one row per case, verdict included, so a
failing case is in the table too). ``docs/faults.md`` is generated from the fault table here
as well (``python tests/integration/test_fault_matrix.py`` rewrites both from a fresh run).
"""

from __future__ import annotations

import math
import sys
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

from daemon.config.settings import Config, load_config
from daemon.core.faults import TABLE, UNMAPPED_INJECTIONS, Fault, Kind
from daemon.core.frames import Decoded
from daemon.core.safety import brake_deadline_s
from daemon.core.tick import TILT_FILTER_TAU_S, Mode
from daemon.tools.sim.faultinject import CATALOGUE, INPUT_MESSAGES, hooks_from_specs, parse_spec
from daemon.tools.sim.routes import RouteFollower, viviani_route
from daemon.tools.sim.simulation import Simulation, route_simulation
from drivers.can.receiver import Receiver
from drivers.whill_sim.model import WhillParams
from drivers.whill_sim.stick import JoystickSample, PoseLike

REPO = Path(__file__).resolve().parents[2]
MATRIX_MD = REPO / "docs" / "fault-matrix.md"
FAULTS_MD = REPO / "docs" / "faults.md"
SAFETY_MD = REPO / "docs" / "safety.md"

INJECT_S = 10.0
# The default route runs straight (|omega| < 0.03 rad/s) from about 20.5 s to 25 s: a fault that
# slows both wheels alike shows there as a common-mode mismatch alone, with no yaw of its own.
STRAIGHT_S = 22.0
# A bus that comes back is judged at more than one point of the drive: a TILT raised 0.6 s
# after the bus returned at 3, 5, 12 and 20 s (and after a 3 s bus-off at 5 s), never at 10 s,
# the only time the matrix tried.
BUS_LOSS_AT = ("bus-off@3", "bus-off@5", "bus-off@12", "bus-off@20", "bus-off@5:3",
               "interface-down@5")  # fmt: skip
TICK_S = 0.01
FRAME_S = 0.01  # the chair's 10 ms frame burst (Joystick, encoders, speeds, IMU)
STATUS_S = 0.1  # ChairStatus period
E2E_KINDS = ("bad-crc", "repeated-counter", "wrong-sequence", "wrong-dlc", "out-of-range")
DRIVING = (Mode.ASSIST, Mode.USER_ONLY)
NEUTRAL_STOP = "stick-neutral-or-shutdown"
RESPONDER_STOP = "RESPONDER_TIMEOUT"


@dataclass(frozen=True, slots=True)
class Case:
    """One row of the matrix and what it must show."""

    name: str
    """The ``--fault`` spec, or the name of a case built here (start-deflected, tick-fuzz)."""
    required: tuple[str, ...]
    """Fault codes that must all be detected after the injection."""
    stops: bool
    """The chair must come to rest (a latching fault) instead of driving on (degrading)."""
    detect_s: float
    """Bound on the first required code's detection, after the injection."""
    why: str
    allowed: tuple[str, ...] = ()
    """Further codes that may appear, as a consequence of the same cause."""
    primary: str | None = None
    """The table row whose ``injected_by`` must name this case (None: see ``why``)."""
    clear_s: float = 1.5
    """Degrading codes clear by themselves within this of the cause's end."""
    finishes: bool = True
    responder: bool = False
    """The motor controller's own brake stops the chair (checked against its deadline)."""
    max_wrong_sequence: int | None = None
    """At most this many frames rejected, all wrong-sequence (re-synchronised counters: per
    message the jump and the new reference, which is rejected until the next step confirms it)."""
    judged_at_rest: bool = True
    """The cause can be seen with the chair at rest (False: a latch may clear before the cause
    ended, and the next try to drive judges it again)."""
    min_detections: int = 1
    """The first required code is raised at least this many times."""
    code_bounds: tuple[tuple[str, float], ...] = ()
    """Own detection bounds of further required codes (``detect_s`` bounds the first)."""
    after_end: tuple[str, ...] | None = None
    """The only codes that may be raised once the cause has ended (None: not checked)."""


def _tilt_detect_s(tilt_deg: float, threshold_deg: float) -> float:
    """Time for the tick's first-order accelerometer filter (tau = TILT_FILTER_TAU_S) to carry
    a step from upright to ``tilt_deg`` past ``threshold_deg``, by bisection on the exact
    continuous response of the filtered gravity vector; +0.5 s for the chair's own
    accelerations (up to 1 m/s^2 lateral), which the accelerometer also sees: the tick removes
    its estimate of them, and this keeps room for what the estimate misses."""

    def seen_deg(t_s: float) -> float:
        k = 1.0 - math.exp(-t_s / TILT_FILTER_TAU_S)
        th = math.radians(tilt_deg)
        return math.degrees(math.atan2(math.sin(th) * k, 1.0 - (1.0 - math.cos(th)) * k))

    lo, hi = 0.0, 10.0 * TILT_FILTER_TAU_S
    for _ in range(60):
        mid = (lo + hi) / 2.0
        lo, hi = (mid, hi) if seen_deg(mid) <= threshold_deg else (lo, mid)
    return hi + 0.5


def build_cases(cfg: Config) -> list[Case]:
    tm, mon = cfg.timing, cfg.monitor
    # Detection of a staleness: the last frame came up to one frame period before the fault,
    # the timeout runs from it, and the tick that sees it comes up to one tick later.
    joy = tm.joystick_timeout_ms / 1e3 + FRAME_S + 2 * TICK_S
    enc = tm.encoder_timeout_ms / 1e3 + FRAME_S + 2 * TICK_S
    imu = tm.imu_timeout_ms / 1e3 + FRAME_S + 2 * TICK_S
    chair = tm.chair_status_timeout_ms / 1e3 + STATUS_S + 2 * TICK_S
    next_frame = FRAME_S + 2 * TICK_S  # a fault carried by the next frame
    next_status = STATUS_S + 2 * TICK_S
    # The chair's own brake: 100 ms of command silence, then its next ChairStatus.
    responder = WhillParams().command_timeout_s + STATUS_S + 2 * TICK_S
    # A stalled wheel brakes at the simulated chair's brake rate while the other turns on: yaw
    # accelerates at brake_decel / track (3 rad/s^2) and must pass monitor.yaw_mismatch_radps,
    # then stay beyond it for monitor.yaw_mismatch_ms, seen with the next frame.
    stall_yaw_radps2 = WhillParams().brake_decel_mps2 / cfg.vehicle.track_m
    yaw = mon.yaw_mismatch_radps / stall_yaw_radps2 + mon.yaw_mismatch_ms / 1e3 + next_frame
    motor = mon.motor_mismatch_ms / 1e3 + 3 * cfg.vehicle.motor_time_constant_s + next_frame
    # A counter jump (reboot, bus-off) costs two rejections per message: the wrong sequence and
    # the new reference, rejected until timing.counter_sync_steps (default 1) steps confirm it.
    resync = (1 + tm.counter_sync_steps) * len(INPUT_MESSAGES)
    cases = [
        Case("joystick-dropout@10", ("JOYSTICK_STALE",), True, joy,
             "no Joystick frame: latching stop, clears on neutral", primary="JOYSTICK_STALE"),
        Case("encoder-dropout@10", ("ENCODER_STALE",), True, enc,
             "no WheelEncoders frame: latching stop", primary="ENCODER_STALE"),
        Case("imu-dropout@10", ("IMU_STALE", "ACCEL_STALE"), False, imu,
             "no IMU frame: odometry-only heading, tilt unjudged so reduced speed, drives on",
             primary="IMU_STALE"),
        Case("accel-dropout@10", ("ACCEL_STALE",), False, imu,
             "no ImuAccel frame: tilt unjudged, speed scaled by tilt_reduce_scale, drives on",
             primary="ACCEL_STALE"),
        Case("chair-status-dropout@10", ("CHAIR_STATUS_STALE",), True, chair,
             "no ChairStatus: latching stop", primary="CHAIR_STATUS_STALE"),
        Case("joystick-channel-mismatch@10", ("JOYSTICK_MISMATCH",), True, next_frame,
             "ForwardInv != -Forward: latching stop; the rejected frames count too",
             allowed=("FRAMES_REJECTED",), primary="JOYSTICK_MISMATCH"),
        Case("motor-mismatch@10", ("YAW_RATE_MISMATCH",), True, yaw,
             "left wheel stalled 3 s: the chair pivots, the yaw-rate check brakes it at once "
             "(Enable=0) after yaw_mismatch_ms; a wheel cannot be judged at rest, so the latch "
             "clears at standstill on neutral and a retry judges it again",
             primary="YAW_RATE_MISMATCH", judged_at_rest=False),
        Case("motor-mismatch@10:10", ("YAW_RATE_MISMATCH",), True, yaw,
             "left wheel stalled 10 s: every retry while stalled is braked again, each stop "
             "within the brake's deadline", primary="YAW_RATE_MISMATCH", judged_at_rest=False,
             min_detections=2),
        Case(f"motor-mismatch-both@{STRAIGHT_S:g}", ("MOTOR_MISMATCH",), True, motor,
             "both wheels stalled 3 s on the straight: no yaw of its own, a common-mode "
             "mismatch, controlled stop after motor_mismatch_ms; a retry on a curve may show "
             "as a yaw-rate mismatch first (the chair does not turn as commanded)",
             allowed=("YAW_RATE_MISMATCH",), primary="MOTOR_MISMATCH", judged_at_rest=False),
        Case("low-battery@10", ("LOW_BATTERY",), False, next_status,
             "battery 10 %: slow profile forced, drives on", primary="LOW_BATTERY"),
        Case("tilt@10", ("TILT",), False, _tilt_detect_s(10.0, mon.tilt_reduce_deg),
             "10 deg: speed scaled by tilt_reduce_scale, drives on", primary="TILT"),
        Case("tilt-severe@10", ("TILT_SEVERE",), True, _tilt_detect_s(20.0, mon.tilt_stop_deg),
             "20 deg: latching stop (TILT passes on the way up and down)",
             allowed=("TILT",), primary="TILT_SEVERE"),
        Case("imu-stuck@10", ("IMU_STUCK", "ACCEL_STUCK"), False,
             min(mon.imu_stuck_ms, mon.accel_stuck_ms) / 1e3 + next_frame,
             "IMU repeats one reading, gyro and accelerometer: odometry-only heading, and tilt "
             "unjudged so reduced speed (the accelerometer is found first: accel_stuck_ms)",
             primary="IMU_STUCK",
             code_bounds=(("IMU_STUCK", mon.imu_stuck_ms / 1e3 + next_frame),
                          ("ACCEL_STUCK", mon.accel_stuck_ms / 1e3 + next_frame))),
        Case("accel-stuck@10", ("ACCEL_STUCK",), False, mon.accel_stuck_ms / 1e3 + next_frame,
             "ImuAccel frames keep coming with one frozen reading, the gyro reads on: tilt "
             "unjudged, speed scaled by tilt_reduce_scale, drives on", primary="ACCEL_STUCK"),
        Case("imu-saturated@10", ("IMU_SATURATED", "ACCEL_IMPLAUSIBLE"), False, next_frame,
             "every IMU axis at full scale: the gyro is distrusted (odometry-only heading), and "
             "the accelerometer, which read as a 55 deg tilt (|a| = 55 m/s^2: no gravity), is "
             "ACCEL_IMPLAUSIBLE from its first clipped frame: tilt unjudged, speed scaled by "
             "tilt_reduce_scale, drives on; no TILT, no TILT_SEVERE",
             allowed=("IMU_DISAGREE",), primary="IMU_SATURATED",
             code_bounds=(("ACCEL_IMPLAUSIBLE", next_frame),)),
        Case("encoder-jump@10", ("ENCODER_IMPLAUSIBLE",), True, next_frame,
             "left angle leaps 1.5 rad: latching stop", primary="ENCODER_IMPLAUSIBLE"),
        Case("gyro-bias-step@10", ("IMU_DISAGREE",), False,
             mon.imu_disagree_ms / 1e3 + 0.1 + next_frame,
             "gyro bias +0.5 rad/s: disagrees with odometry, odometry-only heading",
             primary="IMU_DISAGREE"),
        Case("bad-command-frames@10", ("CHAIR_SAFE_STATE",), True, responder,
             "WheelCommand CRCs broken on the wire: the chair brakes on its own timeout and "
             "reports SafeState", primary="CHAIR_SAFE_STATE", responder=True),
        Case("garbage-flood@10", ("FRAMES_REJECTED",), False, 0.5,
             "4000 random frames/s: foreign IDs ignored, damaged frames of ours counted, "
             "drives on", primary="FRAMES_REJECTED", clear_s=1.5),
        _bus_loss_case("bus-off@10", resync),
        _bus_loss_case("interface-down@10", resync),
        *(_bus_loss_case(name, resync) for name in BUS_LOSS_AT),
        Case("daemon-stall@10", ("CHAIR_SAFE_STATE",), True, 2.0 + next_status,
             "daemon loop blocked 2 s: the chair brakes on its own command timeout; the "
             "daemon, back, sees SafeState and re-arms through neutral",
             primary="CHAIR_SAFE_STATE", responder=True),
        Case("daemon-kill@10", (), True, 0.0,
             "daemon gone, no cleanup: the chair brakes on its own command timeout and holds; "
             "no daemon is left to set a bit (no table row: the responder is the mechanism)",
             finishes=False, responder=True),
        Case("responder-restart@10", ("CHAIR_SAFE_STATE", "JOYSTICK_STALE", "ENCODER_STALE"),
             True, joy,
             "motor controller reboots, 0.5 s silent: inputs go stale, it comes back in "
             "SafeState; counters re-synchronise within two frames of each message; the "
             "daemon resumes only through neutral",
             allowed=("IMU_STALE", "ACCEL_STALE", "CHAIR_STATUS_STALE", "FRAMES_REJECTED"),
             primary="CHAIR_SAFE_STATE", responder=True, max_wrong_sequence=resync),
        Case("responder-restart@10:2", ("JOYSTICK_STALE", "ENCODER_STALE", "CHAIR_STATUS_STALE"),
             True, joy,
             "a 2 s reboot: as above; the daemon has re-armed it with Enable=0 before its "
             "first ChairStatus, so SafeState may not be seen",
             allowed=("IMU_STALE", "ACCEL_STALE", "FRAMES_REJECTED", "CHAIR_SAFE_STATE"),
             responder=True, max_wrong_sequence=resync),
        Case("start-deflected", (), True, 0.0,
             "stick held forward from power-up for 3 s: STARTUP_NOT_NEUTRAL (latched from "
             "power-up) holds the chair until the stick was seen neutral",
             primary="STARTUP_NOT_NEUTRAL"),
        Case("tick-fuzz", ("NON_FINITE",), True, next_frame,
             "a NaN stick value slipped past the decoder (a decoder defect): controlled stop "
             "from the last valid command", primary="NON_FINITE"),
    ]  # fmt: skip
    for kind in E2E_KINDS:
        for message in INPUT_MESSAGES:
            cases.append(_e2e_case(kind, message, joy, enc, imu, chair, next_frame))
    return cases


# A bus coming back re-synchronises every counter (wrong-sequence rejections) and may find the
# chair still in the SafeState its own command timeout put it in; it raises nothing else.
BUS_RETURN_CODES = ("FRAMES_REJECTED", "CHAIR_SAFE_STATE")
STALE_ALL = ("JOYSTICK_STALE", "ENCODER_STALE", "IMU_STALE", "ACCEL_STALE", "CHAIR_STATUS_STALE")


def _bus_loss_case(name: str, resync: int) -> Case:
    why = (
        "nothing crosses the daemon's port: latching stop; the chair also brakes on its own "
        "command timeout; once the bus is back, nothing but the counters' re-synchronisation"
    )
    if not name.startswith("bus-off@10"):
        why = "as bus-off@10" if name.startswith("bus-off") else "as bus-off"
    return Case(name, ("BUS_LOSS",), True, 2 * TICK_S, why,
                allowed=(*STALE_ALL, *BUS_RETURN_CODES), primary="BUS_LOSS", responder=True,
                max_wrong_sequence=resync, after_end=BUS_RETURN_CODES)  # fmt: skip


def _e2e_case(
    kind: str, message: str, joy: float, enc: float, imu: float, chair: float, first: float
) -> Case:
    name = f"{kind}/{message}@10"
    # wrong-sequence included: the frame after a wrong sequence is the new reference but is
    # rejected too (drivers/can/e2e.py's sync counter), so a counter that keeps jumping gets no
    # frame through and the input goes stale like under the other kinds.
    if message == "Joystick":
        return Case(name, ("JOYSTICK_E2E_BURST", "FRAMES_REJECTED"), True, first,
                    "every frame rejected past the timeout: E2E burst, latching stop",
                    primary="JOYSTICK_E2E_BURST")  # fmt: skip
    if message == "WheelEncoders":
        return Case(name, ("ENCODER_E2E_BURST", "FRAMES_REJECTED"), True, first,
                    "every frame rejected past the timeout: E2E burst, latching stop",
                    primary="ENCODER_E2E_BURST")  # fmt: skip
    if message == "ChairStatus":
        return Case(name, ("FRAMES_REJECTED", "CHAIR_STATUS_STALE"), True, first,
                    "ChairStatus rejected past its timeout: stale, latching stop",
                    primary="FRAMES_REJECTED")  # fmt: skip
    if message == "ImuGyro":
        return Case(name, ("FRAMES_REJECTED", "IMU_STALE"), False, first,
                    "gyro rejected: stale gyro, odometry-only heading, drives on",
                    primary="FRAMES_REJECTED")  # fmt: skip
    if message == "ImuAccel":
        return Case(name, ("FRAMES_REJECTED", "ACCEL_STALE"), False, first,
                    "accelerometer rejected: tilt unjudged, speed scaled by tilt_reduce_scale, "
                    "drives on", primary="FRAMES_REJECTED")  # fmt: skip
    why = "rejected: drives on; the motor and yaw-rate checks use the encoders' wheel speeds"
    return Case(name, ("FRAMES_REJECTED",), False, first, why, primary="FRAMES_REJECTED")


# ------------------------------------------------------------------------------- running


class _StickHeldAtStart:
    """A driver who holds the stick forward from power-up, then follows the route."""

    def __init__(self, follower: RouteFollower, until_us: int) -> None:
        self.follower = follower
        self.until_us = until_us

    def sample(self, t_us: int, truth: PoseLike) -> JoystickSample:
        if t_us < self.until_us:
            return JoystickSample(0.8, 0.0, 0)
        return self.follower.sample(t_us, truth)

    @property
    def finished(self) -> bool:
        return self.follower.finished


class _NanOnce:
    """The daemon's receiver with a defect: one Joystick frame's Forward decoded as NaN."""

    def __init__(self, inner: Receiver, at_us: int) -> None:
        self.inner = inner
        self.at_us = at_us
        self.done = False

    @property
    def stats(self) -> Any:
        return self.inner.stats

    @property
    def accepted_ids(self) -> frozenset[int]:
        return self.inner.accepted_ids

    def reset(self, name: str | None = None) -> None:
        self.inner.reset(name)

    def receive(self, arbitration_id: int, data: bytes, t_us: int, **flags: bool) -> Any:
        verdict = self.inner.receive(arbitration_id, data, t_us, **flags)
        due = not self.done and t_us >= self.at_us
        if due and isinstance(verdict, Decoded) and verdict.name == "Joystick":
            self.done = True
            return verdict._replace(values={**verdict.values, "Forward": math.nan})
        return verdict


@dataclass
class Outcome:
    summary: dict[str, Any]
    rows: list[tuple[float, float, float, int]] = field(default_factory=list)
    """(t_s, true speed m/s, the daemon's stick magnitude, mode) after every tick."""
    t_inject_s: float = INJECT_S
    t_cause_end_s: float = INJECT_S
    brake_deadline_ms: float = math.inf
    speed_at_inject_mps: float = 0.0
    ticks_after_kill: int = 0
    error: str | None = None


def run_case(name: str) -> Outcome:
    cfg = load_config()
    t_inject_us = round(INJECT_S * 1e6)
    if name == "start-deflected":
        follower = RouteFollower(viviani_route())
        sim = Simulation(cfg, _StickHeldAtStart(follower, 3_000_000), keep_trace=True)
        sim.result.faults_injected = [{"name": name, "t_s": 0.0}]
        t_inject_s, t_end_s = 0.0, 3.0
    elif name == "tick-fuzz":
        sim = route_simulation(cfg, keep_trace=True)
        sim.core.receiver = _NanOnce(sim.core.receiver, t_inject_us)  # type: ignore[assignment]
        sim.result.faults_injected = [{"name": name, "t_s": INJECT_S}]
        t_inject_s = t_end_s = INJECT_S
    else:
        # The fault's start hook lists it under faults_injected when it fires.
        hooks, sim_specs = hooks_from_specs([name])
        sim = route_simulation(cfg, hooks=hooks, keep_trace=True, duration_s=120.0)
        sim.result.faults_scheduled = sim_specs
        spec = parse_spec(name)
        t_inject_s = spec.t_s
        t_end_s = spec.t_s + (spec.duration_s or 0.0)
    error = None
    try:
        result = sim.run()
    except Exception as exc:  # reported as a crash, like `wheelassist sim`
        result = sim.result
        result.crashed = True
        error = repr(exc)
    rows = [(r[0], r[4], math.hypot(r[6], r[7]), int(r[8])) for r in result.trace]
    before = [r for r in rows if r[0] <= t_inject_s]
    v0 = before[-1][1] if before else 0.0
    p = sim.model.params
    return Outcome(
        summary=result.summary(),
        rows=rows,
        t_inject_s=t_inject_s,
        t_cause_end_s=t_end_s,
        brake_deadline_ms=1e3 * brake_deadline_s(v0, p.brake_decel_mps2, p.motor_tau_s),
        speed_at_inject_mps=v0,
        ticks_after_kill=max(0, result.commands_sent - round(t_inject_s / TICK_S) - 1),
        error=error,
    )


# ------------------------------------------------------------------------------- judging


@dataclass
class Verdict:
    case: Case
    outcome: Outcome
    problems: list[str]
    detected: dict[str, float]  # code -> first detection after the injection (s after it)
    stop: dict[str, Any] | None  # the stop the case caused
    recovered_s: float | None  # when the last fault of the case cleared (absolute)

    @property
    def ok(self) -> bool:
        return not self.problems


def _row_at(rows: list[tuple[float, float, float, int]], t_s: float) -> tuple[float, ...] | None:
    for r in rows:
        if abs(r[0] - t_s) < 0.0006:
            return r
    return None


def raised_after_end(case: Case, out: Outcome) -> list[dict[str, Any]]:
    """Faults raised once the cause had ended that ``case.after_end`` does not allow."""
    if case.after_end is None:
        return []
    return [
        f
        for f in out.summary["faults_detected"]
        if f["t_s"] >= out.t_cause_end_s and f["code"] not in case.after_end
    ]


def judge(case: Case, out: Outcome, deadband: float) -> Verdict:
    s = out.summary
    problems: list[str] = []
    t0, t_end = out.t_inject_s, out.t_cause_end_s
    if out.error is not None or s["crashed"]:
        problems.append(f"crashed: {out.error}")
    if s["limit_violations"]:
        problems.append(f"{s['limit_violations']} commands outside the envelope")
    if s["stops_late"]:
        problems.append(f"{s['stops_late']} stops late: {s['stops']}")
    early = [f for f in s["faults_detected"] if f["t_s"] < t0]
    if early:
        problems.append(f"faults before the injection: {early}")
    after = [f for f in s["faults_detected"] if f["t_s"] >= t0]
    detected: dict[str, float] = {}
    for f in after:
        detected.setdefault(f["code"], round(f["t_s"] - t0, 3))
    required = set(case.required)
    if case.name == "start-deflected":
        required = set()
    missing = required - set(detected)
    if missing:
        problems.append(f"not detected: {sorted(missing)}")
    unexpected = set(detected) - required - set(case.allowed)
    if unexpected:
        problems.append(f"unexpected fault bits: {sorted(unexpected)}")
    late_raised = raised_after_end(case, out)
    if late_raised:
        problems.append(f"raised after the cause ended: {late_raised}")
    if case.required:
        times = sum(1 for f in after if f["code"] == case.required[0])
        if times < case.min_detections:
            problems.append(f"{case.required[0]} raised {times} times, {case.min_detections}+")
    firsts = [detected[c] for c in case.required if c in detected]
    if firsts and min(firsts) > case.detect_s + 1e-9:
        problems.append(f"detected after {min(firsts):.3f} s, bound {case.detect_s:.3f} s")
    for code, bound_s in case.code_bounds:
        if code in detected and detected[code] > bound_s + 1e-9:
            problems.append(f"{code} detected after {detected[code]:.3f} s, bound {bound_s:.3f} s")

    fault_stops = [st for st in s["stops"] if st["t_s"] >= t0 - 0.2 and st["cause"] != NEUTRAL_STOP]
    neutral_stops = [st for st in s["stops"] if st["cause"] == NEUTRAL_STOP]
    stop = fault_stops[0] if fault_stops else None
    rows = out.rows
    if case.stops and case.name != "start-deflected":
        if stop is None:
            problems.append("the chair was not stopped")
        elif stop["latency_ms"] is None or stop["latency_ms"] > stop["deadline_ms"]:
            problems.append(f"stop missed its deadline: {stop}")
        if case.responder:
            standstill = [r[0] for r in rows if r[0] > t0 and abs(r[1]) < 0.01]
            brake_s = (standstill[0] - t0) * 1e3 if standstill else math.inf
            if brake_s > out.brake_deadline_ms:
                problems.append(
                    f"chair at rest {brake_s:.0f} ms after the fault, its own brake's "
                    f"deadline {out.brake_deadline_ms:.0f} ms"
                )
    elif not case.stops:
        if fault_stops:
            problems.append(f"a degrading fault stopped the chair: {fault_stops}")
        if len(neutral_stops) > 1 or (neutral_stops and neutral_stops[0]["t_s"] < t_end + 5):
            problems.append(f"the chair stopped on the way: {neutral_stops}")
        window = [r for r in rows if t0 <= r[0] <= t_end + case.clear_s]
        not_driving = [r for r in window if Mode(r[3]) not in DRIVING]
        if not_driving:
            problems.append(f"left the driving modes {not_driving[0]}")
    if case.stops and out.speed_at_inject_mps < 0.3 and case.name != "start-deflected":
        problems.append(f"not mid-drive: {out.speed_at_inject_mps:.2f} m/s at the injection")

    # Recovery.
    cleared = [(f["code"], f["t_s"]) for f in s["faults_cleared"] if f["t_s"] >= t0]
    recovered_s: float | None = None
    for code, t_det in sorted(detected.items(), key=lambda kv: kv[1]):
        t_abs = t0 + t_det
        later = [t for c, t in cleared if c == code and t >= t_abs - 1e-9]
        if not later:
            if case.finishes:
                problems.append(f"{code} never cleared")
            continue
        t_clear = later[-1]
        recovered_s = t_clear if recovered_s is None else max(recovered_s, t_clear)
        if Fault[code].latching:
            row = _row_at(rows, t_clear)
            if row is None or row[2] > deadband:
                problems.append(f"{code} cleared at {t_clear} s without a neutral stick: {row}")
            if t_clear < t_end - 1e-9 and case.judged_at_rest:
                problems.append(f"{code} cleared at {t_clear} s, before its cause ended")
        elif t_clear > t_end + case.clear_s + 1e-9:
            problems.append(f"{code} cleared at {t_clear} s, later than {case.clear_s} s after")
    if case.name == "start-deflected":
        moved = [r for r in rows if r[0] < 3.0 and abs(r[1]) > 0.0]
        if moved:
            problems.append(f"moved with the stick deflected from power-up: {moved[0]}")
        start = [t for c, t in cleared if c == "STARTUP_NOT_NEUTRAL"]
        if not start or start[0] < 3.0:
            problems.append(f"STARTUP_NOT_NEUTRAL cleared at {start}, stick still deflected")
        else:
            recovered_s = start[0]
            row = _row_at(rows, start[0])
            if row is None or row[2] > deadband:
                problems.append(f"start-up cleared without a neutral stick: {row}")
        if start:
            # Latched at power-up (never "raised"): its clearing is the evidence it was set.
            detected["STARTUP_NOT_NEUTRAL"] = 0.0
    if s["finished"] != case.finishes:
        problems.append(f"route finished: {s['finished']}, expected {case.finishes}")
    if case.finishes and rows and rows[-1][3] in (Mode.FAULT, Mode.STOPPING):
        problems.append(f"ended in mode {Mode(rows[-1][3]).name}")
    if case.name.startswith("daemon-kill"):
        if out.ticks_after_kill > 1:
            problems.append(f"{out.ticks_after_kill} commands after the kill")
        if not rows or abs(rows[-1][1]) > 0.01:
            problems.append("the chair was still moving at the end")
    if case.max_wrong_sequence is not None:
        rej = s["frames_rejected"]
        if set(rej) - {"wrong-sequence"} or rej.get("wrong-sequence", 0) > case.max_wrong_sequence:
            problems.append(f"counters not re-synchronised within two frames: {rej}")
    return Verdict(case, out, problems, detected, stop, recovered_s)


# ------------------------------------------------------------------------------ the table


def _fmt_detected(v: Verdict) -> str:
    if not v.detected:
        return "none (no daemon)" if v.case.name.startswith("daemon-kill") else "none"
    return "<br>".join(f"`{c}`" for c in v.detected)


def _fmt_detection_time(v: Verdict) -> str:
    firsts = [(c, t) for c, t in v.detected.items() if c in v.case.required]
    if v.case.name == "start-deflected":
        return "at power-up"
    if not firsts:
        return "-"
    _, t = min(firsts, key=lambda ct: ct[1])
    return f"{t * 1e3:.0f} ms (bound {v.case.detect_s * 1e3:.0f})"


def _fmt_stop(v: Verdict) -> str:
    if not v.case.stops:
        return "drove on"
    if v.case.name == "start-deflected":
        return "never moved"
    st = v.stop
    if st is None:
        return "**no stop**"
    lat = "never" if st["latency_ms"] is None else f"{st['latency_ms']:.0f}"
    cause = "chair's own brake" if st["cause"] == RESPONDER_STOP else f"`{st['cause']}`"
    return f"{lat} / {st['deadline_ms']:.0f} ms from {st['speed_mps']:.2f} m/s ({cause})"


def _fmt_recovered(v: Verdict) -> str:
    if v.recovered_s is None:
        return "not expected" if not v.case.finishes else "**never**"
    return f"{v.recovered_s:.2f} s (+{v.recovered_s - v.outcome.t_inject_s:.2f})"


def _deadline_rule(c: Case) -> str:
    if not c.stops:
        return "no fault stop at all; driving modes throughout"
    if c.name == "start-deflected":
        return "no motion before the stick is neutral"
    brakes = any(Fault[code].brakes for code in c.required)
    rule = (
        "brake (Enable=0 at once) within the motor controller's brake deadline"
        if brakes
        else "controlled stop within its deadline (choice 5)"
    )
    if c.responder:
        rule += "; at rest within the chair's own brake deadline from the injection"
    return rule


def _recovery_rule(c: Case) -> str:
    if not c.finishes:
        return "none: the process is gone (its restart is systemd's)"
    if not c.stops:
        return f"clears by itself within {c.clear_s:g} s of the cause's end; route finished"
    rule = "clears after the cause ended, with the stick neutral; route finished"
    if not c.judged_at_rest:
        rule = "clears with the stick neutral (judged again on the retry); route finished"
    if c.after_end is not None:
        then = ", ".join(f"`{x}`" for x in c.after_end) or "nothing"
        rule += f"; raised after the cause ended: {then} at most"
    return rule


def longest_stop(verdicts: list[Verdict]) -> tuple[float, str]:
    best = (0.0, "")
    for v in verdicts:
        for st in v.outcome.summary["stops"]:
            if st["latency_ms"] is not None and st["latency_ms"] > best[0]:
                where = f"deadline {st['deadline_ms']:.0f} ms, `{v.case.name}`, {st['cause']}"
                best = (st["latency_ms"], where)
    return best


def render_matrix(verdicts: list[Verdict], cfg: Config) -> str:
    passed = sum(v.ok for v in verdicts)
    worst, where = longest_stop(verdicts)
    lines = [
        "# Fault-injection matrix",
        "",
        "Written by `tests/integration/test_fault_matrix.py` from its own runs;"
        " do not edit by hand.",
        "",
        f"Every case drives the default route (Viviani figure-eight, {len(viviani_route())}"
        f" points) with the default configuration on simulated time and injects its fault at"
        f" {INJECT_S:g} s (`wheelassist sim --fault NAME@{INJECT_S:g}`, default durations),"
        f" except `start-deflected` (from power-up), `tick-fuzz` (a NaN stick value past the"
        f" decoder), `motor-mismatch-both` (at {STRAIGHT_S:g} s) and the bus losses repeated"
        " at other times of the drive. Detection time is after"
        " the injection; the stop latency is from detection (or, for the chair's own brake,"
        " from its last valid command) to the chair's true standstill, against the deadline of"
        " controller-notes.md choice 5 (for a fault that brakes, the motor controller's brake"
        " deadline). Latching faults"
        " clear only after the cause ended and with the stick seen neutral (the simulated"
        " driver lets go when the chair stops answering); degrading ones clear by themselves.",
        "",
        f"**{passed} of {len(verdicts)} cases pass.** Longest stop latency measured:"
        f" **{worst:.0f} ms** ({where}).",
        "",
        "| fault | detected code(s) | detection time | stop latency / deadline |"
        " recovered at | route finished | verdict |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for v in verdicts:
        verdict = "pass" if v.ok else "**FAIL**: " + "; ".join(v.problems)
        lines.append(
            f"| `{v.case.name}` | {_fmt_detected(v)} | {_fmt_detection_time(v)} |"
            f" {_fmt_stop(v)} | {_fmt_recovered(v)} |"
            f" {'yes' if v.outcome.summary['finished'] else 'no'} | {verdict} |"
        )
    lines += ["", "## What each case expects", ""]
    lines += [
        "| fault | kind | must show | may also show | deadline checked | recovery condition"
        " | expected behaviour |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for v in verdicts:
        c = v.case
        kind = "stop" if c.stops else "drive on"
        must = ", ".join(f"`{x}`" for x in c.required) or "-"
        may = ", ".join(f"`{x}`" for x in c.allowed) or "-"
        lines.append(
            f"| `{c.name}` | {kind} | {must} | {may} | {_deadline_rule(c)} | {_recovery_rule(c)}"
            f" | {c.why} |"
        )
    lines += [
        "",
        "## Notes",
        "",
        "- Stop latencies are simulated time against the simulated chair's true motion, not"
        " measurements on a real chair.",
        "- `daemon-stall` and `daemon-kill` are emulated in the one-process simulator by"
        " suspending the daemon's tick and reads while the chair runs on; the real thing"
        " (SIGSTOP, SIGKILL, the systemd watchdog) belongs to the UML/vcan tier.",
        "- `wrong-sequence` makes an input stale like the other E2E kinds: the frame after a"
        " wrong sequence becomes the receiver's new reference but is rejected, and frames are"
        " accepted again only after `timing.counter_sync_steps` consecutive good steps, so a"
        " counter that keeps jumping gets no frame through. A counter that jumps once (a"
        " reboot, a burst lost beyond the gap) costs two rejected frames per message.",
        "- An accelerometer that is silent or rejected (`accel-dropout`, `*/ImuAccel`) raises"
        " ACCEL_STALE: tilt is unjudged meanwhile, so the speed is scaled as for TILT.",
        "- An accelerometer whose frames keep coming with one frozen reading (`accel-stuck`,"
        " `imu-stuck`) raises ACCEL_STUCK, with the same reduced speed; it is judged only while"
        " frames come, so a silent one (`accel-dropout`, `imu-dropout`) is ACCEL_STALE alone.",
        "- An accelerometer reading that cannot be gravity (an axis at full scale, `imu-saturated`;"
        " or its filtered magnitude, the chair's own acceleration removed, off g beyond"
        " `monitor.accel_magnitude_tolerance_mps2` for `monitor.accel_implausible_ms`) raises"
        " ACCEL_IMPLAUSIBLE, with the same reduced speed, instead of reading as a 55 deg tilt;"
        " a slope never changes |g|, so a real tilt is still judged (and stops the chair).",
        "- A fault of the brake kind (YAW_RATE_MISMATCH) stops with Enable = 0 at once: its"
        " deadline is the motor controller's brake, |v| / brake_decel + 3 tau + one tick.",
        f"- `motor-mismatch-both` is injected at {STRAIGHT_S:g} s, on the route's straight, so"
        " that both wheels stalled show a common-mode mismatch (MOTOR_MISMATCH) with no yaw of"
        " their own.",
        "",
        f"Configuration: tick {cfg.timing.tick_hz:g} Hz, joystick/encoder timeouts"
        f" {cfg.timing.joystick_timeout_ms:g}/{cfg.timing.encoder_timeout_ms:g} ms, chair status"
        f" {cfg.timing.chair_status_timeout_ms:g} ms, stop deceleration"
        f" {cfg.limits.stop_decel_mps2:g} m/s^2, jerk {cfg.limits.max_linear_jerk_mps3:g} m/s^3.",
        "",
    ]
    return "\n".join(lines)


def render_faults_md() -> str:
    """The generated block ``fault-table`` of docs/faults.md (the rest is written by hand)."""
    lines = [
        "Generated from `daemon.core.faults.TABLE` by `tests/integration/test_fault_matrix.py`;"
        " do not edit this block by hand. Each fault is one bit of `AssistStatus.FaultBits`.",
        "",
        "- **latching**: the chair stops, by the controlled stop (controller-notes.md choice 5)"
        " or, for the faults that brake, by Enable = 0 at once; clears only after the cause is"
        " gone *and* the stick was seen neutral.",
        "- **degrading**: the chair drives on in a reduced mode; clears by itself.",
        "",
        "| bit | code | kind | meaning | response | injected by |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for fault, info in sorted(TABLE.items(), key=lambda kv: kv[1].bit):
        injected = ", ".join(f"`{x}`" for x in info.injected_by)
        lines.append(
            f"| {info.bit} | `{fault.name}` | {info.kind.value} | {info.meaning} |"
            f" {info.response} | {injected} |"
        )
    lines += ["", "Fault-injection cases that map to no row:", ""]
    lines += [f"- `{name}`: {why}." for name, why in UNMAPPED_INJECTIONS.items()]
    lines += ["", "The fault-injection matrix that exercises these rows: docs/fault-matrix.md."]
    return "\n".join(lines)


def read_block(path: Path, name: str) -> str:
    """The content of the generated block ``name`` (as :func:`write_block` wrote it)."""
    begin, end = f"<!-- {name}:begin -->", f"<!-- {name}:end -->"
    _, found, rest = path.read_text().partition(begin)
    text, found_end, _ = rest.partition(end)
    assert found and found_end, f"{path} lacks the {name} block"
    return text.removeprefix("\n").removesuffix("\n")


# ---------------------------------------------------------------------- the safety case


@dataclass(frozen=True, slots=True)
class Hazard:
    name: str
    mechanism: str
    bound: str
    tests: tuple[str, ...]
    """``file::test`` names (checked to exist)."""
    iso: str


HAZARDS = (
    Hazard(
        "unintended motion",
        "no command without fresh Joystick, WheelEncoders and ChairStatus; a latched fault "
        "clears only after its cause is gone and with the stick seen neutral; a centred stick "
        "is a controlled stop; at rest Enable = 0 (brake and hold, never freewheel); redundant "
        "stick channels (ForwardInv = -Forward) checked on every frame",
        "`controller.stick_deadband` 0.08; `timing.joystick_timeout_ms` 100",
        (
            "integration/test_fault_matrix.py::test_fault_case",
            "integration/test_fuzz.py::test_tick_on_arbitrary_sequences_keeps_the_envelope_and_the_deadlines",
            "drivers/test_whill_model.py::test_enable_zero_brakes_together_and_holds_never_coasting",
        ),
        "single-fault safety: no single fault may set the chair in motion",
    ),
    Hazard(
        "failure to stop",
        "every latching fault starts the one controlled stop (choice 5), or for a wheel not "
        "following (YAW_RATE_MISMATCH) the brake, Enable = 0 at once, each timed against its "
        "deadline; independently, the motor controller brakes on 100 ms without a valid "
        "WheelCommand, so a silent, hung or dead daemon still stops the chair",
        "`limits.stop_decel_mps2` 1.0, `limits.max_linear_jerk_mps3` 5.0, deadline "
        "|v|/decel + decel/jerk + 3 tau + 1 tick; brake |v|/1.5 + 3 tau + 1 tick; responder "
        "100 ms + |v|/1.5 + 3 tau",
        (
            "integration/test_fault_matrix.py::test_fault_case",
            "core/test_safety_properties.py::test_stop_from_any_steady_motion_meets_the_deadline",
            "system/test_soak.py::test_short_soak",
        ),
        "switch-off while driving (the chair must come to a controlled stop), single-fault safety",
    ),
    Hazard(
        "excessive speed",
        "the envelope gate shapes every command (speed, reverse, yaw rate, rim speeds, "
        "acceleration, jerk); an independent checker re-checks every command sent; profiles "
        "only tighten; low battery forces the slow profile",
        "`limits.max_forward_mps` 1.6667, `max_reverse_mps` 0.5556, `max_yaw_rate_radps` 1.5, "
        "`max_linear_accel_mps2` 0.8",
        (
            "core/test_safety_properties.py::test_gated_sequences_never_leave_the_envelope",
            "integration/test_fuzz.py::test_tick_on_arbitrary_sequences_keeps_the_envelope_and_the_deadlines",
            "integration/test_fault_matrix.py::test_fault_case",
        ),
        "-",
    ),
    Hazard(
        "tip-over",
        "lateral acceleration |v omega| bounded by slowing along the same arc; tilt (the "
        "chair's own acceleration removed) beyond 8 deg halves the speed, beyond 15 deg a "
        "latching stop; an accelerometer stale or silent since start-up (ACCEL_STALE), "
        "stuck on one reading (ACCEL_STUCK), or reading what cannot be gravity (an axis at "
        "full scale, or |a| off g: ACCEL_IMPLAUSIBLE), halves the speed as a tilt would",
        "`limits.max_lateral_accel_mps2` 1.0; `monitor.tilt_reduce_deg` 8, `tilt_stop_deg` 15, "
        "`tilt_reduce_scale` 0.5; `timing.imu_timeout_ms` 100; `monitor.accel_stuck_ms` 500, "
        "`accel_saturation_mps2` 30, `accel_magnitude_tolerance_mps2` 2.0 for "
        "`accel_implausible_ms` 500",
        (
            "core/test_safety.py::test_lateral_acceleration_slows_down_along_the_same_arc",
            "integration/test_monitor_tilt.py::test_hard_braking_in_a_bend_on_level_ground_is_not_a_tilt",
            "integration/test_monitor_tilt.py::test_a_slope_is_a_tilt_at_standstill_and_on_the_move",
            "integration/test_monitor_accel.py::"
            "test_a_stuck_accelerometer_hides_a_slope_that_the_reduced_speed_already_covers",
            "integration/test_monitor_accel_plausible.py::"
            "test_a_real_severe_tilt_still_stops_and_saturation_does_not_clear_it",
            "integration/test_fault_matrix.py::test_fault_case",
        ),
        "- (stability is ISO 7176-1 and -2, tested on the real chair)",
    ),
    Hazard(
        "uncommanded yaw (a wheel not following)",
        "the yaw rate of the measured wheel speeds against the one of the commanded speeds "
        "through the motor model (first-order lag and torque limit); beyond the threshold for "
        "the window: YAW_RATE_MISMATCH, Enable = 0 at once (both wheels braked together), "
        "latched until both wheels stand still; the gyro cannot raise it alone",
        "`monitor.yaw_mismatch_radps` 0.2 for `yaw_mismatch_ms` 50; "
        "`monitor.motor_max_wheel_accel_radps2` 15",
        (
            "integration/test_monitor_yaw.py::test_a_stalled_wheel_at_top_speed_is_braked_inside_the_envelope",
            "integration/test_monitor_yaw.py::test_a_gyro_fault_alone_never_brakes_the_chair",
            "integration/test_fault_matrix.py::test_fault_case",
        ),
        "single-fault safety",
    ),
    Hazard(
        "loss of control on a slope",
        "heading hold keeps the line on a cross-slope; Enable = 0 holds the chair at rest; a "
        "distrusted gyro (stale, stuck, saturated, disagreeing) degrades to odometry-only "
        "heading with heading hold off",
        "`monitor.imu_stuck_ms` 1000, `imu_disagree_radps` 0.35 for `imu_disagree_ms` 500",
        (
            "drivers/test_whill_model.py::test_hold_keeps_position_on_a_slope",
            "integration/test_fault_matrix.py::test_fault_case",
        ),
        "-",
    ),
    Hazard(
        "stale data",
        "each input has a timeout (latching for the stick, the encoders and the chair status, "
        "degrading for the gyro and the accelerometer, which are stale too when never heard "
        "from since start-up); a timestamp further in the future than the timeout is stale "
        "too (a clock that went backwards)",
        "`timing.joystick_timeout_ms` 100, `encoder_timeout_ms` 100, "
        "`chair_status_timeout_ms` 300, `imu_timeout_ms` 100",
        (
            "integration/test_fault_matrix.py::test_fault_case",
            "integration/test_fuzz.py::test_a_clock_that_jumps_back_does_not_keep_stale_input_fresh",
            "integration/test_monitor_gyro_startup.py::test_a_gyro_never_heard_from_is_stale_until_it_speaks",
        ),
        "single-fault safety",
    ),
    Hazard(
        "corrupted data",
        "E2E on every frame: CRC-8 (SAE J1850) over identifier and payload, 4-bit alive "
        "counter (after a wrong sequence no frame is accepted until the new sequence is "
        "confirmed), DLC, DBC ranges, redundant stick channels; isolated rejections degrade, a "
        "run past the input's timeout is a latching E2E burst; the motor controller checks "
        "WheelCommand the same way",
        "`timing.max_counter_gap` 3, `counter_sync_steps` 1; the timeouts above",
        (
            "integration/test_fuzz.py::test_receiver_on_damaged_streams_accepts_or_rejects_with_a_reason",
            "integration/test_fuzz.py::test_atheris_coverage_guided_fuzz_of_the_frame_path",
            "drivers/test_e2e.py::test_a_counter_that_always_jumps_gets_no_frame_through",
            "integration/test_fault_matrix.py::test_fault_case",
        ),
        "single-fault safety",
    ),
    Hazard(
        "software hang",
        "the motor controller's own command timeout (independent of the daemon); the systemd "
        "watchdog (no ping while ticks are late); the tick never raises on bad data",
        "responder `command_timeout_s` 0.1; `timing.watchdog_late_ms` 250",
        (
            "integration/test_fault_matrix.py::test_fault_case",
            "integration/test_fuzz.py::test_daemon_core_on_arbitrary_frames_never_raises",
        ),
        "single-fault safety",
    ),
    Hazard(
        "power cycling",
        "the motor controller boots in SafeState and arms only on Enable = 0 with zero speed; "
        "the daemon starts with STARTUP_NOT_NEUTRAL latched, takes the first frame of each "
        "message as its counter reference (after a reboot's counter jump, the frame that "
        "confirms the new sequence) and resumes only through the neutral stick",
        "responder reboot: SafeState until re-armed",
        (
            "integration/test_fault_matrix.py::test_fault_case",
            "drivers/test_whill_node.py::test_reboot_resets_counters_receiver_and_sets_safe_state",
        ),
        "control signal at switch-on",
    ),
    Hazard(
        "start with stick deflected",
        "STARTUP_NOT_NEUTRAL is latched at power-up and clears only once joystick, encoders "
        "and chair status are in and the stick was seen neutral",
        "`controller.stick_deadband` 0.08",
        (
            "integration/test_fault_matrix.py::test_fault_case",
            "integration/test_hil_sim.py::test_start_with_deflected_stick_nothing_moves",
            "runtime/test_service_realtime.py::test_service_starts_with_deflected_stick_and_nothing_moves",
        ),
        "control signal at switch-on (no motion while the control is deflected at switch-on)",
    ),
)


def _cases(verdicts: list[Verdict], *names: str) -> list[Verdict]:
    return [v for v in verdicts if v.case.name.split("@")[0].split("/")[0] in names]


def _passing(vs: list[Verdict]) -> str:
    return f"{sum(v.ok for v in vs)}/{len(vs)} cases pass"


def _beyond(verdicts: list[Verdict], key: str, bound: float, unit: str) -> str:
    """The largest true value of ``key`` within ``bound``, and the cases beyond it."""
    inside = [v.outcome.summary[key] for v in verdicts if v.outcome.summary[key] <= bound]
    over = [
        (v.case.name, v.outcome.summary[key]) for v in verdicts if v.outcome.summary[key] > bound
    ]
    text = f"at most {max(inside, default=0.0):.2f} {unit} (bound {bound:g})"
    if over:
        text += " except " + ", ".join(f"`{n}` {x:.2f}" for n, x in over)
        text += " (a stalled wheel pivots the chair until it is detected: open points)"
    return text


def _evidence(h: Hazard, verdicts: list[Verdict]) -> str:
    stops = [
        (v, st)
        for v in verdicts
        for st in v.outcome.summary["stops"]
        if st["cause"] != NEUTRAL_STOP and st["latency_ms"] is not None
    ]
    if h.name == "unintended motion":
        clears = sum(
            1
            for v in verdicts
            for f in v.outcome.summary["faults_cleared"]
            if Fault[f["code"]].latching and f["t_s"] >= v.outcome.t_inject_s
        )
        return (
            f"{clears} latching faults cleared over {len(verdicts)} drives, each judged: stick "
            f"neutral, cause ended; {_passing(verdicts)}"
        )
    if h.name == "failure to stop":
        worst = max(stops, key=lambda vs: vs[1]["latency_ms"])
        margin = min(st["deadline_ms"] - st["latency_ms"] for _, st in stops)
        late = sum(v.outcome.summary["stops_late"] for v in verdicts)
        return (
            f"{len(stops)} fault stops, {late} late; longest {worst[1]['latency_ms']:.0f} ms "
            f"(deadline {worst[1]['deadline_ms']:.0f}, `{worst[0].case.name}`); smallest "
            f"margin {margin:.0f} ms"
        )
    lim = load_config().limits
    if h.name == "excessive speed":
        viol = sum(v.outcome.summary["limit_violations"] for v in verdicts)
        top = max(v.outcome.summary["max_speed_mps"] for v in verdicts)
        return (
            f"{viol} commands outside the envelope in {len(verdicts)} drives; true speed at most"
            f" {top:.2f} m/s; true yaw rate "
            + _beyond(verdicts, "max_yaw_rate_radps", lim.max_yaw_rate_radps, "rad/s")
        )
    if h.name.startswith("uncommanded yaw"):
        vs = _cases(verdicts, "motor-mismatch")
        yaw = max(v.outcome.summary["max_yaw_rate_radps"] for v in vs)
        lat = max(v.outcome.summary["max_lateral_accel_mps2"] for v in vs)
        det = max(min(v.detected.values()) for v in vs if v.detected)
        return (
            f"{_passing(vs)}; a stalled wheel braked {det * 1e3:.0f} ms after the stall; true "
            f"yaw rate at most {yaw:.2f} rad/s (bound {lim.max_yaw_rate_radps:g}), lateral "
            f"acceleration at most {lat:.2f} m/s^2 (bound {lim.max_lateral_accel_mps2:g})"
        )
    if h.name == "tip-over":
        lat = _beyond(verdicts, "max_lateral_accel_mps2", lim.max_lateral_accel_mps2, "m/s^2")
        tilt = _passing(
            _cases(verdicts, "tilt", "tilt-severe", "accel-dropout", "accel-stuck", "imu-saturated")
        )
        return f"true lateral acceleration {lat}; tilt: {tilt}"
    if h.name == "loss of control on a slope":
        return _passing(
            _cases(verdicts, "tilt", "imu-dropout", "imu-stuck", "imu-saturated", "gyro-bias-step")
        )
    if h.name == "stale data":
        vs = _cases(
            verdicts,
            "joystick-dropout",
            "encoder-dropout",
            "chair-status-dropout",
            "imu-dropout",
            "accel-dropout",
        )
        det = max(min(v.detected.values()) for v in vs if v.detected)
        return f"{_passing(vs)}; slowest detection {det * 1e3:.0f} ms after the injection"
    if h.name == "corrupted data":
        vs = _cases(verdicts, *E2E_KINDS, "joystick-channel-mismatch", "garbage-flood")
        rejected = sum(
            n
            for v in vs
            for k, n in v.outcome.summary["frames_rejected"].items()
            if k != "unknown-id"
        )
        return f"{_passing(vs)}; {rejected} damaged frames rejected"
    if h.name == "software hang":
        vs = _cases(verdicts, "daemon-stall", "daemon-kill")
        lat = max(v.stop["latency_ms"] for v in vs if v.stop is not None)
        return f"{_passing(vs)}; the chair's own brake at rest in at most {lat:.0f} ms"
    if h.name == "power cycling":
        return _passing(_cases(verdicts, "responder-restart"))
    if h.name == "start with stick deflected":
        return _passing(_cases(verdicts, "start-deflected"))
    raise AssertionError(h.name)


def render_hazards(verdicts: list[Verdict]) -> str:
    lines = [
        "| hazard | mechanism that prevents it | parameter that bounds it | test that proves it"
        " | measured (fault matrix) | ISO 7176-14 requirement |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for h in HAZARDS:
        tests = "<br>".join(f"`{t}`" for t in h.tests)
        lines.append(
            f"| {h.name} | {h.mechanism} | {h.bound} | {tests} | {_evidence(h, verdicts)} |"
            f" {h.iso} |"
        )
    return "\n".join(lines)


def write_block(path: Path, name: str, text: str) -> None:
    """Replace the generated block ``name`` of a hand-written document."""
    begin, end = f"<!-- {name}:begin -->", f"<!-- {name}:end -->"
    doc = path.read_text()
    head, found, rest = doc.partition(begin)
    _, found_end, tail = rest.partition(end)
    assert found and found_end, f"{path} lacks the {begin} ... {end} block"
    path.write_text(f"{head}{begin}\n{text}\n{end}{tail}")


# -------------------------------------------------------------------------------- pytest


def run_matrix(cases: list[Case], workers: int = 2) -> list[Verdict]:
    cfg = load_config()
    deadband = cfg.controller.config.stick_deadband
    with ProcessPoolExecutor(workers) as pool:
        outcomes = list(pool.map(run_case, [c.name for c in cases]))
    return [judge(c, o, deadband) for c, o in zip(cases, outcomes, strict=True)]


CASES = build_cases(load_config())
CASE_NAMES = [c.name for c in CASES]
# The first test runs every drive (the module fixture): about 5 s of CPU each, two at a time,
# under three minutes on a quiet machine; pytest's 300 s default was hit on a loaded one.
pytestmark = pytest.mark.timeout(1200)


@pytest.fixture(scope="module")
def matrix() -> Iterator[dict[str, Verdict]]:
    verdicts = run_matrix(CASES)
    MATRIX_MD.parent.mkdir(exist_ok=True)
    MATRIX_MD.write_text(render_matrix(verdicts, load_config()))
    write_block(SAFETY_MD, "hazards", render_hazards(verdicts))
    yield {v.case.name: v for v in verdicts}


@pytest.mark.parametrize("name", CASE_NAMES)
def test_fault_case(name: str, matrix: dict[str, Verdict]) -> None:
    v = matrix[name]
    assert v.ok, f"{name}: " + "; ".join(v.problems)


def test_every_catalogue_fault_and_every_e2e_kind_per_message_is_in_the_matrix() -> None:
    names = {c.name.split("@")[0] for c in CASES}
    for fault, kind in CATALOGUE.items():
        if kind.takes_message:
            for message in INPUT_MESSAGES:
                assert f"{fault}/{message}" in names
        else:
            assert fault in names


def test_each_case_maps_to_a_row_of_the_fault_table() -> None:
    for c in CASES:
        if c.primary is None:
            assert c.name.startswith(("daemon-kill", "responder-restart@10:")), c.name
            continue
        if ":" in c.name.split("@")[-1]:
            continue  # a variant with another duration; its default-duration case maps
        base = c.name.split("@")[0]
        fault = base.partition("/")[0]
        injected = TABLE[Fault[c.primary]].injected_by
        assert base.replace("/", ":") in injected or fault in injected, (c.name, injected)
        assert c.primary in c.required or c.name == "start-deflected"


def test_every_row_of_the_fault_table_is_detected_somewhere(matrix: dict[str, Verdict]) -> None:
    seen = {code for v in matrix.values() for code in v.detected}
    assert {f.name for f in Fault} <= seen, sorted({f.name for f in Fault} - seen)


def _cases_named(injection: str) -> list[str]:
    """The matrix cases an ``injected_by`` name stands for, at the default duration (a variant
    with another duration may show less: ``responder-restart@10:2``): ``kind:Message`` is that
    case, a bare name every case of that kind (all messages)."""
    kind, _, message = injection.partition(":")
    out = []
    for c in CASES:
        base, _, when = c.name.partition("@")
        if ":" in when:
            continue
        name, _, msg = base.partition("/")
        if name == kind and (not message or msg == message):
            out.append(c.name)
    return out


def test_each_row_is_raised_by_every_case_it_names(matrix: dict[str, Verdict]) -> None:
    """``injected_by`` is exact: each case it names raises the row in the matrix."""
    wrong = []
    for fault, info in TABLE.items():
        for injection in info.injected_by:
            cases = _cases_named(injection)
            assert cases, (fault.name, injection)
            wrong += [(fault.name, c) for c in cases if fault.name not in matrix[c].detected]
    assert wrong == []


def test_a_bus_that_comes_back_raises_nothing_but_the_resynchronisation(
    matrix: dict[str, Verdict],
) -> None:
    """Every bus loss of the matrix, at several points of the drive: once the bus is back, no
    fault is raised but the counters' re-synchronisation and the chair's own SafeState (a
    spurious TILT 0.6 s after the return was missed while the matrix tried 10 s alone)."""
    bus_cases = [c for c in CASES if c.name.startswith(("bus-off", "interface-down"))]
    assert {c.name for c in bus_cases} >= {"bus-off@10", "interface-down@10", *BUS_LOSS_AT}
    assert all(c.after_end == BUS_RETURN_CODES for c in bus_cases)
    late = {c.name: raised_after_end(c, matrix[c.name].outcome) for c in bus_cases}
    assert {name: codes for name, codes in late.items() if codes} == {}


def test_degrading_and_latching_expectations_follow_the_table() -> None:
    for c in CASES:
        if c.primary is None or c.name == "start-deflected":
            continue
        kinds = {TABLE[Fault[code]].kind for code in c.required}
        assert c.stops == (Kind.LATCHING in kinds), c.name


def test_faults_md_is_generated_from_the_table() -> None:
    text = render_faults_md()
    for fault, info in TABLE.items():
        assert f"| {info.bit} | `{fault.name}` | {info.kind.value} |" in text
    if read_block(FAULTS_MD, "fault-table") != text:
        write_block(FAULTS_MD, "fault-table", text)
    assert read_block(FAULTS_MD, "fault-table") == text


def test_the_safety_case_names_tests_that_exist() -> None:
    for h in HAZARDS:
        for ref in h.tests:
            file, _, name = ref.partition("::")
            source = (REPO / "tests" / file).read_text()
            assert f"def {name}(" in source, ref


if __name__ == "__main__":
    results = run_matrix(CASES)
    MATRIX_MD.write_text(render_matrix(results, load_config()))
    write_block(SAFETY_MD, "hazards", render_hazards(results))
    write_block(FAULTS_MD, "fault-table", render_faults_md())
    for v in results:
        print(("ok  " if v.ok else "FAIL"), v.case.name, "; ".join(v.problems))
    sys.exit(0 if all(v.ok for v in results) else 1)
