"""The evaluation's resumable store (daemon.tools.evaluate.grid): drives kept as they finish,
a rerun skipping them, a cut line dropped, another experiment refused; and two runs with the
same arguments giving the same bytes."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from daemon.cli import main
from daemon.config.settings import load_config
from daemon.exitcodes import ExitCode
from daemon.tools.evaluate.drive import DriveJob, DriveOutcome
from daemon.tools.evaluate.grid import (
    STORE_NAME,
    DriveStore,
    Experiment,
    Reading,
    StoreMismatchError,
    identity,
    run_jobs,
)
from daemon.tools.sim.population import REFERENCE


def _route() -> np.ndarray:
    return np.array([[0.0, 0.0], [4.0, 0.0], [8.0, 1.0]])


def _experiment(v_m: float = 2.0, seeds: tuple[int, ...] = (0, 1)) -> Experiment:
    return Experiment(
        routes=(("line", _route()),),
        readings=(Reading(units="mps", v_m=(v_m,), route_scale=1.0),),
        drivers=(REFERENCE,),
        seeds=seeds,
        config_path=None,
        user_overrides=(),
    )


def _jobs(experiment: Experiment) -> list[DriveJob]:
    return experiment.jobs(load_config(None), plot_seed=0)


def fake_drive(job: DriveJob) -> DriveOutcome:
    """A drive that costs nothing: its row names the job; the plotted ones keep a trace."""
    trace = np.full((3, 9), float(job.seed)) if job.keep_trace else None
    row = {"key": job.key, "seed": job.seed, "assist": job.assist, "x": 0.1 + job.seed}
    return DriveOutcome(key=job.key, row=row, trace=trace, wall_s=0.5, cpu_s=0.25)


def test_jobs_cover_the_grid_with_unique_keys() -> None:
    jobs = _jobs(_experiment())
    assert len(jobs) == 4  # 1 reading x 1 route x 1 v_m x 1 driver x 2 arms x 2 seeds
    assert len({j.key for j in jobs}) == 4
    assert {j.key for j in jobs if j.keep_trace} == {
        "mps/line@1/vm2/reference/s0/without",
        "mps/line@1/vm2/reference/s0/with",
    }


def test_every_drive_is_stored_as_it_finishes_and_a_rerun_skips_it(tmp_path: Path) -> None:
    experiment = _experiment()
    jobs = _jobs(experiment)
    ident = identity(experiment, jobs)
    store = DriveStore(tmp_path, ident)
    seen: list[int] = []

    def progress(done: int, total: int, outcome: DriveOutcome) -> None:
        # Each drive is on disk before the next one is reported.
        lines = (tmp_path / STORE_NAME).read_text().splitlines()
        assert json.loads(lines[-1])["key"] == outcome.key
        seen.append(done)

    assert run_jobs(jobs, 1, store, progress, run=fake_drive) == 4
    assert seen == [1, 2, 3, 4]
    again = DriveStore(tmp_path, identity(experiment, jobs))
    assert set(again.done) == {j.key for j in jobs}
    assert again.costs[jobs[0].key] == (0.5, 0.25)
    assert run_jobs(jobs, 1, again, run=fake_drive) == 0
    trace = again.trace("mps/line@1/vm2/reference/s0/with")
    assert trace is not None and trace.shape == (3, 9)


def test_a_line_cut_short_is_dropped_and_its_drive_run_again(tmp_path: Path) -> None:
    experiment = _experiment()
    jobs = _jobs(experiment)
    store = DriveStore(tmp_path, identity(experiment, jobs))
    run_jobs(jobs[:2], 1, store, run=fake_drive)
    path = tmp_path / STORE_NAME
    with path.open("ab") as f:
        f.write(b'{"key": "mps/line@1/vm2/refer')  # the crash came mid-line
    resumed = DriveStore(tmp_path, identity(experiment, jobs))
    assert len(resumed.done) == 2
    assert path.read_bytes().endswith(b"\n")  # cut back to the last whole line
    assert run_jobs(jobs, 1, resumed, run=fake_drive) == 2
    lines = path.read_text().splitlines()
    assert len(lines) == 5 and all(json.loads(line) for line in lines)


def test_an_empty_store_is_a_new_one(tmp_path: Path) -> None:
    experiment = _experiment()
    jobs = _jobs(experiment)
    (tmp_path / STORE_NAME).write_bytes(b"")
    store = DriveStore(tmp_path, identity(experiment, jobs))
    assert store.done == {}
    assert json.loads((tmp_path / STORE_NAME).read_text())["experiment"]["drives"] == 4


def test_a_damaged_line_inside_the_store_is_refused(tmp_path: Path) -> None:
    experiment = _experiment()
    jobs = _jobs(experiment)
    store = DriveStore(tmp_path, identity(experiment, jobs))
    run_jobs(jobs[:2], 1, store, run=fake_drive)
    path = tmp_path / STORE_NAME
    lines = path.read_text().splitlines()
    lines[1] = lines[1][:20]
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(StoreMismatchError, match="line 2 is damaged; --fresh"):
        DriveStore(tmp_path, identity(experiment, jobs))


def test_another_experiment_is_refused_with_what_differs_and_fresh_discards(
    tmp_path: Path,
) -> None:
    first = _experiment()
    jobs = _jobs(first)
    run_jobs(jobs, 1, DriveStore(tmp_path, identity(first, jobs)), run=fake_drive)
    other = _experiment(v_m=1.5, seeds=(0, 1, 2))
    other_jobs = _jobs(other)
    with pytest.raises(StoreMismatchError) as refused:
        DriveStore(tmp_path, identity(other, other_jobs))
    message = str(refused.value)
    assert "v_m: stored {'mps': [2.0]}, now {'mps': [1.5]}" in message
    assert "seeds: stored [0, 1], now [0, 1, 2]" in message
    assert "--fresh" in message
    fresh = DriveStore(tmp_path, identity(other, other_jobs), fresh=True)
    assert fresh.done == {}
    assert not list((tmp_path / "traces").glob("*.npy"))
    assert run_jobs(other_jobs, 1, fresh, run=fake_drive) == len(other_jobs)


def test_a_changed_job_list_with_the_same_arguments_is_another_experiment(
    tmp_path: Path,
) -> None:
    experiment = _experiment()
    jobs = _jobs(experiment)
    ident = identity(experiment, jobs)
    DriveStore(tmp_path, ident)
    changed = dict(ident, jobs_sha256="0" * 64)
    with pytest.raises(StoreMismatchError, match="the job list"):
        DriveStore(tmp_path, changed)
    changed = dict(ident, code_version="0.0.0+other")
    with pytest.raises(StoreMismatchError, match="the code version"):
        DriveStore(tmp_path, changed)


def test_the_pool_stores_every_drive(tmp_path: Path) -> None:
    experiment = _experiment(seeds=(0, 1, 2))
    jobs = _jobs(experiment)
    store = DriveStore(tmp_path, identity(experiment, jobs))
    assert run_jobs(jobs, 2, store, run=fake_drive) == len(jobs)
    assert set(DriveStore(tmp_path, identity(experiment, jobs)).done) == {j.key for j in jobs}


# ------------------------------------------------------------------ end to end


def _evaluate(route: Path, out: Path, *extra: str) -> int:
    argv = ["evaluate", "--route-file", str(route), "--v-m", "3.5", "--seeds", "1"]
    return main([*argv, "--no-plots", "--out", str(out), *extra])


def _documents(out: Path) -> tuple[bytes, bytes]:
    return (out / "results.json").read_bytes(), (out / "stats.json").read_bytes()


@pytest.mark.integration  # five evaluations of one pair of drives each
def test_same_arguments_same_bytes_and_an_interrupted_run_resumes(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    route = tmp_path / "route.csv"
    route.write_text("x_m,y_m\n0,0\n3,0\n5,1\n")
    a, b = tmp_path / "a", tmp_path / "b"
    assert _evaluate(route, a) == ExitCode.OK
    assert _evaluate(route, b) == ExitCode.OK
    assert _documents(a) == _documents(b)
    document = json.loads((a / "results.json").read_text())
    assert not any("wall" in key for row in document["runs"] for key in row)
    # Interrupted after its first drive, mid-way through writing the second.
    store = a / STORE_NAME
    header, first, _ = store.read_text().splitlines()
    store.write_text(f'{header}\n{first}\n{{"key": "kmh/ro')
    capsys.readouterr()
    assert _evaluate(route, a) == ExitCode.OK
    out = capsys.readouterr().out
    assert "1 stored in" in out and "(1 drives in" in out
    assert _documents(a) == _documents(b)
    # The same arguments again: nothing to drive.
    assert _evaluate(route, a) == ExitCode.OK
    assert "(0 drives in" in capsys.readouterr().out
    # Another experiment in the same DIR: refused before any drive, then --fresh.
    assert _evaluate(route, a, "--seed-offset", "3") == ExitCode.USAGE
    err = capsys.readouterr().err
    assert "holds drives of another experiment (seeds: stored [0], now [3])" in err
    assert "Traceback" not in err
    assert _evaluate(route, a, "--seed-offset", "3", "--fresh") == ExitCode.OK
    rows = json.loads((a / "results.json").read_text())["runs"]
    assert {r["seed"] for r in rows} == {3}
    assert not math.isnan(rows[0]["path_rms_m"])


def test_identity_names_code_config_and_jobs() -> None:
    experiment = _experiment()
    ident = identity(experiment, _jobs(experiment))
    assert set(ident) == {
        "describe",
        "code_version",
        "config_sha256",
        "jobs_sha256",
        "drives",
    }
    assert ident["drives"] == 4
    assert identity(experiment, _jobs(experiment)) == ident  # stable
