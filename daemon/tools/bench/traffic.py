"""The traffic of a real-time benchmark run: the simulated chair, and a flooding third node.

Both run in threads of the measuring process (python-can's ``virtual`` bus reaches no other
process), so neither is counted in the daemon's CPU figures (``daemon.tools.bench.realtime``
measures per
thread) and both keep their hold on the GIL short:

- ``ChairThread``: ``drivers.whill_sim.node.WhillNode`` on its own virtual Bus, its 10 ms burst
  (Joystick, WheelEncoders, WheelSpeeds, ImuGyro, ImuAccel; ChairStatus every 100 ms) sent at
  ``origin_us + k * 10 ms`` with ``time.sleep`` to each deadline. The origin is put half a
  chair period after a grid point of the daemon's tick, so every tick finds a burst of the same
  age and ``input_age_ms`` compares the two daemons at the same phase. Frames carry their send
  time (monotonic) as timestamp: the bus is opened with ``preserve_timestamps``.
- ``Flooder``: frames at ``rate_fps`` put straight into the daemon's receive queue in 1 ms
  batches, as the bus itself would deliver them. Going around ``VirtualBus.send`` skips the
  per-receiver ``deepcopy`` that is the in-process bus's own cost and no part of a CAN
  controller's, so the flooding node costs the shared GIL about a microsecond a frame.
  ``mode="foreign"``: identifiers the DBC does not know (another node on a shared bus);
  ``mode="garbage"``: random payloads on the identifiers the daemon receives (fail CRC, and the
  rare good CRC then meets the counter, range and channel checks).
"""

from __future__ import annotations

import queue
import random
import threading
import time

import can

from drivers.whill_sim.node import WhillNode

CHAIR_PERIOD_US = 10_000


def monotonic_us() -> int:
    return time.monotonic_ns() // 1000


def _sleep_until_us(deadline_us: int) -> None:
    remaining = deadline_us - monotonic_us()
    if remaining > 0:
        time.sleep(remaining / 1e6)


class ChairThread(threading.Thread):
    """The simulated chair in real time on a fixed grid from ``origin_us`` (monotonic)."""

    def __init__(self, bus: can.BusABC, node: WhillNode, origin_us: int) -> None:
        super().__init__(name="bench-chair", daemon=True)
        self.bus = bus
        self.node = node
        self.origin_us = origin_us
        self.stop = threading.Event()
        self.bursts = 0
        self.late_bursts = 0
        self.frames_sent = 0

    def run(self) -> None:
        deadline_us = self.origin_us
        node_t0 = self.node.now_us
        while not self.stop.is_set():
            _sleep_until_us(deadline_us)
            node_t = node_t0 + (deadline_us - self.origin_us)
            while (msg := self.bus.recv(timeout=0)) is not None:
                self.node.on_frame(
                    msg.arbitration_id,
                    msg.data,
                    node_t,
                    is_extended=msg.is_extended_id,
                    is_remote=msg.is_remote_frame,
                    is_error=msg.is_error_frame,
                )
            for arb, data in self.node.poll(node_t):
                self.bus.send(
                    can.Message(
                        timestamp=monotonic_us() / 1e6,
                        arbitration_id=arb,
                        data=data,
                        is_extended_id=False,
                    )
                )
                self.frames_sent += 1
            self.bursts += 1
            deadline_us += CHAIR_PERIOD_US
            now = monotonic_us()
            if now - deadline_us >= CHAIR_PERIOD_US:
                # Behind by a whole period (a stalled machine): skip, never burst to catch up.
                skipped = (now - deadline_us) // CHAIR_PERIOD_US
                self.late_bursts += skipped
                deadline_us += skipped * CHAIR_PERIOD_US


FOREIGN_IDS = tuple(range(0x400, 0x700, 7))


class Flooder(threading.Thread):
    """Extra frames at ``rate_fps`` (changeable while running) into ``target``'s queue."""

    def __init__(self, target: can.BusABC, garbage_ids: tuple[int, ...], seed: int = 5) -> None:
        super().__init__(name="bench-flooder", daemon=True)
        rx_queue = getattr(target, "queue", None)
        if not isinstance(rx_queue, queue.Queue):
            raise TypeError("the flooder needs python-can's virtual bus (its receive queue)")
        self._queue: queue.Queue[can.Message] = rx_queue
        self._rng = random.Random(seed)
        self._garbage_ids = garbage_ids
        # Foreign frames are never looked at beyond their identifier: a pool is reused.
        self._foreign = [
            can.Message(
                timestamp=0.0,
                arbitration_id=FOREIGN_IDS[i % len(FOREIGN_IDS)],
                data=self._rng.randbytes(8),
                is_extended_id=False,
                is_rx=True,
            )
            for i in range(512)
        ]
        self.rate_fps = 0.0
        self.mode = "foreign"
        self.stop = threading.Event()
        self.sent = 0
        self._lock = threading.Lock()

    def set(self, rate_fps: float, mode: str = "foreign") -> None:
        if mode not in ("foreign", "garbage"):
            raise ValueError(f"unknown flood mode {mode!r}")
        with self._lock:
            self.rate_fps = float(rate_fps)
            self.mode = mode

    def run(self) -> None:
        put = self._queue.put_nowait
        pool = self._foreign
        credit = 0.0
        last_us = monotonic_us()
        deadline_us = last_us
        i = 0
        while not self.stop.is_set():
            deadline_us += 1000
            _sleep_until_us(deadline_us)
            now = monotonic_us()
            with self._lock:
                rate, mode = self.rate_fps, self.mode
            # Credit for the time that really passed, capped so a stall does not burst.
            credit = min(credit + rate * (now - last_us) / 1e6, rate * 0.005 + 1.0)
            last_us = now
            n = int(credit)
            credit -= n
            if mode == "foreign":
                for _ in range(n):
                    put(pool[i & 511])
                    i += 1
            else:
                stamp = now / 1e6
                for _ in range(n):
                    put(
                        can.Message(
                            timestamp=stamp,
                            arbitration_id=self._rng.choice(self._garbage_ids),
                            data=self._rng.randbytes(8),
                            is_extended_id=False,
                            is_rx=True,
                        )
                    )
            self.sent += n
            if now - deadline_us > 5000:
                deadline_us = now
