"""The scripted-route joystick user (daemon.tools.sim.routes.RouteFollower) letting go.

A person whose chair stops answering lets go of the stick and tries again; the daemon's
latching faults (and its start-up rule) wait for exactly that, a stick seen neutral. The
unit tests stand the chair still under the follower (a fault stop) on simulated time; the
last one runs the whole daemon and chair and latches a fault while the follower eases off
towards the route's end, where its stick (0.2) is beyond the daemon's 0.08 deadband.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest

from daemon.config.settings import load_config
from daemon.tools.sim.faultinject import hooks_from_specs
from daemon.tools.sim.routes import RouteFollower, viviani_route
from daemon.tools.sim.simulation import Simulation
from drivers.whill_sim.stick import JoystickSample, PoseLike

FRAME_US = 10_000
START_DELAY_S = 1.0  # RouteFollowerParams defaults
RELEASE_AFTER_S = 1.0
RELEASE_S = 0.5


@dataclass(frozen=True, slots=True)
class Chair:
    x_m: float = 0.0
    y_m: float = 0.0
    psi_rad: float = 0.0
    v_mps: float = 0.0
    omega_radps: float = 0.0


def _radii(follower: RouteFollower, chair: Chair, duration_s: float) -> tuple[np.ndarray, ...]:
    t, r = [], []
    for k in range(round(duration_s * 1e6 / FRAME_US) + 1):
        s = follower.sample(k * FRAME_US, chair)
        t.append(k * FRAME_US * 1e-6)
        r.append(math.hypot(s.forward, s.side))
    return np.array(t), np.array(r)


def _neutral_spans(t: np.ndarray, r: np.ndarray) -> list[tuple[float, float]]:
    """(first, last) times of each run of neutral samples after the first deflection."""
    spans: list[tuple[float, float]] = []
    deflected_yet = False
    for ti, ri in zip(t, r, strict=True):
        if ri > 0.0:
            deflected_yet = True
        elif deflected_yet:
            if spans and ti - spans[-1][1] <= FRAME_US * 1e-6 * 1.5:
                spans[-1] = (spans[-1][0], ti)
            else:
                spans.append((ti, ti))
    return spans


# A straight route 0.6 m long: standing at its start the follower is easing off for the end
# (2 m of slow-down) and holds forward 0.8 * 0.6 / 2 = 0.24, not yet within the 0.3 m
# finish radius.
EASED = np.array([[0.0, 0.0], [0.6, 0.0]])
LONG = np.array([[0.0, 0.0], [20.0, 0.0]])


def test_the_stick_stays_neutral_for_the_start_delay() -> None:
    t, r = _radii(RouteFollower(LONG), Chair(v_mps=0.5), 2.0)
    assert np.all(r[t < START_DELAY_S] == 0.0)
    assert r[-1] == pytest.approx(0.8)


def test_a_full_stick_the_chair_does_not_answer_is_let_go_and_tried_again() -> None:
    follower = RouteFollower(LONG)
    t, r = _radii(follower, Chair(), 6.0)
    assert r.max() == pytest.approx(0.8)
    spans = _neutral_spans(t, r)
    assert len(spans) >= 2 and follower.releases == len(spans)
    # Unanswered from the first frame after the stick passed 0.3, for release_after_s.
    beyond_s = t[np.argmax(r > 0.3)]
    assert beyond_s < START_DELAY_S + 0.2, "the stick is on its way to 0.8 at 2.5/s"
    assert spans[0][0] == pytest.approx(beyond_s + FRAME_US * 1e-6 + RELEASE_AFTER_S, abs=1e-9)
    for first, last in spans:
        assert last - first == pytest.approx(RELEASE_S - FRAME_US * 1e-6, abs=0.011)


@pytest.mark.parametrize("route", [EASED, LONG], ids=["eased", "full"])
def test_a_stick_the_chair_answers_is_held(route: np.ndarray) -> None:
    follower = RouteFollower(route)
    t, r = _radii(follower, Chair(v_mps=0.1), 6.0)
    assert follower.releases == 0
    assert np.all(r[t > START_DELAY_S + 0.5] > 0.08)


def test_an_eased_stick_the_chair_does_not_answer_is_let_go() -> None:
    """The deadlock: a stick between the daemon's deadband and 0.3, a chair that waits."""
    follower = RouteFollower(EASED)
    t, r = _radii(follower, Chair(), 6.0)
    held = r[(t > START_DELAY_S + 0.5) & (t < START_DELAY_S + RELEASE_AFTER_S)]
    assert np.all((held > 0.08) & (held < 0.3)), "the case: beyond the deadband, below 0.3"
    spans = _neutral_spans(t, r)
    assert follower.releases >= 2 and len(spans) == follower.releases
    # Unanswered from the frame after the stick settled on 0.24, for release_after_s.
    settled_s = t[np.argmax(r == r.max())]
    assert settled_s < START_DELAY_S + 0.2, "0.24 is reached at 2.5/s in 0.1 s"
    assert spans[0][0] == pytest.approx(settled_s + FRAME_US * 1e-6 + RELEASE_AFTER_S, abs=1e-9)
    for first, last in spans:
        assert last - first == pytest.approx(RELEASE_S - FRAME_US * 1e-6, abs=0.011)


class _Watching:
    """The follower, with the first time its stick eased into (0.08, 0.3) past mid-route."""

    def __init__(self, follower: RouteFollower) -> None:
        self.follower = follower
        self.eased_at_us: int | None = None

    @property
    def finished(self) -> bool:
        return self.follower.finished

    def sample(self, t_us: int, truth: PoseLike) -> JoystickSample:
        s = self.follower.sample(t_us, truth)
        half_done = self.follower.progress_m > 0.5 * self.follower.length_m
        if self.eased_at_us is None and half_done and 0.08 < math.hypot(s.forward, s.side) < 0.3:
            self.eased_at_us = t_us
        return s


def test_a_fault_latched_while_easing_off_at_the_end_does_not_deadlock() -> None:
    cfg = load_config()
    probe = _Watching(RouteFollower(viviani_route()))
    clean = Simulation(cfg, probe).run().summary()
    assert clean["finished"] is True and probe.eased_at_us is not None
    # JOYSTICK_STALE latches; it clears only once the stick is seen neutral again.
    t_fault_s = round(probe.eased_at_us / 1e6 + 0.3, 2)
    hooks, _ = hooks_from_specs([f"joystick-dropout@{t_fault_s}:0.3"])
    follower = RouteFollower(viviani_route())
    sim = Simulation(cfg, follower, hooks=hooks, duration_s=clean["duration_s"] + 15.0)
    s = sim.run().summary()
    assert "JOYSTICK_STALE" in [f["code"] for f in s["faults_detected"]]
    assert "JOYSTICK_STALE" in [f["code"] for f in s["faults_cleared"]]
    assert follower.releases >= 1
    assert s["finished"] is True
    assert s["limit_violations"] == 0 and s["stops_late"] == 0
