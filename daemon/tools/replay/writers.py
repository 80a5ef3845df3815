"""``replay --out DIR``: the replayed daemon as a recording (``replayed.blf``) and ``commands.csv``.

``replayed.blf`` holds the log's received frames with the replayed daemon's records in place of
the logged ones (RECORDING_GAP markers passed on, since it lacks the same frames): itself a
recording, replayable. ``commands.csv`` has one row per tick: the computed wheel command, mode
and fault bits beside the logged command (empty while the bus was down). Times are kept
absolute: a log on a monotonic clock (before 2000 as a Unix time) starts the BLF at 0.
"""

from __future__ import annotations

import csv
from collections.abc import Iterable
from pathlib import Path
from typing import IO, Any

import can

from daemon.protocol.framed import TickFrames
from daemon.tools.replay.own import fmt_value, payload
from drivers.can.codec import Codec

_UNIX_EPOCH_2000_S = 946_684_800.0


class ReplayWriter:
    """``--out DIR``: ``replayed.blf`` (a recording of the replayed daemon) and ``commands.csv``."""

    CSV_HEADER = (
        "t_s",
        "bus_ok",
        "left_radps",
        "right_radps",
        "enable",
        "mode",
        "fault_bits",
        "logged_left_radps",
        "logged_right_radps",
        "logged_enable",
    )

    def __init__(self, directory: Path, codec: Codec) -> None:
        directory.mkdir(parents=True, exist_ok=True)
        self.codec = codec
        self.log_path = directory / "replayed.blf"
        self.csv_path = directory / "commands.csv"
        self._writer: Any = None
        self._csv_file: IO[str] = self.csv_path.open("w", newline="", encoding="utf-8")
        self._csv = csv.writer(self._csv_file)
        self._csv.writerow(self.CSV_HEADER)

    def _log(self, t_s: float) -> Any:
        if self._writer is None:
            from can.io.blf import BLFWriter

            self._writer = BLFWriter(str(self.log_path))
            if t_s < _UNIX_EPOCH_2000_S:
                # Not a Unix time (a monotonic clock): BLF could keep it only relative to a
                # start it cannot store, so start at 0 and keep every time absolute.
                self._writer.start_timestamp = 0.0
        return self._writer

    def frame(self, msg: Any) -> None:
        self._log(msg.timestamp).on_message_received(msg)

    def records(self, t_s: float, records: Iterable[tuple[int, bytes]]) -> None:
        log = self._log(t_s)
        for arb, data in records:
            log.on_message_received(
                can.Message(
                    timestamp=t_s, arbitration_id=arb, data=data, is_extended_id=False, is_rx=False
                )
            )

    def tick(self, t_s: float, tf: TickFrames, bus_ok: bool, logged: bytes | None) -> None:
        self.records(t_s, tf.records)
        out = tf.output
        row: list[object] = [f"{t_s:.6f}", int(bus_ok)]
        row += self._wheel(tf.wheel_command[1])
        row += [out.mode.name, out.fault_bits]
        row += self._wheel(logged)
        self._csv.writerow(row)

    def _wheel(self, data: bytes | None) -> list[object]:
        values = None if data is None else payload(self.codec, "WheelCommand", data)
        if values is None:
            return ["", "", ""]
        return [
            fmt_value(values["LeftWheelSpeed"]),
            fmt_value(values["RightWheelSpeed"]),
            int(values["Enable"]),
        ]

    def close(self) -> None:
        if self._writer is not None:
            self._writer.stop()
        self._csv_file.close()


__all__ = ["ReplayWriter"]
