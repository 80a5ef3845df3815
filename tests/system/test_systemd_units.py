"""The systemd units in systemd/: static checks, systemd-analyze, and a run in a real systemd.

Host side: the unit is parsed (systemd's syntax: repeated keys, an empty value resets a list)
and each required directive is asserted; ``systemd-analyze verify`` and ``security`` run on it.
Guest side (marked uml): a User-Mode-Linux guest with systemd as PID 1 loads the unit from
/run/systemd/system, starts it with a stand-in daemon at the production ExecStart path and
watches what systemd does with it (notify, watchdog restart, reload, controlled stop), and
runs systemd-networkd on the .netdev/.network files.
"""

from __future__ import annotations

import json
import re
import shlex
import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from umlrunner import in_ci, require_uml, run_in_uml
from units import (
    CAN0_DEVICE,
    CAN0_NETWORK,
    PRODUCTION_EXEC,
    SERVICE,
    SYSUSERS,
    VCAN0_NETDEV,
    VCAN0_NETWORK,
    Unit,
    assignments,
    read_unit,
    single,
    without_device_dependency,
    words,
)

_SPAN = re.compile(r"(\d+(?:\.\d+)?)\s*(us|ms|s|sec|min|m|h)?\s*")
_SPAN_S = {"us": 1e-6, "ms": 1e-3, "s": 1.0, "sec": 1.0, "min": 60.0, "m": 60.0, "h": 3600.0}


def timespan_s(text: str) -> float:
    """systemd.time(7) span ("0.5", "500ms", "1min 30s"; a bare number is seconds)."""
    pos, total = 0, 0.0
    while pos < len(text):
        m = _SPAN.match(text, pos)
        assert m and m.end() > pos, f"not a time span: {text!r}"
        total += float(m.group(1)) * _SPAN_S[m.group(2) or "s"]
        pos = m.end()
    return total


def test_timespan_parser_matches_systemd_time_units() -> None:
    assert timespan_s("0.5") == 0.5
    assert timespan_s("500ms") == 0.5
    assert timespan_s("1min 30s") == 90.0
    assert timespan_s("100ms") == pytest.approx(0.1)


@pytest.fixture(scope="module")
def service() -> Unit:
    return read_unit(SERVICE)


def test_service_is_notify_with_half_second_watchdog(service: Unit) -> None:
    assert single(service, "Service", "Type") == "notify"
    assert single(service, "Service", "NotifyAccess") == "main"
    assert timespan_s(single(service, "Service", "WatchdogSec")) == 0.5
    assert single(service, "Service", "Restart") == "on-failure"
    assert timespan_s(single(service, "Service", "RestartSec")) == 1.0


def test_stop_timeout_leaves_room_for_a_controlled_stop(service: Unit) -> None:
    # Worst case: ramp down from 6 km/h at 1 m/s^2 = (6 / 3.6) / 1.0 = 1.67 s, within the
    # 2.5 s budget for a controlled stop; systemd must wait at least twice the budget.
    ramp_s = (6.0 / 3.6) / 1.0
    budget_s = 2.5
    assert ramp_s < budget_s
    stop_s = timespan_s(single(service, "Service", "TimeoutStopSec"))
    assert 2 * budget_s <= stop_s <= 30.0


def test_exec_lines_and_environment(service: Unit) -> None:
    assert single(service, "Service", "ExecStart") == (
        f"{PRODUCTION_EXEC} run --config /etc/wheelassist/config.yaml"
    )
    assert single(service, "Service", "ExecReload") == "/bin/kill -HUP $MAINPID"
    env = dict(
        item.split("=", 1)
        for value in assignments(service, "Service", "Environment")
        for item in shlex.split(value)
    )
    assert env["PYTHONUNBUFFERED"] == "1"


def test_runs_as_dedicated_static_user(service: Unit) -> None:
    assert single(service, "Service", "User") == "wheelassist"
    assert single(service, "Service", "Group") == "wheelassist"
    assert assignments(service, "Service", "DynamicUser") == []
    assert single(service, "Service", "LogsDirectory") == "wheelassist"
    sysusers = [line.split() for line in SYSUSERS.read_text().splitlines()]
    assert ["u", "wheelassist", "-"] in [fields[:3] for fields in sysusers]


