"""The daemon on a real clock and a real bus: the service's loop, its scheduler, systemd's notify
protocol, logging, the recorders and the black box, the SIGHUP reloader and start-up signals."""
