"""The fault-injection matrix: every fault of ``wheelassist sim --fault``, mid-drive.

Each case drives the default route (the Viviani figure-eight) on simulated time and injects
one fault at ``INJECT_S`` (one case, a common-mode stall, at ``STRAIGHT_S``, on the route's
straight). What each case must show is written down in its ``Case``, before any run: the fault
bits that must appear on ``AssistStatus`` (rows of ``daemon.core.faults.TABLE``), the bits
that may appear as a consequence, whether the chair must come to rest (latching) or drive on
(degrading), a bound on the detection time computed from the configuration's timeouts, and the
recovery. ``judge`` turns a run into a ``Verdict`` (its list of problems; empty is a pass).

Guarantees: the runs are on simulated time, so the same tree gives the same verdicts (and the
same generated documents, ``daemon.tools.docs``); the cases are a pure function of the
configuration. ``tests/integration/test_fault_matrix.py`` runs it and asserts on the verdicts.
"""

from __future__ import annotations

import math
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from typing import Any

from daemon.config.settings import Config, load_config
from daemon.core.faults import Fault
from daemon.core.frames import Decoded
from daemon.core.safety import brake_deadline_s
from daemon.core.sections import Monitor
from daemon.core.tick import TILT_FILTER_TAU_S, Mode
from daemon.tools.sim.faultinject import INPUT_MESSAGES, hooks_from_specs, parse_spec
from daemon.tools.sim.routes import RouteFollower, viviani_route
from daemon.tools.sim.simulation import Simulation, route_simulation
from drivers.can.receiver import Receiver
from drivers.whill_sim.model import WhillParams
from drivers.whill_sim.stick import JoystickSample, PoseLike

INJECT_S = 10.0
# The default route runs straight (|omega| < 0.03 rad/s) from about 20.5 s to 25 s: a fault that
# slows both wheels alike shows there as a common-mode mismatch alone, with no yaw of its own.
STRAIGHT_S = 22.0
# A bus that comes back is judged at several points of the drive (what the estimator and the
# tilt filter hold differs along the route) and after a longer loss, not at INJECT_S alone.
BUS_LOSS_AT = (
    "bus-off@3",
    "bus-off@5",
    "bus-off@12",
    "bus-off@20",
    "bus-off@5:3",
    "interface-down@5",
)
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


@dataclass(frozen=True, slots=True)
class Bounds:
    """Detection bounds (s after the injection) computed from the configuration."""

    joy: float
    enc: float
    imu: float
    chair: float
    next_frame: float
    next_status: float
    responder: float
    yaw: float
    motor: float
    resync: int
    """Frames rejected while every input counter re-synchronises after a jump."""


def bounds(cfg: Config) -> Bounds:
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
    return Bounds(
        joy=joy,
        enc=enc,
        imu=imu,
        chair=chair,
        next_frame=next_frame,
        next_status=next_status,
        responder=responder,
        yaw=yaw,
        motor=motor,
        resync=resync,
    )


