"""ACCEL_IMPLAUSIBLE: an accelerometer reading that cannot be gravity is a sensor fault, not a tilt.

A slope turns gravity in the chair's axes; it never changes its magnitude. So a reading with an
axis at full scale, or a filtered specific force (the chair's own acceleration removed, as the
tilt monitor does) off g by more than ``monitor.accel_magnitude_tolerance_mps2`` for
``monitor.accel_implausible_ms``, is named ACCEL_IMPLAUSIBLE (degrading: tilt unjudged, the
reduced speed of TILT, the tilt last judged still counts). Both ways, closed loop on the
simulated WHILL: a saturated IMU (all axes at full scale: 55 degrees as a "tilt") no longer
stops the chair through TILT_SEVERE; a real slope or tilt never raises it, and still stops.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from drives import BRAKING_BEND

from daemon.config.settings import load_config
from daemon.core.faults import Fault
from daemon.core.tick import GRAVITY_MPS2, tilt_deg
from daemon.protocol.framed import TickFrames
from daemon.tools.sim.routes import ScriptedJoystick
from daemon.tools.sim.simulation import Simulation
from drivers.whill_sim.model import ImuFault, WhillParams

STRAIGHT = ((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (1.5, 1.0, 0.0), (14.0, 1.0, 0.0), (14.1, 0, 0))
Hook = Callable[[Simulation, int], None]


@dataclass
class Drive:
    rows: list[tuple[float, float, int, int, float]]
    """(t_s, true speed m/s, FaultBits, latched bits, | |compensated accel| - g |) per tick."""
    summary: dict[str, object]

    def span(self, fault: Fault) -> list[float]:
        return [t for t, _, bits, _, _ in self.rows if bits & fault.mask]

    def latched(self, fault: Fault) -> list[float]:
        return [t for t, _, _, latched, _ in self.rows if latched & fault.mask]

    def codes(self) -> list[str]:
        faults = self.summary["faults_detected"]
        assert isinstance(faults, list)
        return [f["code"] for f in faults]


def drive(
    trace: Sequence[Sequence[float]],
    hooks: Sequence[tuple[float, Hook]] = (),
    duration_s: float = 16.0,
    whill: WhillParams | None = None,
) -> Drive:
    sim = Simulation(
        load_config(),
        ScriptedJoystick(trace),
        whill=whill,
        hooks=[(round(t * 1e6), h) for t, h in hooks],
        duration_s=duration_s,
    )
    rows: list[tuple[float, float, int, int, float]] = []
    run_tick = sim.core.run_tick

    def recording(t_us: int, **kwargs: bool) -> TickFrames:
        frames = run_tick(t_us, **kwargs)
        st = sim.core.state
        a = st.accel_compensated
        off = 0.0 if a is None else abs(math.sqrt(sum(c * c for c in a)) - GRAVITY_MPS2)
        latched = sum(f.mask for f in st.latched)
        rows.append((t_us / 1e6, sim.model.truth().v_mps, frames.output.fault_bits, latched, off))
        return frames

    sim.core.run_tick = recording  # type: ignore[method-assign]
    return Drive(rows, sim.run().summary())


def _saturated(on: bool) -> Hook:
    def hook(sim: Simulation, t_us: int) -> None:
        sim.model.set_imu_fault(ImuFault.SATURATED if on else ImuFault.NONE, t_us)

    return hook


def _tilt(roll_deg: float) -> Hook:
    def hook(sim: Simulation, t_us: int) -> None:
        sim.model.set_tilt(math.radians(roll_deg), 0.0, t_us)

    return hook


def _accel_distorted(transform: Callable[[np.ndarray], np.ndarray] | None) -> Hook:
    """From now on the accelerometer reads ``transform`` of its true reading (None: healthy).

    A sensor fault the simulated chair has no switch for (a gain error, a shock): the model's
    IMU reading is wrapped, the gyro untouched."""

    def hook(sim: Simulation, t_us: int) -> None:
        model = sim.model
        original = getattr(model, "_accel_true_reading", None)
        if original is None:
            original = model._imu_reading
            model._accel_true_reading = original  # type: ignore[attr-defined]
        if transform is None:
            model._imu_reading = original  # type: ignore[method-assign]
            return

        def distorted(noise: np.ndarray) -> tuple[float, float, float, float, float, float]:
            r = original(noise)
            a = transform(np.array(r[3:6]))
            return (r[0], r[1], r[2], float(a[0]), float(a[1]), float(a[2]))

        model._imu_reading = distorted  # type: ignore[method-assign]

    return hook


def test_a_saturated_imu_is_an_implausible_accelerometer_not_a_severe_tilt() -> None:
    cfg = load_config()
    d = drive(STRAIGHT, [(5.0, _saturated(True)), (7.0, _saturated(False))])
    # What the tilt monitor was given before: every axis at full scale is 54.7 degrees, far
    # beyond tilt_stop_deg (so the drive can fail: judged as tilt it was TILT_SEVERE).
    full = WhillParams().accel_range_mps2
    assert tilt_deg((full, full, full)) > cfg.monitor.tilt_stop_deg + 30.0
    implausible = d.span(Fault.ACCEL_IMPLAUSIBLE)
    assert implausible and 5.0 <= implausible[0] <= 5.02, implausible[:1]
    timeout_s = cfg.timing.imu_timeout_ms / 1e3
    assert 7.0 + timeout_s - 0.02 <= implausible[-1] <= 7.0 + timeout_s + 0.02, implausible[-1]
    codes = set(d.codes())
    assert (
        {"IMU_SATURATED", "ACCEL_IMPLAUSIBLE"}
        <= codes
        <= {
            "IMU_SATURATED",
            "ACCEL_IMPLAUSIBLE",
            "IMU_DISAGREE",
        }
    ), codes
    assert not d.span(Fault.TILT) and not d.span(Fault.TILT_SEVERE)
    assert not d.span(Fault.ACCEL_STUCK), "clipped, not frozen"
    assert not any(latched for t, _, _, latched, _ in d.rows if t > 2.0), "degrading: no stop"
    reduced = cfg.monitor.tilt_reduce_scale * cfg.limits.max_forward_mps
    assert max(v for t, v, _, _, _ in d.rows if t < 5.0) > reduced + 0.3
    assert all(v <= reduced + 0.02 for t, v, _, _, _ in d.rows if 6.5 <= t <= 7.0)
    assert max(v for t, v, _, _, _ in d.rows if t > 9.5) > reduced + 0.3, "full speed again"


def test_a_real_severe_tilt_still_stops_and_saturation_does_not_clear_it() -> None:
    # 20 degrees at 3 s (a latching stop); the IMU saturates at 6 s; level and neutral from
    # 7 s; it reads again at 10 s. The latched stop holds through the implausible readings and
    # clears only once the accelerometer showed the chair level again.
    trace = ((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (1.5, 0.6, 0.0), (5.0, 0.0, 0.0), (14.0, 0.0, 0.0))
    hooks = [(3.0, _tilt(20.0)), (6.0, _saturated(True)), (7.0, _tilt(0.0))]
    d = drive(trace, [*hooks, (10.0, _saturated(False))], duration_s=14.0)
    severe = d.latched(Fault.TILT_SEVERE)
    assert severe and severe[0] < 4.0, d.codes()
    assert not [t for t in d.span(Fault.ACCEL_IMPLAUSIBLE) if t < 6.0], "the tilt was gravity"
    assert d.span(Fault.ACCEL_IMPLAUSIBLE)
    assert severe[-1] >= 10.0, "held while implausible, although level and neutral since 7 s"
    assert severe[-1] < 12.0, "cleared once the accelerometer showed the chair level again"


def test_slopes_and_hard_driving_never_look_implausible() -> None:
    """What the default tolerance rests on: |compensated filtered accel| - g, measured."""
    mon = load_config().monitor
    worst = 0.0
    for slope_deg, trace, duration_s in (
        (0.0, BRAKING_BEND, 14.0),
        (mon.tilt_reduce_deg + 3.0, BRAKING_BEND, 14.0),
        (mon.tilt_stop_deg + 2.0, ((0.0, 0.0, 0.0), (3.0, 0.0, 0.0)), 3.0),
    ):
        whill = WhillParams(ground_slope_rad=math.radians(slope_deg))
        d = drive(trace, duration_s=duration_s, whill=whill)
        assert not d.span(Fault.ACCEL_IMPLAUSIBLE), slope_deg
        worst = max(worst, max(off for t, _, _, _, off in d.rows if t > 0.5))
        if slope_deg > mon.tilt_stop_deg:
            assert "TILT_SEVERE" in d.codes(), d.codes()
        elif slope_deg > 0.0:
            assert "TILT" in d.codes(), d.codes()
        else:
            assert d.codes() == [], d.codes()
    # Measured 0.012 m/s^2 at most (the sensor noise through the filter); the default has a
    # margin of more than 100 times.
    assert worst * 100.0 < mon.accel_magnitude_tolerance_mps2, worst


def test_the_tolerance_exceeds_what_the_compensation_can_be_off() -> None:
    """Gravity alone, compensated by an estimate as wrong as its clamp allows (a wheel spinning
    on ice), differs from g by at most that clamp's magnitude (triangle inequality): the
    default tolerance lies above it, so no real slope can be taken for a sensor fault."""
    cfg = load_config()
    lim, mon = cfg.limits, cfg.monitor
    clamp = math.hypot(max(lim.max_linear_accel_mps2, lim.max_linear_decel_mps2),
                       lim.max_lateral_accel_mps2)  # fmt: skip
    assert clamp < mon.accel_magnitude_tolerance_mps2, clamp
    worst = 0.0
    for slope_deg in range(0, 31, 2):
        for azimuth_deg in range(0, 360, 15):
            s, az = math.radians(slope_deg), math.radians(azimuth_deg)
            g = (GRAVITY_MPS2 * math.sin(s) * math.cos(az),
                 GRAVITY_MPS2 * math.sin(s) * math.sin(az), GRAVITY_MPS2 * math.cos(s))  # fmt: skip
            for ex in (-lim.max_linear_decel_mps2, lim.max_linear_accel_mps2):
                for ey in (-lim.max_lateral_accel_mps2, lim.max_lateral_accel_mps2):
                    m = math.sqrt((g[0] - ex) ** 2 + (g[1] - ey) ** 2 + g[2] ** 2)
                    worst = max(worst, abs(m - GRAVITY_MPS2))
    assert worst <= clamp + 1e-9 and worst < mon.accel_magnitude_tolerance_mps2


def test_a_gain_error_is_found_after_the_window_and_clears_when_it_is_gone() -> None:
    cfg = load_config()
    mon = cfg.monitor
    # The accelerometer reads 1.4 times the truth from 5 s to 9 s: |a| = 13.7 m/s^2 at rest,
    # the direction (so the tilt) unchanged; no axis near full scale.
    d = drive(STRAIGHT, [(5.0, _accel_distorted(lambda a: 1.4 * a)), (9.0, _accel_distorted(None))])
    implausible = d.span(Fault.ACCEL_IMPLAUSIBLE)
    assert implausible, d.codes()
    # The filter takes -tau ln(1 - tol / (0.4 g)) to pass the tolerance, then the window runs.
    cross_s = -0.5 * math.log(1.0 - mon.accel_magnitude_tolerance_mps2 / (0.4 * GRAVITY_MPS2))
    first = 5.0 + cross_s + mon.accel_implausible_ms / 1e3
    assert first - 0.03 <= implausible[0] <= first + 0.05, (implausible[0], first)
    assert 9.0 < implausible[-1] < 10.0, implausible[-1]
    assert d.codes() == ["ACCEL_IMPLAUSIBLE"], d.codes()


def test_a_deviation_shorter_than_the_window_is_a_bump_not_a_fault() -> None:
    mon = load_config().monitor
    # +6 m/s^2 on z for 0.3 s (a kerb): the filtered magnitude passes the tolerance, for less
    # than accel_implausible_ms. Judged as it is meanwhile (no tilt: it is vertical).
    bump = _accel_distorted(lambda a: a + np.array([0.0, 0.0, 6.0]))
    d = drive(STRAIGHT, [(5.0, bump), (5.3, _accel_distorted(None))], duration_s=8.0)
    over = [t for t, _, _, _, off in d.rows if off > mon.accel_magnitude_tolerance_mps2]
    assert over, "the bump did pass the tolerance (so the test can fail)"
    assert over[-1] - over[0] < mon.accel_implausible_ms / 1e3
    assert d.codes() == [], d.codes()
