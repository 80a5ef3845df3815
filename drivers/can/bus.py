"""The one place that opens a python-can bus, and guarded reading and sending for asyncio.

- ``open_bus(config, receive_ids=...)`` opens any python-can interface from a ``BusConfig``,
  with receive filters for the identifiers the receiver takes (in the kernel where the
  interface supports it, as SocketCAN does; python-can filters in software otherwise). The
  ``virtual`` interface (in-process tests) is opened with ``preserve_timestamps=True``, since
  python-can's virtual bus otherwise overwrites every frame's timestamp with its own clock.
- ``AsyncFrameSource`` reads for an asyncio program without python-can's
  Notifier/AsyncBufferedReader: those can leave a coroutine waiting forever when an interface
  goes down, because the asyncio notifier does not route ``bus.recv`` errors to its listeners
  and AsyncBufferedReader has no way to pass an error on (python-can issue 1865), and errors
  raised in listener callbacks on the event loop bypass the notifier's error handling
  (python-can issue 1912). Here a dedicated thread calls ``bus.recv(timeout)`` and hands
  frames to the loop; every ``read`` has its own timeout, and every failure comes back as a
  ``BusError`` value (interface down, bus-off, closed, stalled reader, ...) instead of a hang.
- ``FrameSender`` wraps ``bus.send``: a ``can.CanError`` (or any other failure of the
  interface) becomes a counted, reported ``BusError``, never an exception in the control loop.

Wheel commands are sent by the control loop, one ``FrameSender.send`` per tick, and never with
python-can's ``send_periodic``: a periodic broadcast task (SocketCAN's BCM runs in the kernel)
would keep repeating the last command if the daemon stalled or died, where silence makes the
motor controller brake on its own.

Timestamps are integer microseconds on the source's clock (the monotonic clock by default).
``Frame.t_us`` is when the frame arrived: the interface's own receive timestamp
(``Message.timestamp``: the kernel's on SocketCAN) mapped onto that clock when it is present
and plausible, else the moment ``bus.recv`` returned it (``Frame.read_t_us``). A reader that
is late under load (the GIL, a busy machine) would otherwise stamp a whole burst with its own
lateness: two encoder frames 10 ms apart read 1 ms apart look like a wheel five times as fast
(a false ENCODER_IMPLAUSIBLE). SocketCAN and python-can's virtual bus stamp with the wall
clock (``time.time()``); the offset between the wall clock and the source's clock is measured
at ``start`` and again if the wall clock is stepped. A stamp already on the source's clock
(python-can's virtual bus with ``preserve_timestamps`` passing on a sender's monotonic
stamps, as the simulated chair in one process sends them) is taken as it is. A stamp counts
as plausible when it lies at most ``BUS_STAMP_MAX_AGE_US`` before the read and at most
``BUS_STAMP_MAX_AHEAD_US`` after it (the clock offset's measurement error; such a stamp is
taken as the read time); anything else (absent, zero, another clock) falls back to the read
time. ``t_us`` never decreases from one frame to the next, so a mix of both never reorders
the frames' time.
"""

from __future__ import annotations

import asyncio
import collections
import enum
import errno
import logging
import math
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from types import TracebackType
from typing import Any, NamedTuple

import can

from daemon.core.params import param

LOG = logging.getLogger(__name__)

CAN_ERR_BUSOFF = 0x040
"""SocketCAN error class bit (linux/can/error.h) carried in an error frame's identifier."""
_STANDARD_ID_MASK = 0x7FF
_ERROR_QUEUE = 64
BUS_STAMP_MAX_AGE_US = 500_000
"""A bus timestamp further than this before the read is not trusted (another clock, most
likely; a reader that late has reported READER_STALLED anyway)."""
BUS_STAMP_MAX_AHEAD_US = 2_000
"""A bus timestamp up to this far after the read is the clock offset's measurement error:
the frame is stamped with the read time. Further ahead it is not trusted."""
_OFFSET_REMEASURE_US = 1_000_000
"""At most once a second: a wall-clock stamp that no longer maps plausibly re-measures the
offset (the wall clock was stepped)."""


def wall_us() -> int:
    return time.time_ns() // 1000


def monotonic_us() -> int:
    return time.monotonic_ns() // 1000


