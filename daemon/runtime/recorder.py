"""Recording frames to python-can log files (.blf, .asc, .log, .csv, ... by extension).

``SyncRecorder`` writes in the caller's thread: right for the simulator on simulated time,
where nothing is real-time. It never drops a frame (a failing write raises), so its recordings
hold no RecordingGap markers. The service uses the black-box recorder (off the hot path,
rotating, bounded, marking what it loses: ``daemon.runtime.blackbox``) instead.
"""

from __future__ import annotations

from pathlib import Path

import can


class SyncRecorder:
    """Every frame, in the order given, to one log file; the format comes from the suffix."""

    def __init__(self, path: Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        self._logger = can.Logger(str(path))
        self.frames = 0

    def record(self, msg: can.Message) -> None:
        self._logger.on_message_received(msg)
        self.frames += 1

    def close(self) -> None:
        self._logger.stop()


def open_sync_recorder(path: Path) -> SyncRecorder:
    suffixes = {".blf", ".asc", ".log", ".csv", ".trc", ".mf4", ".txt"}
    if path.suffix.lower() not in suffixes:
        raise ValueError(
            f"--log {path}: unknown log format {path.suffix!r} (use .blf .asc .log .csv)"
        )
    return SyncRecorder(path)
