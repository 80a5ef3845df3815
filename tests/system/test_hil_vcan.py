"""Hardware-in-the-loop over real SocketCAN (transport 2): daemon and chair as processes.

Each scenario of ``tests/integration/test_hil_sim.py`` (transport 1, simulated time, one process)
runs here
in real time in a User-Mode-Linux guest with vcan0: ``tests/support/hil_guest.py`` starts the
daemon as
systemd would (``wheelassist run --config``, ``NOTIFY_SOCKET``, ``WATCHDOG_USEC``), the
simulated WHILL (``wheelassist responder``), an observer on the bus and, for one scenario, a
process sending corrupt frames; it signals the daemon at scripted times and writes what it saw
to JSON, which the tests below judge on the host.

Deadlines are those of controller-notes.md choice 5 (``daemon.core.safety.stop_deadline_s`` from the
chair's speed when the stop was called for), times ``GUEST_SLOWDOWN`` = 5: the guest is one slow
CPU shared by the daemon, the chair and the observer. The other timing checks are protocol
rules with wide margins (the watchdog pings' median interval, FRAMES_REJECTED clearing after
its one-second window) or checks of the rig itself (the joystick falling silent on cue).

Each guest needs about one host CPU in real time. The module runs one guest per host CPU at
a time (two here: three rounds of about 16 s), each pinned to its CPU (UML's kernel and its
processes then hand over on one CPU: unpinned, two guests starve each other) and with its
session's autogroup weight raised (``GuestPriority``): with the kernel's autogroup
scheduling a guest's session otherwise competes as one equal share with every other session
on a busy host, and freezes for tens of milliseconds at a time. A run in which the host froze
the guest anyway (the simulated chair, which is not under test, sent a burst more than
``STARVED_LATE_MS`` late) measures the host, not the daemon: it is run again, at most
``ATTEMPTS`` times, and each rerun is reported as a warning (``starved_ms``). Failure
messages carry the rig's health.
"""

from __future__ import annotations

import ast
import itertools
import json
import math
import os
import statistics
import threading
import warnings
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any, TypeVar

import hil_guest
import pytest
from umlrunner import require_uml, run_in_uml

from daemon.config.settings import Config, load_config
from daemon.core.faults import Fault
from daemon.core.safety import stop_deadline_s
from daemon.core.tick import REJECT_WINDOW_US, Mode

GUEST_SLOWDOWN = 5.0
"""Factor on every safety deadline inside the guest (one slow CPU, see the module docstring)."""
GUEST_TIMEOUT_S = 90.0
STARVED_LATE_MS = 25.0
ATTEMPTS = 3
STILL_RADPS = 0.0105
"""A wheel reading at most this is still: the chair's own standstill threshold (0.01 rad/s,
``WhillParams.standstill_speed_radps``) plus half the bus resolution of 0.001 rad/s."""
WHEEL_QUANTUM_RADPS = 0.001
SEND_JITTER_S = 0.002
LATCHING = [f for f in Fault if f.latching]

Result = dict[str, Any]
T = TypeVar("T")


# ------------------------------------------------------------------------- the guests


def _cpus() -> list[int]:
    return sorted(os.sched_getaffinity(0))


class GuestPriority:
    """Raises the scheduling weight of this process's UML guests while it runs.

    The runner starts each guest in a session of its own (setsid), and with the kernel's
    autogroup scheduling a session competes with every other session as one, whatever its
    processes' nice values: on a host busy with other work a guest then gets a small share of
    a CPU in bursts, freezes for tens of milliseconds at a time, and the real-time scenarios
    measure the host instead of the daemon. A negative autogroup nice (root or CAP_SYS_NICE)
    gives the guest's session the weight it needs; the guests only run for seconds. Without
    the privilege nothing changes (``boosted`` stays empty).
    """

    def __init__(self, nice: int = -15, period_s: float = 0.2) -> None:
        self.nice = nice
        self.boosted: set[int] = set()
        self._period_s = period_s
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="guest-priority", daemon=True)

    def __enter__(self) -> GuestPriority:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(2.0)

    def _run(self) -> None:
        me = os.getpid()
        while not self._stop.wait(self._period_s):
            for entry in os.scandir("/proc"):
                if not entry.name.isdigit() or int(entry.name) in self.boosted:
                    continue
                try:
                    if Path(entry.path, "comm").read_text().strip() != "linux.uml":
                        continue
                    if me in _ancestors(int(entry.name)):
                        Path(entry.path, "autogroup").write_text(str(self.nice))
                        self.boosted.add(int(entry.name))
                except OSError:
                    continue


