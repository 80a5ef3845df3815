"""The generated documents, from one command: ``make docs`` (``python -m daemon.tools.docs``).

What is generated: the ``fault-table`` block of docs/faults.md (from
``daemon.core.faults.TABLE``), docs/fault-matrix.md and the ``hazards`` block of
docs/safety.md (from the runs of ``daemon.tools.sim.faultmatrix``), the ``soak`` block of
docs/safety.md (the short soak, ``daemon.tools.sim.soak``) and config/default.yaml (from the
parameter declarations). ``--long-soak`` adds the ``soak-long`` block (hours).

Guarantees: the same tree gives the same bytes (simulated time only: no wall times, dates or
machine facts in a generated block); nothing outside the generated parts is touched; the tests
compare the committed files against the same renderers (``generate.stale``) and write nothing.
"""
