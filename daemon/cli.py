"""The ``wheelassist`` command line: one console script, one subcommand per job.

Exit codes: ``daemon.exitcodes.ExitCode`` (0 success, 1 runtime failure, 2 usage or
configuration error, 3 the CAN bus could not be opened, or for ``status`` no service
answers), per subcommand in the README. Every
number and every output path on the command line is checked as it is parsed
(``daemon.cliargs``): a bad one is argparse's error naming the option, status 2, before
anything runs.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Callable, Sequence
from typing import cast

from daemon import __version__
from daemon import cliargs as ca
from daemon.exitcodes import ExitCode
from daemon.tools.sim.bounds import STICK_INTERPOLATIONS

Handler = Callable[[argparse.Namespace], int]
AddParser = Callable[..., argparse.ArgumentParser]
"""``add_parser`` of the subcommands (``ArgumentParser.add_subparsers()``)."""


OFFLINE_CONFIG_HELP = (
    "YAML config (default: the built-in defaults, as `wheelassist default-config` prints them)"
)


def _add_config_args(
    p: argparse.ArgumentParser, *, default: str | None = None, help: str = OFFLINE_CONFIG_HELP
) -> None:
    p.add_argument("--config", metavar="FILE", default=default, help=help)
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override one config key, e.g. --set controller.n=3 (repeatable)",
    )


def _cmd_check_config(args: argparse.Namespace) -> int:
    from daemon.config.settings import load_config

    cfg = load_config(args.config, args.overrides, simulation=args.simulation)
    mode = ", for the offline tools" if args.simulation else ""
    what = f"preset {cfg.controller.preset}, n = {cfg.controller.params.n:g}{mode}"
    print(f"{args.config}: ok ({what})")
    return ExitCode.OK


def _cmd_default_config(args: argparse.Namespace) -> int:
    """The packaged ``default.yaml`` on stdout, byte for byte (comments included)."""
    from daemon.config.settings import DEFAULT_CONFIG_PATH

    try:
        sys.stdout.buffer.write(DEFAULT_CONFIG_PATH.read_bytes())
        sys.stdout.flush()
    except BrokenPipeError:  # `| head`: the reader had enough
        return ExitCode.OK
    return ExitCode.OK


def _lazy(module: str) -> Handler:
    """The ``main(args)`` of a subcommand's module, imported only when it runs (a ``--help``
    or ``check-config`` must not pay for importing the simulator or the plotting code)."""

    def run(args: argparse.Namespace) -> int:
        handler = cast(Handler, importlib.import_module(module).main)
        return handler(args)

    return run


_cmd_service = _lazy("daemon.runtime.service")
_cmd_sim = _lazy("daemon.tools.sim.cli")
_cmd_responder = _lazy("daemon.tools.sim.responder")
_cmd_replay = _lazy("daemon.tools.replay.cli")
_cmd_evaluate = _lazy("daemon.tools.evaluate.run")
_cmd_bench = _lazy("daemon.tools.bench.cli")
_cmd_status = _lazy("daemon.runtime.statusclient")
_cmd_figures = _lazy("daemon.tools.docs.figures")


def _cmd_run(args: argparse.Namespace) -> int:
    """``run``. ``--channel`` becomes the last ``--set`` (of ``bus.channel``): it wins over the
    file and any ``--set bus.channel``, is validated like the file's value, and a reload, which
    re-reads the file with the same overrides, keeps it."""
    problem = ca.unreadable_file(args.config)
    if problem is not None:
        _config_missing(args.config, problem)
        return ExitCode.CONFIG
    if args.channel is not None:
        args.overrides = [*args.overrides, ca.channel_override(args.channel)]
    return _cmd_service(args)


def _config_missing(path: str, problem: str) -> None:
    """``run`` without its file: a chair is never driven by the built-in limits, which are not
    its clinician's; the message names the command that makes the file."""
    print(
        f"wheelassist: config: {path}: {problem}; the service never falls back to the "
        "built-in limits, which are not the chair's.\n"
        f"wheelassist: create it with: wheelassist default-config > {path}\n"
        "wheelassist: then set the chair's limits in it and check it with: "
        f"wheelassist check-config {path}",
        file=sys.stderr,
    )