HARDENING = {
    "NoNewPrivileges": "yes",
    "ProtectSystem": "strict",
    "ProtectHome": "yes",
    "PrivateTmp": "yes",
    "PrivateDevices": "yes",
    "ProtectKernelTunables": "yes",
    "ProtectKernelModules": "yes",
    "ProtectControlGroups": "yes",
    "RestrictNamespaces": "yes",
    "RestrictRealtime": "yes",
    "RestrictSUIDSGID": "yes",
    "LockPersonality": "yes",
    "MemoryDenyWriteExecute": "yes",
    "SystemCallArchitectures": "native",
}


@pytest.mark.parametrize(("key", "value"), sorted(HARDENING.items()))
def test_hardening_directive(service: Unit, key: str, value: str) -> None:
    assert single(service, "Service", key) == value


def test_capabilities_and_address_families_are_minimal(service: Unit) -> None:
    assert single(service, "Service", "CapabilityBoundingSet") == ""
    assert words(service, "Service", "AmbientCapabilities") == []
    families = words(service, "Service", "RestrictAddressFamilies")
    assert not any(f.startswith("~") for f in families)  # an allow list, not a deny list
    assert set(families) == {"AF_CAN", "AF_UNIX"}


def test_bound_to_can0_and_installed_for_boot_and_hotplug(service: Unit) -> None:
    assert CAN0_DEVICE in words(service, "Unit", "BindsTo")
    assert CAN0_DEVICE in words(service, "Unit", "After")
    assert set(words(service, "Install", "WantedBy")) == {"multi-user.target", CAN0_DEVICE}


def test_can0_network_sets_bitrate_and_bus_off_restart() -> None:
    net = read_unit(CAN0_NETWORK)
    assert single(net, "Match", "Name") == "can0"
    bitrate = single(net, "CAN", "BitRate")
    # networkd reads K/M with base 1000 (systemd.network(5)): 500K is 500 000 bit/s.
    m = re.fullmatch(r"(\d+)([KM]?)", bitrate)
    assert m is not None
    assert int(m.group(1)) * {"": 1, "K": 1000, "M": 1_000_000}[m.group(2)] == 500_000
    assert 0 < timespan_s(single(net, "CAN", "RestartSec")) <= 1.0
    assert single(net, "Link", "RequiredForOnline") == "no"


def test_vcan0_bench_units() -> None:
    netdev = read_unit(VCAN0_NETDEV)
    assert single(netdev, "NetDev", "Name") == "vcan0"
    assert single(netdev, "NetDev", "Kind") == "vcan"
    net = read_unit(VCAN0_NETWORK)
    assert single(net, "Match", "Name") == "vcan0"
    assert single(net, "Link", "RequiredForOnline") == "no"


# ---- systemd-analyze on the host -------------------------------------------------------------


def systemd_tool(name: str, *args: str) -> subprocess.CompletedProcess[str]:
    """Run a systemd tool; like the UML tests, skip locally but fail in CI when it is absent."""
    if shutil.which(name) is None:
        why = f"{name} not found (package systemd; apt-get install systemd)"
        if in_ci():
            pytest.fail(f"CI is set but {why}", pytrace=False)
        pytest.skip(why)
    return subprocess.run([name, *args], capture_output=True, text=True, timeout=60, check=False)


def analyze(*args: str) -> subprocess.CompletedProcess[str]:
    return systemd_tool("systemd-analyze", *args)


def verifiable_copy(tmp_path: Path, text: str | None = None) -> Path:
    """The unit with ExecStart pointed at /bin/true: verify insists the binary exists, and the
    CLI is installed only on a chair (the venv's entry point may not exist yet either)."""
    text = SERVICE.read_text() if text is None else text
    assert text.count(f"ExecStart={PRODUCTION_EXEC} ") == 1
    copy = tmp_path / "wheelassist.service"
    copy.write_text(text.replace(f"ExecStart={PRODUCTION_EXEC} ", "ExecStart=/bin/true "))
    return copy


def test_systemd_analyze_verify_is_clean(tmp_path: Path) -> None:
    proc = analyze("verify", "--man=no", str(verifiable_copy(tmp_path)))
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout + proc.stderr == ""  # warnings (unknown keys, bad values) print here


