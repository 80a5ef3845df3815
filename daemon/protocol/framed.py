"""The daemon's frame-level core: E2E-checked frames in, ``tick`` decisions out as frames.

``DaemonCore`` is what the service's asyncio loop, the one-process simulator and log replay
all drive, so that every one of them runs the very same decision path:

    on_frame(...)   every received frame, in arrival order (Receiver: DLC, CRC, counter,
                    range, redundant channels); the verdicts queue up for the next tick
    run_tick(now)   ``daemon.core.tick.tick`` on the queued verdicts, then the frames to send:
                    one ``WheelCommand``, and ``AssistStatus``/``AssistState`` when due

It does no I/O and reads no clock; the caller sends the frames and reports whether the bus
is usable (``bus_ok``), and records what it likes (``recorded`` gives LogEvent frames for the
events no bus frame carries).
"""

from __future__ import annotations

import enum
from collections.abc import Sequence
from dataclasses import dataclass

from daemon.core.faults import Fault
from daemon.core.frames import Decoded, Rejected
from daemon.core.tick import (
    DaemonState,
    Reload,
    Settings,
    TickInputs,
    TickOutput,
    initial_state,
    tick,
)
from drivers.can.codec import Codec
from drivers.can.receiver import Receiver
from drivers.can.transmitter import Transmitter

CHAIR_MESSAGES = ("Joystick", "WheelEncoders", "WheelSpeeds", "ImuGyro", "ImuAccel", "ChairStatus")


class LogKind(enum.IntEnum):
    """``LogEvent.Kind`` (see the DBC's value table)."""

    DAEMON_START = 0
    CONFIG_RELOAD = 1
    COMMAND_NOT_SENT = 2
    FAULT_RAISED = 3
    FAULT_CLEARED = 4
    SHUTDOWN = 5
    RECORDING_GAP = (
        6  # written by the black-box recorder, not by DaemonCore (daemon.runtime.blackbox)
    )


# LogEvent codes that replay acts on (the recording's own protocol, see daemon.tools.replay.run).
START_FRESH = 0  # DAEMON_START: a new daemon state
START_RECEIVER_RESET = 1  # DAEMON_START: the bus was reopened, counters taken afresh
NOT_SENT_BUS_DOWN = 1  # COMMAND_NOT_SENT: the tick ran with bus_ok = False, nothing was sent
NOT_SENT_SEND_FAILED = 2  # COMMAND_NOT_SENT: the send of this tick's command failed
RELOAD_NO_PROFILE = 0xFFFF  # CONFIG_RELOAD Code when the reload names no profile
# RECORDING_GAP: Code = frames lost (this many or more at the maximum), Value = seconds from the
# first to the last lost frame rounded up to 0.1 (that long or longer at the maximum); its
# Counter is the recorder's own sequence, outside the daemon's LogEvent sequence (the DBC).
GAP_FRAMES_MAX = 0xFFFF
GAP_SPAN_MAX_S = 3276.7


@dataclass(frozen=True, slots=True)
class TickFrames:
    """One tick's result and its frames, (arbitration_id, data) each.

    ``send``: what goes on the bus, the WheelCommand first (nothing while the bus is down).
    ``records``: what the recording gets, in this order: the LogEvents of the tick (a config
    reload before anything else, so replay applies it to the same tick), then the tick's
    marker (its WheelCommand, or while the bus is down a COMMAND_NOT_SENT LogEvent), then the
    status frames. Replay relies on exactly this order.
    """

    output: TickOutput
    wheel_command: tuple[int, bytes]
    status: tuple[tuple[int, bytes], ...]
    log_events: tuple[tuple[int, bytes], ...]
    send: tuple[tuple[int, bytes], ...]
    records: tuple[tuple[int, bytes], ...]


