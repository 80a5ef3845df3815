"""The simulated WHILL Model C's motor controller: the plant (``model``), its node on the CAN
bus (``node``) and the interface of whatever moves its joystick (``stick``)."""