def test_systemd_analyze_verify_catches_what_we_rely_on(tmp_path: Path) -> None:
    # Controls for the test above: a typo only warns (so "no output" is the real check), and
    # the unmodified ExecStart fails on a machine without the installed daemon.
    typo = verifiable_copy(tmp_path, SERVICE.read_text().replace("NotifyAccess=", "NotifyAcess="))
    proc = analyze("verify", "--man=no", str(typo))
    assert "Unknown key" in proc.stdout + proc.stderr
    if not Path(PRODUCTION_EXEC).exists():
        proc = analyze("verify", "--man=no", str(SERVICE))
        assert proc.returncode != 0
        assert "not executable" in proc.stdout + proc.stderr


def test_systemd_analyze_security_exposure_is_low(tmp_path: Path) -> None:
    proc = analyze("security", "--offline=yes", "--no-pager", str(verifiable_copy(tmp_path)))
    m = re.search(r"Overall exposure level for wheelassist\.service: (\d+\.\d+)", proc.stdout)
    assert m is not None, proc.stdout + proc.stderr
    assert float(m.group(1)) <= 2.0  # systemd's scale: 0 (locked down) .. 10 ("UNSAFE")


def test_sysusers_file_creates_the_user() -> None:
    proc = systemd_tool("systemd-sysusers", "--dry-run", str(SYSUSERS))
    assert proc.returncode == 0, proc.stderr
    assert "wheelassist" in proc.stdout + proc.stderr


# ---- in a UML guest with systemd as PID 1 --------------------------------------------------

# Stand-in for the daemon, installed in the guest at the production ExecStart path. Standard
# library only, so the sandboxed user can run it whatever the host's venv location (the host
# venv may live under /root, which ProtectHome hides). It reports what the sandbox allows,
# speaks sd_notify, pings the watchdog, stops pinging when it sees CAN ID 0x7FF on can0, and
# on SIGTERM takes 0.5 s for a "controlled stop" before exiting 0.
STUB = r"""#!/usr/bin/python3
import errno, json, os, select, signal, socket, sys, time

def notify(msg):
    addr = os.environ["NOTIFY_SOCKET"]
    if addr.startswith("@"):
        addr = "\0" + addr[1:]
    with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as s:
        s.sendto(msg.encode(), addr)

def error(fn):  # errno name of the OSError fn() raises, None if it succeeds
    try:
        fn()
    except OSError as e:
        return errno.errorcode.get(e.errno, str(e.errno))
    return None

logs = os.environ["LOGS_DIRECTORY"]
def event(text):
    with open(os.path.join(logs, "events"), "a") as f:
        f.write(f"{text} {os.getpid()}\n")

assert sys.argv[1:3] == ["run", "--config"], sys.argv
with open(sys.argv[3]) as f:
    config = f.read().strip()
can = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
can.bind(("can0",))
report = {
    "argv": sys.argv[1:], "config": config, "uid": os.getuid(), "logs": logs,
    "watchdog_usec": os.environ.get("WATCHDOG_USEC"),
    "unbuffered": os.environ.get("PYTHONUNBUFFERED"),
    # Each of these would succeed for this user without the sandbox (the driver prepared
    # them), so the errno names the setting that stopped it.
    "inet": error(lambda: socket.socket(socket.AF_INET, socket.SOCK_DGRAM).close()),
    "netlink": error(lambda: socket.socket(socket.AF_NETLINK, socket.SOCK_RAW).close()),
    "write_own_dir_in_srv": error(lambda: open("/srv/wa-probe/x", "w").close()),
    "read_home": error(lambda: open("/home/wa-probe/visible").close()),
    "read_tmp": error(lambda: open("/tmp/wa-probe-visible").close()),
    "write_logs": error(lambda: open(os.path.join(logs, "probe"), "w").close()),
}
with open(os.path.join(logs, "report.json"), "w") as f:
    json.dump(report, f)

def on_term(signum, frame):
    event("stop-begin")
    time.sleep(0.5)
    event("stop-end")
    sys.exit(0)

signal.signal(signal.SIGTERM, on_term)
signal.signal(signal.SIGHUP, lambda signum, frame: event("reload"))
event("start")
notify("READY=1")
period_s = int(os.environ["WATCHDOG_USEC"]) / 4e6
while True:
    readable, _, _ = select.select([can], [], [], period_s)
    if readable and int.from_bytes(can.recv(16)[:4], sys.byteorder) == 0x7FF:
        event("hang")
        time.sleep(3600)
    notify("WATCHDOG=1")
"""