def on_one_cpu(cpu: int, fn: Callable[..., T], *args: Any, **kwargs: Any) -> T:
    """``fn(*args, **kwargs)`` in a thread pinned to ``cpu``: a UML guest started there runs
    its kernel and its processes on that CPU (they inherit the affinity), where they hand
    over to each other without cross-CPU wake-ups (one unpinned guest keeps both CPUs of
    this host busy)."""
    with ThreadPoolExecutor(max_workers=1) as pool:
        return pool.submit(_pinned, cpu, fn, args, kwargs).result()


def _pinned(cpu: int, fn: Callable[..., T], args: tuple[Any, ...], kwargs: dict[str, Any]) -> T:
    os.sched_setaffinity(0, {cpu})  # this thread only: 0 is the calling thread on Linux
    return fn(*args, **kwargs)


def _ancestors(pid: int, depth: int = 16) -> list[int]:
    out: list[int] = []
    for _ in range(depth):
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        pid = int(fields[1])
        if pid <= 1:
            break
        out.append(pid)
    return out


@pytest.fixture(scope="module")
def cfg() -> Config:
    """The daemon's configuration in the guest, loaded here from the very same text."""
    return load_config_text(hil_guest.config_yaml())


def load_config_text(text: str) -> Config:
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "config.yaml"
        path.write_text(text)
        return load_config(path)


SCENARIO_OF_TEST = {
    "test_drive_ready_watchdog_moves_and_ends_at_rest": "drive",
    "test_joystick_silence_stops_the_chair_within_the_deadline": "joystick-stop",
    "test_stick_deflected_from_power_up_nothing_moves": "start-deflected",
    "test_sigterm_mid_drive_stops_the_chair_then_exits": "sigterm",
    "test_sighup_reloads_n_without_a_jump_in_the_commands": "sighup",
    "test_bad_frames_are_counted_and_the_drive_goes_on": "bad-frames",
}


@pytest.fixture(scope="module")
def guests(
    request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
) -> Iterator[dict[str, Future[Result]]]:
    """The selected tests' scenarios, started together once for the module: one guest per
    host CPU at a time."""
    require_uml()
    wanted = [
        SCENARIO_OF_TEST[item.name]
        for item in request.session.items
        if getattr(item, "module", None) is request.module and item.name in SCENARIO_OF_TEST
    ]
    out = tmp_path_factory.mktemp("hil")
    cpus = _cpus()
    free = list(cpus)
    lock = threading.Lock()

    def run_once(name: str, attempt: int) -> Result:
        with lock:
            cpu = free.pop()
        path = out / f"{name}-{attempt}.json"
        try:
            proc = on_one_cpu(
                cpu,
                run_in_uml,
                [".venv/bin/python", "tests/support/hil_guest.py", name, str(path)],
                timeout_s=GUEST_TIMEOUT_S,
                rw_dirs=(out,),
            )
        finally:
            with lock:
                free.append(cpu)
        assert proc.returncode == 0 or path.exists(), (
            f"guest rc={proc.returncode}\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
        )
        res: Result = json.loads(path.read_text())
        res["guest_rc"] = proc.returncode
        return res

    def run(name: str) -> Result:
        starved: list[float] = []
        for attempt in range(ATTEMPTS):
            res = run_once(name, attempt)
            late_ms = starved_ms(res)
            if late_ms is None or attempt == ATTEMPTS - 1:
                break
            starved.append(late_ms)
        res["starved_runs_ms"] = starved
        return res

    repo = Path(hil_guest.__file__).resolve().parents[2]
    assert Path.cwd() == repo, "run pytest from the repository root (the guest inherits it)"
    workers = len(cpus) if len(cpus) <= 2 else len(cpus) - 1
    with GuestPriority(), ThreadPoolExecutor(max_workers=workers) as pool:
        yield {name: pool.submit(run, name) for name in wanted}


