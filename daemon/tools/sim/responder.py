"""The simulated WHILL in real time on a real bus: the ``wheelassist responder`` subcommand.

``run_responder`` puts a ``WhillNode`` on any python-can bus (vcan0 or can0 through SocketCAN,
``virtual`` in tests). Node time is the monotonic clock shifted so that the run starts at the
node's current time, so a node built at ``t0_us = 0`` starts at 0 whenever the run begins.

- Frames are read by ``AsyncFrameSource`` (a reader thread; every read has a timeout, every
  failure comes back as a ``BusError``) and handed to ``node.on_frame`` with their read time.
- ``node.poll`` runs at each ``node.next_due_us()``; the due times are points of the node's
  fixed grid, so lateness of one wake-up (asyncio's timer resolution, a busy machine) never
  accumulates into drift. Frames go out through ``FrameSender`` (send failures are counted,
  never raised); how late each burst went out is measured.
- The run ends after ``duration_s``, when ``stop`` is set (SIGTERM/SIGINT in ``main``), or when
  the bus is closed under it; it then returns a ``ResponderSummary``.
- HIL scripting (``daemon.tools.sim.responderfaults``): ``--fault`` injects the chair-side
  faults of ``wheelassist sim``'s catalogue on the run's clock; the daemon's AssistStatus
  fault bits are read as they arrive, each rising bit a raise, and the chair's stop after each
  is timed, so ``--expect-fault`` and ``--fail-on-fault`` are judged as in ``sim``
  (``daemon.tools.sim.expect``).

``main`` is ``wheelassist responder``. Exit codes (``daemon.exitcodes.ExitCode``): 0 ended by
duration or signal with every expectation met, 1 the bus failed during the run, the run
crashed (one line, no traceback), an expectation was not met or the summary could not be
written, 2 usage or configuration error, 3 the bus could not be opened. Human output goes to
stderr; ``--summary-json -`` writes the JSON summary (``schema`` RESPONDER_SUMMARY_SCHEMA) alone
on stdout.
"""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import logging
import math
import signal
import sys
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import can
import numpy as np

from daemon.config.loader import ConfigError
from daemon.config.settings import Config
from daemon.core.faults import Fault
from daemon.exitcodes import ExitCode
from daemon.tools.sim.bounds import MAX_DURATION_S
from daemon.tools.sim.expect import judge
from daemon.tools.sim.faultinject import Action, hooks_from_specs
from daemon.tools.sim.output import list_faults, write_json
from daemon.tools.sim.responderfaults import FaultWatch, ResponderFaults, StopRules
from daemon.tools.sim.routes import RouteFollower, spiral_route, viviani_route
from daemon.tools.sim.stickscript import load_script_csv
from drivers.can.bus import open_bus
from drivers.can.busconfig import BusConfig
from drivers.can.buserror import BusError, BusErrorKind, BusOpenError
from drivers.can.codec import Codec
from drivers.can.sender import FrameSender
from drivers.can.source import AsyncFrameSource, Frame
from drivers.can.stamps import monotonic_us
from drivers.whill_sim.model import WhillModel, WhillParams
from drivers.whill_sim.node import COMMAND_MESSAGE, SafeStateEvent, WhillNode
from drivers.whill_sim.stick import NEUTRAL, JoystickSample, JoystickSource, PoseLike

LOG = logging.getLogger(__name__)

RESPONDER_SUMMARY_SCHEMA = 1
"""The version of the ``wheelassist responder --summary-json`` document (its ``schema`` key):
raised when a key changes meaning or goes away, not when one is added
(docs/simulated-chair.md)."""

MAX_WAIT_S = 0.05
"""Longest single wait for a frame: bounds how soon a set ``stop`` is noticed."""


@dataclass(frozen=True, slots=True)
class SafeStateSummary:
    """A SafeState entry, in seconds from the start of the run."""

    reason: str
    at_s: float
    """When the chair entered SafeState (for a command timeout: when the timeout fired)."""
    last_command_at_s: float | None
    """The last valid WheelCommand before a command timeout."""
    standstill_at_s: float | None
    stop_time_s: float | None
    """Entry to standstill."""
    cleared_at_s: float | None