def _input_cases(b: Bounds) -> list[Case]:
    """Inputs that go silent or disagree, and stalled wheels."""
    return [
        Case(
            name="joystick-dropout@10",
            required=("JOYSTICK_STALE",),
            stops=True,
            detect_s=b.joy,
            why="no Joystick frame: latching stop, clears on neutral",
            primary="JOYSTICK_STALE",
        ),
        Case(
            name="encoder-dropout@10",
            required=("ENCODER_STALE",),
            stops=True,
            detect_s=b.enc,
            why="no WheelEncoders frame: latching stop",
            primary="ENCODER_STALE",
        ),
        Case(
            name="imu-dropout@10",
            required=("IMU_STALE", "ACCEL_STALE"),
            stops=False,
            detect_s=b.imu,
            why="no IMU frame: odometry-only heading, tilt unjudged so reduced speed, drives on",
            primary="IMU_STALE",
        ),
        Case(
            name="accel-dropout@10",
            required=("ACCEL_STALE",),
            stops=False,
            detect_s=b.imu,
            why="no ImuAccel frame: tilt unjudged, speed scaled by tilt_reduce_scale, drives on",
            primary="ACCEL_STALE",
        ),
        Case(
            name="chair-status-dropout@10",
            required=("CHAIR_STATUS_STALE",),
            stops=True,
            detect_s=b.chair,
            why="no ChairStatus: latching stop",
            primary="CHAIR_STATUS_STALE",
        ),
        Case(
            name="joystick-channel-mismatch@10",
            required=("JOYSTICK_MISMATCH",),
            stops=True,
            detect_s=b.next_frame,
            why="ForwardInv != -Forward: latching stop; the rejected frames count too",
            allowed=("FRAMES_REJECTED",),
            primary="JOYSTICK_MISMATCH",
        ),
        Case(
            name="motor-mismatch@10",
            required=("YAW_RATE_MISMATCH",),
            stops=True,
            detect_s=b.yaw,
            why="left wheel stalled 3 s: the chair pivots, the yaw-rate check brakes it at once "
            "(Enable=0) after yaw_mismatch_ms; a wheel cannot be judged at rest, so the latch "
            "clears at standstill on neutral and a retry judges it again",
            primary="YAW_RATE_MISMATCH",
            judged_at_rest=False,
        ),
        Case(
            name="motor-mismatch@10:10",
            required=("YAW_RATE_MISMATCH",),
            stops=True,
            detect_s=b.yaw,
            why="left wheel stalled 10 s: every retry while stalled is braked again, each stop "
            "within the brake's deadline",
            primary="YAW_RATE_MISMATCH",
            judged_at_rest=False,
            min_detections=2,
        ),
        Case(
            name=f"motor-mismatch-both@{STRAIGHT_S:g}",
            required=("MOTOR_MISMATCH",),
            stops=True,
            detect_s=b.motor,
            why="both wheels stalled 3 s on the straight: no yaw of its own, a common-mode "
            "mismatch, controlled stop after motor_mismatch_ms; a retry on a curve may show "
            "as a yaw-rate mismatch first (the chair does not turn as commanded)",
            allowed=("YAW_RATE_MISMATCH",),
            primary="MOTOR_MISMATCH",
            judged_at_rest=False,
        ),
    ]


