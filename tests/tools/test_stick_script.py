"""The stick-script loader (``daemon.tools.sim.stickscript``), shared by ``responder
--script`` and ``sim --stick-script``: the format, both interpolations, and a refusal with
``file:line`` for every kind of bad row."""

from __future__ import annotations

from pathlib import Path

import pytest

from daemon.config.loader import ConfigError
from daemon.tools.sim import responder
from daemon.tools.sim.stickscript import load_script_csv, read_script_csv, scripted_joystick
from drivers.whill_sim.stick import JoystickSample


class _Pose:
    x_m = 0.0
    y_m = 0.0
    psi_rad = 0.0
    v_mps = 0.0
    omega_radps = 0.0
    t_us = 0


POSE = _Pose()


def _write(tmp_path: Path, text: str, name: str = "stick.csv") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def _at(stick: object, t_s: float) -> JoystickSample:
    return stick.sample(round(t_s * 1e6), POSE)  # type: ignore[attr-defined]


def test_linear_interpolation_between_rows(tmp_path: Path) -> None:
    path = _write(tmp_path, "t_s,forward,side\n0,0,0\n1,0.5,-0.5\n\n2,0.5,-0.5\n")
    stick = load_script_csv(path)
    half = _at(stick, 0.5)
    assert (half.forward, half.side) == pytest.approx((0.25, -0.25))
    assert _at(stick, 3.0).forward == 0.5  # holds the last row
    assert _at(stick, -1.0) == JoystickSample(0.0, 0.0, 0)  # neutral before the first


def test_step_holds_the_earlier_row(tmp_path: Path) -> None:
    path = _write(tmp_path, "t_s,forward,side,buttons\n0,0,0,0\n1,0.5,-0.5,1\n2,1,0,0\n")
    stick = load_script_csv(path, interp="step")
    assert _at(stick, 0.999) == JoystickSample(0.0, 0.0, 0)
    assert _at(stick, 1.5) == JoystickSample(0.5, -0.5, 1)
    assert _at(stick, 2.0) == JoystickSample(1.0, 0.0, 0)


def test_the_responder_uses_the_same_loader() -> None:
    assert responder.load_script_csv is load_script_csv


def test_rows_and_the_stick_of_rows(tmp_path: Path) -> None:
    rows = read_script_csv(_write(tmp_path, "t_s,forward,side\n0,0,0\n2.5,1,0.1\n"))
    assert rows == [[0.0, 0.0, 0.0], [2.5, 1.0, 0.1]]
    assert _at(scripted_joystick(rows, "linear"), 1.25).side == pytest.approx(0.05)
    with pytest.raises(ConfigError, match="--stick-interp 'cubic': expected linear or step"):
        scripted_joystick(rows, "cubic")


@pytest.mark.parametrize(
    ("text", "where", "why"),
    [
        ("time,forward,side\n0,0,0\n", ":1:", "expected the header t_s,forward,side"),
        ("t_s,forward,side\n0,0,0\n1,zero,0\n", ":3:", "not a number"),
        ("t_s,forward,side\n0,0,0\n\n1,0\n", ":4:", "expected 3 columns"),
        ("t_s,forward,side\n1,0,0\n0,0,0\n", ":3:", "times must not decrease"),
        ("t_s,forward,side\n0,nan,0\n", ":2:", "non-finite"),
        ("t_s,forward,side,buttons\n0,0,0,4\n", ":2:", "bit 0 and bit 1 only"),
        ("t_s,forward,side\n", ":", "no rows after the header"),
        ("", ":1:", "expected the header"),
    ],
)
def test_a_bad_script_names_its_file_and_line(
    tmp_path: Path, text: str, where: str, why: str
) -> None:
    path = _write(tmp_path, text)
    with pytest.raises(ConfigError) as refused:
        load_script_csv(path, flag="--stick-script")
    message = str(refused.value)
    assert f"--stick-script {path}{where}" in message and why in message


def test_an_unreadable_script_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"--script .*missing\.csv: cannot read"):
        load_script_csv(tmp_path / "missing.csv")
    binary = tmp_path / "binary.csv"
    binary.write_bytes(b"\xff\xfe\x00t_s")
    with pytest.raises(ConfigError, match="not a text CSV file"):
        load_script_csv(binary)
