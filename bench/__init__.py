"""Benchmarks of the wheelassist daemon against a naive python-can + cantools baseline.

``bench.baseline`` is the baseline (frozen once the optimising started: see bench/README.md);
``bench.run`` is the suite behind ``wheelassist bench``.
"""
