"""The command line: numbers and output paths refused with the option named, before anything
runs; ``sim``'s exit status and what its summary says was injected; the one exit-code table.

Most cases call ``daemon.cli.main`` in-process (argparse errors come back as status 2 with the
message on stderr); the few where the console script itself matters run it as a subprocess,
each a 2 s drive at most.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from daemon.cli import build_parser, main
from daemon.exitcodes import ExitCode
from daemon.tools.sim import cli as simcli
from daemon.tools.sim.simulation import (
    STOP_IN_TIME,
    STOP_LATE,
    STOP_UNFINISHED,
    SimResult,
    StopRecord,
)

REPO = Path(__file__).resolve().parents[2]
WHEELASSIST = Path(sys.executable).parent / "wheelassist"


def _cli(*argv: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [str(WHEELASSIST), *argv], capture_output=True, text=True, timeout=120, check=False
    )


def _usage_error(capsys: pytest.CaptureFixture[str], *argv: str) -> str:
    """``main(argv)`` refused the command line: status 2, its message on stderr."""
    status = main(list(argv))
    err = capsys.readouterr().err
    assert status == ExitCode.USAGE, err
    assert "Traceback" not in err
    return err


# ------------------------------------------------------------------- numbers, option named

BAD_NUMBERS = [
    (("sim",), "--duration", value)
    for value in ("inf", "1e309", "nan", "-1", "0", "-inf", "ten", "1e6")
] + [
    (("sim",), "--seed", "-1"),
    (("sim",), "--seed", "1.5"),
    (("sim",), "--seed", str(2**64)),
    (("responder", "--interface", "virtual"), "--duration", "inf"),
    (("responder", "--interface", "virtual"), "--duration", "-1"),
    (("responder", "--interface", "virtual"), "--seed", "-3"),
    (("evaluate",), "--v-m", "nan"),
    (("evaluate",), "--v-m", "0"),
    (("evaluate",), "--v-m", "-2"),
    (("evaluate",), "--v-m", "1e309"),
    (("evaluate",), "--v-m", "4"),
    (("evaluate",), "--seeds", "0"),
    (("evaluate",), "--seeds", "-1"),
    (("evaluate",), "--seeds", "100000"),
    (("evaluate",), "--seed-offset", "-1"),
    (("evaluate",), "--seed-offset", "nan"),
]


@pytest.mark.parametrize(("head", "option", "value"), BAD_NUMBERS)
def test_every_bad_number_is_refused_naming_its_option(
    capsys: pytest.CaptureFixture[str], head: tuple[str, ...], option: str, value: str
) -> None:
    err = _usage_error(capsys, *head, f"{option}={value}")
    assert f"error: argument {option}: expected " in err
    assert f"got {value!r}" in err


@pytest.mark.parametrize(
    ("spec", "says"),
    [
        ("tilt@inf", "SECONDS must be finite and >= 0 s, got 'inf'"),
        ("tilt@nan", "SECONDS must be finite and >= 0 s, got 'nan'"),
        ("tilt@-1", "SECONDS must be finite and >= 0 s, got '-1'"),
        ("tilt@1e309", "SECONDS must be finite and >= 0 s"),
        ("tilt@5:0", "DURATION must be finite and > 0 s, got '0'"),
        ("tilt@5:inf", "DURATION must be finite and > 0 s, got 'inf'"),
        ("tilt@100000", "SECONDS '100000' is past 86400 s"),
        ("tilt@x", "SECONDS 'x' is not a number of seconds"),
        ("tilt", "expected NAME[/MESSAGE]@SECONDS[:DURATION]"),
        ("nope@5", "unknown fault 'nope'"),
        ("bad-crc/Nope@5", "message 'Nope' not allowed here"),
    ],
)
def test_a_bad_fault_spec_is_refused_naming_the_option_and_the_part(
    capsys: pytest.CaptureFixture[str], spec: str, says: str
) -> None:
    err = _usage_error(capsys, "sim", "--fault", spec)
    assert f"error: argument --fault: {spec!r}: " in err
    assert says in err


def test_good_numbers_pass_through() -> None:
    args = build_parser().parse_args(
        ["sim", "--duration", "2.5", "--seed", "7", "--fault", "tilt@1e3:2"]
    )
    assert (args.duration, args.seed, args.fault) == (2.5, 7, ["tilt@1e3:2"])
    args = build_parser().parse_args(
        ["evaluate", "--v-m", "3.5", "--seeds", "2", "--seed-offset", "100"]
    )
    assert (args.v_m, args.seeds, args.seed_offset) == ([3.5], 2, 100)


def test_sim_duration_inf_is_a_usage_error_not_a_traceback() -> None:
    # Reproduction: an OverflowError traceback (status 1); `-1` ran for no time with status 0.
    for value in ("inf", "-1"):
        done = _cli("sim", "--duration", value, "--quiet")
        assert done.returncode == ExitCode.USAGE, done.stderr
        assert "Traceback" not in done.stderr
        assert "argument --duration: expected a finite number of seconds > 0" in done.stderr
        assert f"got {value!r}" in done.stderr
        assert done.stdout == "", "nothing ran"


# ------------------------------------------------------------------------- output paths


def _output_cases(tmp: Path) -> list[tuple[tuple[str, ...], str]]:
    """(command line, what the message must say) for every output option of every command."""
    a_file = tmp / "a-file"
    a_file.write_text("x")
    missing = tmp / "missing" / "dir"
    return [
        (("sim", "--summary-json", str(missing / "s.json")), "does not exist"),
        (("sim", "--summary-json", str(a_file / "s.json")), "is not a directory"),
        (("sim", "--summary-json", str(tmp / "s.yaml")), "unknown format '.yaml'"),
        (("sim", "--summary-json", str(tmp)), "unknown format ''"),
        (("sim", "--log", str(missing / "d.blf")), "does not exist"),
        (("sim", "--log", str(tmp / "d.pcap")), "unknown format '.pcap'"),
        (("responder", "--summary-json", str(missing / "s.json")), "does not exist"),
        (("replay", "x.blf", "--out", str(a_file)), "is not a directory"),
        (("replay", "x.blf", "--out", str(a_file / "sub")), "cannot be created"),
        (("evaluate", "--out", str(a_file / "sub" / "sub")), "cannot be created"),
        (("bench", "--out", str(missing / "b.json")), "does not exist"),
        (("bench", "--out", str(tmp / "b.csv")), "unknown format '.csv'"),
    ]


def test_every_output_path_is_checked_before_anything_runs(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    for argv, says in _output_cases(tmp_path):
        option = next(a for a in argv if a.startswith("--"))
        err = _usage_error(capsys, *argv)
        assert f"error: argument {option}: " in err and says in err, (argv, err)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a-file"], "nothing was written"


def test_output_directories_that_their_command_creates_are_accepted(tmp_path: Path) -> None:
    new = tmp_path / "new" / "deeper"
    args = build_parser().parse_args(["replay", "x.blf", "--out", str(new)])
    assert args.out == str(new)
    args = build_parser().parse_args(["evaluate", "--out", str(new)])
    assert args.out == str(new)
    assert not (tmp_path / "new").exists(), "checked, not created, by the parser"


def test_sim_summary_json_into_a_missing_directory_fails_at_once() -> None:
    # Reproduction: the whole drive ran, then a FileNotFoundError traceback.
    done = _cli("sim", "--duration", "2", "--quiet", "--summary-json", "/nonexistent/dir/s.json")
    assert done.returncode == ExitCode.USAGE, done.stderr
    assert "Traceback" not in done.stderr
    says = "argument --summary-json: /nonexistent/dir/s.json: directory /nonexistent/dir does"
    assert f"{says} not exist" in done.stderr
    assert done.stdout == "", "refused before the run"


# ------------------------------------------------------------------- sim: stops, status


def _stop(t_detect_us: int, deadline_ms: float, t_standstill_us: int | None) -> StopRecord:
    return StopRecord("JOYSTICK_STALE", t_detect_us, 1.0, deadline_ms, t_standstill_us)


def test_a_stop_running_at_the_end_is_late_only_past_its_deadline() -> None:
    running = _stop(1_000_000, 1200.0, None)
    assert running.status(end_us=2_000_000) == STOP_UNFINISHED
    assert running.status(end_us=2_200_000) == STOP_UNFINISHED  # at the deadline: not past
    assert running.status(end_us=2_200_001) == STOP_LATE
    assert _stop(1_000_000, 1200.0, 2_100_000).status(end_us=9_000_000) == STOP_IN_TIME
    assert _stop(1_000_000, 1200.0, 2_300_000).status(end_us=9_000_000) == STOP_LATE


def _result(**fields: object) -> SimResult:
    result = SimResult(end_us=3_000_000)
    for name, value in fields.items():
        setattr(result, name, value)
    return result


def test_sim_exit_status_counts_crashes_violations_and_late_stops() -> None:
    assert simcli.exit_status(_result()) == ExitCode.OK
    unfinished = _result(stops=[_stop(2_500_000, 1200.0, None)])
    assert unfinished.stops_late == 0 and unfinished.stops_unfinished == 1
    assert simcli.exit_status(unfinished) == ExitCode.OK
    late = _result(stops=[_stop(1_000_000, 1200.0, None)])
    assert late.stops_late == 1 and late.stops_unfinished == 0
    assert simcli.exit_status(late) == ExitCode.FAILURE
    assert simcli.exit_status(_result(limit_violations=1)) == ExitCode.FAILURE
    assert simcli.exit_status(_result(crashed=True)) == ExitCode.FAILURE


def _sim_summary(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], *argv: str
) -> tuple[int, dict[str, object], str]:
    out = tmp_path / "summary.json"
    status = main(["sim", "--quiet", "--summary-json", str(out), *argv])
    err = capsys.readouterr().err
    return status, json.loads(out.read_text(encoding="utf-8")), err


def test_a_stop_cut_short_by_the_duration_is_unfinished_not_late(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # Reproduction: the stop still running at the end counted as late (latency null).
    status, s, _ = _sim_summary(
        tmp_path, capsys, "--duration", "3.3", "--fault", "joystick-dropout@3"
    )
    stops = s["stops"]
    assert isinstance(stops, list) and len(stops) == 1
    assert stops[0]["status"] == STOP_UNFINISHED and stops[0]["latency_ms"] is None
    assert (s["stops_late"], s["stops_unfinished"]) == (0, 1)
    assert status == ExitCode.OK


def test_sim_exits_1_on_a_late_stop(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    # Reproduction: a late stop left the status at 0. A deadline no stop can meet makes one.
    import daemon.tools.sim.simulation

    monkeypatch.setattr(daemon.tools.sim.simulation, "stop_deadline_s", lambda *a, **k: 0.05)
    status, s, _ = _sim_summary(
        tmp_path, capsys, "--duration", "5", "--fault", "joystick-dropout@2.5"
    )
    assert s["stops_late"] == 1, s["stops"]
    assert status == ExitCode.FAILURE


def test_a_crash_inside_the_run_is_one_line_status_1_and_the_summary_still_written(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    import daemon.tools.sim.simulation

    tick = daemon.tools.sim.simulation.Simulation._tick

    def failing_tick(self: daemon.tools.sim.simulation.Simulation, t_us: int) -> None:
        if t_us > 1_000_000:
            raise RuntimeError("injected defect")
        tick(self, t_us)

    monkeypatch.setattr(daemon.tools.sim.simulation.Simulation, "_tick", failing_tick)
    status, s, err = _sim_summary(tmp_path, capsys, "--duration", "2")
    assert status == ExitCode.FAILURE
    assert "wheelassist sim: crashed: RuntimeError: injected defect" in err
    assert "Traceback" not in err
    assert s["crashed"] is True
    assert s["commands_sent"] == 100 and 1.0 < s["duration_s"] < 1.1  # type: ignore[operator]


def test_sim_lists_as_injected_only_the_faults_it_reached(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # Reproduction: tilt@50 in a 2 s drive was listed as injected.
    status, s, _ = _sim_summary(
        tmp_path, capsys, "--duration", "2", "--fault", "low-battery@1", "--fault", "tilt@50"
    )
    assert s["faults_injected"] == [{"name": "low-battery", "t_s": 1.0, "duration_s": 5.0}]
    assert s["faults_not_reached"] == [{"name": "tilt", "t_s": 50.0, "duration_s": 4.0}]
    assert status == ExitCode.OK


def test_sim_summary_names_what_was_not_reached(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["sim", "--quiet", "--duration", "1", "--fault", "tilt@50"]) == ExitCode.OK
    out = capsys.readouterr().out
    assert "  faults injected     none" in out
    assert "  not reached         tilt@50 (after the end)" in out


def test_responder_crash_is_one_line_and_status_1(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    import daemon.tools.sim.responder as runner

    async def failing(*args: object, **kwargs: object) -> None:
        raise RuntimeError("injected defect")

    monkeypatch.setattr(runner, "run_responder", failing)
    argv = ["responder", "--interface", "virtual", "--channel", f"cli-{os.getpid()}"]
    assert main([*argv, "--duration", "0.2", "--route", "none"]) == ExitCode.FAILURE
    err = capsys.readouterr().err
    assert "wheelassist responder: crashed: RuntimeError: injected defect" in err
    assert "Traceback" not in err


# ---------------------------------------------------------------------- exit-code table


def test_exit_codes_are_one_table() -> None:
    assert [(c.name, int(c)) for c in ExitCode] == [
        ("OK", 0),
        ("FAILURE", 1),
        ("USAGE", 2),
        ("BUS", 3),
    ]
    assert ExitCode.CONFIG is ExitCode.USAGE


def test_the_readme_has_one_exit_code_table_naming_every_subcommand() -> None:
    readme = (REPO / "README.md").read_text(encoding="utf-8")
    _, found, rest = readme.partition("\n## Exit codes\n")
    assert found, "README.md has an 'Exit codes' section"
    lines = rest.split("\n## ", 1)[0].splitlines()
    header = next(line for line in lines if line.startswith("| command |"))
    assert header == "| command | " + " | ".join(str(int(c)) for c in ExitCode) + " |"
    named = {m[1] for line in lines if (m := re.match(r"\| `([a-z-]+)`", line))}
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    assert isinstance(sub.choices, dict)
    assert set(sub.choices) <= named, sorted(set(sub.choices) - named)