def starved_ms(res: Result) -> float | None:
    """The chair's lateness if the host starved the guest in this run, else None.

    The simulated chair is the canary: it is not under test, it only has to send its frames
    every 10 ms, and a burst later than ``STARVED_LATE_MS`` (two and a half of its periods: it
    then skips slots and sends the next frames in a burst, whose encoder step the daemon rightly
    reads as a jump, which no motor controller with a CPU of its own does) means the guest as a
    whole was frozen, not that the daemon misbehaved: such a run
    says nothing about real-time behaviour and is run again (at most ``ATTEMPTS`` times, each
    rerun reported as a warning). A daemon hogging the guest's CPU delays the chair in every
    run, and still fails.
    """
    late = res.get("responder", {}).get("summary", {}).get("max_send_late_ms")
    return float(late) if late is not None and late > STARVED_LATE_MS else None


def result(guests: dict[str, Future[Result]], name: str) -> Result:
    res = guests[name].result()
    if res["starved_runs_ms"]:
        warnings.warn(
            f"{name}: run {len(res['starved_runs_ms']) + 1} times; the host starved the guest "
            f"before (the chair's bursts late by {res['starved_runs_ms']} ms)",
            stacklevel=2,
        )
    assert res["errors"] == [], f"{name}: {res['errors']}\n{health(res)}"
    assert res["guest_rc"] == 0
    return res


def health(res: Result) -> str:
    """The rig's state, for failure messages: how punctual the chair and the daemon were."""
    s = res.get("responder", {}).get("summary", {})
    cmds = [row[0] for row in res.get("frames", {}).get("WheelCommand", [])]
    gap = max((b - a for a, b in itertools.pairwise(cmds)), default=math.nan)
    lines = [line for _, line in res.get("daemon", {}).get("stderr", [])]
    return (
        f"rig: responder late <= {s.get('max_send_late_ms')} ms, missed slots "
        f"{s.get('missed_slots')}; largest gap between daemon commands {gap * 1000:.0f} ms; "
        f"earlier runs starved by the host: {res.get('starved_runs_ms')} ms late\n"
        "daemon log:\n  " + "\n  ".join(lines[-25:])
    )


# --------------------------------------------------------------- reading the records


def action_t(res: Result, action: str) -> float:
    return float(next(t for a, t in res["actions"] if a == action))


def rows(res: Result, message: str) -> list[list[float]]:
    out: list[list[float]] = res["frames"][message]
    return out


def chair_motion(
    speeds: Sequence[Sequence[float]], t_s: float, cfg: Config, window_s: float = 0.1
) -> tuple[float, float, float, float]:
    """(v, omega, dv/dt, domega/dt) of the chair from the WheelSpeeds frames in the window
    before ``t_s``: the mean, and the least-squares slope."""
    v = cfg.vehicle
    pts = [
        (
            t,
            (r * v.right_radius_m + lft * v.left_radius_m) / 2.0,
            (r * v.right_radius_m - lft * v.left_radius_m) / v.track_m,
        )
        for t, lft, r in speeds
        if t_s - window_s <= t <= t_s
    ]
    assert len(pts) >= 3, f"no chair speeds before {t_s}"
    ts = [p[0] for p in pts]
    t_mean = statistics.fmean(ts)
    den = sum((t - t_mean) ** 2 for t in ts)

    def slope(k: int) -> float:
        m = statistics.fmean(p[k] for p in pts)
        return sum((p[0] - t_mean) * (p[k] - m) for p in pts) / den

    return (
        statistics.fmean(p[1] for p in pts),
        statistics.fmean(p[2] for p in pts),
        slope(1),
        slope(2),
    )


def standstill_from(
    speeds: Sequence[Sequence[float]], t_from: float, t_until: float
) -> float | None:
    """First WheelSpeeds time at or after ``t_from`` from which both wheels read still up to
    ``t_until``; None if the chair was still moving at ``t_until`` (or no frame came)."""
    window = [row for row in speeds if t_from <= row[0] <= t_until]
    still_since: float | None = None
    for t, left, right in window:
        if abs(left) <= STILL_RADPS and abs(right) <= STILL_RADPS:
            if still_since is None:
                still_since = t
        else:
            still_since = None
    return still_since


def deadline_s(cfg: Config, motion: tuple[float, float, float, float]) -> float:
    v, omega, a, alpha = motion
    return stop_deadline_s(
        v,
        cfg.limits,
        cfg.vehicle.motor_time_constant_s,
        1.0 / cfg.timing.tick_hz,
        yaw_rate_radps=omega,
        accel_mps2=a,
        alpha_radps2=alpha,
    )