def _sensor_cases(b: Bounds, mon: Monitor) -> list[Case]:
    """Battery, tilt and sensor faults."""
    return [
        Case(
            name="low-battery@10",
            required=("LOW_BATTERY",),
            stops=False,
            detect_s=b.next_status,
            why="battery 10 %: slow profile forced, drives on",
            primary="LOW_BATTERY",
        ),
        Case(
            name="tilt@10",
            required=("TILT",),
            stops=False,
            detect_s=_tilt_detect_s(10.0, mon.tilt_reduce_deg),
            why="10 deg: speed scaled by tilt_reduce_scale, drives on",
            primary="TILT",
        ),
        Case(
            name="tilt-severe@10",
            required=("TILT_SEVERE",),
            stops=True,
            detect_s=_tilt_detect_s(20.0, mon.tilt_stop_deg),
            why="20 deg: latching stop (TILT passes on the way up and down)",
            allowed=("TILT",),
            primary="TILT_SEVERE",
        ),
        Case(
            name="imu-stuck@10",
            required=("IMU_STUCK", "ACCEL_STUCK"),
            stops=False,
            detect_s=min(mon.imu_stuck_ms, mon.accel_stuck_ms) / 1e3 + b.next_frame,
            why="IMU repeats one reading, gyro and accelerometer: odometry-only heading, and tilt "
            "unjudged so reduced speed (the accelerometer is found first: accel_stuck_ms)",
            primary="IMU_STUCK",
            code_bounds=(
                ("IMU_STUCK", mon.imu_stuck_ms / 1e3 + b.next_frame),
                ("ACCEL_STUCK", mon.accel_stuck_ms / 1e3 + b.next_frame),
            ),
        ),
        Case(
            name="accel-stuck@10",
            required=("ACCEL_STUCK",),
            stops=False,
            detect_s=mon.accel_stuck_ms / 1e3 + b.next_frame,
            why="ImuAccel frames keep coming with one frozen reading, the gyro reads on: tilt "
            "unjudged, speed scaled by tilt_reduce_scale, drives on",
            primary="ACCEL_STUCK",
        ),
        Case(
            name="imu-saturated@10",
            required=("IMU_SATURATED", "ACCEL_IMPLAUSIBLE"),
            stops=False,
            detect_s=b.next_frame,
            why="every IMU axis at full scale: the gyro is distrusted (odometry-only heading), and "
            "the accelerometer, which read as a 55 deg tilt (|a| = 55 m/s^2: no gravity), is "
            "ACCEL_IMPLAUSIBLE from its first clipped frame: tilt unjudged, speed scaled by "
            "tilt_reduce_scale, drives on; no TILT, no TILT_SEVERE",
            allowed=("IMU_DISAGREE",),
            primary="IMU_SATURATED",
            code_bounds=(("ACCEL_IMPLAUSIBLE", b.next_frame),),
        ),
        Case(
            name="encoder-jump@10",
            required=("ENCODER_IMPLAUSIBLE",),
            stops=True,
            detect_s=b.next_frame,
            why="left angle leaps 1.5 rad: latching stop",
            primary="ENCODER_IMPLAUSIBLE",
        ),
        Case(
            name="gyro-bias-step@10",
            required=("IMU_DISAGREE",),
            stops=False,
            detect_s=mon.imu_disagree_ms / 1e3 + 0.1 + b.next_frame,
            why="gyro bias +0.5 rad/s: disagrees with odometry, odometry-only heading",
            primary="IMU_DISAGREE",
        ),
    ]


def _link_cases(b: Bounds) -> list[Case]:
    """The command link, the bus, the daemon's process, the chair's reboot, start-up, a NaN."""
    return [
        Case(
            name="bad-command-frames@10",
            required=("CHAIR_SAFE_STATE",),
            stops=True,
            detect_s=b.responder,
            why="WheelCommand CRCs broken on the wire: the chair brakes on its own timeout and "
            "reports SafeState",
            primary="CHAIR_SAFE_STATE",
            responder=True,
        ),
        Case(
            name="garbage-flood@10",
            required=("FRAMES_REJECTED",),
            stops=False,
            detect_s=0.5,
            why="4000 random frames/s: foreign IDs ignored, damaged frames of ours counted, "
            "drives on",
            primary="FRAMES_REJECTED",
            clear_s=1.5,
        ),
        _bus_loss_case("bus-off@10", b.resync),
        _bus_loss_case("interface-down@10", b.resync),
        *(_bus_loss_case(name, b.resync) for name in BUS_LOSS_AT),
        Case(
            name="daemon-stall@10",
            required=("CHAIR_SAFE_STATE",),
            stops=True,
            detect_s=2.0 + b.next_status,
            why="daemon loop blocked 2 s: the chair brakes on its own command timeout; the "
            "daemon, back, sees SafeState and re-arms through neutral",
            primary="CHAIR_SAFE_STATE",
            responder=True,
        ),
        Case(
            name="daemon-kill@10",
            required=(),
            stops=True,
            detect_s=0.0,
            why="daemon gone, no cleanup: the chair brakes on its own command timeout and holds; "
            "no daemon is left to set a bit (no table row: the responder is the mechanism)",
            finishes=False,
            responder=True,
        ),
        Case(
            name="responder-restart@10",
            required=("CHAIR_SAFE_STATE", "JOYSTICK_STALE", "ENCODER_STALE"),
            stops=True,
            detect_s=b.joy,
            why="motor controller reboots, 0.5 s silent: inputs go stale, it comes back in "
            "SafeState; counters re-synchronise within two frames of each message; the "
            "daemon resumes only through neutral",
            allowed=("IMU_STALE", "ACCEL_STALE", "CHAIR_STATUS_STALE", "FRAMES_REJECTED"),
            primary="CHAIR_SAFE_STATE",
            responder=True,
            max_wrong_sequence=b.resync,
        ),
        Case(
            name="responder-restart@10:2",
            required=("JOYSTICK_STALE", "ENCODER_STALE", "CHAIR_STATUS_STALE"),
            stops=True,
            detect_s=b.joy,
            why="a 2 s reboot: as above; the daemon has re-armed it with Enable=0 before its "
            "first ChairStatus, so SafeState may not be seen",
            allowed=("IMU_STALE", "ACCEL_STALE", "FRAMES_REJECTED", "CHAIR_SAFE_STATE"),
            responder=True,
            max_wrong_sequence=b.resync,
        ),
        Case(
            name="start-deflected",
            required=(),
            stops=True,
            detect_s=0.0,
            why="stick held forward from power-up for 3 s: STARTUP_NOT_NEUTRAL (latched from "
            "power-up) holds the chair until the stick was seen neutral",
            primary="STARTUP_NOT_NEUTRAL",
        ),
        Case(
            name="tick-fuzz",
            required=("NON_FINITE",),
            stops=True,
            detect_s=b.next_frame,
            why="a NaN stick value slipped past the decoder (a decoder defect): controlled stop "
            "from the last valid command",
            primary="NON_FINITE",
        ),
    ]


