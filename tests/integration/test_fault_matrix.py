"""The fault-injection matrix: every fault of ``wheelassist sim --fault``, mid-drive.

Each case drives the default route (the Viviani figure-eight) on simulated time and injects
one fault at ``INJECT_S`` (the chair then runs at about 1.1 m/s; one case, a common-mode stall,
at ``STRAIGHT_S``, on the route's straight). What each case must show is written down in
``daemon.tools.sim.faultmatrix``, per fault, before any run: the fault bits that must appear on
``AssistStatus`` (rows of ``daemon.core.faults.TABLE``), the bits that may appear as a consequence,
whether the chair must come to rest (latching) or drive on (degrading), a bound on the
detection time computed from the configuration's timeouts, and the recovery: latching faults
clear only after the cause is gone and with the stick seen neutral (the simulated driver lets
go when the chair stops answering), degrading ones clear by themselves within ``clear_s`` of
the cause's end. Every stop is checked against its deadline (controller-notes.md choice 5),
every command against the envelope (``safety.violations``, through the tick's monitor).

The cases, the runner and the judge are ``daemon.tools.sim.faultmatrix``. The drives run two at
a time in a process pool; the module fixture runs them all once, and the same results are
compared with the committed docs/fault-matrix.md and the ``hazards`` block of docs/safety.md
(``make docs`` regenerates them; this test writes nothing).
"""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from daemon.config.settings import load_config
from daemon.core.faults import TABLE, Fault, Kind
from daemon.tools.docs.blocks import read_block
from daemon.tools.docs.faults import render_faults_md
from daemon.tools.docs.generate import FAULTS_MD, REPO, matrix_outputs, stale
from daemon.tools.docs.hazards import HAZARDS
from daemon.tools.sim.faultinject import CATALOGUE, INPUT_MESSAGES
from daemon.tools.sim.faultmatrix import (
    BUS_LOSS_AT,
    BUS_RETURN_CODES,
    Verdict,
    build_cases,
    raised_after_end,
    run_matrix,
)

CASES = build_cases(load_config())
CASE_NAMES = [c.name for c in CASES]
# The first test runs every drive (the module fixture): about 5 s of CPU each, two at a time,
# under three minutes on a quiet machine; pytest's 300 s default was hit on a loaded one.
pytestmark = pytest.mark.timeout(1200)


@pytest.fixture(scope="module")
def matrix() -> Iterator[dict[str, Verdict]]:
    verdicts = run_matrix(CASES)
    yield {v.case.name: v for v in verdicts}


@pytest.mark.parametrize("name", CASE_NAMES)
def test_fault_case(name: str, matrix: dict[str, Verdict]) -> None:
    v = matrix[name]
    assert v.ok, f"{name}: " + "; ".join(v.problems)


def test_every_catalogue_fault_and_every_e2e_kind_per_message_is_in_the_matrix() -> None:
    names = {c.name.split("@")[0] for c in CASES}
    for fault, kind in CATALOGUE.items():
        if kind.takes_message:
            for message in INPUT_MESSAGES:
                assert f"{fault}/{message}" in names
        else:
            assert fault in names


def test_each_case_maps_to_a_row_of_the_fault_table() -> None:
    for c in CASES:
        if c.primary is None:
            assert c.name.startswith(("daemon-kill", "responder-restart@10:")), c.name
            continue
        if ":" in c.name.split("@")[-1]:
            continue  # a variant with another duration; its default-duration case maps
        base = c.name.split("@")[0]
        fault = base.partition("/")[0]
        injected = TABLE[Fault[c.primary]].injected_by
        assert base.replace("/", ":") in injected or fault in injected, (c.name, injected)
        assert c.primary in c.required or c.name == "start-deflected"


def test_every_row_of_the_fault_table_is_detected_somewhere(matrix: dict[str, Verdict]) -> None:
    seen = {code for v in matrix.values() for code in v.detected}
    assert {f.name for f in Fault} <= seen, sorted({f.name for f in Fault} - seen)


def _cases_named(injection: str) -> list[str]:
    """The matrix cases an ``injected_by`` name stands for, at the default duration (a variant
    with another duration may show less: ``responder-restart@10:2``): ``kind:Message`` is that
    case, a bare name every case of that kind (all messages)."""
    kind, _, message = injection.partition(":")
    out = []
    for c in CASES:
        base, _, when = c.name.partition("@")
        if ":" in when:
            continue
        name, _, msg = base.partition("/")
        if name == kind and (not message or msg == message):
            out.append(c.name)
    return out


def test_each_row_is_raised_by_every_case_it_names(matrix: dict[str, Verdict]) -> None:
    """``injected_by`` is exact: each case it names raises the row in the matrix."""
    wrong = []
    for fault, info in TABLE.items():
        for injection in info.injected_by:
            cases = _cases_named(injection)
            assert cases, (fault.name, injection)
            wrong += [(fault.name, c) for c in cases if fault.name not in matrix[c].detected]
    assert wrong == []


def test_a_bus_that_comes_back_raises_nothing_but_the_resynchronisation(
    matrix: dict[str, Verdict],
) -> None:
    """Every bus loss of the matrix, at several points of the drive: once the bus is back, no
    fault is raised but the counters' re-synchronisation and the chair's own SafeState (a
    spurious TILT 0.6 s after the return was missed while the matrix tried 10 s alone)."""
    bus_cases = [c for c in CASES if c.name.startswith(("bus-off", "interface-down"))]
    assert {c.name for c in bus_cases} >= {"bus-off@10", "interface-down@10", *BUS_LOSS_AT}
    assert all(c.after_end == BUS_RETURN_CODES for c in bus_cases)
    late = {c.name: raised_after_end(c, matrix[c.name].outcome) for c in bus_cases}
    assert {name: codes for name, codes in late.items() if codes} == {}


def test_degrading_and_latching_expectations_follow_the_table() -> None:
    for c in CASES:
        if c.primary is None or c.name == "start-deflected":
            continue
        kinds = {TABLE[Fault[code]].kind for code in c.required}
        assert c.stops == (Kind.LATCHING in kinds), c.name


def test_faults_md_is_generated_from_the_table() -> None:
    text = render_faults_md()
    for fault, info in TABLE.items():
        assert f"| {info.bit} | `{fault.name}` | {info.kind.value} |" in text
    committed = read_block((REPO / FAULTS_MD).read_text(encoding="utf-8"), "fault-table")
    assert committed == text, f"{FAULTS_MD} (block `fault-table`) is stale: run `make docs`"


def test_the_safety_case_names_tests_that_exist() -> None:
    for h in HAZARDS:
        for ref in h.tests:
            file, _, name = ref.partition("::")
            source = (REPO / "tests" / file).read_text()
            assert f"def {name}(" in source, ref


def test_the_committed_matrix_documents_are_current(matrix: dict[str, Verdict]) -> None:
    """docs/fault-matrix.md and the ``hazards`` block of docs/safety.md are what these runs
    render (the runs of ``make docs``, on simulated time, are the same)."""
    messages = stale(matrix_outputs(list(matrix.values()), load_config()))
    assert messages == [], "; ".join(messages)