@dataclass(frozen=True, slots=True)
class ResponderSummary:
    """What a responder run did; ``as_dict`` is the ``--summary-json`` document."""

    ended_by: str
    """``duration``, ``stop`` (signal) or ``bus-closed``."""
    duration_s: float
    distance_m: float
    max_speed_mps: float
    final_x_m: float
    final_y_m: float
    final_psi_rad: float
    final_safe_state: bool
    safe_state_events: tuple[SafeStateSummary, ...]
    commands_accepted: int
    commands_rejected: dict[str, int]
    """By reject reason; only reasons that occurred."""
    frames_received: int
    frames_ignored: int
    frames_sent: dict[str, int]
    """Per message: frames the bus took (failed sends not counted)."""
    send_failures: int
    bus_errors: dict[str, int]
    """By kind; only kinds that occurred."""
    missed_slots: int
    max_send_late_ms: float
    """Latest burst against its due time."""
    mean_send_late_ms: float
    faults_scheduled: list[dict[str, Any]] = dataclasses.field(default_factory=list)
    """Every ``--fault`` of the run, as given."""
    faults_injected: list[dict[str, Any]] = dataclasses.field(default_factory=list)
    """Those whose start time the run reached."""
    foreign_frames_sent: int = 0
    """Frames of a garbage flood the bus took."""
    faults_raised: list[dict[str, Any]] = dataclasses.field(default_factory=list)
    """Each fault bit that rose in the daemon's AssistStatus: code, seconds from the start."""
    faults_active_at_first_status: list[str] = dataclasses.field(default_factory=list)
    """Bits already set in the first AssistStatus heard (raised before the run)."""
    status_frames: int = 0
    """AssistStatus frames heard and accepted (0: no daemon on the bus)."""
    status_frames_rejected: int = 0
    """AssistStatus frames that failed their E2E check (never believed)."""
    schema: int = RESPONDER_SUMMARY_SCHEMA

    @property
    def timeouts(self) -> tuple[SafeStateSummary, ...]:
        return tuple(e for e in self.safe_state_events if e.reason == "command-timeout")

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def _reason_name(event: SafeStateEvent) -> str:
    return event.reason.name.lower().replace("_", "-")


def _summarise_event(event: SafeStateEvent, start_us: int) -> SafeStateSummary:
    def rel(t_us: int | None) -> float | None:
        return None if t_us is None else (t_us - start_us) / 1e6

    stop_us = event.stop_time_us
    return SafeStateSummary(
        reason=_reason_name(event),
        at_s=(event.entered_us - start_us) / 1e6,
        last_command_at_s=rel(event.last_command_us),
        standstill_at_s=rel(event.standstill_us),
        stop_time_s=None if stop_us is None else stop_us / 1e6,
        cleared_at_s=rel(event.cleared_us),
    )


@dataclass(slots=True)
class _RunCounts:
    frames_sent: dict[str, int]
    send_late_max_us: int = 0
    send_late_sum_us: int = 0
    bursts: int = 0
    frames_received: int = 0
    foreign_frames_sent: int = 0
    bus_errors: dict[str, int] = dataclasses.field(default_factory=dict)