def notify(res: Result, key: str) -> list[tuple[float, str]]:
    """(time, line) of every notify datagram line starting with ``key``."""
    return [
        (t, line)
        for t, payload in res["notify"]
        for line in payload.split("\n")
        if line.startswith(key)
    ]


def final_log(res: Result) -> dict[str, int]:
    """The rejected-frame counts of the daemon's last log line (``daemon/runtime/service.py``)."""
    lines = [line for _, line in res["daemon"]["stderr"] if "stopped: " in line]
    assert lines, f"no final 'stopped:' line\n{health(res)}"
    counts = ast.literal_eval(lines[-1].split("rejected ", 1)[1])
    assert isinstance(counts, dict)
    return counts


def latched(status: Sequence[Sequence[float]]) -> list[str]:
    names = {f.name for row in status for f in LATCHING if int(row[4]) & f.mask}
    return sorted(names)


def assert_exit_clean(res: Result) -> None:
    assert res["daemon"]["rc"] == 0, health(res)
    term = action_t(res, "sigterm")
    assert notify(res, "STOPPING=1"), "no STOPPING=1 after SIGTERM"
    assert all(t >= term for t, _ in notify(res, "STOPPING=1"))
    # The last command before the daemon exited: brake and hold, zero speed.
    last = rows(res, "WheelCommand")[-1]
    assert last[1:] == [0.0, 0.0, 0]
    # The chair's own command timeout fired once the daemon had gone, and found the chair
    # already standing: the controlled stop was complete before the process ended.
    timeouts = [
        e
        for e in res["responder"]["summary"]["safe_state_events"]
        if e["reason"] == "command-timeout" and e["at_s"] >= term
    ]
    assert timeouts, f"the responder never saw the daemon go quiet\n{health(res)}"
    assert timeouts[0]["stop_time_s"] == 0.0, timeouts[0]


def assert_stopped_in_time(
    res: Result,
    cfg: Config,
    detect_s: float,
    motion: tuple[float, float, float, float],
    until_s: float,
) -> float:
    """Standstill after ``detect_s`` within GUEST_SLOWDOWN x the deadline, held until
    ``until_s``; returns the measured stop time."""
    allowed = GUEST_SLOWDOWN * deadline_s(cfg, motion)
    still = standstill_from(rows(res, "WheelSpeeds"), detect_s, until_s)
    assert still is not None, f"still moving at {until_s:.2f} s\n{health(res)}"
    took = still - detect_s
    assert took <= allowed, f"stop took {took:.3f} s > {allowed:.3f} s\n{health(res)}"
    return took


# --------------------------------------------------------------------- the scenarios


@pytest.mark.uml
def test_drive_ready_watchdog_moves_and_ends_at_rest(
    guests: dict[str, Future[Result]], cfg: Config
) -> None:
    res = result(guests, "drive")
    summary = res["responder"]["summary"]
    ready = notify(res, "READY=1")
    assert len(ready) == 1
    # READY once the chair's frames were in: after the chair started sending (time 0), and
    # before the chair was commanded to move.
    moving = [row[0] for row in rows(res, "WheelCommand") if row[1] or row[2]]
    assert moving, f"never commanded motion\n{health(res)}"
    assert 0.0 <= ready[0][0] < moving[0]
    # Watchdog: pings at half of WATCHDOG_USEC (sd_watchdog_enabled(3)'s advice).
    usec = res["setup"]["watchdog_usec"]
    pings = [t for t, _ in notify(res, "WATCHDOG=1")]
    term = action_t(res, "sigterm")
    assert len(pings) >= 10, f"{len(pings)} pings\n{health(res)}"
    median = statistics.median(b - a for a, b in itertools.pairwise(pings))
    assert 0.4 * usec / 1e6 <= median <= 0.75 * usec / 1e6, median
    assert any(t > term - 1.0 for t in pings), "pings stopped before the drive ended"
    assert any("STATUS=assist" in p for _, p in notify(res, "STATUS="))
    # It drove, in the envelope, and was standing when the daemon was told to stop.
    assert summary["distance_m"] > 2.0, health(res)
    assert summary["max_speed_mps"] <= cfg.limits.max_forward_mps + 0.05
    assert summary["commands_rejected"] == {}
    assert Mode.ASSIST in {int(r[1]) for r in rows(res, "AssistStatus")}
    assert standstill_from(rows(res, "WheelSpeeds"), term - 0.5, term) is not None
    assert_exit_clean(res)


