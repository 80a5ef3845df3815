"""Frames in, decisions out as frames: ``DaemonCore`` joins the CAN codec (``drivers.can``) and
the pure ``tick`` (``daemon.core``), without I/O or a clock, for the service, simulator and
replay."""
