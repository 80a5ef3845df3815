"""Parameters of the service that the pure core does not read: recording, and the one section
only the offline tools accept (``simulation``).

The tick's sections (timing, monitors, profiles) are in ``daemon.core.sections``; the
controller's, the envelope's, the estimator's and the bus's in their own modules. Each is
declared once with ``daemon.core.params.param``; ``daemon.config.loader`` validates YAML
against these declarations.
"""

from __future__ import annotations

from dataclasses import dataclass

from daemon.core.params import param

PATH_MAX_CHARS = 4095
"""Linux's PATH_MAX (4096 bytes) less its terminating NUL."""


@dataclass(frozen=True, slots=True)
class Recording:
    """The black-box recorder (python-can log formats, rotated and bounded)."""

    enabled: bool = param(True, doc="record every received and sent frame")
    directory: str = param(
        "/var/log/wheelassist",
        max_len=PATH_MAX_CHARS,
        doc="where the rotating logs go: an absolute path, not / nor in a system directory",
    )
    format: str = param("blf", choices=("blf", "asc", "log", "csv"), doc="log file format")
    max_file_mb: float = param(
        16.0,
        unit="MiB",
        lo=0.1,
        hi=4096.0,
        doc="rotate at this size at the most (earlier on a small budget or disk: 1/8 of either)",
    )
    max_total_mb: float = param(
        256.0,
        unit="MiB",
        lo=1.0,
        hi=65536.0,
        doc="delete the oldest files past this total (files holding a stop: up to half of it)",
    )
    flush_interval_s: float = param(
        1.0, unit="s", lo=0.05, hi=10.0, doc="a power cut loses at most this much"
    )
    queue_frames: int = param(
        20000, lo=100, hi=10_000_000, doc="frames buffered before drops are counted"
    )


@dataclass(frozen=True, slots=True)
class Simulation:
    """Settings of the offline tools only (``sim``, ``evaluate``, ``replay``): ``run`` and
    ``check-config`` refuse the whole section (``check-config --simulation`` accepts it), so
    nothing here can reach a chair."""

    lift_limits: bool = param(
        False,
        doc=(
            "the envelope's limits may go past the chair's maxima up to their simulation "
            "ceilings (daemon.core.safety.Limits sim_hi: 3.5 m/s forward and at the rim), as the "
            "evaluation does to drive the paper's v_m"
        ),
    )
