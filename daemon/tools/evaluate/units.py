"""The names of the two readings of the paper's v_m (a leaf: the command line imports it
without the simulator; ``daemon.tools.evaluate.speeds`` says what each reading does)."""

from __future__ import annotations

from typing import Literal

SpeedUnits = Literal["kmh", "mps"]
SPEED_UNITS: tuple[SpeedUnits, ...] = ("kmh", "mps")

__all__ = ["SPEED_UNITS", "SpeedUnits"]
