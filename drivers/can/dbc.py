"""Where the protocol lives: ``config/whill.dbc``, the one definition of every frame.

The DBC is found relative to this package (``<repo>/config/whill.dbc``), so the daemon, the
simulated chair, the tests and ``python -m cantools dump`` all read the same file.
"""

from __future__ import annotations

from pathlib import Path

import cantools
from cantools.database.can import Database

DBC_PATH: Path = Path(__file__).resolve().parents[2] / "config" / "whill.dbc"


def load_database(path: Path | str = DBC_PATH, *, strict: bool = True) -> Database:
    """Load the DBC with cantools; ``strict`` refuses overlapping or overflowing signals."""
    db = cantools.database.load_file(str(path), database_format="dbc", strict=strict)
    if not isinstance(db, Database):
        raise TypeError(f"{path}: not a CAN database")
    return db


__all__ = ["DBC_PATH", "load_database"]
