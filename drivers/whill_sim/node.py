"""The simulated WHILL's motor controller and joystick module on the CAN bus: ``WhillNode``.

The node puts config/whill.dbc's framing around the plant (``drivers.whill_sim.model``), with
no I/O or clock of its own (time comes in as integer microseconds). It guarantees:

- ``on_frame`` checks every received frame with a ``Receiver`` that takes ``WheelCommand``
  only; a valid command goes to ``WhillModel.on_command``, a rejected one on its identifier to
  ``on_invalid_command`` (counted, no refresh of the command timeout: a run of bad frames is
  silence, and the chair brakes on its own); other identifiers are ignored (counted).
- ``poll(t_us)`` returns the frames due on a fixed grid from ``t0_us`` (the DBC's cycle times,
  each message at its offset of ``WhillNodeParams``); the five sensor frames of one burst carry
  one ``WhillModel.sensors`` reading. A late poll sends each overdue message once and counts
  the grid points it skipped (``NodeStats.missed_slots``): the schedule never drifts and never
  bursts to catch up. ``next_due_us`` is the next grid point.
- Values are clamped into their signal's DBC [min|max] before encoding (counted), so the codec
  never refuses them; a non-finite value sends no frame (counted). The Joystick's redundant
  channels carry exactly the negated quantised ``Forward``/``Side``.
- ``tamper`` (``drivers.whill_sim.tamper``) injects frame faults; ``reboot(t_us)`` restarts the
  controller (SafeState until re-armed, every counter back to 0, the command receiver's
  reference forgotten, optionally ``silence_us`` of boot time without any frame).
- ``events`` records each entry into SafeState, the time the chair then stood still, and for a
  command timeout the exact grid time it fired and the last valid command before it.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field

from daemon.core.frames import Decoded, Rejected, RejectReason
from daemon.core.params import param, spec_of
from drivers.can.codec import Codec
from drivers.can.e2e import COUNTER_MODULO, DEFAULT_MAX_GAP, MAX_GAP
from drivers.can.layout import SignalSpec
from drivers.can.receiver import Receiver, ReceiverStats
from drivers.whill_sim.model import ChairTruth, ErrorCode, SensorReadings, WhillModel
from drivers.whill_sim.stick import BUTTON_ASSIST_TOGGLE, BUTTON_PROFILE_STEP, JoystickSource
from drivers.whill_sim.tamper import WRONG_SEQUENCE_STEP, FrameFault, FrameTamper, mismatched

COMMAND_MESSAGE = "WheelCommand"
JOYSTICK_MESSAGE = "Joystick"
STATUS_MESSAGE = "ChairStatus"
SENSOR_MESSAGES = ("WheelEncoders", "WheelSpeeds", "ImuGyro", "ImuAccel")
SENT_MESSAGES = (JOYSTICK_MESSAGE, *SENSOR_MESSAGES, STATUS_MESSAGE)
"""What the chair sends, in the order frames due together are returned."""

_BUTTON_BITS = BUTTON_ASSIST_TOGGLE | BUTTON_PROFILE_STEP


@dataclass(frozen=True, slots=True)
class WhillNodeParams:
    """Where in each period the chair sends, and what its command receiver tolerates."""

    sensor_offset_us: int = param(
        0,
        unit="us",
        lo=0,
        hi=9_999,
        doc="offset of the 10 ms burst (Joystick, encoders, speeds, IMU) within its period",
    )
    status_offset_us: int = param(
        0, unit="us", lo=0, hi=99_999, doc="offset of ChairStatus within its 100 ms period"
    )
    command_max_gap: int = param(
        DEFAULT_MAX_GAP,
        lo=1,
        hi=MAX_GAP,
        doc="largest WheelCommand counter step the chair accepts (step-1 frames lost)",
    )


def _check_node_params(params: WhillNodeParams) -> list[str]:
    problems: list[str] = []
    for f in dataclasses.fields(params):
        spec = spec_of(f)
        value = getattr(params, f.name)
        if spec is None:
            continue
        if isinstance(value, bool) or not isinstance(value, int):
            problems.append(f"{f.name}: expected an integer, got {value!r}")
        elif (spec.lo is not None and value < spec.lo) or (spec.hi is not None and value > spec.hi):
            problems.append(f"{f.name}: {value!r} outside [{spec.lo}, {spec.hi}]")
    return problems


@dataclass(slots=True)
class NodeStats:
    """Counts of the node: per sent message by name, per rejected command by reason."""

    frames_sent: dict[str, int] = field(default_factory=lambda: dict.fromkeys(SENT_MESSAGES, 0))
    """Frames returned by ``poll`` (tampered ones included, dropped ones not)."""
    frames_tampered: dict[str, int] = field(default_factory=lambda: dict.fromkeys(SENT_MESSAGES, 0))
    frames_dropped: dict[str, int] = field(default_factory=lambda: dict.fromkeys(SENT_MESSAGES, 0))
    """Frames not sent because of a ``dropout`` fault."""
    frames_unencodable: dict[str, int] = field(
        default_factory=lambda: dict.fromkeys(SENT_MESSAGES, 0)
    )
    """Frames not sent because a value was non-finite."""
    values_clamped: dict[str, int] = field(default_factory=lambda: dict.fromkeys(SENT_MESSAGES, 0))
    """Signal values clamped into their DBC range before encoding."""
    missed_slots: int = 0
    """Grid points skipped because ``poll`` came later than a whole period."""
    commands_accepted: int = 0
    commands_rejected: dict[RejectReason, int] = field(
        default_factory=lambda: dict.fromkeys(RejectReason, 0)
    )
    frames_ignored: int = 0
    """Frames of other identifiers, and every frame received while booting."""

    @property
    def commands_rejected_total(self) -> int:
        return sum(self.commands_rejected.values())


@dataclass(frozen=True, slots=True)
class SafeStateEvent:
    """One entry into SafeState (a command timeout, a reboot, an empty battery)."""

    reason: ErrorCode
    entered_us: int
    """For COMMAND_TIMEOUT the model's grid point at which the timeout fired."""
    last_command_us: int | None = None
    """The last valid WheelCommand before a COMMAND_TIMEOUT (silence began after it)."""
    standstill_us: int | None = None
    """When the chair stood still after entering (None while it still moves)."""
    cleared_us: int | None = None
    """When the controller was re-armed (None while still in SafeState)."""

    @property
    def stop_time_us(self) -> int | None:
        """Entry to standstill."""
        return None if self.standstill_us is None else self.standstill_us - self.entered_us


