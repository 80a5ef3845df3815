"""The simulated-driver population (daemon.tools.sim.population): its API, its roles, the
reference profile, ``select``, and that profiles are people (deterministic per seed, distinct
from each other) in the kinematic loop of tests/support/kinematic.py. The profiles on the
full daemon and chair: tests/integration/test_population_drives.py."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from kinematic import drive, straight

from daemon.tools.sim.people import HumanDriverParams, param_problems
from daemon.tools.sim.population import (
    PROFILES,
    REFERENCE,
    REPORTED,
    TUNING,
    DriverProfile,
    driver_params,
    habits_text,
    select,
)
from daemon.tools.sim.routes import spiral_route


def test_roles_are_disjoint_and_large_enough() -> None:
    assert REFERENCE == "reference"
    assert len(REPORTED) >= 8 and len(TUNING) >= 2
    assert not set(REPORTED) & set(TUNING)
    assert REFERENCE not in REPORTED and REFERENCE not in TUNING
    assert list(PROFILES) == [REFERENCE, *TUNING, *REPORTED]  # the fixed order
    for name, profile in PROFILES.items():
        assert isinstance(profile, DriverProfile) and profile.name == name
        expected = "reference" if name == REFERENCE else "tuning" if name in TUNING else "reported"
        assert profile.role == expected
        assert profile.summary and "\n" not in profile.summary and len(profile.summary) <= 100


def test_reference_is_todays_driver_field_by_field() -> None:
    reference = PROFILES[REFERENCE].params
    today = HumanDriverParams()
    for field in dataclasses.fields(HumanDriverParams):
        assert getattr(reference, field.name) == getattr(today, field.name), field.name


@pytest.mark.parametrize("name", list(PROFILES))
def test_every_profile_is_valid_at_every_paper_v_m(name: str) -> None:
    for v_m in (1.0, 2.0, 2.5, 3.0, 3.5):
        params = driver_params(PROFILES[name], v_m)
        assert param_problems(params) == []
        assert params.v_m_mps == v_m
        assert dataclasses.replace(params, v_m_mps=PROFILES[name].params.v_m_mps) == (
            PROFILES[name].params
        )  # v_m is the only field a run changes


def test_profiles_are_distinct_people() -> None:
    habits = [dataclasses.replace(p.params, v_m_mps=1.0) for p in PROFILES.values()]
    assert len(set(habits)) == len(habits)


def test_novices_have_no_preview_and_let_go_for_trouble() -> None:
    novices = [n for n in REPORTED if not PROFILES[n].params.plans_speed]
    assert len(novices) >= 2
    assert all(PROFILES[n].params.lets_go_for_trouble for n in novices)
    assert any(PROFILES[n].params.lets_go_for_trouble for n in TUNING)  # tuned on one, too
    assert any(PROFILES[n].params.tremor_amplitude > 0.0 for n in REPORTED)


@pytest.mark.parametrize(
    ("spec", "expected"),
    [
        ("reported", REPORTED),
        ("tuning", TUNING),
        ("reference", (REFERENCE,)),
        ("all", tuple(PROFILES)),
        ("novice, expert", ("novice", "expert")),
        (
            "expert,reported",
            ("expert", *(n for n in REPORTED if n != "expert")),
        ),
        ("reference,reference", (REFERENCE,)),
    ],
)
def test_select(spec: str, expected: tuple[str, ...]) -> None:
    assert select(spec) == expected


@pytest.mark.parametrize("spec", ["nobody", "expert,nobody", "Expert"])
def test_select_names_the_unknown_and_the_known(spec: str) -> None:
    with pytest.raises(ValueError) as err:
        select(spec)
    message = str(err.value)
    unknown = next(s for s in spec.split(",") if s not in PROFILES)
    assert repr(unknown) in message
    assert all(name in message for name in PROFILES)
    assert "reported" in message and "tuning" in message


@pytest.mark.parametrize("spec", ["", " ", "expert,,novice"])
def test_select_refuses_empty_names(spec: str) -> None:
    with pytest.raises(ValueError, match="profiles: reference"):
        select(spec)


@pytest.mark.parametrize("name", list(PROFILES))
def test_a_profile_is_a_person_and_a_seed_is_a_day(name: str) -> None:
    params = driver_params(PROFILES[name], 1.5)
    route = spiral_route(first_leg_m=6.0, n_legs=3)
    a, _, _ = drive(route, params, seed=11, duration_s=6.0)
    b, _, _ = drive(route, params, seed=11, duration_s=6.0)
    c, _, _ = drive(route, params, seed=12, duration_s=6.0)
    np.testing.assert_array_equal(a, b)
    assert a.shape != c.shape or not np.array_equal(a[:, 5:], c[:, 5:])


def test_the_population_steers_differently() -> None:
    # The same straight at 2 m/s: how far the profiles weave spans a real range.
    rms = {}
    for name in PROFILES:
        rows, _, driver = drive(straight(30.0), driver_params(PROFILES[name], 2.0), seed=1)
        assert driver.finished, name
        rms[name] = float(np.sqrt(np.mean(rows[:, 2] ** 2)))
    assert max(rms.values()) > 4.0 * min(rms.values())


_DOCS = Path(__file__).resolve().parents[2] / "docs" / "drivers.md"


def _table_rows(text: str, first_header: str) -> dict[str, list[str]]:
    """The rows of the Markdown table whose first header cell is first_header, by name."""
    lines = text.splitlines()
    start = next(i for i, ln in enumerate(lines) if ln.startswith(f"| {first_header} |"))
    rows: dict[str, list[str]] = {}
    for line in lines[start + 2 :]:
        if not line.startswith("|"):
            break
        cells = [c.strip() for c in line.strip("|").split("|")]
        rows[cells[0].strip("`")] = cells[1:]
    return rows


def test_docs_give_every_parameter_and_every_profile_as_coded() -> None:
    text = _DOCS.read_text(encoding="utf-8")
    params = _table_rows(text, "parameter")
    today = HumanDriverParams()
    assert list(params) == [f.name for f in dataclasses.fields(HumanDriverParams)]
    for f in dataclasses.fields(HumanDriverParams):
        value = getattr(today, f.name)
        shown = str(value).lower() if isinstance(value, bool) else f"{value:g}"
        assert params[f.name][2] == shown, f.name
    profiles = _table_rows(text, "profile")
    assert list(profiles) == list(PROFILES)
    for name, profile in PROFILES.items():
        role, summary, habits = profiles[name]
        assert (role, summary) == (profile.role, profile.summary)
        assert habits == (habits_text(profile) or "(the defaults)"), name
