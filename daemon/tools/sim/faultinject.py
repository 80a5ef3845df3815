"""Fault injection for ``wheelassist sim --fault NAME[/MESSAGE]@SECONDS[:DURATION]``.

Each fault is a pair of actions on the running ``Simulation`` (start at SECONDS, end after
DURATION, or never for an event), acting on the simulated chair's model (``WhillModel``), on
its frames (``WhillNode.tamper``), on the daemon's transmissions, or on the daemon's process
itself (``daemon-stall``, ``daemon-kill``: in the one-process simulator its tick and its reads
are suspended while the chair runs on, which is what a frozen or killed process looks like from
the bus). ``CATALOGUE`` is the single list of names; each maps to rows of the daemon's fault
table (``daemon.core.faults.TABLE``) through their ``injected_by`` names.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from daemon.tools.sim.bounds import MAX_DURATION_S
from drivers.whill_sim.model import ImuFault, MotorFault, Wheel
from drivers.whill_sim.tamper import FrameFault

if TYPE_CHECKING:
    from daemon.tools.sim.simulation import Simulation

Action = Callable[["Simulation", int], None]

INPUT_MESSAGES = ("Joystick", "WheelEncoders", "WheelSpeeds", "ImuGyro", "ImuAccel", "ChairStatus")
FLOOD_FRAMES_PER_S = 4000  # a saturated 500 kbit/s bus


@dataclass(frozen=True, slots=True)
class FaultSpec:
    name: str
    message: str | None
    t_s: float
    duration_s: float | None

    def as_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {"name": self.name, "t_s": self.t_s}
        if self.message is not None:
            d["message"] = self.message
        if self.duration_s is not None:
            d["duration_s"] = self.duration_s
        return d


@dataclass(frozen=True, slots=True)
class FaultKind:
    """``default_s``: the duration when none is given (None: an instantaneous event)."""

    doc: str
    default_s: float | None
    start: Callable[[Simulation, int, FaultSpec], None]
    end: Callable[[Simulation, int, FaultSpec], None] | None = None
    takes_message: bool = False


def _tamper(kind: FrameFault, messages: tuple[str, ...] | None = None) -> FaultKind:
    def targets(spec: FaultSpec) -> tuple[str, ...]:
        if messages is not None:
            return messages
        return (spec.message or "Joystick",)

    def start(sim: Simulation, t: int, spec: FaultSpec) -> None:
        for m in targets(spec):
            sim.node.tamper.set(m, kind, True)

    def end(sim: Simulation, t: int, spec: FaultSpec) -> None:
        for m in targets(spec):
            sim.node.tamper.set(m, kind, False)

    what = "the frames" if messages is None else f"{', '.join(messages)} frames"
    return FaultKind(f"{kind.value} on {what}", 1.0, start, end, takes_message=messages is None)


def _model(
    on: Callable[[Simulation, int], None],
    off: Callable[[Simulation, int], None] | None,
    doc: str,
    default_s: float | None,
) -> FaultKind:
    return FaultKind(
        doc,
        default_s,
        lambda sim, t, spec: on(sim, t),
        None if off is None else (lambda sim, t, spec: off(sim, t)),
    )


def _battery_low(sim: Simulation, t: int) -> None:
    sim.model.set_battery_percent(10.0, t)


def _battery_ok(sim: Simulation, t: int) -> None:
    sim.model.set_battery_percent(80.0, t)


def _flood_start(sim: Simulation, t: int, spec: FaultSpec) -> None:
    rng = np.random.default_rng(12345 + t)
    state = {"t": t}

    def step(s: Simulation, now: int) -> None:
        n = int((now - state["t"]) * FLOOD_FRAMES_PER_S / 1e6)
        if n <= 0:
            return
        state["t"] += round(n * 1e6 / FLOOD_FRAMES_PER_S)
        ids = rng.integers(0, 0x800, size=n)
        lengths = rng.integers(0, 9, size=n)
        for arb, length in zip(ids.tolist(), lengths.tolist(), strict=True):
            data = rng.integers(0, 256, size=length, dtype=np.uint8).tobytes()
            s.inject_foreign(now, arb, data)

    sim.step_hooks["garbage-flood"] = step


def _flood_end(sim: Simulation, t: int, spec: FaultSpec) -> None:
    sim.step_hooks.pop("garbage-flood", None)


def _bus_down(sim: Simulation, t: int, spec: FaultSpec) -> None:
    sim.bus_ok = False
    sim.bus_cut = True


def _bus_up(sim: Simulation, t: int, spec: FaultSpec) -> None:
    sim.bus_ok = True
    sim.bus_cut = False


def _stall(sim: Simulation, t: int, spec: FaultSpec) -> None:
    sim.daemon_stalled_until_us = t + round((spec.duration_s or 2.0) * 1e6)


def _kill(sim: Simulation, t: int, spec: FaultSpec) -> None:
    sim.daemon_alive = False
    sim.end_at_us = t + 3_000_000


def _restart(sim: Simulation, t: int, spec: FaultSpec) -> None:
    silence_us = round((spec.duration_s or 0.5) * 1e6)
    sim.node.reboot(t, silence_us=silence_us)
    end_us = t + silence_us

    # The simulation steps the chair's model only when the node has frames due, and a booting
    # node has none: the chair froze in mid-motion for the whole boot and then jumped to rest,
    # so a 2 s reboot measured a 2.1 s stop against a 1.16 s brake deadline (caught by
    # tests/integration/test_fault_matrix.py). A silent controller still brakes in real time: keep
    # stepping.
    def physics(s: Simulation, now: int) -> None:
        if now >= end_us:
            s.step_hooks.pop("responder-restart", None)
            return
        s.node.step(now)

    sim.step_hooks["responder-restart"] = physics


def _stall_both(sim: Simulation, t: int) -> None:
    for side in (Wheel.LEFT, Wheel.RIGHT):
        sim.model.set_motor_fault(side, MotorFault.STALL, t)


def _heal_both(sim: Simulation, t: int) -> None:
    for side in (Wheel.LEFT, Wheel.RIGHT):
        sim.model.set_motor_fault(side, MotorFault.NONE, t)


def _bad_commands(sim: Simulation, t: int, spec: FaultSpec) -> None:
    sim.corrupt_daemon_tx = True


def _good_commands(sim: Simulation, t: int, spec: FaultSpec) -> None:
    sim.corrupt_daemon_tx = False


_DEG = math.pi / 180.0

CATALOGUE: dict[str, FaultKind] = {
    "joystick-dropout": _tamper(FrameFault.DROPOUT, ("Joystick",)),
    "encoder-dropout": _tamper(FrameFault.DROPOUT, ("WheelEncoders",)),
    "imu-dropout": _tamper(FrameFault.DROPOUT, ("ImuGyro", "ImuAccel")),
    "accel-dropout": _tamper(FrameFault.DROPOUT, ("ImuAccel",)),
    "chair-status-dropout": _tamper(FrameFault.DROPOUT, ("ChairStatus",)),
    "joystick-channel-mismatch": _tamper(FrameFault.CHANNEL_MISMATCH, ("Joystick",)),
    "bad-crc": _tamper(FrameFault.BAD_CRC),
    "repeated-counter": _tamper(FrameFault.REPEATED_COUNTER),
    "wrong-sequence": _tamper(FrameFault.WRONG_SEQUENCE),
    "wrong-dlc": _tamper(FrameFault.WRONG_DLC),
    "out-of-range": _tamper(FrameFault.OUT_OF_RANGE),
    "motor-mismatch": _model(
        lambda s, t: s.model.set_motor_fault(Wheel.LEFT, MotorFault.STALL, t),
        lambda s, t: s.model.set_motor_fault(Wheel.LEFT, MotorFault.NONE, t),
        "the left wheel stops following its command",
        3.0,
    ),
    "motor-mismatch-both": _model(
        _stall_both,
        _heal_both,
        "both wheels stop following their commands",
        3.0,
    ),
    "low-battery": _model(_battery_low, _battery_ok, "battery at 10 %", 5.0),
    "tilt": _model(
        lambda s, t: s.model.set_tilt(10.0 * _DEG, 0.0, t),
        lambda s, t: s.model.set_tilt(0.0, 0.0, t),
        "a 10 degree cross-slope (first threshold)",
        4.0,
    ),
    "tilt-severe": _model(
        lambda s, t: s.model.set_tilt(20.0 * _DEG, 0.0, t),
        lambda s, t: s.model.set_tilt(0.0, 0.0, t),
        "a 20 degree tilt (second threshold)",
        2.0,
    ),
    "imu-stuck": _model(
        lambda s, t: s.model.set_imu_fault(ImuFault.STUCK, t),
        lambda s, t: s.model.set_imu_fault(ImuFault.NONE, t),
        "the IMU repeats one reading",
        4.0,
    ),
    "accel-stuck": _model(
        lambda s, t: s.model.set_imu_fault(ImuFault.ACCEL_STUCK, t),
        lambda s, t: s.model.set_imu_fault(ImuFault.NONE, t),
        "the accelerometer alone repeats one reading (the gyro reads on)",
        4.0,
    ),
    "imu-saturated": _model(
        lambda s, t: s.model.set_imu_fault(ImuFault.SATURATED, t),
        lambda s, t: s.model.set_imu_fault(ImuFault.NONE, t),
        "the gyro reads full scale",
        2.0,
    ),
    "encoder-jump": _model(
        lambda s, t: s.model.inject_encoder_jump(Wheel.LEFT, 1.5, t),
        None,
        "the left wheel angle leaps by 1.5 rad",
        None,
    ),
    "gyro-bias-step": _model(
        lambda s, t: s.model.inject_gyro_bias_step(0.5, t),
        lambda s, t: s.model.inject_gyro_bias_step(-0.5, t),
        "the gyro bias steps by 0.5 rad/s",
        4.0,
    ),
    "bad-command-frames": FaultKind(
        "WheelCommand frames reach the motor controller with a bad CRC",
        0.5,
        _bad_commands,
        _good_commands,
    ),
    "garbage-flood": FaultKind(
        f"random IDs, lengths and payloads at {FLOOD_FRAMES_PER_S} frames/s",
        2.0,
        _flood_start,
        _flood_end,
    ),
    "bus-off": FaultKind("the daemon's controller goes bus-off", 1.0, _bus_down, _bus_up),
    "interface-down": FaultKind("the CAN interface goes down", 1.0, _bus_down, _bus_up),
    "daemon-stall": FaultKind("the daemon's loop blocks", 2.0, _stall),
    "daemon-kill": FaultKind("the daemon is gone, no cleanup", None, _kill),
    "responder-restart": FaultKind(
        "the motor controller reboots (silent for DURATION)", 0.5, _restart
    ),
}

_SPEC = re.compile(r"^(?P<name>[a-z-]+)(?:/(?P<msg>[A-Za-z]+))?@(?P<t>[^:@]+)(?::(?P<d>[^:@]+))?$")


def parse_spec(text: str) -> FaultSpec:
    """``NAME[/MESSAGE]@SECONDS[:DURATION]``; a ValueError says what is wrong with ``text``
    (the CLI's ``--fault`` validator passes it on as the option's error)."""
    m = _SPEC.match(text.strip())
    if m is None:
        raise ValueError(f"{text!r}: expected NAME[/MESSAGE]@SECONDS[:DURATION]")
    name = m["name"]
    kind = CATALOGUE.get(name)
    if kind is None:
        raise ValueError(f"{text!r}: unknown fault {name!r} (known: {', '.join(CATALOGUE)})")
    msg = m["msg"]
    if msg is not None and (not kind.takes_message or msg not in INPUT_MESSAGES):
        allowed = ", ".join(INPUT_MESSAGES) if kind.takes_message else "none"
        raise ValueError(f"{text!r}: message {msg!r} not allowed here ({allowed})")
    t_s = _spec_seconds(text, "SECONDS", m["t"], zero_ok=True)
    dur = kind.default_s if m["d"] is None else _spec_seconds(text, "DURATION", m["d"])
    return FaultSpec(name, msg, t_s, dur)


def _spec_seconds(text: str, part: str, value: str, *, zero_ok: bool = False) -> float:
    """One time of a spec: a number of seconds, at most MAX_DURATION_S (> 0 unless
    ``zero_ok``: a fault may start at power-up, but a duration of none is no fault)."""
    try:
        seconds = float(value)
    except ValueError:
        raise ValueError(f"{text!r}: {part} {value!r} is not a number of seconds") from None
    above_floor = seconds >= 0.0 if zero_ok else seconds > 0.0
    if not (math.isfinite(seconds) and above_floor):
        lowest = ">= 0" if zero_ok else "> 0"
        raise ValueError(f"{text!r}: {part} must be finite and {lowest} s, got {value!r}")
    if seconds > MAX_DURATION_S:
        raise ValueError(f"{text!r}: {part} {value!r} is past {MAX_DURATION_S:g} s")
    return seconds


def hooks_for(spec: FaultSpec) -> list[tuple[int, Action]]:
    """The start hook (which also lists the spec in the result's ``faults_injected``) and, for a
    fault that lasts, the end hook."""
    kind = CATALOGUE[spec.name]
    t0 = round(spec.t_s * 1e6)

    def start(sim: Simulation, t: int) -> None:
        kind.start(sim, t, spec)
        sim.result.faults_injected.append(spec.as_dict())

    hooks: list[tuple[int, Action]] = [(t0, start)]
    end = kind.end
    if end is not None and spec.duration_s is not None:
        hooks.append((t0 + round(spec.duration_s * 1e6), lambda sim, t: end(sim, t, spec)))
    return hooks


def hooks_from_specs(specs: list[str]) -> tuple[list[tuple[int, Action]], list[dict[str, Any]]]:
    """Hooks for the simulation and the result's ``faults_scheduled`` list (a spec's start
    hook lists it in ``faults_injected`` when it fires)."""
    try:
        parsed = [parse_spec(s) for s in specs]
    except ValueError as exc:
        raise ValueError(f"--fault {exc}") from None
    hooks = [h for spec in parsed for h in hooks_for(spec)]
    return hooks, [p.as_dict() for p in parsed]