# The guest side, run as root in the systemd guest: install, drive, observe; JSON to stdout.
DRIVER = r"""
import json, os, pathlib, shutil, socket, subprocess, sys, time

src = pathlib.Path(sys.argv[1])
res = {"t": {"uptime_at_driver": float(open("/proc/uptime").read().split()[0])}}
T0 = time.monotonic()

def mark(phase):  # guest seconds since the driver started, for the report
    res["t"][phase] = round(time.monotonic() - T0, 2)

def sh(*cmd, timeout=120):
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    return {"rc": p.returncode, "out": p.stdout, "err": p.stderr}

def prop(name):
    return sh("systemctl", "show", "-p", name, "--value", "wheelassist")["out"].strip()

def wait_for(pred, timeout_s):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.1)
    return False

def events():
    p = pathlib.Path("/var/log/wheelassist/events")
    return [line.split() for line in p.read_text().splitlines()] if p.exists() else []

res["state"] = sh("systemctl", "is-system-running", "--wait")["out"].strip()

mark("booted")
# Install as the README says, with the stub as the daemon.
pathlib.Path("/run/sysusers.d").mkdir(exist_ok=True)
shutil.copy(src / "wheelassist.sysusers.conf", "/run/sysusers.d/wheelassist.conf")
res["sysusers"] = sh("systemd-sysusers")
res["passwd"] = sh("getent", "passwd", "wheelassist")["out"].strip()
bindir = pathlib.Path("/opt/wheelassist/.venv/bin")
bindir.mkdir(parents=True)
shutil.copy(src / "stub.py", bindir / "wheelassist")
(bindir / "wheelassist").chmod(0o755)
etc = pathlib.Path("/etc/wheelassist")
etc.mkdir()
(etc / "config.yaml").write_text("stub: config\n")
shutil.chown(etc / "config.yaml", "root", "wheelassist")
(etc / "config.yaml").chmod(0o640)

# Probes for the sandbox: without it, the daemon's user could do all of these.
pathlib.Path("/srv/wa-probe").mkdir(parents=True)
shutil.chown("/srv/wa-probe", "wheelassist", "wheelassist")
pathlib.Path("/home/wa-probe").mkdir(parents=True)
pathlib.Path("/home/wa-probe/visible").write_text("x")
pathlib.Path("/tmp/wa-probe-visible").write_text("x")
for p in ("/home/wa-probe/visible", "/tmp/wa-probe-visible"):
    os.chmod(p, 0o644)
os.chmod("/home/wa-probe", 0o755)

mark("installed")
# 1. The unit as shipped: verify, load, cat.
unit = pathlib.Path("/run/systemd/system/wheelassist.service")
shutil.copy(src / "wheelassist.service", unit)
res["verify"] = sh("systemd-analyze", "verify", "--man=no", str(unit))
res["reload_daemon"] = sh("systemctl", "daemon-reload")
res["cat"] = sh("systemctl", "cat", "wheelassist")
res["load_state"] = prop("LoadState")

mark("loaded")
# 2. The copy without the can0 device dependency (no udev here), started and driven.
shutil.copy(src / "wheelassist-guest.service", unit)
sh("systemctl", "daemon-reload")
t0 = time.monotonic()
res["start"] = sh("systemctl", "start", "wheelassist")
res["start_s"] = time.monotonic() - t0
shown = dict(line.split("=", 1) for line in sh(
    "systemctl", "show", "-p", "ActiveState,SubState,User,WatchdogUSec,MainPID", "wheelassist"
)["out"].splitlines())
res["active"] = [shown["ActiveState"], shown["SubState"]]
res["user"] = shown["User"]
res["watchdog_usec"] = shown["WatchdogUSec"]
pid = int(shown["MainPID"])
status = dict(line.split(":\t", 1) for line in open(f"/proc/{pid}/status").read().splitlines()
              if ":\t" in line)
res["proc"] = {k: status.get(k, "").strip() for k in ("Uid", "CapEff", "CapBnd", "CapPrm",
                                                      "NoNewPrivs", "Seccomp")}
logs = pathlib.Path("/var/log/wheelassist")
res["report"] = json.loads((logs / "report.json").read_text())
st = logs.resolve().stat()
res["logs_dir"] = {"owner": st.st_uid, "mode": oct(st.st_mode & 0o777)}

mark("started")
res["reload"] = sh("systemctl", "reload", "wheelassist")
res["reload_seen"] = wait_for(lambda: ["reload", str(pid)] in events(), 60)

mark("reloaded")
# 3. A hung daemon: stop pinging; systemd must kill it and start a new one.
with socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW) as s:
    s.bind(("can0",))
    s.send((0x7FF).to_bytes(4, sys.byteorder) + bytes(12))
res["hang_seen"] = wait_for(lambda: ["hang", str(pid)] in events(), 60)
res["restarted"] = wait_for(
    lambda: prop("NRestarts") == "1" and prop("SubState") == "running"
    and int(prop("MainPID") or 0) not in (0, pid), 90)
res["journal"] = sh("journalctl", "-q", "-o", "cat", "-u", "wheelassist")["out"]

mark("restarted")
# 4. A controlled stop.
pid2 = int(prop("MainPID"))
t0 = time.monotonic()
res["stop"] = sh("systemctl", "stop", "wheelassist")
res["stop_s"] = time.monotonic() - t0
res["after_stop"] = [prop("ActiveState"), prop("Result")]
res["events"] = events()
res["pids"] = [pid, pid2]

mark("stopped")
# 5. systemd-networkd on the .netdev/.network files (vcan0 created by networkd; the runner
# made can0). The control file is broken on purpose: its complaints show that networkd's
# would-be complaints about ours are logged where we look.
net = pathlib.Path("/run/systemd/network")
net.mkdir(exist_ok=True)
for name in ("80-can0.network", "vcan0.netdev", "vcan0.network"):
    shutil.copy(src / name, net / name)
(net / "90-control.network").write_text("[Match]\nName=nomatch0\n[CAN]\nBitRate=fast\nNoSuch=1\n")
res["networkd"] = sh("systemctl", "start", "systemd-networkd")
res["vcan0_up"] = wait_for(
    lambda: os.path.exists("/sys/class/net/vcan0/flags")
    and int(open("/sys/class/net/vcan0/flags").read(), 16) & 1 == 1, 10)
res["vcan0_kind"] = sh("ip", "-d", "link", "show", "vcan0")["out"]
wait_for(lambda: "can0: Configuring" in sh("journalctl", "-q", "-o", "cat", "-u",
                                          "systemd-networkd")["out"], 5)
res["networkd_log"] = sh("journalctl", "-q", "-o", "cat", "-u", "systemd-networkd")["out"]
mark("networkd")
print(json.dumps(res))
"""