@pytest.mark.uml
def test_joystick_silence_stops_the_chair_within_the_deadline(
    guests: dict[str, Future[Result]], cfg: Config
) -> None:
    res = result(guests, "joystick-stop")
    silent_from = res["setup"]["dropout_at_s"]
    joystick = rows(res, "Joystick")
    last = max(t for t, *_ in joystick)
    assert silent_from - 0.05 <= last <= silent_from + 0.05, "the joystick went silent on cue"
    assert res["responder"]["summary"]["joystick_frames_dropped"] > 100
    # Staleness is detected joystick_timeout_ms after the last frame; the deadline of the stop
    # runs from there, from the speed the chair then had.
    detect = last + cfg.timing.joystick_timeout_ms / 1000.0
    motion = chair_motion(rows(res, "WheelSpeeds"), detect, cfg)
    assert motion[0] > 0.5, f"not at speed when the stick fell silent: {motion}"
    term = action_t(res, "sigterm")
    took = assert_stopped_in_time(res, cfg, detect, motion, term)
    assert took > 0.0
    status = rows(res, "AssistStatus")
    after = [r for r in status if detect + 0.2 <= r[0] <= term]
    assert after and all(int(r[4]) & Fault.JOYSTICK_STALE.mask for r in after), health(res)
    assert all(int(r[1]) in (Mode.STOPPING, Mode.FAULT) for r in after)
    before = [r for r in status if 2.0 <= r[0] < last]
    assert before and latched(before) == [], health(res)
    assert_exit_clean(res)


@pytest.mark.uml
def test_stick_deflected_from_power_up_nothing_moves(
    guests: dict[str, Future[Result]],
) -> None:
    res = result(guests, "start-deflected")
    summary = res["responder"]["summary"]
    assert summary["distance_m"] == 0.0
    assert summary["max_speed_mps"] == 0.0
    commands = rows(res, "WheelCommand")
    assert len(commands) > 300, "the daemon commanded all along"
    assert {(r[1], r[2], r[3]) for r in commands} == {(0.0, 0.0, 0)}
    status = rows(res, "AssistStatus")
    seen = [r for r in status if r[0] >= 0.2]
    assert seen and all(int(r[4]) & Fault.STARTUP_NOT_NEUTRAL.mask for r in seen)
    assert {int(r[1]) for r in seen} == {Mode.WAITING_NEUTRAL}
    assert notify(res, "READY=1"), "READY does not wait for a neutral stick"
    assert_exit_clean(res)


@pytest.mark.uml
def test_sigterm_mid_drive_stops_the_chair_then_exits(
    guests: dict[str, Future[Result]], cfg: Config
) -> None:
    res = result(guests, "sigterm")
    term = action_t(res, "sigterm")
    motion = chair_motion(rows(res, "WheelSpeeds"), term, cfg)
    assert motion[0] > 0.8, f"not at speed at SIGTERM: {motion}\n{health(res)}"
    status = rows(res, "AssistStatus")
    driving = [r for r in status if 1.5 <= r[0] <= term]
    assert latched(driving) == [], health(res)
    took = assert_stopped_in_time(res, cfg, term, motion, res["daemon"]["exit_t"])
    # The ramp itself cannot beat physics: |v| / stop_decel at the least.
    assert took >= motion[0] / cfg.limits.stop_decel_mps2 * 0.9
    assert_exit_clean(res)


