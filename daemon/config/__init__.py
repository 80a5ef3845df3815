"""The configuration: bounded YAML reading, the declared sections, and the checked ``Config``
that the service, the simulator and replay are built from."""