@pytest.fixture(scope="module")
def guest(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, Any]]:
    require_uml()
    src = tmp_path_factory.mktemp("units")
    for f in (SERVICE, SYSUSERS, CAN0_NETWORK, VCAN0_NETDEV, VCAN0_NETWORK):
        shutil.copy(f, src / f.name)
    (src / "wheelassist-guest.service").write_text(without_device_dependency(SERVICE.read_text()))
    (src / "stub.py").write_text(STUB)
    (src / "driver.py").write_text(DRIVER)
    proc = run_in_uml(
        [sys.executable, str(src / "driver.py"), str(src)],
        timeout_s=300,
        systemd=True,
        ifaces=("can0",),
    )
    assert proc.returncode == 0, f"guest rc={proc.returncode}\n{proc.stdout}\n{proc.stderr}"
    yield json.loads(proc.stdout)


@pytest.mark.uml
def test_guest_verifies_and_loads_the_shipped_unit(guest: dict[str, Any]) -> None:
    assert guest["state"] == "running"
    assert guest["sysusers"]["rc"] == 0
    assert guest["passwd"].startswith("wheelassist:x:")
    assert guest["verify"]["rc"] == 0, guest["verify"]
    assert guest["verify"]["out"] + guest["verify"]["err"] == ""
    assert guest["reload_daemon"]["rc"] == 0
    assert guest["load_state"] == "loaded"
    assert guest["cat"]["rc"] == 0
    assert guest["cat"]["out"].startswith("# /run/systemd/system/wheelassist.service\n")
    assert guest["cat"]["out"].endswith(SERVICE.read_text())