@dataclass(frozen=True, slots=True)
class BusConfig:
    """How to reach the bus. Any python-can interface; ``virtual`` for in-process tests."""

    interface: str = param(
        "socketcan", doc="python-can interface (socketcan, virtual, pcan, kvaser, slcan, ...)"
    )
    channel: str = param("can0", doc="interface channel (can0, vcan0; any name for virtual)")
    bitrate: int = param(
        500_000,
        unit="bit/s",
        lo=10_000,
        hi=1_000_000,
        doc="bit rate, as the DBC's Baudrate (SocketCAN takes it from `ip link` instead)",
    )
    receive_timeout_s: float = param(
        0.05,
        unit="s",
        lo=0.001,
        hi=1.0,
        doc="longest single bus.recv() call of the reader thread (bounds how soon it stops)",
    )
    send_timeout_s: float = param(
        0.001,
        unit="s",
        lo=0.0,
        hi=0.005,
        doc="how long a send may wait for room in the transmit queue before it counts as failed",
    )
    queue_frames: int = param(
        1024,
        lo=16,
        hi=1_000_000,
        doc="received frames buffered for the control loop; past it the oldest are dropped",
    )
    error_backoff_s: float = param(
        0.1, unit="s", lo=0.001, hi=10.0, doc="pause after a receive error before trying again"
    )
    stall_timeout_s: float = param(
        0.5,
        unit="s",
        lo=0.01,
        hi=10.0,
        doc="a bus.recv() call overdue by this much is reported as a stalled reader",
    )
    kernel_filters: bool = param(
        True, doc="install receive filters for the identifiers the receiver accepts"
    )


class BusErrorKind(enum.StrEnum):
    INTERFACE_DOWN = "interface-down"
    BUS_OFF = "bus-off"
    CLOSED = "closed"
    """The bus was shut down (or its file descriptor closed): final, the reader stops."""
    TX_BUFFER_FULL = "tx-buffer-full"
    READER_STALLED = "reader-stalled"
    """bus.recv() has not come back for stall_timeout_s past its own timeout."""
    IO_ERROR = "io-error"
    """Any other failure of the interface."""


@dataclass(frozen=True, slots=True)
class BusError:
    """A failure of the bus, reported as a value (never raised into the control loop)."""

    kind: BusErrorKind
    detail: str
    t_us: int


class BusOpenError(Exception):
    """The bus could not be opened (the CLI's exit code 3)."""


class Frame(NamedTuple):
    """A frame as read. ``t_us``: when it arrived, on the source's clock (the module
    docstring: the bus timestamp mapped, else the read time)."""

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


def receive_filters(ids: Iterable[int]) -> list[dict[str, Any]]:
    """python-can exact-match filters for 11-bit ``ids``.

    Refuses an empty set: python-can reads no filters as "let everything through".
    """
    wanted = sorted(set(ids))
    if not wanted:
        raise ValueError("no identifiers to receive")
    for i in wanted:
        if not 0 <= i <= _STANDARD_ID_MASK:
            raise ValueError(f"not an 11-bit identifier: {i!r}")
    return [{"can_id": i, "can_mask": _STANDARD_ID_MASK, "extended": False} for i in wanted]


def open_bus(config: BusConfig, *, receive_ids: Iterable[int] | None = None) -> can.BusABC:
    """Open the configured bus; with ``receive_ids``, only those identifiers are received.

    Raises BusOpenError for anything that keeps the bus from opening.
    """
    kwargs: dict[str, Any] = {
        "interface": config.interface,
        "channel": config.channel,
        "bitrate": config.bitrate,
    }
    if receive_ids is not None and config.kernel_filters:
        kwargs["can_filters"] = receive_filters(receive_ids)
    if config.interface == "virtual":
        kwargs["preserve_timestamps"] = True
    try:
        return can.Bus(**kwargs)
    except Exception as exc:  # any interface, any driver: all of it means "not opened"
        raise BusOpenError(
            f"cannot open {config.interface} channel {config.channel!r}: {exc}"
        ) from exc


def classify_error(exc: BaseException) -> BusErrorKind:
    """Map an interface's exception to a kind, by errno where it carries one, else by text."""
    code = getattr(exc, "error_code", None) if isinstance(exc, can.CanError) else None
    if code is None:
        code = getattr(exc, "errno", None)
    cause = exc.__cause__
    if code is None and isinstance(cause, OSError):
        code = cause.errno
    text = str(exc).lower()
    if code in (errno.ENETDOWN, errno.ENODEV, errno.ENXIO) or "network is down" in text:
        return BusErrorKind.INTERFACE_DOWN
    if "bus-off" in text or "bus off" in text or "busoff" in text:
        return BusErrorKind.BUS_OFF
    if code == errno.EBADF or "closed" in text or "shut down" in text:
        return BusErrorKind.CLOSED
    if code in (errno.ENOBUFS, errno.EAGAIN) or "buffer full" in text:
        return BusErrorKind.TX_BUFFER_FULL
    return BusErrorKind.IO_ERROR


