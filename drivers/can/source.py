"""``AsyncFrameSource``: the frames of a bus for asyncio, read by a thread of its own; never hangs.

A dedicated thread calls ``bus.recv(timeout)`` and queues what it reads; the control loop takes
it with ``read(timeout_s)`` (waits at most that long) or ``poll()`` (everything queued, without
waiting). Every failure of the interface comes back as a ``BusError`` value (interface down,
bus-off, closed, a ``bus.recv`` that does not return), ahead of queued frames, instead of a
hang or an exception; python-can's Notifier/AsyncBufferedReader can leave a coroutine waiting
forever when an interface goes down. Each ``Frame`` carries when it arrived on the source's
clock (``drivers.can.stamps``), never earlier than the frame before it. docs/protocol.md has
the rules.
"""

from __future__ import annotations

import asyncio
import collections
import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from types import TracebackType
from typing import NamedTuple

import can

from drivers.can.busconfig import BusConfig
from drivers.can.buserror import (
    CAN_ERR_BUSOFF,
    BusError,
    BusErrorKind,
    classify_error,
    describe_error,
)
from drivers.can.stamps import ArrivalStamper, monotonic_us, wall_us

LOG = logging.getLogger(__name__)

_ERROR_QUEUE = 64


class Frame(NamedTuple):
    """A frame as read. ``t_us``: when it arrived, on the source's clock (its bus timestamp
    mapped onto that clock, ``drivers.can.stamps``, else the read time)."""

    arbitration_id: int
    data: bytes
    t_us: int
    is_extended: bool = False
    is_remote: bool = False
    is_error: bool = False
    bus_timestamp_us: int = 0
    """The interface's own timestamp as it came (epoch-based on SocketCAN; the sender's on
    virtual with preserve_timestamps); 0 when there was none."""
    read_t_us: int = 0
    """When ``bus.recv`` returned it, on the source's clock."""


@dataclass(slots=True)
class SourceStats:
    """Written by the reader thread; read them for monitoring only."""

    frames: int = 0
    dropped: int = 0
    """Frames dropped because the control loop fell queue_frames behind (oldest first)."""
    errors: dict[BusErrorKind, int] = field(default_factory=lambda: dict.fromkeys(BusErrorKind, 0))
    abandoned: bool = False
    """close() gave up waiting for a reader thread stuck in bus.recv()."""
    bus_stamped: int = 0
    """Frames whose ``t_us`` is their bus timestamp (mapped onto the source's clock)."""
    stamps_refused: int = 0
    """Frames that carried a bus timestamp found implausible: stamped with the read time."""