@pytest.mark.uml
def test_sighup_reloads_n_without_a_jump_in_the_commands(
    guests: dict[str, Future[Result]], cfg: Config
) -> None:
    res = result(guests, "sighup")
    hup, term = action_t(res, "sighup"), action_t(res, "sigterm")
    assert load_config_text(res["setup"]["reload_config"]).controller.params.n == (
        hil_guest.RELOAD_N
    )
    status = rows(res, "AssistStatus")
    before = {r[3] for r in status if 1.0 <= r[0] < hup}
    # The config is read in a child process in the idle scheduling class (daemon.runtime.reloader):
    # about 0.15 s on the host, seconds in the busy guest. Judged from the daemon's own word
    # that it applied the reload (its log line, written after the core took the new n), within
    # the reload's deadline (3 s) and a margin for the guest.
    applied = [t for t, line in res["daemon"]["stderr"] if "reload: n=6" in line]
    assert applied and hup < applied[0] < hup + 4.0, health(res)
    after = [r for r in status if applied[0] + 0.2 <= r[0] < term]
    assert before == {cfg.controller.params.n}
    assert after and {r[3] for r in after} == {hil_guest.RELOAD_N}, health(res)
    faults = sorted({f.name for r in after for f in Fault if int(r[4]) & f.mask})
    assert {int(r[1]) for r in after} == {Mode.ASSIST}, f"faults {faults}\n{health(res)}"
    # From the drive's start: STARTUP_NOT_NEUTRAL latches at power-up until the neutral stick.
    assert latched([r for r in status if 1.0 <= r[0] < term]) == [], health(res)
    # Each commanded wheel speed changes by at most what the envelope's accelerations allow
    # over the time between frames (floored at one tick: a frame sent late is followed by
    # one sent sooner, but the daemon's own step was a tick), plus SEND_JITTER_S of that
    # (the daemon reads its clock, then computes, then sends) and the bus resolution.
    lim, veh = cfg.limits, cfg.vehicle
    rim_accel = max(lim.max_linear_accel_mps2, lim.max_linear_decel_mps2)
    rim_accel += lim.max_angular_accel_radps2 * veh.track_m / 2.0
    tick_s = 1.0 / cfg.timing.tick_hz
    commands = [r for r in rows(res, "WheelCommand") if 1.0 <= r[0] < term]
    worst = 0.0
    for a, b in itertools.pairwise(commands):
        dt = min(max(b[0] - a[0], tick_s), lim.max_step_s) + SEND_JITTER_S
        for k, radius in ((1, veh.left_radius_m), (2, veh.right_radius_m)):
            allowed = rim_accel / radius * dt + 2 * WHEEL_QUANTUM_RADPS
            worst = max(worst, abs(b[k] - a[k]) / allowed)
    assert worst <= 1.0, f"a wheel command stepped {worst:.2f}x the envelope's allowance"
    # It was still driving across the reload: the check above saw real commands.
    around = [r for r in commands if hup - 0.5 <= r[0] <= hup + 1.0]
    assert around and min(abs(r[1]) + abs(r[2]) for r in around) > 2.0
    assert_exit_clean(res)


@pytest.mark.uml
def test_bad_frames_are_counted_and_the_drive_goes_on(
    guests: dict[str, Future[Result]], cfg: Config
) -> None:
    res = result(guests, "bad-frames")
    sent = res["bad_frames"]["sent"]
    assert res["bad_frames"]["rc"] == 0
    assert len(sent) == hil_guest.BAD_FRAME_COUNT
    first, last = sent[0][0], sent[-1][0]
    # The daemon counted every one, by reason, and nothing else (final log line).
    expected: dict[str, int] = {}
    for _, _, kind in sent:
        expected[kind] = expected.get(kind, 0) + 1
    assert final_log(res) == expected
    # While they came the chair kept driving: never below walking pace, and far.
    speeds = [r for r in rows(res, "WheelSpeeds") if first <= r[0] <= last + 0.2]
    v = cfg.vehicle
    rims = [(r[1] * v.left_radius_m + r[2] * v.right_radius_m) / 2.0 for r in speeds]
    assert speeds and min(rims) > 0.5, f"slowed to {min(rims):.2f} m/s\n{health(res)}"
    status = rows(res, "AssistStatus")
    term = action_t(res, "sigterm")
    assert latched([r for r in status if 1.0 <= r[0] < term]) == [], health(res)
    # The rejections are reported as the degrading FRAMES_REJECTED, which clears again.
    during = [r for r in status if first + 0.1 <= r[0] <= last + 0.5]
    assert during and all(int(r[4]) & Fault.FRAMES_REJECTED.mask for r in during)
    assert {int(r[1]) for r in during} == {Mode.ASSIST}
    window_s = REJECT_WINDOW_US / 1e6
    assert term - last >= 2 * window_s, "the scenario leaves FRAMES_REJECTED time to clear"
    later = [r for r in status if term - 0.5 <= r[0] < term]
    assert later and not any(int(r[4]) & Fault.FRAMES_REJECTED.mask for r in later)
    assert res["frames_bad"] == {}, "the observer, filtering, never saw the corrupt IDs"
    assert_exit_clean(res)


