"""``wheelassist sim``: the embedded default demo and the simulated-time test bench's CLI.

Output: the live status line and the human summary go to stdout, or to stderr with
``--summary-json -`` (stdout then carries the JSON document alone, for a script to read).
Exit status (``daemon.exitcodes.ExitCode``): 0 the drive ended with no limit violation, no late
stop and every expectation met; 1 a crash, a command outside the envelope, a late stop, a
failed ``--expect-fault`` / ``--fail-on-fault`` (the summary's ``expectations`` says which and
why) or a summary that could not be written; 2 a usage or configuration error.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any, TextIO

from daemon.config.loader import ConfigError
from daemon.config.settings import Config, load_config
from daemon.core.faults import Fault
from daemon.exitcodes import ExitCode
from daemon.tools.sim.expect import Expectations, judge
from daemon.tools.sim.output import human_stream, list_faults, write_json
from daemon.tools.sim.routes import RouteFollower, load_route_csv
from daemon.tools.sim.simulation import SimResult, Simulation, make_route
from daemon.tools.sim.stickscript import read_script_csv, scripted_joystick
from drivers.whill_sim.model import WhillParams
from drivers.whill_sim.stick import JoystickSource


def _status_printer(quiet: bool, stream: TextIO) -> Any:
    if quiet:
        return None
    tty = stream.isatty()

    def show(line: str) -> None:
        if tty:
            print("\r" + line, end="", flush=True, file=stream)
        else:
            print(line, flush=True, file=stream)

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
        f"  envelope clips      {s['envelope_clips']} of {s['ticks']} ticks; while driving "
        f"(no start-up, stop or fault): {_clips_by_limit(s)}",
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


def _clips_by_limit(s: dict[str, Any]) -> str:
    """Each limit that clipped while driving, with its share of the driving ticks."""
    driving = max(1, s["ticks_driving"])
    clipped = sorted(s["clip_ticks_driving"].items(), key=lambda kv: -kv[1])
    parts = [f"{name} {n} ({100.0 * n / driving:.0f} %)" for name, n in clipped if n]
    return f"{', '.join(parts) or 'none'} of {s['ticks_driving']} ticks"


def _specs(specs: list[dict[str, Any]]) -> str:
    return ", ".join(f"{f['name']}@{f['t_s']:g}" for f in specs) or "none"


SCRIPT_TAIL_S = 2.0
"""``--stick-script`` without ``--duration``: the run ends this long after the script's last
row (a script that ends at a neutral row has the chair at rest by then)."""


def _stick(args: argparse.Namespace) -> tuple[JoystickSource, float | None]:
    """The stick and the run's duration: ``--stick-script`` (not with ``--route-file``),
    else the route follower of ``--route-file`` or ``--route``. ConfigError for a bad one."""
    script = getattr(args, "stick_script", None)
    if script is None:
        points = load_route_csv(args.route_file) if args.route_file else make_route(args.route)
        return RouteFollower(points), args.duration
    if args.route_file:
        raise ConfigError(["--stick-script and --route-file: give one (the stick or a route)"])
    rows = read_script_csv(script, flag="--stick-script")
    duration_s = args.duration if args.duration is not None else rows[-1][0] + SCRIPT_TAIL_S
    return scripted_joystick(rows, args.stick_interp), duration_s


def chair_params(args: argparse.Namespace) -> WhillParams:
    """The simulated chair: the default WHILL, its ground tilted by ``--cross-slope-deg``
    (the fall line to the right of the start heading, ``ground_downhill_azimuth_rad``'s
    default)."""
    slope_deg = float(getattr(args, "cross_slope_deg", 0.0) or 0.0)
    return WhillParams(ground_slope_rad=math.radians(slope_deg))


def build_simulation(args: argparse.Namespace, cfg: Config) -> Simulation:
    from daemon.runtime.recorder import open_sync_recorder
    from daemon.tools.sim.faultinject import hooks_from_specs

    joystick, duration_s = _stick(args)
    whill = chair_params(args)
    hooks, specs = hooks_from_specs(args.fault)
    recorder = open_sync_recorder(Path(args.log)) if args.log else None
    sim = Simulation(
        cfg,
        joystick,
        whill=whill,
        seed=args.seed,
        duration_s=duration_s,
        realtime=args.realtime,
        recorder=recorder,
        hooks=hooks,
        status=_status_printer(args.quiet, human_stream(args)),
    )
    sim.result.faults_scheduled = specs
    return sim


def exit_status(result: SimResult, expectations: Expectations | None = None) -> ExitCode:
    """FAILURE for a crash, a command outside the envelope or a stop past its deadline; a stop
    still running at the end within its deadline (``unfinished``) is no failure. EXPECTATION
    (the same status) for a failed ``--expect-fault`` or ``--fail-on-fault``."""
    if result.crashed or result.limit_violations or result.stops_late:
        return ExitCode.FAILURE
    if expectations is not None and not expectations.ok:
        return ExitCode.EXPECTATION
    return ExitCode.OK


def expectations_of(args: argparse.Namespace, result: SimResult) -> Expectations:
    """``--expect-fault`` and ``--fail-on-fault`` judged on the run (no flag: no check)."""
    expected = [Fault[name] for name in getattr(args, "expect_fault", None) or []]
    fail_on_fault = bool(getattr(args, "fail_on_fault", False))
    return judge(expected, fail_on_fault, result.fault_raises())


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


def main(args: argparse.Namespace) -> int:
    if getattr(args, "list_faults", False):
        return list_faults()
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
    out = human_stream(args)
    if not args.quiet and out.isatty():
        print(file=out)
    print(format_summary(result), file=out)
    expectations = expectations_of(args, result)
    for line in expectations.failures():
        print(f"wheelassist sim: expectation failed: {line}", file=sys.stderr)
    status = exit_status(result, expectations)
    document = {**result.summary(), "expectations": expectations.as_dict()}
    if args.summary_json and not write_json(args.summary_json, document, "sim"):
        status = ExitCode.FAILURE
    return int(status)


__all__ = [
    "SCRIPT_TAIL_S",
    "build_simulation",
    "chair_params",
    "exit_status",
    "expectations_of",
    "format_summary",
    "main",
]