def build_cases(cfg: Config) -> list[Case]:
    """Every case of the matrix, in the order of its table."""
    b = bounds(cfg)
    cases = [*_input_cases(b), *_sensor_cases(b, cfg.monitor), *_link_cases(b)]
    for kind in E2E_KINDS:
        for message in INPUT_MESSAGES:
            cases.append(_e2e_case(kind, message, b.joy, b.enc, b.imu, b.chair, b.next_frame))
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
    return Case(
        name=name,
        required=("BUS_LOSS",),
        stops=True,
        detect_s=2 * TICK_S,
        why=why,
        allowed=(*STALE_ALL, *BUS_RETURN_CODES),
        primary="BUS_LOSS",
        responder=True,
        max_wrong_sequence=resync,
        after_end=BUS_RETURN_CODES,
    )


def _e2e_case(
    kind: str, message: str, joy: float, enc: float, imu: float, chair: float, first: float
) -> Case:
    name = f"{kind}/{message}@10"
    # wrong-sequence included: the frame after a wrong sequence is the new reference but is
    # rejected too (drivers/can/e2e.py's sync counter), so a counter that keeps jumping gets no
    # frame through and the input goes stale like under the other kinds.
    if message == "Joystick":
        return Case(
            name=name,
            required=("JOYSTICK_E2E_BURST", "FRAMES_REJECTED"),
            stops=True,
            detect_s=first,
            why="every frame rejected past the timeout: E2E burst, latching stop",
            primary="JOYSTICK_E2E_BURST",
        )
    if message == "WheelEncoders":
        return Case(
            name=name,
            required=("ENCODER_E2E_BURST", "FRAMES_REJECTED"),
            stops=True,
            detect_s=first,
            why="every frame rejected past the timeout: E2E burst, latching stop",
            primary="ENCODER_E2E_BURST",
        )
    if message == "ChairStatus":
        return Case(
            name=name,
            required=("FRAMES_REJECTED", "CHAIR_STATUS_STALE"),
            stops=True,
            detect_s=first,
            why="ChairStatus rejected past its timeout: stale, latching stop",
            primary="FRAMES_REJECTED",
        )
    if message == "ImuGyro":
        return Case(
            name=name,
            required=("FRAMES_REJECTED", "IMU_STALE"),
            stops=False,
            detect_s=first,
            why="gyro rejected: stale gyro, odometry-only heading, drives on",
            primary="FRAMES_REJECTED",
        )
    if message == "ImuAccel":
        return Case(
            name=name,
            required=("FRAMES_REJECTED", "ACCEL_STALE"),
            stops=False,
            detect_s=first,
            why="accelerometer rejected: tilt unjudged, speed scaled by tilt_reduce_scale, "
            "drives on",
            primary="FRAMES_REJECTED",
        )
    why = "rejected: drives on; the motor and yaw-rate checks use the encoders' wheel speeds"
    return Case(
        name=name,
        required=("FRAMES_REJECTED",),
        stops=False,
        detect_s=first,
        why=why,
        primary="FRAMES_REJECTED",
    )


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