# ----------------------------------------------------------- host-side: the analysis


def test_standstill_is_the_start_of_the_final_still_run() -> None:
    speeds = [
        [0.00, 5.0, 5.0],
        [0.01, 0.01, 0.0],  # still for a moment (noise on a slow wheel)...
        [0.02, 0.02, 0.0],  # ...but moving again
        [0.03, 0.0, 0.005],
        [0.04, 0.0, -0.01],
        [0.05, 0.0, 0.0],
    ]
    assert standstill_from(speeds, 0.0, 0.05) == 0.03
    assert standstill_from(speeds, 0.0, 0.02) is None
    assert standstill_from(speeds, 0.045, 0.05) == 0.05


def test_chair_motion_from_wheel_speeds() -> None:
    cfg = load_config()
    r, track = cfg.vehicle.wheel_radius_m, cfg.vehicle.track_m
    # Left 4 rad/s, right 6 rad/s, both rising by 1 rad/s per second, by hand:
    # v = r (4 + 6) / 2 = 5 r; omega = r (6 - 4) / track; dv/dt = r; domega/dt = 0.
    speeds = [[t / 100, 4.0 + t / 100, 6.0 + t / 100] for t in range(11)]
    v, omega, a, alpha = chair_motion(speeds, 0.1, cfg)
    assert v == pytest.approx(r * (4.05 + 6.05) / 2)
    assert omega == pytest.approx(r * 2.0 / track)
    assert a == pytest.approx(r)
    assert alpha == pytest.approx(0.0, abs=1e-9)


def test_a_late_chair_marks_a_starved_run() -> None:
    def run(late_ms: float | None) -> Result:
        return {"responder": {"summary": {"max_send_late_ms": late_ms}}}

    assert starved_ms(run(12.0)) is None
    assert starved_ms(run(STARVED_LATE_MS)) is None
    assert starved_ms(run(93.0)) == 93.0
    assert starved_ms(run(None)) is None
    assert starved_ms({"errors": ["no responder"]}) is None  # an error, reported as one


def test_ancestors_lead_to_this_process() -> None:
    assert _ancestors(os.getpid())[0] == os.getppid()


def test_final_log_line_parses_rejected_counts() -> None:
    res = {
        "daemon": {
            "stderr": [
                [
                    1.0,
                    "INFO wheelassist: stopped: 5 ticks, 5 commands sent, "
                    "0 failed, rejected {'bad-crc': 8, 'wrong-dlc': 4}",
                ]
            ]
        }
    }
    assert final_log(res) == {"bad-crc": 8, "wrong-dlc": 4}


def test_guest_config_is_valid_and_points_at_vcan0() -> None:
    cfg = load_config_text(hil_guest.config_yaml())
    assert cfg.bus.channel == hil_guest.CHANNEL == "vcan0"
    assert cfg.bus.interface == "socketcan"
    assert cfg.recording.enabled is False
    assert cfg.controller.params.n != hil_guest.RELOAD_N, "the reload must change n"
    reloaded = load_config_text(hil_guest.config_yaml(hil_guest.RELOAD_N))
    assert reloaded.controller.params.n == hil_guest.RELOAD_N
    # Only n differs: anything else would be refused by the live reload as needing a restart.
    assert reloaded.limits == cfg.limits and reloaded.timing == cfg.timing


def test_guest_reads_the_shipped_units_watchdog() -> None:
    assert hil_guest.unit_watchdog_usec() == 500_000  # WatchdogSec=0.5 in wheelassist.service


def test_every_scenario_has_its_test() -> None:
    assert sorted(SCENARIO_OF_TEST.values()) == sorted(hil_guest.SCENARIOS)
    assert all(name in globals() for name in SCENARIO_OF_TEST)


def test_scenarios_fit_the_brief() -> None:
    for name, sc in hil_guest.SCENARIOS.items():
        actions = [a for _, a in sc.actions]
        assert actions[-1] == "sigterm", name
        assert sc.duration_s >= sc.actions[-1][0] + 2.0, f"{name}: the chair must outlast it"
        assert sc.actions[-1][0] <= 10.0, name