@dataclass(slots=True)
class _Run:
    """One run's loop state: the node, the bus's sender and clock offset, the HIL parts."""

    node: WhillNode
    sender: FrameSender
    counts: _RunCounts
    names_by_id: dict[int, str]
    offset_us: int
    """Monotonic clock minus node time."""
    faults: ResponderFaults | None
    watch: FaultWatch | None

    @classmethod
    def start(
        cls,
        node: WhillNode,
        sender: FrameSender,
        faults: ResponderFaults | None,
        watch: FaultWatch | None,
    ) -> _Run:
        """A run starting at the node's current time (the HIL parts told so)."""
        for part in (faults, watch):
            if part is not None:
                part.begin(node.now_us)
        layouts = node.codec.layouts
        return cls(
            node=node,
            sender=sender,
            counts=_RunCounts(frames_sent={name: 0 for name in node.stats.frames_sent}),
            names_by_id={layout.arbitration_id: name for name, layout in layouts.items()},
            offset_us=0,
            faults=faults,
            watch=watch,
        )

    def burst(self, now_us: int, due_us: int) -> None:
        """The node's frames due by ``now_us``, sent; how late they went out, counted."""
        counts = self.counts
        late_us = now_us - due_us
        counts.bursts += 1
        counts.send_late_sum_us += late_us
        counts.send_late_max_us = max(counts.send_late_max_us, late_us)
        for arbitration_id, data in self.node.poll(now_us):
            if self._send(arbitration_id, data, now_us):
                name = self.names_by_id.get(arbitration_id)
                if name in counts.frames_sent:
                    counts.frames_sent[name] += 1
        if self.watch is not None:
            self.watch.observe(self.node.model.truth())

    def _send(self, arbitration_id: int, data: bytes, now_us: int) -> bool:
        error = self.sender.send(arbitration_id, data, timestamp_us=now_us + self.offset_us)
        if error is not None:
            _count(self.counts.bus_errors, error.kind)
        return error is None

    def faults_step(self, now_us: int) -> None:
        """The injected faults' hooks due by now, and any foreign frames they made, sent."""
        if self.faults is None:
            return
        for arbitration_id, data in self.faults.advance(now_us):
            if self._send(arbitration_id, data, now_us):
                self.counts.foreign_frames_sent += 1

    def wait_us(self, now_us: int, due_us: int, end_us: int | None) -> int:
        wait_us = due_us - now_us
        if end_us is not None:
            wait_us = min(wait_us, end_us - now_us)
        wake_us = None if self.faults is None else self.faults.next_wake_us(now_us)
        if wake_us is not None:
            wait_us = min(wait_us, max(0, wake_us - now_us))
        return wait_us

    def deliver(self, item: Frame) -> None:
        """A frame read from the bus: AssistStatus to the watch, the rest to the node."""
        self.counts.frames_received += 1
        t_us = item.t_us - self.offset_us
        flags = {
            "is_extended": item.is_extended,
            "is_remote": item.is_remote,
            "is_error": item.is_error,
        }
        if self.watch is not None and item.arbitration_id == self.watch.status_id:
            self.watch.on_frame(item.data, t_us, self.node.model.truth(), **flags)
            return
        data = item.data
        if self.faults is not None:
            data = self.faults.received(item.arbitration_id, data)
        self.node.on_frame(item.arbitration_id, data, t_us, **flags)


async def run_responder(
    bus: can.BusABC,
    node: WhillNode,
    *,
    duration_s: float | None,
    clock_us: Callable[[], int] = monotonic_us,
    stop: asyncio.Event | None = None,
    bus_config: BusConfig | None = None,
    faults: ResponderFaults | None = None,
    watch: FaultWatch | None = None,
) -> ResponderSummary:
    """Run ``node`` on ``bus`` until ``duration_s`` (None: no limit) or ``stop`` is set.

    ``bus_config`` supplies the reader's and sender's timeouts (``BusConfig()`` defaults).
    ``faults`` injects ``--fault`` on the run's clock; ``watch`` reads the daemon's
    AssistStatus (the bus must deliver it). The bus is not closed here. ValueError for a
    negative or non-finite ``duration_s``.
    """
    if duration_s is not None and not (math.isfinite(duration_s) and duration_s >= 0.0):
        raise ValueError(f"duration_s must be finite and >= 0, got {duration_s!r}")
    config = bus_config if bus_config is not None else BusConfig()
    start_us = node.now_us
    run = _Run.start(node, FrameSender.from_config(bus, config, clock_us=clock_us), faults, watch)
    run.offset_us = clock_us() - start_us
    end_us = None if duration_s is None else start_us + round(duration_s * 1e6)
    ended_by = "duration"
    async with AsyncFrameSource.from_config(bus, config, clock_us=clock_us) as source:
        while True:
            if stop is not None and stop.is_set():
                ended_by = "stop"
                break
            now_us = clock_us() - run.offset_us
            if end_us is not None and now_us >= end_us:
                break
            run.faults_step(now_us)
            due_us = node.next_due_us()
            if due_us <= now_us:
                run.burst(now_us, due_us)
                continue
            item = await source.read(min(run.wait_us(now_us, due_us, end_us) / 1e6, MAX_WAIT_S))
            if item is None:
                continue
            if isinstance(item, BusError):
                _count(run.counts.bus_errors, item.kind)
                if item.kind is BusErrorKind.CLOSED:
                    LOG.error("responder: the bus closed: %s", item.detail)
                    ended_by = "bus-closed"
                    break
                LOG.warning("responder: bus error %s: %s", item.kind, item.detail)
                continue
            run.deliver(item)
    end_at_us = clock_us() - run.offset_us
    node.step(end_at_us)
    if watch is not None:
        watch.finish(end_at_us, node.model.truth())
    return _summary(run, start_us, end_at_us, ended_by)


def _count(table: dict[str, int], kind: BusErrorKind) -> None:
    table[str(kind)] = table.get(str(kind), 0) + 1


