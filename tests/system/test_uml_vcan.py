"""Real SocketCAN in a User-Mode-Linux guest: python-can on vcan0, kernel filters, systemd.

The host kernel has no AF_CAN, so each scenario boots a throwaway guest (tests/uml/run-in-uml.sh,
about 4 s; with systemd about 6 s) and runs a small script there that prints JSON; the
assertions are made here on the host. The module's guests boot in parallel, once, when the
first test asks for one (each uses about 60 MB and one host CPU). Expected values are written
out by hand (filter masks worked bit by bit in the comments), not taken from a previous run.
"""

from __future__ import annotations

import json
import os
import sys
import time
from collections.abc import Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from subprocess import CompletedProcess
from typing import Any

import pytest
import umlrunner
from umlrunner import require_uml, run_in_uml, uml_available

import daemon.tools.bench.uml as bench_uml

GUEST_TIMEOUT_S = 180.0
"""Generous: six guests boot at once on a host that may be busy; none of them is timed."""

SEND_RECV = r"""
import json
import can

rx = can.Bus(interface="socketcan", channel="vcan0")
tx = can.Bus(interface="socketcan", channel="vcan0")
tx.send(can.Message(arbitration_id=0x123, data=bytes([1, 2, 3, 4]), is_extended_id=False))
tx.send(can.Message(arbitration_id=0x1ABCDE, data=b"\xff", is_extended_id=True))
got = [rx.recv(2.0) for _ in range(2)]
own = tx.recv(0.3)  # receive_own_messages is off by default: the sender hears nothing
with open("/proc/net/can/stats") as f:
    stats = f.read()
txf = next(int(line.split()[0]) for line in stats.splitlines() if "transmitted frames" in line)
print(json.dumps({
    "frames": [
        None if m is None else
        {"id": m.arbitration_id, "ext": m.is_extended_id, "data": list(m.data),
         "channel": m.channel}
        for m in got
    ],
    "own": own is not None,
    "kernel_tx_frames": txf,
}))
rx.shutdown()
tx.shutdown()
"""

FILTERS = r"""
import json, socket, struct
import can

# Accept standard IDs whose bits 4..10 equal those of 0x100 (mask 0x7F0), standard frames only.
rx = can.Bus(interface="socketcan", channel="vcan0",
             can_filters=[{"can_id": 0x100, "can_mask": 0x7F0, "extended": False}])
tx = can.Bus(interface="socketcan", channel="vcan0")
sent = [(0x200, False), (0x100, False), (0x10F, False), (0x110, False), (0x100, True),
        (0x300, False), (0x105, False)]
for seq, (can_id, ext) in enumerate(sent):
    tx.send(can.Message(arbitration_id=can_id, data=[seq], is_extended_id=ext))

# Read the raw socket, below python-can's own software filtering: whatever arrives here
# passed the kernel's CAN_RAW_FILTER. struct can_frame: u32 can_id, u8 len, 3 pad, 8 data.
rx.socket.settimeout(0.5)
seen = []
while True:
    try:
        frame = rx.socket.recv(72)
    except (socket.timeout, TimeoutError):
        break
    can_id, length = struct.unpack_from("=IB", frame)
    seen.append({"id": can_id & socket.CAN_EFF_MASK,
                 "ext": bool(can_id & socket.CAN_EFF_FLAG), "seq": frame[8]})
print(json.dumps(seen))
rx.shutdown()
tx.shutdown()
"""

TWO_PROCESSES = r"""
import json, os, subprocess, sys

RX = '''
import json, os, sys
import can
bus = can.Bus(interface="socketcan", channel="vcan0")
print("ready", flush=True)
got = []
while len(got) < 20:
    m = bus.recv(60.0)  # the sender's Python start-up alone takes seconds in a busy guest
    if m is None:
        break
    got.append([m.arbitration_id, m.data[0]])
print(json.dumps({"pid": os.getpid(), "got": got}))
bus.shutdown()
'''
TX = '''
import os
import can
bus = can.Bus(interface="socketcan", channel="vcan0")
for i in range(20):
    bus.send(can.Message(arbitration_id=0x321, data=[i], is_extended_id=False))
print(os.getpid())
bus.shutdown()
'''
rx = subprocess.Popen([sys.executable, "-c", RX], stdout=subprocess.PIPE, text=True)
assert rx.stdout.readline().strip() == "ready"
tx = subprocess.run([sys.executable, "-c", TX], stdout=subprocess.PIPE, text=True, check=True)
out, _ = rx.communicate(timeout=120)
result = json.loads(out)
print(json.dumps({"rx_pid": result["pid"], "tx_pid": int(tx.stdout),
                  "got": result["got"], "rx_rc": rx.returncode}))
"""