@pytest.mark.uml
def test_guest_service_starts_as_notify_daemon_in_its_sandbox(guest: dict[str, Any]) -> None:
    assert guest["start"]["rc"] == 0, guest["start"]
    assert guest["active"] == ["active", "running"]
    assert guest["user"] == "wheelassist"
    assert guest["watchdog_usec"] == "500ms"
    uid = int(guest["passwd"].split(":")[2])
    assert guest["proc"]["Uid"].split()[0] == str(uid)
    assert int(guest["proc"]["CapEff"], 16) == 0
    assert int(guest["proc"]["CapBnd"], 16) == 0
    assert guest["proc"]["NoNewPrivs"] == "1"
    assert guest["proc"]["Seccomp"] == "2"  # filter mode: RestrictAddressFamilies and friends
    report = guest["report"]
    assert report["argv"] == ["run", "--config", "/etc/wheelassist/config.yaml"]
    assert report["config"] == "stub: config"  # root:wheelassist 0640 is readable
    assert report["watchdog_usec"] == "500000"
    assert report["unbuffered"] == "1"
    assert report["inet"] == "EAFNOSUPPORT"  # RestrictAddressFamilies (seccomp)
    assert report["netlink"] == "EAFNOSUPPORT"
    assert report["write_own_dir_in_srv"] == "EROFS"  # ProtectSystem=strict
    assert report["read_home"] in ("EACCES", "ENOENT")  # ProtectHome=yes
    assert report["read_tmp"] == "ENOENT"  # PrivateTmp=yes
    assert report["write_logs"] is None  # LogsDirectory= is the writable exception
    assert guest["logs_dir"] == {"owner": uid, "mode": "0o750"}


@pytest.mark.uml
def test_guest_reload_sends_sighup(guest: dict[str, Any]) -> None:
    assert guest["reload"]["rc"] == 0
    assert guest["reload_seen"]


@pytest.mark.uml
def test_guest_watchdog_kills_and_restarts_a_hung_daemon(guest: dict[str, Any]) -> None:
    assert guest["hang_seen"]
    assert guest["restarted"], guest["journal"]
    assert "Watchdog timeout" in guest["journal"]
    first, second = guest["pids"]
    starts = [int(pid) for what, pid in guest["events"] if what == "start"]
    assert starts == [first, second]


@pytest.mark.uml
def test_guest_controlled_stop_finishes_before_the_stop_timeout(guest: dict[str, Any]) -> None:
    second = str(guest["pids"][1])
    assert guest["stop"]["rc"] == 0
    assert guest["after_stop"] == ["inactive", "success"]  # exited 0, not killed at timeout
    assert guest["events"][-2:] == [["stop-begin", second], ["stop-end", second]]
    # systemd waited for the 0.5 s controlled stop and it ended before TimeoutStopSec (how
    # much before depends on the guest's CPU, not on the unit).
    stop_timeout_s = timespan_s(single(read_unit(SERVICE), "Service", "TimeoutStopSec"))
    assert 0.5 <= guest["stop_s"] < stop_timeout_s


@pytest.mark.uml
def test_guest_networkd_creates_vcan0_and_takes_can0(guest: dict[str, Any]) -> None:
    log = guest["networkd_log"]
    assert guest["networkd"]["rc"] == 0
    assert guest["vcan0_up"]
    assert "vcan " in guest["vcan0_kind"]
    assert "vcan0: Configuring with /run/systemd/network/vcan0.network" in log
    assert "can0: Configuring with /run/systemd/network/80-can0.network" in log
    complaints = [line for line in log.splitlines() if "ignoring" in line or "Failed" in line]
    assert any("90-control.network" in line for line in complaints), log
    ours = ("80-can0.network", "vcan0.netdev", "vcan0.network")
    assert [line for line in complaints if any(name in line for name in ours)] == []
