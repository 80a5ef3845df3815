"""wheelassist as an integrator installs it: the wheel into a fresh venv, run from anywhere.

The wheel is built from a clean copy of the checkout's tracked files and installed from a
wheelhouse with ``pip install --no-index --find-links`` into a venv outside the checkout
(``tests/support/wheelhouse.py``). Every command then runs from an unrelated directory with no
``PYTHONPATH``, so a module or data file the wheel lacks fails here as it would on a chair:
``sim`` with a recording and a JSON summary, ``replay --compare`` of that recording,
``default-config`` into a file that ``check-config`` accepts, ``run --config`` of it on
python-can's virtual bus until SIGTERM, ``run`` without a configuration file, ``evaluate``,
``responder``, ``status``, ``bench --quick``, and every subcommand's ``--help``.
"""

from __future__ import annotations

import json
import signal
import subprocess
from pathlib import Path

import pytest
from hil_guest import NotifyListener
from wheelhouse import (
    REPO,
    Venv,
    Wheelhouse,
    fresh_venv,
    scrubbed_env,
    tracked_files,
    wheel_bytes,
    wheel_names,
    wheelhouse,
)

from daemon.cli import build_parser
from daemon.config.settings import SERVICE_CONFIG_PATH

PACKAGED = {
    "drivers/can/data/whill.dbc": "config/whill.dbc",
    "drivers/can/data/default.yaml": "config/default.yaml",
}
"""Where the wheel carries each data file, and where it lives in the repository."""
SIM_S = "20"
RUN_UP_TIMEOUT_S = 60.0
RUN_STOP_TIMEOUT_S = 30.0


@pytest.fixture(scope="module")
def house(tmp_path_factory: pytest.TempPathFactory) -> Wheelhouse:
    return wheelhouse(tmp_path_factory)


@pytest.fixture(scope="module")
def venv(house: Wheelhouse, tmp_path_factory: pytest.TempPathFactory) -> Venv:
    return fresh_venv(house, tmp_path_factory.mktemp("user") / "venv")


