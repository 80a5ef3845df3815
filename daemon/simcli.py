"""``wheelassist sim``: the embedded default demo and the simulated-time test bench's CLI."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from daemon.config import ConfigError
from daemon.exitcodes import ExitCode
from daemon.settings import Config, load_config
from daemon.simulation import SimResult, Simulation, make_route
from drivers.whill_sim import RouteFollower, load_route_csv


def _status_printer(quiet: bool) -> Any:
    if quiet:
        return None
    tty = sys.stdout.isatty()

    def show(line: str) -> None:
        if tty:
            print("\r" + line, end="", flush=True)
        else:
            print(line, flush=True)

    return show


def format_summary(result: SimResult) -> str:
    s = result.summary()
    faults = ", ".join(f"{f['code']}@{f['t_s']}s" for f in s["faults_detected"]) or "none"
    rejected = ", ".join(f"{k}={v}" for k, v in s["frames_rejected"].items()) or "none"
    latencies = ", ".join(f"{x} ms" for x in s["stop_latency_ms"] if x is not None) or "none"
    lines = [
        "summary",
        f"  finished route      {'yes' if s['finished'] else 'no'} in {s['duration_s']:.1f} s",
        f"  distance            {s['distance_m']:.1f} m",
        f"  max speed           {s['max_speed_mps']:.2f} m/s",
        f"  max yaw rate        {s['max_yaw_rate_radps']:.2f} rad/s",
        f"  max lateral accel   {s['max_lateral_accel_mps2']:.2f} m/s^2",
        f"  commands sent       {s['commands_sent']}",
        f"  envelope clips      {s['envelope_clips']}",
        f"  limit violations    {s['limit_violations']}",
        f"  faults              {faults}",
        f"  stop latencies      {latencies} (late: {s['stops_late']})",
        f"  frames rejected     {rejected}",
    ]
    return "\n".join(lines)


def build_simulation(args: argparse.Namespace, cfg: Config) -> Simulation:
    from daemon.faultinject import hooks_from_specs
    from daemon.recorder import open_sync_recorder

    points = load_route_csv(args.route_file) if args.route_file else make_route(args.route)
    recorder = open_sync_recorder(Path(args.log)) if args.log else None
    hooks, specs = hooks_from_specs(args.fault)
    sim = Simulation(
        cfg,
        RouteFollower(points),
        seed=args.seed,
        duration_s=args.duration,
        realtime=args.realtime,
        recorder=recorder,
        hooks=hooks,
        status=_status_printer(args.quiet),
    )
    sim.result.faults_injected = specs
    return sim


def main(args: argparse.Namespace) -> int:
    overrides = list(args.overrides)
    if args.no_assist:
        overrides.append("controller.n=1")
    cfg = load_config(args.config, overrides)
    try:
        sim = build_simulation(args, cfg)
    except (ValueError, OSError, NotImplementedError) as exc:
        # A bad route file, log path or fault spec is a usage error, not a crash.
        raise ConfigError([str(exc)]) from None
    try:
        result = sim.run()
    except Exception as exc:  # the summary still goes out, marked as a crash
        result = sim.result
        result.crashed = True
        print(f"\nwheelassist sim: crashed: {exc!r}", file=sys.stderr)
    if not args.quiet and sys.stdout.isatty():
        print()
    print(format_summary(result))
    if args.summary_json:
        Path(args.summary_json).write_text(json.dumps(result.summary(), indent=2) + "\n")
    if result.crashed:
        return ExitCode.FAILURE
    return ExitCode.OK if result.limit_violations == 0 else ExitCode.FAILURE


__all__ = ["build_simulation", "format_summary", "main"]
