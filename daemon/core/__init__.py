"""The pure core: the paper's control law, the estimator, the safety envelope, the fault table and
the one ``tick``. Standard library only, no I/O, no clock: time comes in as integer microseconds,
so the service, the simulator, replay and the benchmarks all run this very code."""
