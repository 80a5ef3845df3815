"""The systemd unit files of ``systemd/`` as the system tier's tests read them.

``read_unit`` parses systemd's ini syntax (sections, continuation lines, repeated keys kept in
order) without judging it; ``single`` and ``words`` read a setting the way systemd does (one
assignment; a list that an empty assignment resets). ``without_device_dependency`` is the one
change the UML guests make to the shipped unit: they have no udev, so no can0 device unit.
"""

from __future__ import annotations

from pathlib import Path

SYSTEMD_DIR = Path(__file__).resolve().parents[2] / "systemd"
SERVICE = SYSTEMD_DIR / "wheelassist.service"
SYSUSERS = SYSTEMD_DIR / "wheelassist.sysusers.conf"
CAN0_NETWORK = SYSTEMD_DIR / "80-can0.network"
VCAN0_NETDEV = SYSTEMD_DIR / "vcan0.netdev"
VCAN0_NETWORK = SYSTEMD_DIR / "vcan0.network"
PRODUCTION_EXEC = "/opt/wheelassist/.venv/bin/wheelassist"
CAN0_DEVICE = "sys-subsystem-net-devices-can0.device"

Unit = dict[str, list[tuple[str, str]]]


def read_unit(path: Path) -> Unit:
    """Sections of a systemd-style ini file, each an ordered list of (key, value)."""
    unit: Unit = {}
    section: list[tuple[str, str]] | None = None
    pending = ""
    for raw in path.read_text().splitlines():
        line = pending + raw.strip()
        pending = ""
        if line.endswith("\\"):
            pending = line[:-1] + " "
            continue
        if not line or line[0] in "#;":
            continue
        if line.startswith("[") and line.endswith("]"):
            section = unit.setdefault(line[1:-1], [])
            continue
        assert section is not None, f"{path}: assignment before any section: {line}"
        key, sep, value = line.partition("=")
        assert sep, f"{path}: not an assignment: {line}"
        section.append((key.strip(), value.strip()))
    return unit


def assignments(unit: Unit, section: str, key: str) -> list[str]:
    return [v for k, v in unit.get(section, []) if k == key]


def single(unit: Unit, section: str, key: str) -> str:
    """The value of a setting that must be assigned exactly once (no silent overrides)."""
    values = assignments(unit, section, key)
    assert len(values) == 1, f"[{section}] {key}= assigned {len(values)} times: {values}"
    return values[0]


def words(unit: Unit, section: str, key: str) -> list[str]:
    """A list setting as systemd sees it: values accumulate, an empty assignment resets."""
    out: list[str] = []
    for value in assignments(unit, section, key):
        out = [] if value == "" else [*out, *value.split()]
    return out


def without_device_dependency(text: str) -> str:
    """The unit minus its can0 device lines: the guest has no udev, so systemd (seeing /sys
    read-only) refuses to start a unit bound to a device. Everything else stays verbatim."""
    bind = f"BindsTo={CAN0_DEVICE}\n"
    after = f"After={CAN0_DEVICE} "
    assert text.count(bind) == 1 and text.count(after) == 1, "unit's can0 lines changed"
    return text.replace(bind, "").replace(after, "After=")
