"""Stick scripts shared by the monitor tests: ``(t_s, forward, side)`` points of a
``ScriptedJoystick``."""

from __future__ import annotations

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