def _describe(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {exc}"


@dataclass(slots=True)
class SendStats:
    sent: int = 0
    failed: int = 0
    failed_by_kind: dict[BusErrorKind, int] = field(
        default_factory=lambda: dict.fromkeys(BusErrorKind, 0)
    )
    last_error: BusError | None = None


class FrameSender:
    """Sends one frame per call; a failure is counted and returned, never raised.

    For the control loop: the wheel command of each tick goes out through ``send`` (never
    through ``send_periodic``, see the module docstring). ``send_timeout_s`` bounds how long
    a full transmit queue can hold the loop.
    """

    def __init__(
        self,
        bus: can.BusABC,
        *,
        send_timeout_s: float = 0.001,
        clock_us: Callable[[], int] = monotonic_us,
    ) -> None:
        if not (math.isfinite(send_timeout_s) and send_timeout_s >= 0.0):
            raise ValueError(f"send_timeout_s must be finite and >= 0, got {send_timeout_s!r}")
        self._bus = bus
        self._timeout_s = send_timeout_s
        self._clock_us = clock_us
        self.stats = SendStats()

    @classmethod
    def from_config(
        cls, bus: can.BusABC, config: BusConfig, *, clock_us: Callable[[], int] = monotonic_us
    ) -> FrameSender:
        return cls(bus, send_timeout_s=config.send_timeout_s, clock_us=clock_us)

    def send(
        self, arbitration_id: int, data: bytes, *, timestamp_us: int | None = None
    ) -> BusError | None:
        """Send a classic 11-bit data frame; None when it went out, else the counted error.

        ``timestamp_us`` sets the frame's timestamp, which only the virtual bus (opened with
        preserve_timestamps) passes on to receivers, e.g. a simulation's own clock.
        """
        try:
            message = can.Message(
                timestamp=0.0 if timestamp_us is None else timestamp_us / 1e6,
                arbitration_id=arbitration_id,
                data=data,
                is_extended_id=False,
                check=True,
            )
            self._bus.send(message, timeout=self._timeout_s)
        except Exception as exc:  # the control loop must survive any interface failure
            error = BusError(classify_error(exc), _describe(exc), self._clock_us())
            self.stats.failed += 1
            self.stats.failed_by_kind[error.kind] += 1
            self.stats.last_error = error
            return error
        self.stats.sent += 1
        return None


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

    ``use_bus_timestamps``: stamp frames with their bus timestamp where plausible (the module
    docstring); False stamps every frame with its read time.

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
        self._wall_clock_us = wall_clock_us
        self._wall_offset_us = 0
        """Wall clock minus the source's clock (``_measure_offset``)."""
        self._offset_measured_us: int | None = None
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
        self._measure_offset()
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
                BusErrorKind.CLOSED, "the reader thread has ended", self._clock_us()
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
                BusErrorKind.READER_STALLED,
                f"bus.recv() has not returned for {waited_ns / 1e9:.3f} s",
                self._clock_us(),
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
                    error = BusError(kind, _describe(exc), self._clock_us())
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
            t_us = self._arrival_us(bus_us, read_us)
        last = self._last_t_us
        if last is not None and t_us < last:
            t_us = last  # never back in time: frames stay in order on the clock too
        self._last_t_us = t_us
        frame = Frame(
            message.arbitration_id,
            bytes(message.data),
            t_us,
            message.is_extended_id,
            message.is_remote_frame,
            message.is_error_frame,
            bus_us,
            read_us,
        )
        self.stats.frames += 1
        if len(self._frames) == self._frames.maxlen:
            self.stats.dropped += 1
        self._frames.append(frame)
        if frame.is_error and frame.arbitration_id & CAN_ERR_BUSOFF:
            kind = BusErrorKind.BUS_OFF
            self.stats.errors[kind] += 1
            self._errors.append(BusError(kind, "bus-off error frame", read_us))
            self._wake(always=True)
        elif self._waiting:
            self._wake()

    def _measure_offset(self) -> None:
        """Wall clock minus the source's clock, read between two readings of the latter."""
        before = self._clock_us()
        wall = self._wall_clock_us()
        after = self._clock_us()
        self._wall_offset_us = wall - (before + after) // 2
        self._offset_measured_us = after

    def _arrival_us(self, bus_us: int, read_us: int) -> int:
        """The bus timestamp on the source's clock, or ``read_us`` if it is not plausible."""
        for offset in (self._wall_offset_us, 0):
            age = read_us - (bus_us - offset)
            if 0 <= age <= BUS_STAMP_MAX_AGE_US:
                self.stats.bus_stamped += 1
                return bus_us - offset
            if -BUS_STAMP_MAX_AHEAD_US <= age < 0:
                self.stats.bus_stamped += 1
                return read_us
        measured = self._offset_measured_us
        if measured is None or abs(read_us - measured) >= _OFFSET_REMEASURE_US:
            self._measure_offset()
            age = read_us - (bus_us - self._wall_offset_us)
            if -BUS_STAMP_MAX_AHEAD_US <= age <= BUS_STAMP_MAX_AGE_US:
                self.stats.bus_stamped += 1
                return min(bus_us - self._wall_offset_us, read_us)
        self.stats.stamps_refused += 1
        return read_us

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


__all__ = [
    "BUS_STAMP_MAX_AGE_US",
    "BUS_STAMP_MAX_AHEAD_US",
    "CAN_ERR_BUSOFF",
    "AsyncFrameSource",
    "BusConfig",
    "BusError",
    "BusErrorKind",
    "BusOpenError",
    "Frame",
    "FrameSender",
    "SendStats",
    "SourceStats",
    "classify_error",
    "monotonic_us",
    "open_bus",
    "receive_filters",
    "wall_us",
]