def _add_run(add_parser: AddParser) -> None:
    from daemon.config.settings import SERVICE_CONFIG_PATH

    p = add_parser("run", help="run the service on the configured CAN bus")
    _add_config_args(
        p,
        default=str(SERVICE_CONFIG_PATH),
        help=f"the chair's YAML config (default: {SERVICE_CONFIG_PATH}; make one with "
        f"`wheelassist default-config > {SERVICE_CONFIG_PATH}`); the service never falls back "
        "to the built-in defaults",
    )
    p.add_argument(
        "--channel",
        type=ca.bus_channel,
        metavar="IFACE",
        help="the bus channel, overriding the config's bus.channel (wheelassist@IFACE.service)",
    )
    p.add_argument(
        "--status-socket",
        type=ca.status_socket,
        metavar="PATH",
        help="serve the live status here (default: status.sock in $RUNTIME_DIRECTORY, "
        "which systemd sets; without it, none)",
    )
    p.set_defaults(handler=_cmd_run)


def _add_status(add_parser: AddParser) -> None:
    p = add_parser("status", help="show what the running service is doing now")
    p.add_argument(
        "--socket",
        metavar="PATH",
        help="the service's status socket (default: $RUNTIME_DIRECTORY/status.sock, else "
        "/run/wheelassist/status.sock)",
    )
    p.add_argument("--watch", action="store_true", help="refresh every 0.5 s until Ctrl-C")
    p.add_argument("--json", action="store_true", help="the raw status document (JSON)")
    p.set_defaults(handler=_cmd_status)


def _add_sim(add_parser: AddParser) -> None:
    p = add_parser(
        "sim",
        help="drive the simulated WHILL along a route (the embedded default demo)",
        epilog=_HIL_EPILOG.format(
            failure="a command outside the envelope, a stop past its deadline, the summary not "
            "written",
            bus="",
        ),
    )
    _add_config_args(p)
    p.add_argument(
        "--route",
        default="viviani",
        choices=("viviani", "spiral"),
        help="the built-in route to follow (default: viviani)",
    )
    p.add_argument("--route-file", metavar="CSV", help="waypoints, header x_m,y_m")
    p.add_argument(
        "--stick-script",
        metavar="CSV",
        help="drive the stick from a script instead of following a route (responder --script's "
        "format, header t_s,forward,side[,buttons]); the run ends 2 s after its last row "
        "unless --duration says otherwise",
    )
    _add_stick_interp(p)
    p.add_argument(
        "--cross-slope-deg",
        type=ca.cross_slope_deg,
        default=0.0,
        metavar="D",
        help="tilt the simulated ground sideways by D degrees (0 to 20), falling to the "
        "chair's right at the start (default: level)",
    )
    p.add_argument(
        "--duration", type=ca.seconds, metavar="S", help="stop after S simulated seconds"
    )
    p.add_argument("--no-assist", action="store_true", help="user-only driving (n = 1)")
    p.add_argument("--realtime", action="store_true", help="pace the simulation in real time")
    p.add_argument(
        "--log",
        type=ca.log_file,
        metavar="FILE",
        help=f"record every frame ({' '.join(ca.LOG_SUFFIXES)}; {ca.MF4_SUFFIX} with asammdf)",
    )
    _add_hil_args(p, ca.fault_spec, "simulated")
    p.add_argument("--seed", type=ca.seed, default=1, help="noise seed of the simulated chair")
    p.add_argument("--quiet", action="store_true", help="no live status line")
    p.set_defaults(handler=_cmd_sim)


def _add_stick_interp(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--stick-interp",
        choices=STICK_INTERPOLATIONS,
        default="linear",
        help="between a script's rows the stick moves linearly, or holds the earlier row "
        "until the next (default: linear)",
    )


