"""``python -m daemon.tools.docs``: regenerate the generated documents (``make docs``).

``--check`` writes nothing and exits 1 naming each stale file; ``--only`` picks the parts
(``table``: seconds; ``matrix``: the fault-injection matrix, minutes; ``soak``: the short soak,
minutes); ``--long-soak`` also runs the 8-hour soak (simulated; tens of minutes) for its block.
Figures that depend on the machine (wall times, memory) are printed, never written.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

from daemon.config.settings import load_config
from daemon.tools.docs.generate import (
    REPO,
    Output,
    matrix_outputs,
    soak_output,
    stale,
    table_outputs,
    write,
)
from daemon.tools.sim import faultmatrix, soak

PARTS = ("table", "matrix", "soak")


def _matrix(failures: list[str]) -> list[Output]:
    cfg = load_config()
    verdicts = faultmatrix.run_matrix(faultmatrix.build_cases(cfg))
    failures += [
        f"matrix case {v.case.name}: {'; '.join(v.problems)}" for v in verdicts if not v.ok
    ]
    return matrix_outputs(verdicts, cfg)


def _soak(long: bool, failures: list[str]) -> Output:
    hours = soak.LONG_HOURS if long else soak.SHORT_S / 3600.0
    seed = soak.LONG_SEED if long else soak.SHORT_SEED
    windows = soak.long_windows(hours) if long else soak.SHORT_WINDOWS_S
    with tempfile.TemporaryDirectory(prefix="wheelassist-soak-") as tmp:
        directory = Path(tmp) / "blackbox"
        log, result, recorder = soak.run_soak(hours * 3600.0, directory, windows, seed=seed)
        line = soak.soak_line("Long" if long else "Short", seed, log, result, recorder, directory)
    print(f"soak (machine-dependent): {soak.machine_report(log, recorder)}")
    if not line.endswith("pass."):
        failures.append(line)
    return soak_output(line, long=long)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m daemon.tools.docs", description=__doc__)
    ap.add_argument("--check", action="store_true", help="write nothing; exit 1 if stale")
    ap.add_argument("--only", action="append", choices=PARTS, help="a part (repeatable)")
    ap.add_argument("--long-soak", action="store_true", help="also the 8-hour soak's block")
    ap.add_argument("--root", type=Path, default=REPO, help="the checkout (default: this one)")
    args = ap.parse_args(argv)
    parts = args.only or list(PARTS)
    outputs: list[Output] = []
    failures: list[str] = []
    for part in parts:
        start = time.monotonic()
        if part == "table":
            outputs += table_outputs()
        elif part == "matrix":
            outputs += _matrix(failures)
        else:
            outputs.append(_soak(False, failures))
        print(f"{part}: {time.monotonic() - start:.0f} s wall")
    if args.long_soak:
        outputs.append(_soak(True, failures))
    if args.check:
        messages = stale(outputs, args.root)
        print("\n".join(messages) or "all generated files are current")
        return 1 if messages else 0
    for path in write(outputs, args.root):
        print(f"wrote {path}")
    for failure in failures:
        print(f"FAIL {failure}", file=sys.stderr)
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