def _summary(run: _Run, start_us: int, end_us: int, ended_by: str) -> ResponderSummary:
    node, counts = run.node, run.counts
    truth = node.model.truth()
    stats = node.stats
    watch = run.watch
    return ResponderSummary(
        ended_by=ended_by,
        duration_s=(end_us - start_us) / 1e6,
        distance_m=truth.distance_m,
        max_speed_mps=node.max_speed_mps,
        final_x_m=truth.x_m,
        final_y_m=truth.y_m,
        final_psi_rad=truth.psi_rad,
        final_safe_state=truth.safe_state,
        safe_state_events=tuple(
            _summarise_event(e, start_us) for e in node.events if e.entered_us >= start_us
        ),
        commands_accepted=stats.commands_accepted,
        commands_rejected={str(r): n for r, n in stats.commands_rejected.items() if n},
        frames_received=counts.frames_received,
        frames_ignored=stats.frames_ignored,
        frames_sent=dict(counts.frames_sent),
        send_failures=run.sender.stats.failed,
        bus_errors=dict(counts.bus_errors),
        missed_slots=stats.missed_slots,
        max_send_late_ms=counts.send_late_max_us / 1000.0,
        mean_send_late_ms=(
            counts.send_late_sum_us / counts.bursts / 1000.0 if counts.bursts else 0.0
        ),
        faults_injected=[] if run.faults is None else list(run.faults.faults_injected),
        foreign_frames_sent=counts.foreign_frames_sent,
        faults_raised=[] if watch is None else watch.raised(),
        faults_active_at_first_status=[] if watch is None else watch.active_at_first_status,
        status_frames=0 if watch is None else watch.status_frames,
        status_frames_rejected=0 if watch is None else watch.status_rejected,
    )


# ------------------------------------------------------------------------------ the CLI


class _Neutral:
    """``--route none``: the user never touches the stick."""

    def sample(self, t_us: int, truth: PoseLike) -> JoystickSample:
        return NEUTRAL


def make_joystick(args: argparse.Namespace) -> JoystickSource:
    """``--script`` if given (it wins over ``--route``; ``--stick-interp`` between its rows),
    else the ``--route`` follower."""
    if args.script:
        return load_script_csv(args.script, interp=getattr(args, "stick_interp", "linear"))
    if args.route == "viviani":
        return RouteFollower(viviani_route())
    if args.route == "spiral":
        return RouteFollower(spiral_route())
    if args.route == "none":
        return _Neutral()
    raise ConfigError([f"--route {args.route!r}: expected viviani, spiral or none"])


def load_responder_config(args: argparse.Namespace) -> Config:
    """The configuration (``--config``, ``--set``) with ``--interface`` and ``--channel`` on
    top of its ``bus`` section. The one place the responder reads config: the bus, and the
    limits and tick the stops after a raise are judged by (``--expect-fault``)."""
    from daemon.config.settings import load_config

    config = load_config(args.config, args.overrides or ())
    changes: dict[str, Any] = {}
    if args.interface:
        changes["interface"] = args.interface
    if args.channel:
        changes["channel"] = args.channel
    return dataclasses.replace(config, bus=dataclasses.replace(config.bus, **changes))


def load_bus_config(args: argparse.Namespace) -> BusConfig:
    """The bus settings of ``load_responder_config``."""
    return load_responder_config(args).bus


def _duration(args: argparse.Namespace) -> float | None:
    """``--duration`` again (the parser checks it: ``daemon.cliargs.seconds``), for callers that
    build the namespace themselves."""
    duration = args.duration
    if duration is None:
        return None
    if not (math.isfinite(duration) and 0.0 < duration <= MAX_DURATION_S):
        raise ConfigError(
            [
                f"--duration {duration!r}: expected a finite number of seconds > 0 "
                f"(at most {MAX_DURATION_S:g})"
            ]
        )
    return float(duration)


@dataclass(frozen=True, slots=True)
class _Plan:
    """What the command line asks of a run, checked before the bus is opened."""

    bus: BusConfig
    joystick: JoystickSource
    duration_s: float | None
    hooks: list[tuple[int, Action]]
    specs: list[dict[str, Any]]
    rules: StopRules
    chair: WhillParams


