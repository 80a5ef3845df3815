"""The simulated WHILL Model C's motor controller only: the plant (``model``), its node on the
CAN bus (``node``, with frame-fault injection in ``tamper``) and the interface of whatever moves
its joystick (``stick``). What moves the stick (routes, scripts, simulated people) is the
experiment and lives in ``daemon.tools.sim``; docs/simulated-chair.md is the specification."""
