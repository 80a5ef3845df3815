"""The daemon and the simulated WHILL on one virtual CAN bus, on simulated (or real) time.

Both sides talk through python-can's ``virtual`` interface (two ``Bus`` objects on one private
channel, ``preserve_timestamps=True`` so the frames keep the simulated receive time), so every
frame really is encoded, put on a bus, received, E2E-checked and decoded. The daemon side is
``daemon.protocol.framed.DaemonCore``, the same core the service runs; the chair side is
``drivers.whill_sim.node.WhillNode``. Time advances event by event (the chair's frame schedule
and the daemon's tick schedule), so a run is deterministic and as fast as the machine allows;
``realtime=True`` paces the same loop on the wall clock.

Besides driving, the simulation is the test bench: every sent command is checked again by
``safety.violations`` (through the tick's monitor), every stop is timed from its detection to
the chair's true standstill and compared with its deadline (controller-notes.md choice 5; one
still running when the run ends is ``unfinished`` until its deadline has passed, then late),
and the summary has the keys the CLI's ``--summary-json`` promises. Each raise of a latching
fault is timed the same way on its own (``SimResult.fault_stops``: the chair at rest within the
deadline of a stop from the state at that raise), which is what ``--expect-fault`` judges.
"""

from __future__ import annotations

import itertools
import time
import uuid
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any, Protocol

import can

from daemon.config.settings import Config
from daemon.core.faults import Fault
from daemon.core.safety import EnvelopeLimit, brake_deadline_s, stop_deadline_s
from daemon.core.tick import Mode
from daemon.protocol.framed import START_FRESH, DaemonCore, LogKind, TickFrames, fault_names
from daemon.tools.sim.expect import STOP_IN_TIME, STOP_LATE, STOP_UNFINISHED, FaultRaise
from daemon.tools.sim.routes import Route, RouteFollower, spiral_route, viviani_route
from drivers.can.codec import Codec
from drivers.whill_sim.model import WhillModel, WhillParams
from drivers.whill_sim.node import WhillNode
from drivers.whill_sim.stick import JoystickSource

STANDSTILL_MPS = 0.01
STANDSTILL_RADPS = 0.02
TICK_PHASE_US = 3_000  # daemon ticks sit 3 ms after the chair's 10 ms frame burst
SIM_SUMMARY_SCHEMA = 1
"""The version of the ``wheelassist sim --summary-json`` document (its ``schema`` key): raised
when a key changes meaning or goes away, not when one is added (docs/simulated-chair.md)."""
_channel_ids = itertools.count()


class FrameRecorder(Protocol):
    def record(self, msg: can.Message) -> None: ...

    def close(self) -> None: ...


@dataclass(slots=True)
class StopRecord:
    """One controlled stop (or the chair's own brake), detection to true standstill."""

    cause: str
    t_detect_us: int
    speed_mps: float
    deadline_ms: float
    t_standstill_us: int | None = None

    @property
    def latency_ms(self) -> float | None:
        if self.t_standstill_us is None:
            return None
        return (self.t_standstill_us - self.t_detect_us) / 1000.0

    def status(self, end_us: int) -> str:
        """``in-time``, ``late``, or ``unfinished``: still running when the run ended at
        ``end_us`` with its deadline not yet reached (it could still make it; a run cut short
        by ``--duration`` proves nothing either way). One past its deadline is late, at
        standstill or not."""
        latency_ms = self.latency_ms
        if latency_ms is None:
            if (end_us - self.t_detect_us) / 1000.0 <= self.deadline_ms:
                return STOP_UNFINISHED
            return STOP_LATE
        return STOP_LATE if latency_ms > self.deadline_ms else STOP_IN_TIME