class DaemonCore:
    """Receiver + tick state + transmitter: one daemon, independent of transport and clock."""

    def __init__(self, settings: Settings, codec: Codec | None = None) -> None:
        self.codec = codec if codec is not None else Codec.from_dbc()
        self.settings = settings
        self.receiver = Receiver(
            self.codec,
            accept=CHAIR_MESSAGES,
            max_gap=settings.timing.max_counter_gap,
            sync_steps=settings.timing.counter_sync_steps,
        )
        self.transmitter = Transmitter(self.codec)
        self.state: DaemonState = initial_state(settings)
        self._pending: list[Decoded | Rejected] = []
        self._reload: Reload | None = None
        self.last_output: TickOutput | None = None
        self._shutdown_logged = False
        self.commands_built = 0

    @property
    def receive_ids(self) -> frozenset[int]:
        return self.receiver.accepted_ids

    def on_frame(
        self,
        arbitration_id: int,
        data: bytes | bytearray,
        t_us: int,
        *,
        is_extended: bool = False,
        is_remote: bool = False,
        is_error: bool = False,
    ) -> Decoded | Rejected:
        verdict = self.receiver.receive(
            arbitration_id,
            data,
            t_us,
            is_extended=is_extended,
            is_remote=is_remote,
            is_error=is_error,
        )
        self._pending.append(verdict)
        return verdict

    def request_reload(self, n: float | None = None, profile: int | None = None) -> None:
        """Apply a live change at the next tick (the only ones allowed without a restart).

        n is taken to 0.1, the resolution it has on the bus (``AssistStatus.Reliance``) and in
        the recording, so that a replay of the reload applies exactly the same value.
        """
        n_stepped = None if n is None else round(n * 10.0) / 10.0
        self._reload = Reload(n=n_stepped, profile=profile)

    def peer_restarted(self) -> tuple[int, bytes]:
        """Take the next frames as counter references (the bus was reopened); returns the
        LogEvent to record so that replay resets at the same point."""
        self.receiver.reset()
        return self.log_event(LogKind.DAEMON_START, START_RECEIVER_RESET, 0.0)

    def schedule_status(self, due_us: int) -> None:
        """Make the next ``AssistStatus``/``AssistState`` due at ``due_us`` (replay follows a
        log's status phase with it, as mid-drive the schedule's own phase is unknown)."""
        self.state.schedule.next_status_us = due_us

    def run_tick(self, now_us: int, *, bus_ok: bool = True, shutdown: bool = False) -> TickFrames:
        events: Sequence[Decoded | Rejected] = self._pending
        self._pending = []
        reload, self._reload = self._reload, None
        out = tick(
            self.state,
            TickInputs(events=events, bus_ok=bus_ok, reload=reload, shutdown=shutdown),
            now_us,
        )
        self.last_output = out
        wheel = self.transmitter.next_frame(
            "WheelCommand",
            {
                "LeftWheelSpeed": _clip16(out.left_radps),
                "RightWheelSpeed": _clip16(out.right_radps),
                "Enable": 1 if out.enable else 0,
            },
        )
        self.commands_built += 1
        status: tuple[tuple[int, bytes], ...] = ()
        if out.status_due:
            status = (
                self.transmitter.next_frame("AssistStatus", out.assist_status()),
                self.transmitter.next_frame("AssistState", out.assist_state()),
            )
        logs: list[tuple[int, bytes]] = []
        if shutdown and not self._shutdown_logged:
            # No bus frame says a stop was requested: replay needs it to follow the stop.
            self._shutdown_logged = True
            logs.append(self.log_event(LogKind.SHUTDOWN, 0, 0.0))
        if reload is not None:
            # The request itself, not the state after the tick (a button press in the same
            # tick would otherwise replay one profile step off).
            code = RELOAD_NO_PROFILE if reload.profile is None else reload.profile
            logs.append(self.log_event(LogKind.CONFIG_RELOAD, code, reload.n or 0.0))
        for f in out.raised:
            logs.append(self.log_event(LogKind.FAULT_RAISED, int(f), 0.0))
        for f in out.cleared:
            logs.append(self.log_event(LogKind.FAULT_CLEARED, int(f), 0.0))
        if bus_ok:
            send: tuple[tuple[int, bytes], ...] = (wheel, *status)
            marker = wheel
        else:
            # Bus loss: stop commanding; the tick is still recorded, so replay can follow it.
            send = ()
            marker = self.log_event(LogKind.COMMAND_NOT_SENT, NOT_SENT_BUS_DOWN, 0.0)
        records = (*logs, marker, *(status if bus_ok else ()))
        return TickFrames(
            output=out,
            wheel_command=wheel,
            status=status,
            log_events=tuple(logs),
            send=send,
            records=records,
        )

    def log_event(self, kind: LogKind, code: int, value: float) -> tuple[int, bytes]:
        """A ``LogEvent`` frame for the recording (never sent on the bus)."""
        v = max(-3276.7, min(3276.7, value))
        return self.transmitter.next_frame(
            "LogEvent", {"Kind": int(kind), "Code": code, "Value": v}
        )


def _clip16(value: float) -> float:
    # The gate bounds wheel speeds far inside int16 at 0.001 rad/s; this only keeps the
    # encoder from refusing a value in a configuration with extreme (but valid) geometry.
    return max(-32.767, min(32.767, value))


def fault_names(bits_value: int) -> list[str]:
    return [f.name for f in Fault if bits_value & f.mask]