def _plan(args: argparse.Namespace) -> _Plan:
    """ConfigError for anything wrong on the command line or in the configuration."""
    config = load_responder_config(args)
    joystick = make_joystick(args)
    duration_s = _duration(args)
    try:
        hooks, specs = hooks_from_specs(list(args.fault), chair_side_only=True)
    except ValueError as exc:
        raise ConfigError([str(exc)]) from None
    chair = WhillParams()
    rules = StopRules(
        limits=config.limits,
        motor_time_constant_s=config.vehicle.motor_time_constant_s,
        tick_s=1.0 / config.timing.tick_hz,
        brake_decel_mps2=chair.brake_decel_mps2,
        chair_motor_tau_s=chair.motor_tau_s,
    )
    return _Plan(
        bus=config.bus,
        joystick=joystick,
        duration_s=duration_s,
        hooks=hooks,
        specs=specs,
        rules=rules,
        chair=chair,
    )


async def _serve(
    bus: can.BusABC, node: WhillNode, plan: _Plan, watch: FaultWatch
) -> ResponderSummary:
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    installed: list[signal.Signals] = []
    for sig in (signal.SIGTERM, signal.SIGINT):
        try:
            loop.add_signal_handler(sig, stop.set)
            installed.append(sig)
        except (NotImplementedError, RuntimeError, ValueError):
            # Not the main thread, or no signals on this platform: duration or stop only.
            pass
    faults = ResponderFaults(node, plan.hooks) if plan.hooks else None
    try:
        print(
            f"wheelassist responder: running on {plan.bus.interface} {plan.bus.channel}",
            file=sys.stderr,
            flush=True,
        )
        return await run_responder(
            bus,
            node,
            duration_s=plan.duration_s,
            stop=stop,
            bus_config=plan.bus,
            faults=faults,
            watch=watch,
        )
    finally:
        for sig in installed:
            loop.remove_signal_handler(sig)


def main(args: argparse.Namespace) -> int:
    """``wheelassist responder``: the simulated WHILL on ``--interface``/``--channel``."""
    if args.list_faults:
        return list_faults(chair_side_only=True)
    try:
        plan = _plan(args)
    except ConfigError as err:
        for problem in err.problems:
            print(f"wheelassist: config: {problem}", file=sys.stderr)
        return ExitCode.CONFIG
    codec = Codec.from_dbc()
    model = WhillModel(plan.chair, rng=np.random.default_rng(args.seed))
    node = WhillNode(model, plan.joystick, codec)
    watch = FaultWatch(codec, plan.rules)
    try:
        bus = open_bus(
            plan.bus, receive_ids=[codec.arbitration_id(COMMAND_MESSAGE), watch.status_id]
        )
    except BusOpenError as err:
        print(f"wheelassist: {err}", file=sys.stderr)
        return ExitCode.BUS
    try:
        summary = asyncio.run(_serve(bus, node, plan, watch))
    except Exception as exc:  # a defect, not the user's: one line, no traceback
        print(f"wheelassist responder: crashed: {type(exc).__name__}: {exc}", file=sys.stderr)
        return ExitCode.FAILURE
    finally:
        bus.shutdown()
    summary = dataclasses.replace(summary, faults_scheduled=plan.specs)
    return _report(args, summary, watch)


def _report(args: argparse.Namespace, summary: ResponderSummary, watch: FaultWatch) -> int:
    """The run's line and expectations on stderr, the summary JSON; the exit status."""
    expected = [Fault[name] for name in args.expect_fault]
    expectations = judge(expected, args.fail_on_fault, watch.raises())
    document = {**summary.as_dict(), "expectations": expectations.as_dict()}
    print(
        "wheelassist responder: {ended_by} after {duration_s:.2f} s, {distance_m:.2f} m, "
        "{commands_accepted} commands, {n} SafeState events, faults raised: {raised}".format(
            n=len(summary.safe_state_events),
            raised=", ".join(f"{f['code']}@{f['t_s']}s" for f in summary.faults_raised) or "none",
            **document,
        ),
        file=sys.stderr,
    )
    if summary.status_frames == 0:
        print("wheelassist responder: no AssistStatus heard from a daemon", file=sys.stderr)
    for line in expectations.failures():
        print(f"wheelassist responder: expectation failed: {line}", file=sys.stderr)
    status = ExitCode.OK
    if summary.ended_by == "bus-closed":
        status = ExitCode.FAILURE
    elif not expectations.ok:
        status = ExitCode.EXPECTATION
    if args.summary_json and not write_json(
        args.summary_json, document, "responder", sort_keys=True
    ):
        status = ExitCode.FAILURE
    return int(status)


__all__ = [
    "RESPONDER_SUMMARY_SCHEMA",
    "ResponderSummary",
    "SafeStateSummary",
    "load_bus_config",
    "load_responder_config",
    "load_script_csv",
    "main",
    "make_joystick",
    "run_responder",
]