@dataclass(slots=True)
class SimResult:
    """Everything a run measured; ``summary()`` is the ``--summary-json`` document."""

    duration_s: float = 0.0
    finished: bool = False
    distance_m: float = 0.0
    max_speed_mps: float = 0.0
    max_yaw_rate_radps: float = 0.0
    max_lateral_accel_mps2: float = 0.0
    commands_sent: int = 0
    limit_violations: int = 0
    envelope_clips: int = 0
    faults_detected: list[dict[str, Any]] = field(default_factory=list)
    faults_cleared: list[dict[str, Any]] = field(default_factory=list)
    stops: list[StopRecord] = field(default_factory=list)
    frames_rejected: dict[str, int] = field(default_factory=dict)
    frames_lost: int = 0
    responder_timeouts: int = 0
    modes_seen: list[str] = field(default_factory=list)
    crashed: bool = False
    shutdown_done_s: float | None = None
    faults_scheduled: list[dict[str, Any]] = field(default_factory=list)
    """Every ``--fault`` of the run, as given (``faultinject.hooks_from_specs``)."""
    faults_injected: list[dict[str, Any]] = field(default_factory=list)
    """Those whose start time the run reached (listed by the fault's start hook)."""
    fault_stops: list[StopRecord] = field(default_factory=list)
    """One per raise of a latching fault, its cause the fault: the chair at rest within the
    deadline of a stop from that moment (at rest already: latency 0)."""
    trace: list[tuple[float, ...]] = field(default_factory=list)
    end_us: int = 0
    """Simulated time at which the run ended (crashed or not)."""
    ticks: int = 0
    """Ticks the daemon ran (a stalled or killed daemon runs none)."""
    ticks_driving: int = 0
    """Of those, the ticks that drove: mode ASSIST or USER_ONLY and no controlled stop under
    way (``driving_tick``), so not the start-up wait, a stop, a fault or the shutdown."""
    clip_ticks: dict[str, int] = field(default_factory=lambda: _limit_counts())
    """Per ``EnvelopeLimit`` value: the ticks on which the gate clipped that limit. A tick can
    clip several, so the counts add up to at least ``envelope_clips`` (ticks with any clip)."""
    clip_ticks_driving: dict[str, int] = field(default_factory=lambda: _limit_counts())
    """The same over the driving ticks only (``ticks_driving``)."""

    def _stops_with(self, status: str) -> int:
        return sum(1 for s in self.stops if s.status(self.end_us) == status)

    @property
    def stops_late(self) -> int:
        return self._stops_with(STOP_LATE)

    @property
    def stops_unfinished(self) -> int:
        return self._stops_with(STOP_UNFINISHED)

    @property
    def faults_not_reached(self) -> list[dict[str, Any]]:
        """Scheduled faults the run ended before (e.g. ``tilt@50`` in a 10 s drive)."""
        pending = list(self.faults_injected)
        missing = []
        for spec in self.faults_scheduled:
            if spec in pending:
                pending.remove(spec)
            else:
                missing.append(spec)
        return missing

    def fault_raises(self) -> list[FaultRaise]:
        """Every fault raised, with its stop for a latching one (``--expect-fault``)."""
        # Keyed as faults_detected is written (``_tick``: the time rounded to the ms).
        records = {(r.cause, round(r.t_detect_us / 1e6, 3)): r for r in self.fault_stops}
        raises = []
        for f in self.faults_detected:
            fault = Fault[f["code"]]
            record = records.get((fault.name, f["t_s"]))
            if record is None:
                raises.append(FaultRaise(fault=fault, t_s=f["t_s"]))
                continue
            raises.append(
                FaultRaise(
                    fault=fault,
                    t_s=f["t_s"],
                    stop=record.status(self.end_us),
                    latency_ms=record.latency_ms,
                    deadline_ms=record.deadline_ms,
                )
            )
        return raises

    def summary(self) -> dict[str, Any]:
        return {
            "schema": SIM_SUMMARY_SCHEMA,
            "duration_s": round(self.duration_s, 3),
            "finished": self.finished,
            "distance_m": round(self.distance_m, 3),
            "max_speed_mps": round(self.max_speed_mps, 4),
            "max_yaw_rate_radps": round(self.max_yaw_rate_radps, 4),
            "max_lateral_accel_mps2": round(self.max_lateral_accel_mps2, 4),
            "commands_sent": self.commands_sent,
            "limit_violations": self.limit_violations,
            "envelope_clips": self.envelope_clips,
            "faults_detected": self.faults_detected,
            "faults_cleared": self.faults_cleared,
            "stop_latency_ms": [
                None if s.latency_ms is None else round(s.latency_ms, 1) for s in self.stops
            ],
            "stops": [
                {
                    "cause": s.cause,
                    "t_s": round(s.t_detect_us / 1e6, 3),
                    "speed_mps": round(s.speed_mps, 3),
                    "latency_ms": None if s.latency_ms is None else round(s.latency_ms, 1),
                    "deadline_ms": round(s.deadline_ms, 1),
                    "status": s.status(self.end_us),
                }
                for s in self.stops
            ],
            "stops_late": self.stops_late,
            "stops_unfinished": self.stops_unfinished,
            "frames_rejected": self.frames_rejected,
            "frames_lost": self.frames_lost,
            "responder_timeouts": self.responder_timeouts,
            "faults_injected": self.faults_injected,
            "faults_not_reached": self.faults_not_reached,
            "crashed": self.crashed,
            "shutdown_done_s": self.shutdown_done_s,
            "ticks": self.ticks,
            "ticks_driving": self.ticks_driving,
            "clip_ticks": dict(self.clip_ticks),
            "clip_ticks_driving": dict(self.clip_ticks_driving),
        }


