"""Markers by tier, from the folder a test is in (see docs/testing.md).

``tests/integration/`` is marked ``integration`` (several layers together, on simulated time)
and ``tests/system/`` ``system`` (UML guests, systemd, soaks); every other folder is the unit
tier of one package. ``uml`` (needs a User-Mode-Linux guest) and ``soak`` (opt-in) are set by
the tests themselves; a ``uml`` test is of the system tier wherever it is, so it is marked
``system`` as well. ``make check`` runs ``-m "not integration and not system"``.
"""

from __future__ import annotations

from pathlib import Path

import pytest

TESTS = Path(__file__).resolve().parent
TIERS = {"integration": pytest.mark.integration, "system": pytest.mark.system}


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        try:
            folder = item.path.resolve().relative_to(TESTS).parts[0]
        except ValueError:
            continue
        mark = TIERS.get(folder)
        if mark is not None:
            item.add_marker(mark)
        elif item.get_closest_marker("uml") is not None:
            item.add_marker(pytest.mark.system)
