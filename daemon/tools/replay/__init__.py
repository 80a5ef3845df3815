"""Replay of recordings through the daemon's own core: the regression oracle (``--compare``),
bounded reading of damaged logs, and real-time play onto a bus."""
