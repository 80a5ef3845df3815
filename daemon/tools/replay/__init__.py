"""Replay of recordings through the daemon's own core: the regression oracle (``--compare``),
bounded reading of damaged logs, and real-time play onto a bus.

One idea per module: ``read`` (reading logs), ``own`` (the daemon's frames, a log's direction),
``resync`` (the state machine), ``oracle`` (the comparison), ``result`` (findings and verdict),
``writers`` (``--out``), ``progress``, ``play`` (``--play``), ``run`` (``replay()``, the loop)
and ``cli`` (``main``). The specification is docs/replay.md."""