SYSTEMD_PROBE = r"""
set -u
echo "pid1=$(cat /proc/1/comm)"
echo "state=$(systemctl is-system-running --wait)"
echo "version=$(systemctl --version | head -n1)"
echo "vcan0=$(cat /sys/class/net/vcan0/operstate)"
systemd-run -q --unit=wa-ok -p Type=oneshot -p RemainAfterExit=yes /bin/sh -c 'echo hello-$((6*7))'
systemd-run -q --unit=wa-fail -p Type=oneshot -p RemainAfterExit=yes /bin/sh -c 'exit 3'
echo "fail_start_rc=$?"
for u in wa-ok wa-fail; do
  # LoadState too: systemctl show reports Result=success for a unit that does not exist.
  show() { systemctl show -p "$1" --value "$u"; }
  echo "$u=$(show LoadState)/$(show Result)/$(show ExecMainStatus)"
done
echo "journal=$(journalctl -q -o cat -u wa-ok -t sh)"
"""


def runner_probe(rw: Path, ro: Path) -> list[str]:
    return [
        "bash",
        "-c",
        'echo "token=$WA_TOKEN"; echo "cwd=$PWD"; echo to-stderr >&2; '
        f"echo kept > {rw}/out; echo lost > {ro}/out; "
        f'[ "$(cat {ro}/out)" = lost ] || exit 99; '  # written inside the guest...
        "ip -br link show vcan1 >/dev/null && ! ip link show vcan0 2>/dev/null && exit 7",
    ]


class Guests(dict[str, "Future[CompletedProcess[str]]"]):
    """The module's guest runs by scenario name, with their directories and durations."""

    dirs: dict[str, Path]
    elapsed_s: dict[str, float]


def json_of(future: Future[CompletedProcess[str]]) -> Any:
    proc = future.result()
    assert proc.returncode == 0, f"guest rc={proc.returncode}\n{proc.stdout}\n{proc.stderr}"
    return json.loads(proc.stdout)


@pytest.fixture(scope="module")
def guests(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Guests]:
    require_uml()
    tmp = tmp_path_factory.mktemp("uml")
    runs = Guests()
    runs.dirs = {"rw": tmp / "rw", "ro": tmp / "ro"}
    runs.elapsed_s = {}
    for d in runs.dirs.values():
        d.mkdir()
    scenarios: dict[str, tuple[list[str], dict[str, Any]]] = {}
    for name, source in (
        ("send_recv", SEND_RECV),
        ("filters", FILTERS),
        ("two_processes", TWO_PROCESSES),
    ):
        script = tmp / f"{name}.py"
        script.write_text(source)
        scenarios[name] = ([sys.executable, str(script)], {})
    scenarios["runner"] = (
        runner_probe(runs.dirs["rw"], runs.dirs["ro"]),
        {"env": {"WA_TOKEN": "x y z"}, "ifaces": ("vcan1",), "rw_dirs": [runs.dirs["rw"]]},
    )
    scenarios["timeout"] = (["sleep", "600"], {"timeout_s": 3})
    scenarios["systemd"] = (["bash", "-c", SYSTEMD_PROBE], {"systemd": True})

    def run(name: str, argv: list[str], kwargs: dict[str, Any]) -> CompletedProcess[str]:
        t0 = time.monotonic()
        try:
            return run_in_uml(argv, **{"timeout_s": GUEST_TIMEOUT_S, **kwargs})
        finally:
            runs.elapsed_s[name] = time.monotonic() - t0

    with ThreadPoolExecutor(max_workers=len(scenarios)) as pool:
        for name, (argv, kwargs) in scenarios.items():
            runs[name] = pool.submit(run, name, argv, kwargs)
        yield runs


@pytest.mark.uml
def test_python_can_socketcan_sends_and_receives_on_vcan0(guests: Guests) -> None:
    out = json_of(guests["send_recv"])
    assert out["frames"] == [
        {"id": 0x123, "ext": False, "data": [1, 2, 3, 4], "channel": "vcan0"},
        {"id": 0x1ABCDE, "ext": True, "data": [255], "channel": "vcan0"},
    ]
    assert out["own"] is False
    # The guest kernel's CAN core counted them: this went through AF_CAN, not a Python fake.
    assert out["kernel_tx_frames"] >= 2


