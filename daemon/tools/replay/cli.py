"""``wheelassist replay``: argument handling and exit status.

``main`` replays (``daemon.tools.replay.run.replay``) or plays (``daemon.tools.replay.play``)
the log named on the command line and prints the summary; with ``--compare`` it exits 0 only
if the verdict passes (``ReplayResult.failures``, docs/replay.md: Verdict), 1 on a difference
or a failed condition, and 2 for a path that is no log or bad arguments. Every subcommand
flag is defined in ``daemon.cli``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import can

from daemon.exitcodes import ExitCode
from daemon.tools.replay.play import play_log
from daemon.tools.replay.progress import make_progress
from daemon.tools.replay.result import ReplayResult
from daemon.tools.replay.run import replay


def main(args: argparse.Namespace) -> int:
    """``wheelassist replay LOG [--config F] [--set K=V] [--compare] [--out DIR] [--play]``."""
    from daemon.config.settings import load_config

    cfg = load_config(args.config, args.overrides, simulation=True)
    path = Path(args.log)
    if not path.exists():
        print(f"wheelassist replay: {path}: no such file or directory", file=sys.stderr)
        return ExitCode.CONFIG
    if args.play:
        if args.compare or args.out:
            print(
                "wheelassist replay: --play sends the log; not with --compare/--out",
                file=sys.stderr,
            )
            return ExitCode.CONFIG
        from drivers.can.buserror import BusOpenError

        try:
            played = play_log(path, cfg, interface=args.interface, channel=args.channel)
        except BusOpenError as exc:
            print(f"wheelassist replay: {exc}", file=sys.stderr)
            return ExitCode.BUS
        except (ValueError, NotImplementedError) as exc:
            print(f"wheelassist replay: {exc}", file=sys.stderr)
            return ExitCode.CONFIG
        except can.CanError as exc:
            print(f"wheelassist replay: sending failed: {exc}", file=sys.stderr)
            return ExitCode.FAILURE
        print(f"played {played.sent} frames of {path}")
        for problem in played.problems:
            print(f"  {problem}")
        if played.problems:
            print("not played in full: the log is damaged (see above)")
            return ExitCode.FAILURE
        return ExitCode.OK
    if args.interface is not None or args.channel is not None:
        print("wheelassist replay: --interface/--channel apply only with --play", file=sys.stderr)
    try:
        result = replay(
            path,
            cfg,
            progress=make_progress(not args.no_progress),
            keep_ticks=False,
            out_dir=args.out,
        )
    except (ValueError, NotImplementedError) as exc:  # unknown format, no MF4 support
        print(f"wheelassist replay: {exc}", file=sys.stderr)
        return ExitCode.CONFIG
    except OSError as exc:
        print(f"wheelassist replay: {exc}", file=sys.stderr)
        return ExitCode.CONFIG
    print(result.summary())
    if args.out:
        out = Path(args.out)
        print(f"  wrote           {out / 'replayed.blf'}, {out / 'commands.csv'}")
    if not args.compare:
        return ExitCode.OK
    return _verdict(result)


def _verdict(result: ReplayResult) -> int:
    """``--compare``'s exit status and last lines (docs/replay.md: Verdict)."""
    if result.first_difference is not None:
        print(result.first_difference.describe())
        return ExitCode.FAILURE
    failures = result.failures()
    for why in failures:
        print(f"not verified: {why}")
    if failures:
        return ExitCode.FAILURE
    share = (
        f"{result.ticks_compared} of {result.ticks_verifiable} verifiable ticks "
        f"({100 * result.compared_share:.1f} %)"
    )
    partial = ""
    if result.partial:
        partial = (
            f"; partial: {result.ticks - result.ticks_compared} of {result.ticks} ticks not "
            "verifiable (see above)"
        )
    gaps = len(result.recording_gaps)
    also = f" ({gaps} recording gap(s) not judged, see above)" if gaps else ""
    print(f"identical: {result.frames_compared} frames compared, {share}{partial}{also}")
    return ExitCode.OK


__all__ = ["main"]
