"""``sim --stick-script``, ``--stick-interp`` (sim and responder) and ``--cross-slope-deg``
on the command line: the help, the refusals (exit 2, a message, no traceback), the run's
length and the slope reaching the simulated chair."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from daemon.cli import build_parser, main
from daemon.exitcodes import ExitCode
from daemon.tools.sim.responder import make_joystick

STRAIGHT = "t_s,forward,side\n0,0,0\n3,0,0\n3,1,0\n11,1,0\n12,0,0\n"


class _Pose:
    x_m = y_m = psi_rad = v_mps = omega_radps = 0.0
    t_us = 0


def _script(tmp_path: Path, text: str = STRAIGHT) -> str:
    path = tmp_path / "stick.csv"
    path.write_text(text, encoding="utf-8")
    return str(path)


def test_the_help_names_the_flags(capsys: pytest.CaptureFixture[str]) -> None:
    for sub in ("sim", "responder"):
        assert main([sub, "--help"]) == ExitCode.OK
        out = capsys.readouterr().out
        assert "--stick-interp {linear,step}" in out
    assert main(["sim", "--help"]) == ExitCode.OK
    out = " ".join(capsys.readouterr().out.split())
    assert "--stick-script CSV" in out and "--cross-slope-deg D" in out
    assert "falling to the chair's right" in out and "(0 to 20)" in out


@pytest.mark.parametrize("value", ["-1", "25", "nan", "inf", "five"])
def test_a_cross_slope_outside_the_grounds_range_is_refused(
    capsys: pytest.CaptureFixture[str], value: str
) -> None:
    assert main(["sim", "--cross-slope-deg", value]) == ExitCode.USAGE
    err = capsys.readouterr().err
    assert "argument --cross-slope-deg: expected a cross-slope in degrees from 0 to 20" in err


def test_a_bad_script_is_exit_2_with_file_and_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = _script(tmp_path, "t_s,forward,side\n0,0,0\n2,1,0\n1,1,0\n")
    assert main(["sim", "--stick-script", path, "--quiet"]) == ExitCode.USAGE
    err = capsys.readouterr().err
    assert f"--stick-script {path}:4: " in err and "times must not decrease" in err
    assert "Traceback" not in err
    assert main(["sim", "--stick-script", path + ".missing"]) == ExitCode.USAGE
    assert "cannot read" in capsys.readouterr().err


def test_a_script_and_a_route_file_are_refused_together(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = _script(tmp_path)
    assert main(["sim", "--stick-script", path, "--route-file", path]) == ExitCode.USAGE
    assert "give one" in capsys.readouterr().err


def _summary(tmp_path: Path, *extra: str) -> dict[str, object]:
    out = tmp_path / "summary.json"
    argv = ["sim", "--stick-script", _script(tmp_path), "--quiet", "--summary-json", str(out)]
    assert main([*argv, *extra]) == ExitCode.OK
    summary: dict[str, object] = json.loads(out.read_text(encoding="utf-8"))
    return summary


def test_a_scripted_drive_ends_after_its_last_row_and_feels_the_slope(tmp_path: Path) -> None:
    level = _summary(tmp_path, "--no-assist")
    assert level["duration_s"] == pytest.approx(14.0, abs=0.01)  # last row 12 s, then 2 s
    assert float(level["distance_m"]) > 8.0  # type: ignore[arg-type]
    sloped = _summary(tmp_path, "--no-assist", "--cross-slope-deg", "5")
    # The user alone on a straight stick: the veer of the cross-slope turns the chair.
    assert float(sloped["max_yaw_rate_radps"]) > 0.03  # type: ignore[arg-type]
    assert float(level["max_yaw_rate_radps"]) < 0.02  # type: ignore[arg-type]
    short = _summary(tmp_path, "--duration", "5")
    assert short["duration_s"] == pytest.approx(5.0, abs=0.01)


def test_the_responder_steps_between_rows_with_stick_interp_step(tmp_path: Path) -> None:
    path = _script(tmp_path, "t_s,forward,side\n0,0,0\n2,1,0\n")
    for interp, expected in (("linear", 0.5), ("step", 0.0)):
        args = build_parser().parse_args(["responder", "--script", path, "--stick-interp", interp])
        assert make_joystick(args).sample(1_000_000, _Pose()).forward == expected
    assert build_parser().parse_args(["sim"]).stick_interp == "linear"
