"""The bounds of a simulated run, one definition shared by the command line's parser
(``daemon.cliargs``) and the tools that check their callers' values again (the fault specs of
``faultinject``, the ``responder``'s duration). Standard library only, imports nothing."""

from __future__ import annotations

MAX_DURATION_S = 86_400.0
"""A day of driving, simulated or real: a longer run or a fault later than that is a typo."""

STICK_INTERPOLATIONS = ("linear", "step")
"""``--stick-interp``: between a stick script's rows the stick moves linearly, or holds the
earlier row until the next (``routes.ScriptedJoystick``)."""

__all__ = ["MAX_DURATION_S", "STICK_INTERPOLATIONS"]
