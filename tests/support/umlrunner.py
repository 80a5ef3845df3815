"""The tests' handle on the User-Mode-Linux guest that has real SocketCAN (vcan).

The host kernel of the development and CI machines has no AF_CAN; ``tests/uml/run-in-uml.sh``
boots Debian's ``linux.uml`` (a Linux kernel as an ordinary process) over the host's ``/``, brings
up vcan interfaces and runs one command there. Finding and running it is the package's own
(``daemon.tools.bench.uml``, which the benchmark's kernel-filter check uses too); this module
adds what only tests need::

    require_uml()                      # skip locally / fail in CI when UML is absent
    proc = run_in_uml([sys.executable, str(script)], timeout_s=60)
    assert proc.returncode == 0, proc.stderr

Everything the guest writes is thrown away except under ``rw_dirs``; it sees host files
(the repository, ``.venv``, pytest's ``tmp_path``) as they were when it booted.
"""

from __future__ import annotations

import os

import pytest

from daemon.tools.bench.uml import (
    INSTALL_HINT,
    RUNNER,
    TIMEOUT_STATUS,
    UML_MODULES,
    run_in_uml,
    uml_available,
)

ENSURE = RUNNER.parent / "ensure-uml.sh"

__all__ = [
    "ENSURE",
    "INSTALL_HINT",
    "RUNNER",
    "TIMEOUT_STATUS",
    "UML_MODULES",
    "in_ci",
    "require_uml",
    "run_in_uml",
    "uml_available",
]


def in_ci() -> bool:
    """CI sets CI (GitHub, GitLab, ...): there a missing UML is a failure, never a skip."""
    return os.environ.get("CI", "") != ""


def require_uml() -> None:
    """Skip the calling test when UML is absent locally; fail it when running in CI."""
    ok, why = uml_available()
    if ok:
        return
    if in_ci():
        pytest.fail(
            f"CI is set but the SocketCAN guest cannot run: {why}. "
            "The Makefile's test target runs tests/uml/ensure-uml.sh first; run it.",
            pytrace=False,
        )
    pytest.skip(f"User-Mode Linux unavailable: {why}")
