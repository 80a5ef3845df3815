"""The controller's public API under its established name: ``daemon.core.controller`` re-exported.

Users and scripts import the paper's control law as ``daemon.controller``; the law itself lives in
the pure core (``daemon.core.controller``), and this module adds nothing to it.
"""

from daemon.core.controller import (
    PAPER,
    ControllerParams,
    assistive_command,
    incircle_radius,
    projection_angle,
    rolling_rate,
)

__all__ = [
    "PAPER",
    "ControllerParams",
    "assistive_command",
    "incircle_radius",
    "projection_angle",
    "rolling_rate",
]