class AsyncFrameSource:
    """Frames of a bus for asyncio, read by a dedicated thread; ``read`` never hangs.

    Two ways to take what the thread read, both in arrival order with errors handed out
    ahead of queued frames:

    - ``read(timeout_s)`` returns the next ``Frame``, a ``BusError``, or None when nothing
      arrived within ``timeout_s``; the thread wakes the event loop for it (only while a
      ``read`` is waiting).
    - ``poll()`` returns everything queued at once, without waiting and without any loop
      wake-up per frame: for a loop that takes its input at fixed points (the service, at
      the start of each tick). Handing every frame over through the loop (a thread-safe call,
      an event set, a ``read`` with its timer) cost more than deciding on it.

    The reader thread reports an error once per episode (again only after a frame got
    through or the kind changed) and retries after ``error_backoff_s``; a closed bus ends it,
    after which every ``read`` on an empty queue returns that CLOSED error at once (``poll``
    hands it out once). A ``bus.recv`` that does not come back (a driver ignoring its
    timeout) is reported as READER_STALLED. The queue holds ``queue_frames`` frames; past it
    the oldest are dropped and counted (``stats.dropped``).

    ``use_bus_timestamps``: stamp frames with their bus timestamp where plausible
    (``drivers.can.stamps``); False stamps every frame with its read time.

    The source does not own the bus: close the source, then shut the bus down.
    """

    def __init__(
        self,
        bus: can.BusABC,
        *,
        receive_timeout_s: float = 0.05,
        queue_frames: int = 1024,
        error_backoff_s: float = 0.1,
        stall_timeout_s: float = 0.5,
        clock_us: Callable[[], int] = monotonic_us,
        use_bus_timestamps: bool = True,
        wall_clock_us: Callable[[], int] = wall_us,
    ) -> None:
        for name, value in (
            ("receive_timeout_s", receive_timeout_s),
            ("error_backoff_s", error_backoff_s),
            ("stall_timeout_s", stall_timeout_s),
        ):
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be finite and > 0, got {value!r}")
        if queue_frames < 1:
            raise ValueError(f"queue_frames must be >= 1, got {queue_frames!r}")
        self._bus = bus
        self._receive_timeout_s = receive_timeout_s
        self._error_backoff_s = error_backoff_s
        # A recv is only overdue once its own timeout has passed. Measured on the monotonic
        # clock whatever clock_us is: a simulation's clock says nothing about a stuck driver.
        self._stall_ns = round((stall_timeout_s + receive_timeout_s) * 1e9)
        self._clock_us = clock_us
        # A bounded deque drops its oldest entry itself, so the thread never has to pop one
        # (which could race the loop's popleft on the last entry).
        self._frames: collections.deque[Frame] = collections.deque(maxlen=queue_frames)
        self._errors: collections.deque[BusError] = collections.deque(maxlen=_ERROR_QUEUE)
        self._lock = threading.Lock()
        self._wake_pending = False
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._ready: asyncio.Event | None = None
        self._terminal: BusError | None = None
        self._recv_since_ns: int | None = None
        """Set while the thread is inside bus.recv: when that call began (monotonic)."""
        self._stall_reported_ns: int | None = None
        self._waiting = False
        """A ``read`` is waiting: only then does a frame wake the loop."""
        self._terminal_polled = False
        self._use_bus_timestamps = use_bus_timestamps
        self._stamper = ArrivalStamper(clock_us=clock_us, wall_clock_us=wall_clock_us)
        self._last_t_us: int | None = None
        self.stats = SourceStats()

    @classmethod
    def from_config(
        cls, bus: can.BusABC, config: BusConfig, *, clock_us: Callable[[], int] = monotonic_us
    ) -> AsyncFrameSource:
        return cls(
            bus,
            receive_timeout_s=config.receive_timeout_s,
            queue_frames=config.queue_frames,
            error_backoff_s=config.error_backoff_s,
            stall_timeout_s=config.stall_timeout_s,
            clock_us=clock_us,
        )

    # ---- lifecycle -------------------------------------------------------------------------

    def start(self) -> None:
        """Start the reader thread; call from the running event loop that will ``read``."""
        if self._thread is not None:
            raise RuntimeError("source already started")
        self._loop = asyncio.get_running_loop()
        self._ready = asyncio.Event()
        self._stamper.measure_offset()
        self._thread = threading.Thread(
            target=self._run, name=f"can-reader {self._bus.channel_info}", daemon=True
        )
        self._thread.start()

    async def close(self, join_timeout_s: float = 1.0) -> None:
        """Stop the reader thread; a thread stuck in bus.recv is abandoned (it is a daemon)."""
        self._stop.set()
        thread = self._thread
        if thread is None or not thread.is_alive():
            return
        await asyncio.to_thread(thread.join, join_timeout_s)
        if thread.is_alive():
            self.stats.abandoned = True
            LOG.error("CAN reader thread did not stop within %.1f s; abandoned", join_timeout_s)

    async def __aenter__(self) -> AsyncFrameSource:
        self.start()
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        await self.close()

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    # ---- the control loop's side ----------------------------------------------------------

    async def read(self, timeout_s: float) -> Frame | BusError | None:
        """The next frame or error, or None after ``timeout_s`` seconds without either.

        ``timeout_s`` must be finite and positive; anything else only polls (there is no
        "wait forever": that is the hang this class exists to avoid).
        """
        ready = self._ready
        if ready is None:
            raise RuntimeError("start() the source before reading")
        loop = asyncio.get_running_loop()
        deadline = loop.time() + (timeout_s if math.isfinite(timeout_s) else 0.0)
        # Set before the first look: the thread queues, then looks at this flag, so an item
        # queued after that look always schedules a wake-up.
        self._waiting = True
        try:
            while True:
                item = self._pop()
                if item is not None:
                    return item
                ready.clear()
                # Looked at again after clear(): anything queued since the first look has its
                # wake-up scheduled after this point, so it cannot be missed.
                item = self._pop()
                if item is not None:
                    return item
                idle = self._idle()
                remaining = deadline - loop.time()
                if idle is not None or remaining <= 0.0:
                    return idle
                try:
                    await asyncio.wait_for(ready.wait(), remaining)
                except TimeoutError:
                    return self._idle()
                # Woken: usually by a new item, but a wake-up scheduled for an item that was
                # already taken can arrive late, so go round and wait out the rest.
        finally:
            self._waiting = False

    def poll(self) -> list[Frame | BusError]:
        """Everything queued now, without waiting: errors first, then frames in arrival order.

        With nothing queued: the reader's final error (once), a stall, or an empty list.
        Frames the thread queues while this runs are left for the next call.
        """
        if self._ready is None:
            raise RuntimeError("start() the source before polling")
        items: list[Frame | BusError] = []
        errors = self._errors
        while errors:
            error = errors.popleft()
            if error.kind is BusErrorKind.CLOSED:
                # The thread's final error (it ends on CLOSED): not handed out again by idle.
                self._terminal_polled = True
            items.append(error)
        frames = self._frames
        popleft = frames.popleft
        # As many as are queued now (never more: the thread may drop the oldest meanwhile).
        for _ in range(len(frames)):
            try:
                items.append(popleft())
            except IndexError:  # pragma: no cover - emptied by an overflow drop meanwhile
                break
        if not items:
            idle = self._idle()
            if idle is not None:
                if idle is self._terminal:
                    if self._terminal_polled:
                        return items
                    self._terminal_polled = True
                items.append(idle)
        return items

    def _pop(self) -> Frame | BusError | None:
        if self._errors:
            return self._errors.popleft()
        if self._frames:
            return self._frames.popleft()
        return None

    def _idle(self) -> BusError | None:
        """Nothing queued: the final error if the reader has ended, a stall, or None."""
        if self._terminal is not None:
            return self._terminal
        thread = self._thread
        if thread is not None and not thread.is_alive():
            self._terminal = BusError(
                kind=BusErrorKind.CLOSED,
                detail="the reader thread has ended",
                t_us=self._clock_us(),
            )
            return self._terminal
        since = self._recv_since_ns
        if since is None:
            return None
        waited_ns = time.monotonic_ns() - since
        # One report per stuck call: the call is known by the time it began.
        if waited_ns > self._stall_ns and since != self._stall_reported_ns:
            self._stall_reported_ns = since
            error = BusError(
                kind=BusErrorKind.READER_STALLED,
                detail=f"bus.recv() has not returned for {waited_ns / 1e9:.3f} s",
                t_us=self._clock_us(),
            )
            self.stats.errors[error.kind] += 1
            return error
        return None

    # ---- the reader thread ----------------------------------------------------------------

    def _run(self) -> None:
        last_kind: BusErrorKind | None = None
        bus = self._bus
        try:
            while not self._stop.is_set():
                self._recv_since_ns = time.monotonic_ns()
                try:
                    message = bus.recv(self._receive_timeout_s)
                except Exception as exc:  # every failure becomes a BusError, none kills us
                    self._recv_since_ns = None
                    kind = classify_error(exc)
                    error = BusError(kind=kind, detail=describe_error(exc), t_us=self._clock_us())
                    self.stats.errors[kind] += 1
                    if kind is not last_kind:
                        self._post_error(error)
                    last_kind = kind
                    if kind is BusErrorKind.CLOSED:
                        self._terminal = error
                        return
                    self._stop.wait(self._error_backoff_s)
                    continue
                self._recv_since_ns = None
                if message is None:
                    continue
                t_us = self._clock_us()
                last_kind = None
                self._post_frame(message, t_us)
        finally:
            self._recv_since_ns = None
            self._wake(always=True)

    def _post_frame(self, message: can.Message, read_us: int) -> None:
        stamp = message.timestamp
        bus_us = round(stamp * 1e6) if isinstance(stamp, float) and math.isfinite(stamp) else 0
        t_us = read_us
        if bus_us > 0 and self._use_bus_timestamps:
            t_us, plausible = self._stamper.stamp(bus_us, read_us)
            if plausible:
                self.stats.bus_stamped += 1
            else:
                self.stats.stamps_refused += 1
        last = self._last_t_us
        if last is not None and t_us < last:
            t_us = last  # never back in time: frames stay in order on the clock too
        self._last_t_us = t_us
        frame = Frame(
            arbitration_id=message.arbitration_id,
            data=bytes(message.data),
            t_us=t_us,
            is_extended=message.is_extended_id,
            is_remote=message.is_remote_frame,
            is_error=message.is_error_frame,
            bus_timestamp_us=bus_us,
            read_t_us=read_us,
        )
        self.stats.frames += 1
        if len(self._frames) == self._frames.maxlen:
            self.stats.dropped += 1
        self._frames.append(frame)
        if frame.is_error and frame.arbitration_id & CAN_ERR_BUSOFF:
            kind = BusErrorKind.BUS_OFF
            self.stats.errors[kind] += 1
            self._errors.append(BusError(kind=kind, detail="bus-off error frame", t_us=read_us))
            self._wake(always=True)
        elif self._waiting:
            self._wake()

    def _post_error(self, error: BusError) -> None:
        self._errors.append(error)
        self._wake(always=True)

    def _wake(self, *, always: bool = False) -> None:
        """Wake a waiting ``read``; at most one wake-up is in flight at a time.

        A frame wakes the loop only while a ``read`` waits (``poll`` needs none); errors and
        the thread's end always do, so that a closed loop is noticed and the thread stops.
        """
        loop = self._loop
        if loop is None or not (always or self._waiting):
            return
        with self._lock:
            if self._wake_pending:
                return
            self._wake_pending = True
        try:
            loop.call_soon_threadsafe(self._on_wake)
        except RuntimeError:
            # The loop is closed: nobody is left to read, so the thread stops.
            self._stop.set()

    def _on_wake(self) -> None:
        with self._lock:
            self._wake_pending = False
        if self._ready is not None:
            self._ready.set()


__all__ = ["AsyncFrameSource", "Frame", "SourceStats"]