@dataclass(slots=True)
class _Slot:
    name: str
    arbitration_id: int
    period_us: int
    next_us: int
    base_us: int
    """A grid point of this slot: base_us + k * period_us."""

    def first_at_or_after(self, t_us: int) -> int:
        if t_us <= self.base_us:
            return self.base_us
        k = -((self.base_us - t_us) // self.period_us)  # ceil((t - base) / period)
        return self.base_us + k * self.period_us


class WhillNode:
    """The chair on the bus: ``on_frame`` in, ``poll`` out, time passed in as ``t_us``.

    Never raises on what arrives or on what the model and the joystick return; constructing
    with a DBC that lacks the chair's messages or their cycle times, or with invalid
    ``params``, raises ValueError. ``codec`` defaults to config/whill.dbc (read once here).
    """

    def __init__(
        self,
        model: WhillModel,
        joystick: JoystickSource,
        codec: Codec | None = None,
        *,
        t0_us: int = 0,
        params: WhillNodeParams | None = None,
    ) -> None:
        self._p = params if params is not None else WhillNodeParams()
        problems = _check_node_params(self._p)
        if problems:
            raise ValueError("invalid WhillNodeParams: " + "; ".join(problems))
        self._codec = codec if codec is not None else Codec.from_dbc()
        self._model = model
        self._joystick = joystick
        missing = [m for m in (COMMAND_MESSAGE, *SENT_MESSAGES) if m not in self._codec.layouts]
        if missing:
            raise ValueError(f"the DBC lacks the chair's messages {missing}")
        self._command_id = self._codec.arbitration_id(COMMAND_MESSAGE)
        self._receiver = Receiver(
            self._codec, accept=[COMMAND_MESSAGE], max_gap=self._p.command_max_gap
        )
        self._slots: list[_Slot] = []
        for name in SENT_MESSAGES:
            layout = self._codec.layouts[name]
            if not layout.cycle_time_ms:
                raise ValueError(f"{name} has no GenMsgCycleTime in the DBC")
            period_us = layout.cycle_time_ms * 1000
            offset_us = (
                self._p.status_offset_us if name == STATUS_MESSAGE else self._p.sensor_offset_us
            )
            if offset_us >= period_us:
                raise ValueError(f"{name}: offset {offset_us} us is not within its period")
            base_us = t0_us + offset_us
            self._slots.append(
                _Slot(
                    name=name,
                    arbitration_id=layout.arbitration_id,
                    period_us=period_us,
                    next_us=base_us,
                    base_us=base_us,
                )
            )
        layouts = self._codec.layouts
        self._specs: dict[str, dict[str, SignalSpec]] = {
            name: {s: layouts[name].signal(s) for s in layouts[name].payload}
            for name in SENT_MESSAGES
        }
        self._joystick_pairs = tuple(
            (p.name, q.name) for p, q in self._codec.layouts[JOYSTICK_MESSAGE].inverted_pairs
        )
        self.tamper = FrameTamper(self._codec, SENT_MESSAGES)
        self.stats = NodeStats()
        self._t0_us = t0_us
        self._now_us = t0_us
        self._boot_until_us = t0_us
        self._next_counter: dict[str, int] = dict.fromkeys(SENT_MESSAGES, 0)
        self._last_counter: dict[str, int | None] = dict.fromkeys(SENT_MESSAGES, None)
        self._last_command_us: int | None = None
        self._events: list[SafeStateEvent] = []
        first = model.truth()
        self._was_safe = first.safe_state
        self._seen_reboots = first.reboots
        self._seen_timeouts = first.timeouts
        self._max_speed_mps = abs(first.v_mps)

    # -------------------------------------------------------------------- read-outs

    @property
    def model(self) -> WhillModel:
        return self._model

    @property
    def codec(self) -> Codec:
        return self._codec

    @property
    def params(self) -> WhillNodeParams:
        return self._p

    @property
    def receiver_stats(self) -> ReceiverStats:
        return self._receiver.stats

    @property
    def now_us(self) -> int:
        """The latest time the node has been given (``t0_us`` before any call)."""
        return self._now_us

    @property
    def events(self) -> tuple[SafeStateEvent, ...]:
        return tuple(self._events)

    @property
    def max_speed_mps(self) -> float:
        """Largest |v| seen at any call (so at least at every 10 ms burst)."""
        return self._max_speed_mps

    @property
    def booting(self) -> bool:
        return self._now_us < self._boot_until_us

    def next_due_us(self) -> int:
        """The next time ``poll`` has a frame to send (a grid point after the last poll)."""
        return min(slot.next_us for slot in self._slots)

    # ----------------------------------------------------------------------- inputs

    def on_frame(
        self,
        arbitration_id: int,
        data: bytes | bytearray,
        t_us: int,
        *,
        is_extended: bool = False,
        is_remote: bool = False,
        is_error: bool = False,
    ) -> Decoded | Rejected | None:
        """Take one received frame; returns the receiver's verdict (None while booting)."""
        self._now_us = max(self._now_us, t_us)
        if self.booting:
            self.stats.frames_ignored += 1
            return None
        result = self._receiver.receive(
            arbitration_id,
            data,
            t_us,
            is_extended=is_extended,
            is_remote=is_remote,
            is_error=is_error,
        )
        model = self._model
        if type(result) is Decoded:
            values = result.values
            model.on_command(
                values["LeftWheelSpeed"],
                values["RightWheelSpeed"],
                bool(values["Enable"]),
                t_us,
            )
            # As the model takes it: a frame stamped before the model's time counts as now.
            self._last_command_us = max(t_us, model.t_us)
            self.stats.commands_accepted += 1
        elif isinstance(result, Rejected) and (
            result.name == COMMAND_MESSAGE
            or (arbitration_id == self._command_id and not (is_extended or is_error))
        ):
            model.on_invalid_command(t_us)
            self.stats.commands_rejected[result.reason] += 1
        else:
            self.stats.frames_ignored += 1
        self._observe(model.truth(), t_us)
        return result

    def reboot(self, t_us: int, *, silence_us: int = 0) -> None:
        """Restart the motor controller at ``t_us``; nothing in or out for ``silence_us``.

        The model reboots (SafeState, NOT_ARMED_AFTER_BOOT), every transmit counter restarts
        at 0 and the command receiver forgets its counter reference. The frame schedule keeps
        its grid; the first frames after the silence go out at its next points.
        """
        self._now_us = max(self._now_us, t_us)
        self._model.reboot(t_us)
        for name in SENT_MESSAGES:
            self._next_counter[name] = 0
            self._last_counter[name] = None
        self._receiver.reset()
        self._last_command_us = None
        self._boot_until_us = self._now_us + max(0, int(silence_us))
        for slot in self._slots:
            slot.next_us = max(slot.next_us, slot.first_at_or_after(self._boot_until_us))
        self._observe(self._model.truth(), t_us)

    # ---------------------------------------------------------------------- outputs

    def step(self, t_us: int) -> None:
        """Advance the model (and the node's records) to ``t_us`` without sending anything."""
        self._now_us = max(self._now_us, t_us)
        self._model.step(t_us)
        self._observe(self._model.truth(), t_us)

    def poll(self, t_us: int) -> list[tuple[int, bytes]]:
        """Step the model to ``t_us`` and return the frames due, as (identifier, data)."""
        self._now_us = max(self._now_us, t_us)
        model = self._model
        model.step(t_us)
        due = [slot for slot in self._slots if slot.next_us <= t_us]
        truth = model.truth()
        out: list[tuple[int, bytes]] = []
        if due:
            sensors: SensorReadings | None = None
            if any(slot.name in SENSOR_MESSAGES for slot in due):
                sensors = model.sensors(t_us)
            for slot in sorted(due, key=lambda s: (s.next_us, s.arbitration_id)):
                missed = (t_us - slot.next_us) // slot.period_us
                self.stats.missed_slots += missed
                slot.next_us += (missed + 1) * slot.period_us
                values = self._values(slot.name, t_us, truth, sensors)
                frame = self._frame(slot.name, slot.arbitration_id, values)
                if frame is not None:
                    out.append(frame)
        self._observe(truth, t_us)
        return out

    def _values(
        self, name: str, t_us: int, truth: ChairTruth, sensors: SensorReadings | None
    ) -> dict[str, float] | None:
        if name == JOYSTICK_MESSAGE:
            return self._joystick_values(t_us, truth)
        if name == STATUS_MESSAGE:
            status = self._model.status()
            return self._clamped(
                name,
                {
                    "BatteryPercent": status.battery_percent,
                    "PowerOn": int(status.power_on),
                    "SafeState": int(status.safe_state),
                    "SpeedMode": status.speed_mode,
                    "ErrorCode": status.error_code,
                },
            )
        if sensors is None:  # not reached: poll reads the sensors for any sensor message
            return None
        s = sensors
        by_name: dict[str, dict[str, float]] = {
            "WheelEncoders": {"LeftAngle": s.left_angle_rad, "RightAngle": s.right_angle_rad},
            "WheelSpeeds": {"LeftSpeed": s.left_speed_radps, "RightSpeed": s.right_speed_radps},
            "ImuGyro": {"GyroX": s.gyro_x_radps, "GyroY": s.gyro_y_radps, "GyroZ": s.gyro_z_radps},
            "ImuAccel": {
                "AccelX": s.accel_x_mps2,
                "AccelY": s.accel_y_mps2,
                "AccelZ": s.accel_z_mps2,
            },
        }
        return self._clamped(name, by_name[name])

    def _joystick_values(self, t_us: int, truth: ChairTruth) -> dict[str, float] | None:
        sample = self._joystick.sample(t_us, truth)
        # A non-finite deflection sends no frame this period (counted), as a joystick module
        # with a failed reading would; the daemon then sees the stick go stale.
        axes = self._clamped(JOYSTICK_MESSAGE, {"Forward": sample.forward, "Side": sample.side})
        if axes is None:
            return None
        specs = self._specs[JOYSTICK_MESSAGE]
        # Bits 2-7 are reserved and always sent as zero.
        values: dict[str, float] = {"Buttons": int(sample.buttons) & _BUTTON_BITS}
        for primary, inverted in self._joystick_pairs:
            spec = specs[primary]
            raw = int(spec.to_raw(axes[primary]))
            values[primary] = spec.to_physical(raw)
            values[inverted] = specs[inverted].to_physical(-raw)
        return values

    def _clamped(self, name: str, values: Mapping[str, float]) -> dict[str, float] | None:
        """``values`` inside their signals' ranges (counted), None if one is not finite."""
        specs = self._specs[name]
        out: dict[str, float] = {}
        for key, value in values.items():
            if not math.isfinite(value):
                self.stats.frames_unencodable[name] += 1
                return None
            spec = specs[key]
            if value < spec.minimum:
                value = spec.minimum
                self.stats.values_clamped[name] += 1
            elif value > spec.maximum:
                value = spec.maximum
                self.stats.values_clamped[name] += 1
            out[key] = value
        return out

    def _frame(
        self, name: str, arbitration_id: int, values: dict[str, float] | None
    ) -> tuple[int, bytes] | None:
        if values is None:
            return None
        faults = self.tamper.consume(name)
        if FrameFault.DROPOUT in faults:
            self.stats.frames_dropped[name] += 1
            return None
        if FrameFault.CHANNEL_MISMATCH in faults:
            values = mismatched(values, self._specs[name], self._codec.layouts[name].inverted_pairs)
        last = self._last_counter[name]
        counter = self._next_counter[name]
        if FrameFault.REPEATED_COUNTER in faults and last is not None:
            counter = last
        elif FrameFault.WRONG_SEQUENCE in faults and last is not None:
            counter = (last + WRONG_SEQUENCE_STEP) % COUNTER_MODULO
        try:
            data = self._codec.encode(name, values, counter)
        except ValueError:
            # Not reached with clamped finite values; a frame that cannot be built is not sent.
            self.stats.frames_unencodable[name] += 1
            return None
        self._last_counter[name] = counter
        self._next_counter[name] = (counter + 1) % COUNTER_MODULO
        if faults:
            data = self.tamper.corrupt(name, arbitration_id, data, faults)
            self.stats.frames_tampered[name] += 1
        self.stats.frames_sent[name] += 1
        return arbitration_id, data

    # -------------------------------------------------------------------- observing

    def _observe(self, truth: ChairTruth, t_us: int) -> None:
        """Record SafeState entries, standstill after them, re-arming and the top speed."""
        speed = abs(truth.v_mps)
        if speed > self._max_speed_mps:
            self._max_speed_mps = speed
        now_us = max(t_us, truth.t_us)
        events = self._events
        if truth.reboots != self._seen_reboots:
            events.append(SafeStateEvent(reason=truth.safe_reason, entered_us=now_us))
        elif truth.safe_state and not self._was_safe:
            if truth.safe_reason is ErrorCode.COMMAND_TIMEOUT and truth.timeouts != (
                self._seen_timeouts
            ):
                events.append(self._timeout_event(truth))
            else:
                events.append(SafeStateEvent(reason=truth.safe_reason, entered_us=now_us))
        if events:
            last = events[-1]
            if last.standstill_us is None and truth.standstill_since_us is not None:
                events[-1] = last = dataclasses.replace(
                    last, standstill_us=max(last.entered_us, truth.standstill_since_us)
                )
            if last.cleared_us is None and self._was_safe and not truth.safe_state:
                events[-1] = dataclasses.replace(last, cleared_us=now_us)
        self._was_safe = truth.safe_state
        self._seen_reboots = truth.reboots
        self._seen_timeouts = truth.timeouts

    def _timeout_event(self, truth: ChairTruth) -> SafeStateEvent:
        """The timeout fired at the first substep grid point a full timeout after the last
        valid command: exact, whenever the node happens to look."""
        last_us = self._last_command_us
        if last_us is None:
            return SafeStateEvent(reason=ErrorCode.COMMAND_TIMEOUT, entered_us=truth.t_us)
        p = self._model.params
        target_us = last_us + round(p.command_timeout_s * 1e6)
        dt_us = p.substep_us
        fired_us = truth.t_us - max(0, truth.t_us - target_us) // dt_us * dt_us
        return SafeStateEvent(
            reason=ErrorCode.COMMAND_TIMEOUT, entered_us=fired_us, last_command_us=last_us
        )


__all__ = [
    "COMMAND_MESSAGE",
    "JOYSTICK_MESSAGE",
    "SENSOR_MESSAGES",
    "SENT_MESSAGES",
    "STATUS_MESSAGE",
    "NodeStats",
    "SafeStateEvent",
    "WhillNode",
    "WhillNodeParams",
]