@pytest.mark.uml
def test_kernel_receive_filters_drop_foreign_ids(guests: Guests) -> None:
    seen = json_of(guests["filters"])
    # By hand, id & 0x7F0 == 0x100: 0x200 -> 0x200 no; 0x100 yes; 0x10F -> 0x100 yes;
    # 0x110 -> 0x110 no; extended 0x100: the filter's mask includes the EFF flag, no;
    # 0x300 no; 0x105 -> 0x100 yes. Frames on one vcan arrive in order, so the last accepted
    # one (seq 6) also shows the dropped ones before it were not merely late.
    assert seen == [
        {"id": 0x100, "ext": False, "seq": 1},
        {"id": 0x10F, "ext": False, "seq": 2},
        {"id": 0x105, "ext": False, "seq": 6},
    ]


@pytest.mark.uml
def test_second_process_sees_frames_of_the_first(guests: Guests) -> None:
    out = json_of(guests["two_processes"])
    assert out["rx_rc"] == 0
    assert out["rx_pid"] != out["tx_pid"]
    assert out["got"] == [[0x321, i] for i in range(20)]


@pytest.mark.uml
def test_runner_passes_status_streams_env_cwd_and_rw_dirs(guests: Guests) -> None:
    proc = guests["runner"].result()
    rw, ro = guests.dirs["rw"], guests.dirs["ro"]
    assert proc.returncode == 7, proc.stderr
    assert proc.stdout.splitlines() == ["token=x y z", f"cwd={os.getcwd()}"]
    assert "to-stderr" in proc.stderr
    assert "to-stderr" not in proc.stdout
    assert (rw / "out").read_text() == "kept\n"
    assert not (ro / "out").exists()  # ...but thrown away with the guest


@pytest.mark.uml
def test_runner_times_out_with_status_124(guests: Guests) -> None:
    proc = guests["timeout"].result()
    assert proc.returncode == umlrunner.TIMEOUT_STATUS
    assert "timed out" in proc.stderr
    # 3 s asked of a command that sleeps 600 s: the runner cut it off (the bound is loose, as
    # the guest boots alongside five others on a host that may be busy).
    assert guests.elapsed_s["timeout"] < GUEST_TIMEOUT_S


@pytest.mark.uml
def test_systemd_as_pid1_runs_transient_units(guests: Guests) -> None:
    proc = guests["systemd"].result()
    assert proc.returncode == 0, f"{proc.stdout}\n{proc.stderr}"
    got = dict(line.split("=", 1) for line in proc.stdout.splitlines() if "=" in line)
    assert got["pid1"] == "systemd"
    assert got["state"] == "running"
    assert got["version"].startswith("systemd ")
    assert got["vcan0"] in ("up", "unknown")  # a vcan reports no carrier: "unknown" when up
    assert got["wa-ok"] == "loaded/success/0"
    assert got["wa-fail"] == "loaded/exit-code/3"
    assert got["fail_start_rc"] != "0"
    assert got["journal"] == "hello-42"


# Host-side checks of the skip rule: no guest needed.


def test_missing_uml_names_the_package_and_the_install_command(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setattr(bench_uml, "SEARCH_PATH", "/nonexistent")
    ok, why = uml_available()
    assert not ok
    assert "user-mode-linux" in why
    assert "apt-get install" in why


def test_missing_uml_fails_in_ci_and_skips_locally(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(bench_uml, "SEARCH_PATH", "/nonexistent")
    monkeypatch.setenv("CI", "true")
    with pytest.raises(pytest.fail.Exception, match="CI is set"):
        require_uml()
    monkeypatch.delenv("CI")
    with pytest.raises(pytest.skip.Exception, match="user-mode-linux"):
        require_uml()


def test_run_in_uml_rejects_bad_arguments() -> None:
    with pytest.raises(ValueError):
        run_in_uml([], timeout_s=1)
    with pytest.raises(ValueError):
        run_in_uml(["true"], timeout_s=float("nan"))
    with pytest.raises(ValueError):
        run_in_uml(["true"], timeout_s=1, ifaces=("bad name",))
    with pytest.raises(ValueError):
        run_in_uml(["true"], timeout_s=1, rw_dirs=["relative/dir"])
