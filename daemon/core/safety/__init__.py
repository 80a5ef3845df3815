"""The safety envelope: the last gate before a command becomes a CAN ``WheelCommand``.

The paper's safety constraints (iii) and (iv) bound the blended command u = (1/n)[u_u +
(n - 1) u_c] (Eq:theControllerMainDefi); on top of them (controller-notes.md choice 3) the
daemon enforces hard limits no controller parameter set can exceed. Every stop is a controlled
stop that ends with ``Enable = 0`` (choice 5); a NaN or an infinity starts one (choice 6).
Units are SI; the vehicle is the paper's unicycle (Eq:Kinematicofvehicle).

One idea per module, lowest first:

* :mod:`~daemon.core.safety.limits`: the declaration of the limits, the chair's maxima, the
  speed profiles (:func:`scale_limits`) and the names of the bounds (:class:`EnvelopeLimit`);
* :mod:`~daemon.core.safety.axis` and :mod:`~daemon.core.safety.prepared`: the gate's one-axis
  step and its validated limits;
* :mod:`~daemon.core.safety.gate`: :func:`gate`, :func:`controlled_stop_step`,
  :func:`brake_step`;
* :mod:`~daemon.core.safety.deadlines`: :func:`stop_deadline_s`, :func:`brake_deadline_s`;
* :mod:`~daemon.core.safety.checker`: the independent checker :func:`violations` and its
  history (:func:`monitor_step`), which never imports the gate.

The rules the gate and the checker each implement on their own (elapsed time, acceleration
classes, tightened limits) are specified in docs/envelope.md. This package re-exports the
public names of its modules (the function ``gate`` hides the submodule of that name as an
attribute: import the module as ``from daemon.core.safety.gate import ...``).
"""

from daemon.core.safety.checker import (
    EPS,
    EPS_REL,
    MonitorState,
    Violation,
    brake_monitor,
    holds_ahead,
    monitor_step,
    violations,
)
from daemon.core.safety.deadlines import brake_deadline_s, stop_deadline_s
from daemon.core.safety.gate import (
    REARM_NEUTRAL,
    GateResult,
    GateState,
    SafetyFault,
    brake_step,
    controlled_stop_step,
    envelope_target,
    gate,
)
from daemon.core.safety.limits import (
    MIN_STEP_S,
    EnvelopeLimit,
    Limits,
    check_consistency,
    scale_limits,
)

__all__ = [
    "EPS",
    "EPS_REL",
    "MIN_STEP_S",
    "REARM_NEUTRAL",
    "EnvelopeLimit",
    "GateResult",
    "GateState",
    "Limits",
    "MonitorState",
    "SafetyFault",
    "Violation",
    "brake_deadline_s",
    "brake_monitor",
    "brake_step",
    "check_consistency",
    "controlled_stop_step",
    "envelope_target",
    "gate",
    "holds_ahead",
    "monitor_step",
    "scale_limits",
    "stop_deadline_s",
    "violations",
]
