"""Offline tools, each a subcommand of the CLI: the one-process simulator and its simulated
people, log replay, the evaluation, and the benchmarks. Nothing but the CLI imports them."""