_HIL_EPILOG = (
    "Exit codes: 0 the run ended and every expectation was met; 1 the run failed (a crash, "
    "{failure}) or an expectation was not (--expect-fault, --fail-on-fault: the summary's "
    '"expectations" says which and why); 2 usage or configuration error{bus}. With '
    "--summary-json -, stdout carries the JSON summary alone and the human output goes to "
    "stderr."
)


def _add_hil_args(p: argparse.ArgumentParser, spec: Callable[[str], str], time: str) -> None:
    """The flags ``sim`` and ``responder`` share for HIL scripting (docs/simulated-chair.md)."""
    p.add_argument(
        "--summary-json",
        type=ca.json_output,
        metavar="FILE",
        help="write the summary as JSON (FILE.json, or - for stdout)",
    )
    p.add_argument(
        "--fault",
        type=spec,
        action="append",
        default=[],
        metavar="NAME[/MESSAGE]@SECONDS[:DURATION]",
        help=f"inject a fault at SECONDS of {time} time (repeatable; --list-faults)",
    )
    p.add_argument(
        "--list-faults",
        action="store_true",
        help="list the faults --fault can inject, and the codes each raises, then exit",
    )
    p.add_argument(
        "--expect-fault",
        type=ca.fault_code,
        action="append",
        default=[],
        metavar="CODE",
        help="exit 1 unless fault CODE (e.g. JOYSTICK_STALE) was raised and, for a latching "
        "one, the chair was at rest within its stop's deadline (repeatable)",
    )
    p.add_argument(
        "--fail-on-fault",
        action="store_true",
        help="exit 1 if any fault was raised (those of --expect-fault excepted)",
    )


def _add_check_config(add_parser: AddParser) -> None:
    p = add_parser(
        "check-config",
        help="validate a config file and exit",
        description="Validate a config file as `run` would read it (exit 0 ok, 2 refused). "
        "The file is given as --config FILE, like every other subcommand, or as FILE.",
    )
    p.add_argument(
        "file", nargs="?", metavar="FILE", help="the config file (the same as --config FILE)"
    )
    p.add_argument("--config", metavar="FILE", help="the config file to validate")
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="validate with one key overridden, as the other subcommands' --set (repeatable)",
    )
    p.add_argument(
        "--simulation",
        action="store_true",
        help="validate as sim, evaluate and replay do (a simulation section accepted)",
    )

    def one_file(args: argparse.Namespace) -> None:
        """Exactly one of FILE and --config (argparse's error, status 2, otherwise)."""
        if args.file is not None and args.config is not None:
            p.error(f"give the file once: FILE ({args.file}) or --config ({args.config})")
        if args.file is None and args.config is None:
            p.error("which file? give --config FILE (or FILE)")
        args.config = args.config if args.config is not None else args.file

    p.set_defaults(handler=_cmd_check_config, finish=one_file)


def _add_default_config(add_parser: AddParser) -> None:
    p = add_parser(
        "default-config",
        help="print the annotated default configuration (the start of a chair's config file)",
        description="Print the annotated default configuration, byte for byte the packaged "
        "default.yaml; install it with "
        "`wheelassist default-config > /etc/wheelassist/config.yaml`.",
    )
    p.set_defaults(handler=_cmd_default_config)


def _add_responder(add_parser: AddParser) -> None:
    p = add_parser(
        "responder",
        help="run the simulated WHILL on a real bus (vcan0, can0)",
        epilog=_HIL_EPILOG.format(
            failure="the bus failed during the run, the summary not written",
            bus="; 3 the bus could not be opened",
        ),
    )
    _add_config_args(p)
    p.add_argument("--interface", default=None, help="python-can interface (default: config)")
    p.add_argument("--channel", default=None, help="channel, e.g. vcan0")
    p.add_argument(
        "--route",
        default="viviani",
        choices=("viviani", "spiral", "none"),
        help="the simulated user follows this route; none: the stick stays neutral",
    )
    p.add_argument(
        "--script", metavar="CSV", help="scripted joystick trace t_s,forward,side[,buttons]"
    )
    _add_stick_interp(p)
    p.add_argument(
        "--duration", type=ca.seconds, metavar="S", help="stop after S seconds (default: never)"
    )
    _add_hil_args(p, ca.chair_fault_spec, "the responder's")
    p.add_argument("--seed", type=ca.seed, default=1, help="noise seed of the simulated chair")
    p.set_defaults(handler=_cmd_responder)


