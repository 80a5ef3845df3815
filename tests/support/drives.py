"""Drives shared by the monitor tests (tests/integration/test_monitor_*.py): stick scripts,
``(t_s, forward, side)`` points of a ``ScriptedJoystick``, and ``accel_drive``, a closed-loop
drive on the simulated WHILL that keeps the fault bits after every tick."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import can

from daemon.config.settings import load_config
from daemon.core.faults import Fault
from daemon.protocol.framed import TickFrames
from daemon.tools.sim.routes import ScriptedJoystick
from daemon.tools.sim.simulation import Simulation

# Full speed, into a right-hand bend at the lateral-acceleration bound, then the stick pulled
# back hard while still turning: braking at the deceleration limit in the bend (the chair's own
# acceleration at its largest, on level ground).
BRAKING_BEND = (
    (0.0, 0.0, 0.0),
    (1.0, 0.0, 0.0),
    (1.5, 1.0, 0.0),
    (6.0, 1.0, 0.0),
    (6.5, 1.0, -0.25),
    (9.0, 1.0, -0.25),
    (9.05, -1.0, -1.0),
    (11.0, -1.0, -1.0),
    (11.1, 0.0, 0.0),
)

STRAIGHT = ((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (1.5, 1.0, 0.0), (14.0, 1.0, 0.0), (14.1, 0, 0))
Hook = Callable[[Simulation, int], None]


@dataclass
class AccelDrive:
    rows: list[tuple[float, float, int, int]]
    """(t_s, true speed m/s, FaultBits, latched-fault bits) after every tick."""
    summary: dict[str, object]

    def span(self, fault: Fault) -> list[float]:
        return [t for t, _, bits, _ in self.rows if bits & fault.mask]


class FrameLog:
    """A recorder keeping the frames of one identifier (the simulator's FrameRecorder)."""

    def __init__(self, arbitration_id: int) -> None:
        self.arbitration_id = arbitration_id
        self.frames: list[tuple[float, bytes]] = []

    def record(self, msg: can.Message) -> None:
        if msg.arbitration_id == self.arbitration_id and msg.is_rx:
            self.frames.append((msg.timestamp, bytes(msg.data)))

    def close(self) -> None:
        pass


def accel_drive(
    trace: Sequence[Sequence[float]],
    hooks: Sequence[tuple[float, Hook]],
    duration_s: float = 16.0,
    recorder: FrameLog | None = None,
) -> AccelDrive:
    sim = Simulation(
        load_config(),
        ScriptedJoystick(trace),
        hooks=[(round(t * 1e6), h) for t, h in hooks],
        duration_s=duration_s,
        recorder=recorder,
    )
    rows: list[tuple[float, float, int, int]] = []
    run_tick = sim.core.run_tick

    def recording(t_us: int, **kwargs: bool) -> TickFrames:
        frames = run_tick(t_us, **kwargs)
        latched = sum(f.mask for f in sim.core.state.latched)
        rows.append((t_us / 1e6, sim.model.truth().v_mps, frames.output.fault_bits, latched))
        return frames

    sim.core.run_tick = recording  # type: ignore[method-assign]
    return AccelDrive(rows, sim.run().summary())