def _limit_counts() -> dict[str, int]:
    """A zero count per envelope limit, in the enum's order (a stable summary schema)."""
    return {limit.value: 0 for limit in EnvelopeLimit}


def driving_tick(mode: Mode, *, stopping: bool) -> bool:
    """A tick that drives the chair on the user's stick: ASSIST or USER_ONLY with no
    controlled stop under way. Start-up (WAITING_NEUTRAL), a centred-stick stop, a fault and
    the shutdown are not: their clips are the stop ramp's own, not the driving envelope's."""
    return mode_is_driving(mode) and not stopping


Hook = Callable[["Simulation", int], None]
StepHook = Callable[[int], None]


def _message(t_us: int, arbitration_id: int, data: bytes, *, rx: bool) -> can.Message:
    return can.Message(
        timestamp=t_us / 1e6,
        arbitration_id=arbitration_id,
        data=data,
        is_extended_id=False,
        is_rx=rx,
        channel=0,
    )


def make_route(name: str) -> Route:
    if name == "viviani":
        return viviani_route()
    if name == "spiral":
        return spiral_route()
    raise ValueError(f"unknown route {name!r} (viviani, spiral)")


class Simulation:
    """One drive: ``run()`` until the route is done (and the chair stopped) or ``duration_s``."""

    def __init__(
        self,
        cfg: Config,
        joystick: JoystickSource,
        *,
        whill: WhillParams | None = None,
        seed: int = 1,
        duration_s: float | None = None,
        realtime: bool = False,
        recorder: FrameRecorder | None = None,
        hooks: Iterable[tuple[int, Hook]] = (),
        status: Callable[[str], None] | None = None,
        status_interval_s: float = 0.5,
        keep_trace: bool = False,
    ) -> None:
        import numpy as np

        self.cfg = cfg
        self.codec = Codec.from_dbc()
        self.core = DaemonCore(cfg.tick_settings(), self.codec)
        self.model = WhillModel(whill, rng=np.random.default_rng(seed))
        self.joystick = joystick
        self.node = WhillNode(self.model, joystick, self.codec)
        channel = f"wheelassist-sim-{uuid.uuid4().hex[:8]}-{next(_channel_ids)}"
        self.daemon_bus = can.Bus(interface="virtual", channel=channel, preserve_timestamps=True)
        self.chair_bus = can.Bus(interface="virtual", channel=channel, preserve_timestamps=True)
        self.duration_us = None if duration_s is None else round(duration_s * 1e6)
        self.realtime = realtime
        self.recorder = recorder
        self.hooks = sorted(hooks, key=lambda h: h[0])
        self.status = status
        self.status_interval_us = round(status_interval_s * 1e6)
        self.keep_trace = keep_trace
        self.period_us = round(1e6 / cfg.timing.tick_hz)
        self.result = SimResult()
        self.now_us = 0
        self.daemon_alive = True  # False: daemon-kill (no ticks, no cleanup)
        self.daemon_stalled_until_us = 0  # daemon-stall: ticks skipped until then
        self.bus_ok = True
        self.bus_cut = False  # bus-off / interface-down: nothing crosses the daemon's port
        self.corrupt_daemon_tx = False  # bad-command-frames: WheelCommand CRCs broken on the wire
        self.end_at_us: int | None = None
        self.shutdown_requested = False  # SIGTERM: controlled stop, Enable = 0, then the end
        self.step_hooks: dict[str, StepHook] = {}
        self._stop_open: StopRecord | None = None
        self._fault_stops_open: list[StopRecord] = []
        self._was_stopping = False
        self._responder_safe = False
        self._prev_truth_v = 0.0

    # -------------------------------------------------------------------------- running

    def run(self) -> SimResult:
        """The drive; on an exception the result still holds what was measured up to it."""
        try:
            self.record_start()
            self._run()
        finally:
            self._collect()
            self.daemon_bus.shutdown()
            self.chair_bus.shutdown()
            if self.recorder is not None:
                self.recorder.close()
        return self.result

    def _run(self) -> None:
        next_tick_us = TICK_PHASE_US
        next_status_us = 0
        hooks = list(self.hooks)
        wall_start = time.monotonic()
        settle_until_us: int | None = None
        while True:
            t = min(self.node.next_due_us(), next_tick_us)
            if self.duration_us is not None and t > self.duration_us:
                break
            if self.end_at_us is not None and t > self.end_at_us:
                break
            if self.realtime:
                lag = t / 1e6 - (time.monotonic() - wall_start)
                if lag > 0:
                    time.sleep(lag)
            self.now_us = t
            while hooks and hooks[0][0] <= t:
                hooks.pop(0)[1](self, t)
            for hook in list(self.step_hooks.values()):
                hook(t)
            if self.node.next_due_us() <= t:
                for arb, data in self.node.poll(t):
                    self.chair_bus.send(
                        can.Message(
                            timestamp=t / 1e6, arbitration_id=arb, data=data, is_extended_id=False
                        )
                    )
            running = self.daemon_alive and t >= self.daemon_stalled_until_us
            if running:
                # A stalled or killed daemon reads nothing: frames wait in the bus queue.
                self._drain_daemon_side()
            if next_tick_us <= t:
                next_tick_us += self.period_us
                if running:
                    self._tick(t)
                self._drain_chair_side()
                self._observe(t)
            if self.status is not None and t >= next_status_us:
                next_status_us = t + self.status_interval_us
                self.status(self.status_line())
            if self._route_done():
                if settle_until_us is None:
                    settle_until_us = t + 1_000_000
                elif t >= settle_until_us and self._standstill():
                    self.result.finished = True
                    break

    def _collect(self) -> None:
        """The run's totals into the result, at its end or at a crash."""
        self.result.end_us = self.now_us
        self.result.duration_s = self.now_us / 1e6
        rx = self.core.receiver.stats
        self.result.frames_rejected = {
            str(reason): count for reason, count in rx.rejected.items() if count
        }
        self.result.frames_lost = rx.lost_total
        self.result.limit_violations = self.core.state.limit_violations
        self.result.envelope_clips = self.core.state.envelope_clips
        self.result.responder_timeouts = self.model.truth().timeouts

    def _route_done(self) -> bool:
        finished = getattr(self.joystick, "finished", None)
        if finished is None:
            return False
        return bool(finished() if callable(finished) else finished)

    def _standstill(self) -> bool:
        tr = self.model.truth()
        return abs(tr.v_mps) < STANDSTILL_MPS and abs(tr.omega_radps) < STANDSTILL_RADPS

    @property
    def faults_injected(self) -> list[dict[str, Any]]:
        """The result's list of the faults injected so far (``faultinject.ChairSide``)."""
        return self.result.faults_injected

    def record_start(self) -> None:
        if self.recorder is not None:
            arb, data = self.core.log_event(LogKind.DAEMON_START, START_FRESH, 0.0)
            self.recorder.record(_message(0, arb, data, rx=False))

    def inject_foreign(self, t_us: int, arbitration_id: int, data: bytes) -> None:
        """A frame from another node on the bus (garbage flood), towards the daemon."""
        self.chair_bus.send(
            can.Message(
                timestamp=t_us / 1e6,
                arbitration_id=arbitration_id,
                data=data,
                is_extended_id=False,
                dlc=len(data),
            )
        )

    def _drain_daemon_side(self) -> None:
        while (msg := self.daemon_bus.recv(timeout=0)) is not None:
            if self.bus_cut:
                continue
            if self.recorder is not None:
                self.recorder.record(msg)
            self.core.on_frame(
                msg.arbitration_id,
                msg.data,
                round(msg.timestamp * 1e6),
                is_extended=msg.is_extended_id,
                is_remote=msg.is_remote_frame,
                is_error=msg.is_error_frame,
            )

    def _drain_chair_side(self) -> None:
        while (msg := self.chair_bus.recv(timeout=0)) is not None:
            self.node.on_frame(
                msg.arbitration_id,
                msg.data,
                round(msg.timestamp * 1e6),
                is_extended=msg.is_extended_id,
                is_remote=msg.is_remote_frame,
                is_error=msg.is_error_frame,
            )

    def _send_daemon(self, t_us: int, tf: TickFrames) -> None:
        if self.recorder is not None:
            for arb, data in tf.records:
                self.recorder.record(_message(t_us, arb, data, rx=False))
        if self.bus_cut:
            return
        wheel_id = self.codec.arbitration_id("WheelCommand")
        for arb, data in tf.send:
            if self.corrupt_daemon_tx and arb == wheel_id:
                bad = bytearray(data)
                bad[7] ^= 0x5A
                data = bytes(bad)
            self.daemon_bus.send(_message(t_us, arb, data, rx=False))

    def _tick(self, t_us: int) -> None:
        tf: TickFrames = self.core.run_tick(
            t_us, bus_ok=self.bus_ok, shutdown=self.shutdown_requested
        )
        out = tf.output
        if out.shutdown_done and self.result.shutdown_done_s is None:
            self.result.shutdown_done_s = t_us / 1e6
            self.daemon_alive = False  # the process exits after its last frame
            self.end_at_us = t_us + 300_000
        self._send_daemon(t_us, tf)
        if tf.send and not self.bus_cut:
            self.result.commands_sent += 1
        t_s = round(t_us / 1e6, 3)
        for f in out.raised:
            self.result.faults_detected.append({"code": f.name, "t_s": t_s})
        for f in out.cleared:
            self.result.faults_cleared.append({"code": f.name, "t_s": t_s})
        name = out.mode.name
        if not self.result.modes_seen or self.result.modes_seen[-1] != name:
            self.result.modes_seen.append(name)
        self._track_daemon_stop(t_us, out.stopping, out.raised)
        self._track_fault_stops(t_us, out.raised)
        self._count_clips(out.mode, out.stopping, out.clips)

    def _count_clips(self, mode: Mode, stopping: bool, clips: frozenset[EnvelopeLimit]) -> None:
        """The envelope's share of this tick (``SimResult.clip_ticks``, ``clip_ticks_driving``)."""
        res = self.result
        res.ticks += 1
        driving = driving_tick(mode, stopping=stopping)
        res.ticks_driving += int(driving)
        for limit in clips:
            res.clip_ticks[limit.value] += 1
            if driving:
                res.clip_ticks_driving[limit.value] += 1

    # ------------------------------------------------------------------------ observing

    def _track_daemon_stop(self, t_us: int, stopping: bool, raised: tuple[Fault, ...]) -> None:
        rising = stopping and not self._was_stopping
        self._was_stopping = stopping
        if not rising or self._stop_open is not None:
            return
        if self._standstill():
            return
        cause = raised[0].name if raised else "stick-neutral-or-shutdown"
        deadline_ms = self._stop_deadline_ms(brakes=any(f.brakes for f in raised))
        self._open_stop(StopRecord(cause, t_us, self.model.truth().v_mps, deadline_ms))

    def _stop_deadline_ms(self, *, brakes: bool) -> float:
        """The deadline of a stop starting now (controller-notes.md choice 5)."""
        tr = self.model.truth()
        if brakes:
            # A braking fault sends Enable = 0 at once: the motor controller's brake stops the
            # chair, not the controlled stop (which the gate, left at rest, would time at
            # almost nothing). Its deadline is the brake's without the 100 ms of silence the
            # chair waits for on its own, plus the tick that sent it.
            p = self.model.params
            deadline_s = (
                abs(tr.v_mps) / p.brake_decel_mps2 + 3.0 * p.motor_tau_s + self.period_us / 1e6
            )
            return deadline_s * 1000.0
        st = self.core.state.gate
        limits = self.core.state.cache.limits or self.cfg.limits
        deadline_s = stop_deadline_s(
            st.command.v_mps,
            limits,
            self.cfg.vehicle.motor_time_constant_s,
            self.period_us / 1e6,
            yaw_rate_radps=st.command.omega_radps,
            accel_mps2=st.accel_mps2,
            alpha_radps2=st.alpha_radps2,
        )
        return deadline_s * 1000.0

    def _track_fault_stops(self, t_us: int, raised: tuple[Fault, ...]) -> None:
        """A stop record per latching fault raised now, for ``--expect-fault``."""
        for fault in raised:
            if not fault.latching:
                continue
            at_rest = self._standstill()
            record = StopRecord(
                fault.name,
                t_us,
                self.model.truth().v_mps,
                self._stop_deadline_ms(brakes=fault.brakes),
                t_standstill_us=t_us if at_rest else None,
            )
            self.result.fault_stops.append(record)
            if not at_rest:
                self._fault_stops_open.append(record)

    def _open_stop(self, record: StopRecord) -> None:
        self._stop_open = record
        self.result.stops.append(record)

    def _observe(self, t_us: int) -> None:
        tr = self.model.truth()
        res = self.result
        res.distance_m = tr.distance_m
        res.max_speed_mps = max(res.max_speed_mps, abs(tr.v_mps))
        res.max_yaw_rate_radps = max(res.max_yaw_rate_radps, abs(tr.omega_radps))
        res.max_lateral_accel_mps2 = max(res.max_lateral_accel_mps2, abs(tr.v_mps * tr.omega_radps))
        newly_safe = tr.safe_state and not self._responder_safe
        if newly_safe and self._stop_open is None and abs(tr.v_mps) >= STANDSTILL_MPS:
            # The motor controller braked on its own: its own deadline, counted from the
            # last valid command (it waits 100 ms of silence before it brakes).
            p = self.model.params
            deadline_s = brake_deadline_s(self._prev_truth_v, p.brake_decel_mps2, p.motor_tau_s)
            t0 = t_us - round(p.command_timeout_s * 1e6)
            self._open_stop(StopRecord("RESPONDER_TIMEOUT", t0, tr.v_mps, deadline_s * 1e3))
        self._responder_safe = tr.safe_state
        if self._standstill():
            if self._stop_open is not None:
                self._stop_open.t_standstill_us = t_us
                self._stop_open = None
            for record in self._fault_stops_open:
                record.t_standstill_us = t_us
            self._fault_stops_open.clear()
        self._prev_truth_v = tr.v_mps
        if self.keep_trace:
            out = self.core.last_output
            j = self.core.state.joystick
            res.trace.append(
                (
                    t_us / 1e6,
                    tr.x_m,
                    tr.y_m,
                    tr.psi_rad,
                    tr.v_mps,
                    tr.omega_radps,
                    j.forward if j is not None else 0.0,
                    j.side if j is not None else 0.0,
                    float(out.mode) if out is not None else -1.0,
                )
            )

    def status_line(self) -> str:
        tr = self.model.truth()
        out = self.core.last_output
        mode = out.mode.name if out is not None else "-"
        faults = ",".join(fault_names(out.fault_bits)) if out is not None else ""
        return (
            f"t={self.now_us / 1e6:7.2f}s  v={tr.v_mps:+.2f} m/s  "
            f"w={tr.omega_radps:+.2f} rad/s  mode={mode:<15} "
            f"dist={tr.distance_m:6.1f} m  faults={faults or '-'}"
        )


def route_simulation(
    cfg: Config,
    *,
    route: str = "viviani",
    route_points: Route | None = None,
    **kwargs: Any,
) -> Simulation:
    points = route_points if route_points is not None else make_route(route)
    return Simulation(cfg, RouteFollower(points), **kwargs)


def mode_is_driving(mode: Mode) -> bool:
    return mode in (Mode.ASSIST, Mode.USER_ONLY)