def _add_replay(add_parser: AddParser) -> None:
    p = add_parser("replay", help="re-run a recorded log through tick (and compare)")
    p.add_argument("log", metavar="LOG", help="a python-can log: .blf .asc .log .csv .trc .mf4")
    _add_config_args(p)
    p.add_argument(
        "--out", type=ca.output_dir, metavar="DIR", help="write the computed commands here"
    )
    p.add_argument("--compare", action="store_true", help="bit-compare with the logged commands")
    p.add_argument("--play", action="store_true", help="play the log onto a live bus instead")
    p.add_argument("--interface", default=None, help="with --play: python-can interface")
    p.add_argument("--channel", default=None, help="with --play: channel")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(handler=_cmd_replay)


def _add_evaluate(add_parser: AddParser) -> None:
    p = add_parser("evaluate", help="re-create the paper's experiment with simulated drivers")
    _add_config_args(p)
    p.add_argument(
        "--route",
        action="append",
        choices=("viviani", "spiral"),
        default=None,
        help="a built-in route to drive (repeatable; default: viviani, both with --full; "
        "none with --route-file)",
    )
    p.add_argument("--route-file", metavar="CSV", help="waypoints, header x_m,y_m")
    p.add_argument(
        "--v-m",
        dest="v_m",
        type=ca.v_m_mps,
        action="append",
        default=None,
        metavar="V",
        help="the paper's maximum speed v_m in m/s or km/h, as --speed-units reads it, to "
        "drive at (repeatable; default: 3.5 on the figure-eight; --full: 1, 2 and 3.5 on "
        "both routes; docs/evaluation.md)",
    )
    _add_evaluate_readings(p)
    p.add_argument(
        "--seeds",
        type=ca.seed_count,
        default=None,
        metavar="N",
        help="driver seeds per route and v_m and profile, each one drive with and one "
        "without assistance (default: 5)",
    )
    p.add_argument(
        "--seed-offset",
        type=ca.seed,
        default=0,
        metavar="K",
        help="the first seed: seeds K to K+N-1 (default: 0)",
    )
    _add_evaluate_grid(p)
    p.add_argument(
        "--out",
        type=ca.output_dir,
        metavar="DIR",
        default="out/evaluate",
        help="write results.json, stats.json, results.md, drives.jsonl and the plots here, "
        "created if missing; a rerun resumes the drives stored there (default: out/evaluate)",
    )
    p.add_argument(
        "--no-plots",
        action="store_true",
        help="no PNG plots (they need matplotlib, the 'plots' extra)",
    )

    def check(args: argparse.Namespace) -> None:
        """Refused now, not after every drive has run: --full with a grid flag it replaces,
        and the plots without matplotlib."""
        clash = ca.full_grid_clash(args)
        if clash is not None:
            p.error(clash)
        problem = None if args.no_plots else ca.extra_problem(ca.PLOTS)
        if problem is not None:
            p.error(f"{problem}; or pass --no-plots to skip the plots")

    p.set_defaults(handler=_cmd_evaluate, finish=check)


def _add_evaluate_readings(p: argparse.ArgumentParser) -> None:
    """``evaluate``'s speed reading, route scale and driver profiles."""
    p.add_argument(
        "--speed-units",
        choices=ca.SPEED_UNITS,
        default=None,
        help="read v_m as km/h (the chair's speeds, nothing lifted) or as m/s (the limits "
        "lifted for the experiment only); default: kmh; --full runs both",
    )
    p.add_argument(
        "--route-scale",
        type=ca.route_scale,
        default=None,
        metavar="S",
        help="scale the routes by S (default: 0.5 for kmh, an HTC Vive floor; 1 for mps "
        "and for a --route-file)",
    )
    p.add_argument(
        "--drivers",
        default=None,
        metavar="SPEC",
        help="driver profiles: reported, tuning, all, reference or NAME,NAME (default: "
        "reported; reference alone when --route/--route-file, --v-m and --seeds are given)",
    )


