"""wheelassist daemon: controller, estimator, safety envelope, service and CLI."""

__version__ = "0.1.0"