def _judge_detection(case: Case, out: Outcome, problems: list[str]) -> dict[str, float]:
    """The run's integrity and what it detected: code -> first detection (s after injection)."""
    s = out.summary
    t0 = out.t_inject_s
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
    return detected


def _judge_stop(case: Case, out: Outcome, problems: list[str]) -> dict[str, Any] | None:
    """The stop the case caused (or that it drove on), against its deadline."""
    s = out.summary
    t0, t_end = out.t_inject_s, out.t_cause_end_s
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
    return stop


def _cleared(out: Outcome) -> list[tuple[str, float]]:
    return [
        (f["code"], f["t_s"]) for f in out.summary["faults_cleared"] if f["t_s"] >= out.t_inject_s
    ]


def _judge_recovery(
    case: Case, out: Outcome, detected: dict[str, float], deadband: float, problems: list[str]
) -> float | None:
    """When the last fault of the case cleared (absolute), each clearing judged by its kind."""
    t0, t_end = out.t_inject_s, out.t_cause_end_s
    cleared = _cleared(out)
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
            row = _row_at(out.rows, t_clear)
            if row is None or row[2] > deadband:
                problems.append(f"{code} cleared at {t_clear} s without a neutral stick: {row}")
            if t_clear < t_end - 1e-9 and case.judged_at_rest:
                problems.append(f"{code} cleared at {t_clear} s, before its cause ended")
        elif t_clear > t_end + case.clear_s + 1e-9:
            problems.append(f"{code} cleared at {t_clear} s, later than {case.clear_s} s after")
    return recovered_s


def _judge_start_deflected(
    out: Outcome,
    detected: dict[str, float],
    deadband: float,
    recovered_s: float | None,
    problems: list[str],
) -> float | None:
    """``start-deflected``: no motion, and start-up cleared only with the stick neutral."""
    rows = out.rows
    cleared = _cleared(out)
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
    return recovered_s


def _judge_end(case: Case, out: Outcome, problems: list[str]) -> None:
    """How the drive ended, the killed daemon's silence, the counters' re-synchronisation."""
    s = out.summary
    rows = out.rows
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


def judge(case: Case, out: Outcome, deadband: float) -> Verdict:
    """The case's run against what it must show (``deadband``: the neutral stick's radius)."""
    problems: list[str] = []
    detected = _judge_detection(case, out, problems)
    stop = _judge_stop(case, out, problems)
    recovered_s = _judge_recovery(case, out, detected, deadband, problems)
    if case.name == "start-deflected":
        recovered_s = _judge_start_deflected(out, detected, deadband, recovered_s, problems)
    _judge_end(case, out, problems)
    return Verdict(
        case=case,
        outcome=out,
        problems=problems,
        detected=detected,
        stop=stop,
        recovered_s=recovered_s,
    )


def run_matrix(cases: list[Case], workers: int = 2) -> list[Verdict]:
    """Every case run (``workers`` at a time, in processes) and judged, in the given order."""
    cfg = load_config()
    deadband = cfg.controller.config.stick_deadband
    with ProcessPoolExecutor(workers) as pool:
        outcomes = list(pool.map(run_case, [c.name for c in cases]))
    return [judge(c, o, deadband) for c, o in zip(cases, outcomes, strict=True)]