def _add_evaluate_grid(p: argparse.ArgumentParser) -> None:
    """``evaluate``'s whole-experiment flags: --full and --fresh."""
    p.add_argument(
        "--full",
        action="store_true",
        help="both routes x v_m 1, 2 and 3.5 x both speed readings x the reported profiles "
        "(resumable; docs/evaluation.md for its cost)",
    )
    p.add_argument(
        "--fresh",
        action="store_true",
        help="discard the drives stored in DIR from an earlier run instead of resuming",
    )


def _add_bench(add_parser: AddParser) -> None:
    p = add_parser("bench", help="benchmark wheelassist against a naive baseline daemon")
    p.add_argument("--quick", action="store_true", help="short runs (smoke test)")
    p.add_argument(
        "--out",
        type=ca.json_output,
        metavar="FILE.json",
        default="bench.json",
        help="write the figures here as JSON, the scaling plot beside it as FILE-scaling.png "
        "(default: bench.json; - for stdout, the human output on stderr and no plot kept)",
    )

    def note_missing_plots(args: argparse.Namespace) -> None:
        """The scaling plot needs matplotlib; the figures do not: said now, then run."""
        problem = ca.extra_problem(ca.PLOTS)
        if problem is not None:
            print(f"wheelassist bench: note: no scaling plot: {problem}", file=sys.stderr)

    p.set_defaults(handler=_cmd_bench, finish=note_missing_plots)


def _add_figures(add_parser: AddParser) -> None:
    p = add_parser(
        "figures", help="plot the controller's functions per preset (docs/remark1.md's figures)"
    )
    p.add_argument(
        "--out",
        type=ca.output_dir,
        metavar="DIR",
        default="docs/img",
        help="write the PNGs here, created if missing (default: docs/img)",
    )

    def plots_available(args: argparse.Namespace) -> None:
        """The figures are matplotlib's: refused now, with the pip command, not a traceback."""
        problem = ca.extra_problem(ca.PLOTS)
        if problem is not None:
            p.error(problem)

    p.set_defaults(handler=_cmd_figures, finish=plots_available)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="wheelassist",
        description="Assistive-drive daemon for differential-drive wheelchairs over CAN.",
        epilog="Exit codes: 0 ok, 1 failure, 2 usage/config error, 3 bus could not be opened "
        "(status: the service is not running).",
    )
    parser.add_argument("--version", action="version", version=f"wheelassist {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    _add_run(sub.add_parser)
    _add_status(sub.add_parser)
    _add_sim(sub.add_parser)
    _add_check_config(sub.add_parser)
    _add_default_config(sub.add_parser)
    _add_responder(sub.add_parser)
    _add_replay(sub.add_parser)
    _add_evaluate(sub.add_parser)
    _add_bench(sub.add_parser)
    _add_figures(sub.add_parser)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    # ``run``: SIGINT/SIGTERM/SIGHUP are handled from here on (daemon.runtime.startup explains).
    from daemon.runtime import startup

    if startup.is_run_command(sys.argv[1:] if argv is None else argv):
        return startup.guarded(lambda: _main(argv))
    return _main(argv)


def _main(argv: Sequence[str] | None) -> int:
    try:
        args = build_parser().parse_args(argv)
        finish: Callable[[argparse.Namespace], None] | None = getattr(args, "finish", None)
        if finish is not None:  # a subcommand's check across its arguments
            finish(args)
    except SystemExit as stop:  # argparse: --help or --version (0), a usage error (2)
        return int(stop.code or 0)
    handler: Handler = args.handler
    from daemon.config.loader import ConfigError

    try:
        return handler(args)
    except ConfigError as err:
        for problem in err.problems:
            print(f"wheelassist: config: {problem}", file=sys.stderr)
        return ExitCode.CONFIG
    except KeyboardInterrupt:
        return ExitCode.FAILURE


if __name__ == "__main__":
    sys.exit(main())