@pytest.fixture
def elsewhere(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An unrelated working directory, outside the checkout and the venv."""
    return tmp_path_factory.mktemp("cwd")


def test_the_wheel_carries_every_module_and_the_repositorys_data_files(house: Wheelhouse) -> None:
    names = set(wheel_names(house.wheel))
    sources = {
        name
        for name in tracked_files()
        if name.endswith(".py") and name.split("/", 1)[0] in ("daemon", "drivers")
    }
    code = {name for name in names if name.endswith(".py")}
    assert code == sources, (sorted(sources - code), sorted(code - sources))
    assert "drivers/whill_sim/__init__.py" in code
    assert {"daemon/py.typed", "drivers/py.typed"} <= names
    for packaged, repository in PACKAGED.items():
        assert wheel_bytes(house.wheel, packaged) == (REPO / repository).read_bytes(), packaged


def test_nothing_of_the_checkout_is_importable_in_the_venv(venv: Venv, elsewhere: Path) -> None:
    probe = (
        "import json, sys, daemon, drivers, drivers.whill_sim\n"
        "from drivers.can.packagedata import DBC_NAME, DEFAULT_CONFIG_NAME, resource\n"
        "print(json.dumps({'path': sys.path, 'daemon': daemon.__file__,"
        " 'drivers': drivers.__file__, 'dbc': str(resource(DBC_NAME)),"
        " 'yaml': str(resource(DEFAULT_CONFIG_NAME))}))\n"
    )
    proc = subprocess.run(
        [str(venv.bin / "python"), "-c", probe],
        cwd=elsewhere,
        env=scrubbed_env(),
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    seen = json.loads(proc.stdout)
    site = next(Path(p) for p in seen["path"] if p.endswith("site-packages"))
    assert site.resolve().is_relative_to(venv.root.resolve())
    for key in ("daemon", "drivers", "dbc", "yaml"):
        assert Path(seen[key]).resolve().is_relative_to(site.resolve()), seen[key]
    repo = str(REPO.resolve())
    assert not [p for p in seen["path"] if p and str(Path(p).resolve()).startswith(repo)]


def test_sim_records_and_replay_compares_identical(venv: Venv, elsewhere: Path) -> None:
    sim = venv.run(
        "sim",
        "--duration",
        SIM_S,
        "--quiet",
        "--log",
        "drive.blf",
        "--summary-json",
        "summary.json",
        cwd=elsewhere,
    )
    assert sim.returncode == 0, sim.stderr[-3000:]
    summary = json.loads((elsewhere / "summary.json").read_text())
    assert summary, "a summary was written"
    assert (elsewhere / "drive.blf").stat().st_size > 0
    replay = venv.run("replay", "drive.blf", "--compare", "--no-progress", cwd=elsewhere)
    assert replay.returncode == 0, replay.stdout[-3000:] + replay.stderr[-3000:]
    assert "identical:" in replay.stdout


def _default_config(venv: Venv, cwd: Path) -> Path:
    """``wheelassist default-config > cfg.yaml``, as the install's step 3."""
    cfg = cwd / "cfg.yaml"
    with cfg.open("wb") as out:
        proc = subprocess.run(
            [str(venv.bin / "wheelassist"), "default-config"],
            cwd=cwd,
            env=scrubbed_env(),
            stdout=out,
            stderr=subprocess.PIPE,
            timeout=60,
            check=False,
        )
    assert proc.returncode == 0, proc.stderr
    return cfg


def test_default_config_is_the_repositorys_file_and_check_config_accepts_it(
    venv: Venv, elsewhere: Path
) -> None:
    cfg = _default_config(venv, elsewhere)
    assert cfg.read_bytes() == (REPO / "config" / "default.yaml").read_bytes()
    check = venv.run("check-config", "cfg.yaml", cwd=elsewhere)
    assert check.returncode == 0, check.stderr
    assert check.stdout.startswith("cfg.yaml: ok")


def test_run_with_the_default_config_on_the_virtual_bus_until_sigterm(
    venv: Venv, elsewhere: Path
) -> None:
    _default_config(venv, elsewhere)
    notify = NotifyListener(elsewhere / "notify")
    sets = ("bus.interface=virtual", f"recording.directory={elsewhere / 'rec'}")
    argv = [str(venv.bin / "wheelassist"), "run", "--config", "cfg.yaml"]
    argv += [f"--set={s}" for s in sets]
    proc = subprocess.Popen(
        argv,
        cwd=elsewhere,
        env=scrubbed_env(NOTIFY_SOCKET=str(notify.path)),
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        # Any STATUS= line: the configuration is loaded, the bus open and the loop ticking.
        up = notify.wait_for("STATUS=", RUN_UP_TIMEOUT_S)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=RUN_STOP_TIMEOUT_S)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
        notify.close()
    assert up, f"the service never reported its status\n{err[-3000:]}"
    assert proc.returncode == 0, err[-3000:]
    assert "Traceback" not in err
    assert "wheelassist: stopped: " in err


def test_run_without_a_config_file_is_exit_2_with_the_command_that_makes_one(
    venv: Venv, elsewhere: Path
) -> None:
    if SERVICE_CONFIG_PATH.exists():
        pytest.skip(f"{SERVICE_CONFIG_PATH} exists on this machine")
    res = venv.run("run", cwd=elsewhere)
    assert res.returncode == 2, res.stderr
    assert f"{SERVICE_CONFIG_PATH}: no such file" in res.stderr
    assert f"wheelassist default-config > {SERVICE_CONFIG_PATH}" in res.stderr
    assert "Traceback" not in res.stderr


def test_every_subcommand_has_its_help(venv: Venv, elsewhere: Path) -> None:
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    assert isinstance(sub.choices, dict)
    assert {"run", "sim", "default-config", "check-config"} <= set(sub.choices)
    for command in ("--help", *[f"{c} --help" for c in sub.choices], "--version"):
        res = venv.run(*command.split(), cwd=elsewhere)
        assert res.returncode == 0, (command, res.stderr)
        assert res.stdout.strip() and "Traceback" not in res.stderr, command


def test_the_other_subcommands_do_their_job_from_the_wheel(venv: Venv, elsewhere: Path) -> None:
    """``evaluate`` (a short route, and the plots extra the venv lacks refused before any
    drive), ``responder`` on the virtual bus with its JSON on stdout, ``sim --list-faults``,
    ``status`` with no daemon (exit 3) and ``bench --quick``, each from the wheel alone."""
    route = elsewhere / "route.csv"
    route.write_text("x_m,y_m\n0,0\n4,0\n8,1\n")
    drive = ("evaluate", "--route-file", str(route), "--v-m", "1.0", "--seeds", "1")
    refused = venv.run(*drive, "--out", "no-plots", cwd=elsewhere)
    assert refused.returncode == 2, refused.stderr
    assert "pip install 'wheelassist[plots]'" in refused.stderr
    assert not (elsewhere / "no-plots").exists(), "nothing written before the refusal"
    evaluated = venv.run(*drive, "--no-plots", "--out", "ev", cwd=elsewhere, timeout_s=300.0)
    assert evaluated.returncode == 0, evaluated.stderr[-3000:]
    results = json.loads((elsewhere / "ev" / "results.json").read_text())
    assert results["schema"] == 2 and len(results["runs"]) == 2  # with and without assistance

    responder = venv.run(
        "responder",
        "--interface",
        "virtual",
        "--channel",
        "wheel-test",
        "--duration",
        "1",
        "--summary-json",
        "-",
        cwd=elsewhere,
    )
    assert responder.returncode == 0, responder.stderr[-3000:]
    assert json.loads(responder.stdout)["schema"] == 1

    faults = venv.run("sim", "--list-faults", cwd=elsewhere)
    assert faults.returncode == 0 and "joystick-dropout" in faults.stdout, faults.stderr
    status = venv.run("status", "--socket", str(elsewhere / "none.sock"), cwd=elsewhere)
    assert status.returncode == 3 and "not running" in status.stderr, status.stderr

    bench = venv.run("bench", "--quick", "--out", "-", cwd=elsewhere, timeout_s=600.0)
    assert bench.returncode == 0, bench.stderr[-3000:]
    figures = json.loads(bench.stdout)
    assert figures["schema"] == 1 and figures["bench.mode"] == "quick"
