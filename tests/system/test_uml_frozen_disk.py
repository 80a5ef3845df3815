"""The service on a frozen recording disk, over real SocketCAN in a User-Mode-Linux guest.

A functional check only (nothing is timed in the guest): with the black box's directory on an
ext4 file system frozen by ``fsfreeze -f`` (every write to it sleeps in the kernel until the
thaw), ``wheelassist run`` must start, command the simulated chair on vcan0, stop on SIGTERM
with its final ``stopped:`` line and exit 0 once the disk thaws. The guest script freezes the
disk, runs the daemon and the responder, observes the bus, and prints JSON that the test
judges here. The host cannot freeze a file system of its own unprivileged and without a block
device; the timed counterparts (a blocking file-system call injected in-process) are in
``tests/runtime/test_blackbox.py`` and the service's tests.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
from umlrunner import require_uml, run_in_uml

REPO = Path(__file__).resolve().parents[2]
WHEELASSIST = Path(sys.executable).parent / "wheelassist"

GUEST = r"""
import json, signal, subprocess, sys, threading, time
import can

WA, CFG, OUT = sys.argv[1], sys.argv[2], sys.argv[3]
res = {}
def sh(cmd):
    p = subprocess.run(cmd, shell=True, capture_output=True, text=True)
    return p.returncode, p.stdout + p.stderr

res["setup"] = [sh("modprobe loop"), sh("dd if=/dev/zero of=/tmp/bb.img bs=1M count=16"),
                sh("mkfs.ext4 -q /tmp/bb.img"), sh("mkdir -p /mnt/bb"),
                sh("mount -o loop /tmp/bb.img /mnt/bb"), sh("fsfreeze -f /mnt/bb")]
bus = can.Bus(interface="socketcan", channel="vcan0")
bus.set_filters([{"can_id": 0x080, "can_mask": 0x7FF}])
responder = subprocess.Popen([WA, "responder", "--interface", "socketcan", "--channel", "vcan0",
                              "--route", "viviani", "--duration", "300"],
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
daemon = subprocess.Popen([WA, "run", "--config", CFG], stdout=subprocess.DEVNULL,
                          stderr=subprocess.PIPE, text=True)
commands, moving = 0, 0
end = time.monotonic() + 120.0  # ends at the 50th moving command; a starved guest is slow
while time.monotonic() < end and moving < 50:
    msg = bus.recv(0.5)
    if msg is not None and msg.arbitration_id == 0x080:
        commands += 1
        moving += any(msg.data[:4])  # wheel speeds other than zero
res["commands"], res["moving"] = commands, moving
daemon.send_signal(signal.SIGTERM)
lines = []
reader = threading.Thread(target=lambda: lines.extend(daemon.stderr), daemon=True)
reader.start()
deadline = time.monotonic() + 60.0
while time.monotonic() < deadline and not any("stopped:" in x for x in lines):
    time.sleep(0.2)
res["stopped_before_thaw"] = any("stopped:" in x for x in lines)
res["thaw"] = sh("fsfreeze -u /mnt/bb")
try:
    res["rc"] = daemon.wait(30)
except subprocess.TimeoutExpired:
    daemon.kill()
    res["rc"] = "timeout"
reader.join(5)
buf = "".join(lines)
res["stderr_tail"] = buf[-3000:]
responder.kill()
print(json.dumps(res))
"""


@pytest.mark.uml
def test_the_service_drives_and_stops_with_its_recording_disk_frozen(tmp_path: Path) -> None:
    require_uml()
    script = tmp_path / "guest.py"
    script.write_text(GUEST)
    cfg = tmp_path / "config.yaml"
    cfg.write_text(
        "bus:\n  channel: vcan0\n"
        "recording:\n  enabled: true\n  directory: /mnt/bb/recordings\n  format: log\n"
    )
    out = tmp_path / "out.json"
    proc = run_in_uml(
        [sys.executable, str(script), str(WHEELASSIST), str(cfg), str(out)], timeout_s=300
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    res = json.loads(proc.stdout.strip().splitlines()[-1])
    frozen = res["setup"][-1]
    assert frozen[0] == 0, f"the guest could not freeze its disk: {res['setup']}"
    tail = res["stderr_tail"]
    assert res["commands"] > 100, tail  # the loop ran and commanded the chair
    assert res["moving"] >= 50, tail  # ... and drove it, recording down
    assert res["stopped_before_thaw"], tail  # shutdown did not wait for the disk
    assert res["rc"] == 0, tail
    assert "Traceback" not in tail, tail
