"""What moves the simulated chair's joystick module: the interface a stick source meets.

``WhillNode`` samples a ``JoystickSource`` once per Joystick frame with the time and the
chair's true pose; the source returns ``forward`` and ``side`` in [-1, 1] (``side`` +1 = full
right, as the user sees it) and the button bits. The sources themselves (scripts, route
followers, simulated people) are the experiment, not the chair: they live in
``daemon.tools.sim``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

from daemon.core.frames import BUTTON_ASSIST_TOGGLE, BUTTON_PROFILE_STEP

__all__ = [
    "BUTTON_ASSIST_TOGGLE",
    "BUTTON_PROFILE_STEP",
    "NEUTRAL",
    "JoystickSample",
    "JoystickSource",
    "PoseLike",
    "clamp_unit",
]


class PoseLike(Protocol):
    """What a simulated user looks at: the chair's true planar pose."""

    @property
    def x_m(self) -> float: ...

    @property
    def y_m(self) -> float: ...

    @property
    def psi_rad(self) -> float: ...


@dataclass(frozen=True, slots=True)
class JoystickSample:
    forward: float
    side: float
    buttons: int = 0


NEUTRAL = JoystickSample(forward=0.0, side=0.0, buttons=0)


class JoystickSource(Protocol):
    def sample(self, t_us: int, truth: PoseLike) -> JoystickSample: ...


def clamp_unit(value: float) -> float:
    """``value`` clamped to [-1, 1], a stick deflection's range."""
    return min(1.0, max(-1.0, value))
