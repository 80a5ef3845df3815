"""Benchmarks of the wheelassist daemon against a naive python-can + cantools baseline.

``daemon.tools.bench.baseline`` is the baseline (frozen once the optimising started: see
docs/bench.md);
``daemon.tools.bench.run`` is the suite behind ``wheelassist bench``.
"""
