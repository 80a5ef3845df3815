"""Run a command inside the project's User-Mode-Linux guest, which has real SocketCAN (vcan).

The host kernel of the development and CI machines has no AF_CAN; ``tests/uml/run-in-uml.sh``
boots Debian's ``linux.uml`` (a Linux kernel as an ordinary process) over the host's ``/``, brings
up vcan interfaces and runs one command there. The script ships with a checkout, not with the
wheel: ``uml_available()`` then says why not (the bench reports ``skipped: ...``), and nothing
here raises for a missing guest. Standard library only (no pytest: the tests' helper
``tests/support/umlrunner.py`` adds the skip-or-fail policy on top)::

    ok, why = uml_available()
    proc = run_in_uml([sys.executable, "-c", script], timeout_s=60)

Everything the guest writes is thrown away except under ``rw_dirs``; it sees host files
(the checkout, ``.venv``) as they were when it booted.
"""

from __future__ import annotations

import math
import os
import re
import shutil
import signal
import subprocess
from collections.abc import Mapping, Sequence
from pathlib import Path

CHECKOUT = Path(__file__).resolve().parents[3]
"""The checkout's root when this package runs from one (from a wheel: site-packages)."""
RUNNER = CHECKOUT / "tests" / "uml" / "run-in-uml.sh"
UML_MODULES = Path("/usr/lib/uml/modules")
INSTALL_HINT = "apt-get install user-mode-linux kmod  (or: bash tests/uml/ensure-uml.sh)"
_TOOLS = {"bash": "bash", "linux.uml": "user-mode-linux", "insmod": "kmod", "modprobe": "kmod"}
SEARCH_PATH = os.pathsep.join([os.environ.get("PATH", ""), "/usr/sbin", "/usr/bin", "/sbin"])
_IFNAME = re.compile(r"[A-Za-z0-9_.-]{1,15}")  # IFNAMSIZ - 1
# Seconds the host waits beyond the guest's own timeout before it stops the runner itself.
_BACKSTOP_S = 30.0
TIMEOUT_STATUS = 124


def uml_available() -> tuple[bool, str]:
    """Whether run_in_uml can work here, and if not, why (naming the package to install)."""
    if not RUNNER.is_file():
        return False, f"{RUNNER} not found (the guest runs from a checkout, not from a wheel)"
    for tool, package in _TOOLS.items():
        if shutil.which(tool, path=SEARCH_PATH) is None:
            return False, f"{tool} not found (package {package}); install with: {INSTALL_HINT}"
    needed = ("net/can/can-raw.ko", "drivers/net/can/vcan.ko", "fs/overlayfs/overlay.ko")
    kernels = sorted(UML_MODULES.glob("*/kernel")) if UML_MODULES.is_dir() else []
    if not any(all((k / m).is_file() for m in needed) for k in kernels):
        return False, (
            f"no UML kernel modules for CAN under {UML_MODULES} (package user-mode-linux); "
            f"install with: {INSTALL_HINT}"
        )
    return True, "ok"


def run_in_uml(
    argv: Sequence[str],
    *,
    env: Mapping[str, str] | None = None,
    timeout_s: float,
    ifaces: Sequence[str] = ("vcan0",),
    systemd: bool = False,
    rw_dirs: Sequence[str | os.PathLike[str]] = (),
) -> subprocess.CompletedProcess[str]:
    """Run ``argv`` as root in a fresh UML guest; return its status, stdout and stderr.

    ``env`` adds to (or overrides) the current environment, which the command inherits, as it
    does the current working directory. ``ifaces`` are vcan interfaces created and up before
    the command starts (the names are free: ``("can0",)`` stands in for the chair's bus).
    ``systemd=True`` boots systemd as PID 1 and runs the command as a service once the basic
    system is up (``systemctl is-system-running --wait`` then says ``running``). ``rw_dirs``
    are host directories the guest writes through to; all its other writes are discarded.

    The return code is the command's, or 124 when ``timeout_s`` (boot included) ran out, 125
    when the guest died without reporting one, 2 when the runner could not start it.
    """
    if not argv:
        raise ValueError("argv must name a command")
    if not (math.isfinite(timeout_s) and timeout_s > 0):
        raise ValueError(f"timeout_s must be a positive number, got {timeout_s!r}")
    for name in ifaces:
        if not _IFNAME.fullmatch(name):
            raise ValueError(f"not an interface name: {name!r}")
    dirs = [os.fspath(d) for d in rw_dirs]
    for d in dirs:
        if not os.path.isabs(d) or re.search(r"[\s,]", d) or not os.path.isdir(d):
            raise ValueError(f"rw_dirs entries must be existing absolute paths without spaces: {d}")

    child_env = {k: v for k, v in os.environ.items() if not k.startswith("WHEELASSIST_UML_")}
    child_env.update(env or {})
    child_env.update(
        WHEELASSIST_UML_IFACES=" ".join(ifaces),
        WHEELASSIST_UML_TIMEOUT=str(math.ceil(timeout_s)),
        WHEELASSIST_UML_RW=" ".join(dirs),
    )
    if systemd:
        child_env["WHEELASSIST_UML_SYSTEMD"] = "1"
    child_env.setdefault("PATH", SEARCH_PATH)

    cmd = [shutil.which("bash", path=SEARCH_PATH) or "/bin/bash", str(RUNNER), *argv]
    with subprocess.Popen(
        cmd,
        env=child_env,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        errors="replace",
    ) as proc:
        try:
            out, err = proc.communicate(timeout=math.ceil(timeout_s) + _BACKSTOP_S)
        except subprocess.TimeoutExpired:
            # SIGTERM, not SIGKILL: the runner's trap then kills the guest's process group,
            # which runs in its own session and would otherwise outlive it.
            proc.send_signal(signal.SIGTERM)
            try:
                out, err = proc.communicate(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                out, err = proc.communicate()
            err += "\numlrunner: runner did not finish in time; stopped it\n"
            return subprocess.CompletedProcess(cmd, TIMEOUT_STATUS, out, err)
    return subprocess.CompletedProcess(cmd, proc.returncode, out, err)


__all__ = ["INSTALL_HINT", "RUNNER", "TIMEOUT_STATUS", "run_in_uml", "uml_available"]
