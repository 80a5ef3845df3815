"""End-to-end scenarios on the in-process virtual bus, on simulated time (transport 1).

The daemon core and the simulated WHILL exchange real encoded frames over python-can's
``virtual`` interface; the same scenarios run over real SocketCAN in separate processes in
``tests/system/test_hil_vcan.py`` (transport 2). Deadlines here are the exact ones of
controller-notes.md choice 5, measured on simulated time against the chair's true motion.
"""

from __future__ import annotations

import itertools
import math

import pytest

from daemon.config.settings import Config, load_config
from daemon.core.faults import Fault
from daemon.tools.sim.routes import ScriptedJoystick, route_length_m, viviani_route
from daemon.tools.sim.simulation import Simulation, route_simulation


@pytest.fixture(scope="module")
def cfg() -> Config:
    return load_config()


def _codes(summary: dict[str, object]) -> list[str]:
    faults = summary["faults_detected"]
    assert isinstance(faults, list)
    return [f["code"] for f in faults]


def _assert_stops_on_time(summary: dict[str, object]) -> None:
    stops = summary["stops"]
    assert isinstance(stops, list)
    for stop in stops:
        assert stop["latency_ms"] is not None, f"never reached standstill: {stop}"
        assert stop["latency_ms"] <= stop["deadline_ms"], stop
    assert summary["stops_late"] == 0


def test_drive_the_default_route_and_arrive(cfg: Config) -> None:
    res = route_simulation(cfg).run()
    s = res.summary()
    assert s["finished"] is True
    assert s["limit_violations"] == 0
    assert _codes(s) == [], "a clean drive raises no fault"
    length = route_length_m(viviani_route())
    assert 0.9 * length <= s["distance_m"] <= 1.1 * length
    assert s["max_speed_mps"] <= cfg.limits.max_forward_mps + 0.02
    assert s["max_yaw_rate_radps"] <= cfg.limits.max_yaw_rate_radps + 0.02
    assert s["max_lateral_accel_mps2"] <= cfg.limits.max_lateral_accel_mps2 + 0.05
    assert s["commands_sent"] >= 100 * s["duration_s"] - 2
    assert s["frames_rejected"] == {}
    _assert_stops_on_time(s)


def test_joystick_stops_and_the_chair_stops_within_the_deadline(cfg: Config) -> None:
    from daemon.tools.sim.faultinject import hooks_from_specs

    hooks, _ = hooks_from_specs(["joystick-dropout@12:3"])
    res = route_simulation(cfg, hooks=hooks, keep_trace=True).run()
    s = res.summary()
    assert "JOYSTICK_STALE" in _codes(s)
    fault_t = next(f["t_s"] for f in s["faults_detected"] if f["code"] == "JOYSTICK_STALE")
    # Detected within the 100 ms staleness timeout plus one tick of the last frame.
    assert 12.0 < fault_t <= 12.0 + 0.1 + 0.02
    first = s["stops"][0]
    assert first["cause"] == "JOYSTICK_STALE" and first["speed_mps"] > 0.3
    _assert_stops_on_time(s)
    # While the stick is silent, the chair is at rest by the deadline and stays there.
    dead = first["t_s"] + first["deadline_ms"] / 1000.0
    during = [row for row in res.trace if dead <= row[0] <= 15.0]
    assert during and max(abs(row[4]) for row in during) < 0.01
    assert s["finished"] is True, "recovers through neutral and finishes the route"
    assert s["limit_violations"] == 0


def test_start_with_deflected_stick_nothing_moves(cfg: Config) -> None:
    # Full forward from power-up for 3 s, released for 0.5 s, then forward again.
    script = [(0.0, 0.8, 0.0), (3.0, 0.8, 0.0), (3.0, 0.0, 0.0), (3.5, 0.0, 0.0), (3.5, 0.6, 0.0)]
    sim = Simulation(cfg, ScriptedJoystick(script, linear=True), duration_s=6.0, keep_trace=True)
    res = sim.run()
    before = [row for row in res.trace if row[0] < 3.0]
    assert max(abs(row[4]) for row in before) == 0.0, "no motion with the stick deflected"
    assert max(math.hypot(row[1], row[2]) for row in before) == 0.0
    after = [row for row in res.trace if row[0] > 5.0]
    assert min(row[4] for row in after) > 0.3, "drives once the stick was seen neutral"
    assert res.modes_seen[0] == "WAITING_NEUTRAL"
    assert res.summary()["limit_violations"] == 0


def test_sigterm_mid_drive_stops_and_ends(cfg: Config) -> None:
    def term(sim: Simulation, t: int) -> None:
        sim.shutdown_requested = True

    res = route_simulation(cfg, hooks=[(15_000_000, term)], keep_trace=True).run()
    s = res.summary()
    assert s["shutdown_done_s"] is not None
    stop = s["stops"][0]
    assert stop["t_s"] == pytest.approx(15.0, abs=0.011) and stop["speed_mps"] > 0.3
    _assert_stops_on_time(s)
    assert s["shutdown_done_s"] - 15.0 <= stop["deadline_ms"] / 1000.0
    assert abs(res.trace[-1][4]) < 0.01, "at rest when the process ends"
    assert s["limit_violations"] == 0 and s["finished"] is False


def test_sighup_reload_changes_n_smoothly(cfg: Config) -> None:
    seen_n: list[float] = []
    commands: list[tuple[float, float]] = []

    def reload(sim: Simulation, t: int) -> None:
        sim.core.request_reload(n=6.0)

    sim = route_simulation(cfg, hooks=[(10_000_000, reload)])
    orig = sim.core.run_tick

    def spy(now_us: int, **kw: object) -> object:
        tf = orig(now_us, **kw)  # type: ignore[arg-type]
        seen_n.append(tf.output.n)
        commands.append((tf.output.command.v_mps, tf.output.command.omega_radps))
        return tf

    sim.core.run_tick = spy  # type: ignore[method-assign]
    res = sim.run()
    assert seen_n[0] == cfg.controller.params.n and seen_n[-1] == 6.0
    dt = 1.0 / cfg.timing.tick_hz
    lim = cfg.limits
    steps_v = [abs(b[0] - a[0]) / dt for a, b in itertools.pairwise(commands)]
    steps_w = [abs(b[1] - a[1]) / dt for a, b in itertools.pairwise(commands)]
    assert max(steps_v) <= max(lim.max_linear_accel_mps2, lim.max_linear_decel_mps2) + 1e-6
    assert max(steps_w) <= lim.max_angular_accel_radps2 + 1e-6
    assert res.summary()["limit_violations"] == 0
    assert res.finished


def test_bad_frames_rejected_and_counted_while_driving_continues(cfg: Config) -> None:
    from daemon.tools.sim.faultinject import hooks_from_specs

    specs = [f"bad-crc/ImuGyro@{t}:0.03" for t in (8, 9, 10)]
    specs += ["wrong-dlc/WheelSpeeds@11:0.03", "repeated-counter/ImuAccel@12:0.03"]
    hooks, _ = hooks_from_specs(specs)
    s = route_simulation(cfg, hooks=hooks).run().summary()
    assert s["frames_rejected"]["bad-crc"] >= 6
    assert s["frames_rejected"]["wrong-dlc"] >= 2
    assert s["frames_rejected"]["repeated-counter"] >= 2
    latching = [c for c in _codes(s) if Fault[c].latching]
    assert latching == [], f"isolated bad frames must not stop the chair: {latching}"
    assert "FRAMES_REJECTED" in _codes(s)
    assert s["finished"] is True and s["limit_violations"] == 0
