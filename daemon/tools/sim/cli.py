"""``wheelassist sim``: the embedded default demo and the simulated-time test bench's CLI."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from daemon.config.loader import ConfigError
from daemon.config.settings import Config, load_config
from daemon.exitcodes import ExitCode
from daemon.tools.sim.routes import RouteFollower, load_route_csv
from daemon.tools.sim.simulation import SimResult, Simulation, make_route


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
        f"  stop latencies      {latencies} (late: {s['stops_late']}, "
        f"unfinished: {s['stops_unfinished']})",
        f"  frames rejected     {rejected}",
    ]
    if s["faults_injected"] or s["faults_not_reached"]:
        lines.append(f"  faults injected     {_specs(s['faults_injected'])}")
    if s["faults_not_reached"]:
        lines.append(f"  not reached         {_specs(s['faults_not_reached'])} (after the end)")
    return "\n".join(lines)


def _specs(specs: list[dict[str, Any]]) -> str:
    return ", ".join(f"{f['name']}@{f['t_s']:g}" for f in specs) or "none"


def build_simulation(args: argparse.Namespace, cfg: Config) -> Simulation:
    from daemon.runtime.recorder import open_sync_recorder
    from daemon.tools.sim.faultinject import hooks_from_specs

    points = load_route_csv(args.route_file) if args.route_file else make_route(args.route)
    hooks, specs = hooks_from_specs(args.fault)
    recorder = open_sync_recorder(Path(args.log)) if args.log else None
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
    sim.result.faults_scheduled = specs
    return sim


def exit_status(result: SimResult) -> ExitCode:
    """FAILURE for a crash, a command outside the envelope or a stop past its deadline; a stop
    still running at the end within its deadline (``unfinished``) is no failure."""
    if result.crashed or result.limit_violations or result.stops_late:
        return ExitCode.FAILURE
    return ExitCode.OK


def _run(sim: Simulation) -> SimResult:
    """The run; an exception inside it is a crash: one line, no traceback, the summary of
    what was measured up to it still goes out."""
    try:
        return sim.run()
    except Exception as exc:
        result = sim.result
        result.crashed = True
        print(f"\nwheelassist sim: crashed: {type(exc).__name__}: {exc}", file=sys.stderr)
        return result


def _write_summary(path: str, result: SimResult) -> bool:
    try:
        Path(path).write_text(json.dumps(result.summary(), indent=2) + "\n", encoding="utf-8")
    except OSError as exc:  # checked before the run; the disk can still fill meanwhile
        print(f"wheelassist sim: cannot write {path}: {exc}", file=sys.stderr)
        return False
    return True


def main(args: argparse.Namespace) -> int:
    overrides = list(args.overrides)
    if args.no_assist:
        overrides.append("controller.n=1")
    cfg = load_config(args.config, overrides, simulation=True)
    try:
        sim = build_simulation(args, cfg)
    except (ValueError, OSError, NotImplementedError) as exc:
        # A bad route file, log path or fault spec is a usage error, not a crash.
        raise ConfigError([str(exc)]) from None
    result = _run(sim)
    if not args.quiet and sys.stdout.isatty():
        print()
    print(format_summary(result))
    status = exit_status(result)
    if args.summary_json and not _write_summary(args.summary_json, result):
        status = ExitCode.FAILURE
    return int(status)


__all__ = ["build_simulation", "exit_status", "format_summary", "main"]
