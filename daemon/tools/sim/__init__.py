"""The daemon against the simulated WHILL on one virtual bus: simulation, fault injection, the
routes and simulated people that move the stick, and the real-time ``responder``."""
