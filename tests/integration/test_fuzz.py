"""Fuzzing and properties of the daemon's input side and of its whole decision (hypothesis).

Three layers, each fed what it could meet in the worst case:

* the receiver (``drivers.can.receiver.Receiver``, ``drivers.can.e2e``) on arbitrary frames and on
  valid frame streams with damage: no exception escapes, every frame is either accepted, with
  every value finite and inside its DBC range, or rejected with a named reason, and the counts
  add up. When ``atheris`` is importable the same harness also runs under its coverage-guided
  fuzzer (``python tests/integration/test_fuzz.py [libFuzzer flags]``) in a subprocess.
* the whole ``daemon.core.tick.tick`` on arbitrary input sequences and timestamps (time going
  backwards, huge gaps, NaN and infinities in decoded values, rejections, SafeState, low
  battery, tilt, bus loss, reloads, shutdown): commands always inside the envelope (the
  independent checker finds nothing), Enable = 0 only at a zero command, stale input always
  stopping, and every controlled stop at rest within its deadline (controller-notes.md choice 5)
  on the tick's own clock of progress.
* the configuration loader on arbitrary YAML documents: a ``Config`` or a clean
  ``ConfigError``, never another exception.

``FUZZ_EXAMPLES=...`` scales every property's example count (the default keeps the whole file
well under the 60 s budget on 2 cores).
"""

from __future__ import annotations

import dataclasses
import math
import os
import subprocess
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from daemon.config.loader import ConfigError, apply_overrides, read_yaml
from daemon.config.settings import (
    DEFAULT_CONFIG_PATH,
    SECTIONS,
    Config,
    config_from_document,
    load_config,
)
from daemon.core.command import STOP
from daemon.core.frames import Decoded, Rejected, RejectReason
from daemon.core.safety import Limits, scale_limits, stop_deadline_s
from daemon.core.tick import GRAVITY_MPS2, Reload, TickInputs, initial_state, tick
from daemon.protocol.framed import CHAIR_MESSAGES, DaemonCore
from drivers.can.codec import Codec
from drivers.can.e2e import COUNTER_MODULO
from drivers.can.receiver import Receiver

EXAMPLES = int(os.environ.get("FUZZ_EXAMPLES", "0")) or None
CODEC = Codec.from_dbc()
CFG = load_config()
SETTINGS = CFG.tick_settings()
PERIOD_US = round(1e6 / CFG.timing.tick_hz)


def _examples(default: int) -> int:
    return EXAMPLES if EXAMPLES is not None else default


def _settings(default: int) -> Any:
    return settings(
        max_examples=_examples(default),
        deadline=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    )


# ======================================================================= receiver and E2E


def _sample_values(name: str, data: st.DataObject) -> dict[str, float]:
    """Values of ``name`` that are valid on the wire (inside the range, channels agreeing)."""
    layout = CODEC.layouts[name]
    values: dict[str, float] = {}
    inverted = {q.name: p.name for p, q in layout.inverted_pairs}
    for signal in layout.payload:
        if signal in inverted:
            continue
        spec = layout.signal(signal)
        raw = data.draw(st.integers(int(spec.raw_min), int(spec.raw_max)))
        values[signal] = raw * spec.scale + spec.offset
    for inv, primary in inverted.items():
        values[inv] = -values[primary]
    return values


def _check_verdict(
    rx: Receiver, result: Decoded | Rejected, arbitration_id: int, t_us: int
) -> None:
    assert isinstance(result, Decoded | Rejected)
    assert result.arbitration_id == arbitration_id and result.t_us == t_us
    if isinstance(result, Rejected):
        assert isinstance(result.reason, RejectReason), result
        return
    layout = CODEC.layouts[result.name]
    assert set(result.values) == set(layout.payload), "a decoded frame carries every signal"
    for signal, value in result.values.items():
        spec = layout.signal(signal)
        assert math.isfinite(value)
        lo = spec.raw_min * spec.scale + spec.offset
        hi = spec.raw_max * spec.scale + spec.offset
        assert min(lo, hi) - 1e-9 <= value <= max(lo, hi) + 1e-9, (signal, value)
    for p, q in layout.inverted_pairs:
        # The receiver tolerates one count of rounding between a channel and its inverse.
        assert abs(result.values[p.name] + result.values[q.name]) <= abs(p.scale) * 1.0 + 1e-9


FOREIGN_IDS = st.integers(0, 0x7FF).filter(lambda i: i not in CODEC.by_id)
DAMAGE = st.sampled_from(
    ["none", "none", "bitflip", "truncate", "extend", "repeat", "skip", "foreign", "flags"]
)


@_settings(150)
@given(
    data=st.data(), plan=st.lists(st.tuples(st.sampled_from(CHAIR_MESSAGES), DAMAGE), max_size=40)
)
def test_receiver_on_damaged_streams_accepts_or_rejects_with_a_reason(
    data: st.DataObject, plan: list[tuple[str, str]]
) -> None:
    """A valid stream with damage: each frame is judged, intact in-sequence frames are taken,
    a single flipped bit is always a CRC failure (CRC-8 detects every 1-bit error)."""
    rx = Receiver(
        CODEC,
        accept=CHAIR_MESSAGES,
        max_gap=CFG.timing.max_counter_gap,
        sync_steps=CFG.timing.counter_sync_steps,
    )
    counters = dict.fromkeys(CHAIR_MESSAGES, 0)
    # The previous frame under this message's identifier was intact and accepted.
    prev_ok = dict.fromkeys(CHAIR_MESSAGES, False)
    for i, (name, damage) in enumerate(plan):
        arbitration_id = CODEC.arbitration_id(name)
        values = _sample_values(name, data)
        if damage == "repeat":
            counters[name] = (counters[name] - 1) % COUNTER_MODULO
        elif damage == "skip":
            counters[name] = (counters[name] + data.draw(st.integers(1, 15))) % COUNTER_MODULO
        frame = bytearray(CODEC.encode(name, values, counters[name]))
        counters[name] = (counters[name] + 1) % COUNTER_MODULO
        flags = {"is_extended": False, "is_remote": False, "is_error": False}
        if damage == "bitflip":
            bit = data.draw(st.integers(0, 8 * len(frame) - 1))
            frame[bit // 8] ^= 1 << (bit % 8)
        elif damage == "truncate":
            frame = frame[: data.draw(st.integers(0, len(frame) - 1))]
        elif damage == "extend":
            frame += bytes(data.draw(st.binary(min_size=1, max_size=8)))
        elif damage == "foreign":
            arbitration_id = data.draw(FOREIGN_IDS)
        elif damage == "flags":
            key = data.draw(st.sampled_from(sorted(flags)))
            flags[key] = True
        result = rx.receive(arbitration_id, bytes(frame), i, **flags)
        _check_verdict(rx, result, arbitration_id, i)
        if damage == "bitflip":
            assert isinstance(result, Rejected) and result.reason is RejectReason.BAD_CRC
        elif damage in ("truncate", "extend"):
            assert isinstance(result, Rejected) and result.reason is RejectReason.WRONG_DLC
        elif damage == "foreign":
            assert isinstance(result, Rejected) and result.reason is RejectReason.UNKNOWN_ID
        elif damage == "flags":
            assert isinstance(result, Rejected)
        elif damage == "none" and isinstance(result, Rejected):
            # Valid content: only the counter can refuse it, and never right after an intact
            # accepted frame of the same message (the counter then steps by exactly one).
            assert result.reason in (RejectReason.REPEATED_COUNTER, RejectReason.WRONG_SEQUENCE)
            assert not prev_ok[name], (name, result)
        if damage != "foreign":
            prev_ok[name] = damage == "none" and isinstance(result, Decoded)
        else:
            prev_ok[name] = False  # its counter advanced without a frame under its identifier
    stats = rx.stats
    assert stats.frames == len(plan) == stats.accepted + stats.rejected_total


# The alive counter's verdicts against their definition (re-synchronisation included) are
# property-tested in
# tests/drivers/test_e2e.py::test_counter_checker_with_sync_follows_its_definition.


def _core_frames() -> st.SearchStrategy[list[tuple[int, bytes, bool, bool, bool]]]:
    ids = st.one_of(st.sampled_from(sorted(CODEC.by_id)), st.integers(0, 0x1FFFFFFF))
    frame = st.tuples(ids, st.binary(max_size=12), st.booleans(), st.booleans(), st.booleans())
    return st.lists(frame, max_size=60)


@_settings(100)
@given(_core_frames(), st.lists(st.integers(-50_000, 200_000), min_size=1, max_size=8))
def test_daemon_core_on_arbitrary_frames_never_raises(
    frames: list[tuple[int, bytes, bool, bool, bool]], steps_us: list[int]
) -> None:
    """The whole frame path of the daemon (receive, tick, WheelCommand) on garbage."""
    core = DaemonCore(SETTINGS, CODEC)
    t_us = 0
    for i, (arbitration_id, data, ext, rtr, err) in enumerate(frames):
        verdict = core.on_frame(
            arbitration_id, data, t_us, is_extended=ext, is_remote=rtr, is_error=err
        )
        _check_verdict(core.receiver, verdict, arbitration_id, t_us)
        if i % 7 == 6:
            t_us += steps_us[i % len(steps_us)]
            tf = core.run_tick(t_us)
            assert tf.wheel_command[0] == CODEC.arbitration_id("WheelCommand")
            # Garbage never arms the chair: without a proper start-up it only holds.
            assert not tf.output.enable and tf.output.command == STOP


# ================================================================================ tick fuzz


@dataclass(frozen=True, slots=True)
class StepPlan:
    """One fuzzed tick, repeated ``repeat`` times (long healthy stretches with few draws)."""

    repeat: int
    dt_us: int
    present: frozenset[str]
    forward: float
    side: float
    buttons: float
    stamp_offset_us: int
    safe_state: bool
    battery_percent: float
    tilt_deg: float
    encoder_jump_rad: float
    override: tuple[str, str, float] | None
    reject: tuple[str | None, RejectReason] | None
    bus_ok: bool
    shutdown: bool
    reload: Reload | None


_ALL = frozenset(CHAIR_MESSAGES)
_NASTY = st.sampled_from([math.nan, math.inf, -math.inf, 1e308, -1e308, 0.0, -0.0, 5e-324])
_SIGNALS = [(m, s) for m in CHAIR_MESSAGES for s in CODEC.layouts[m].payload]

_dt = st.one_of(
    st.just(PERIOD_US),
    st.just(PERIOD_US),
    st.just(PERIOD_US),
    st.integers(0, 3 * PERIOD_US),
    st.integers(-2_000_000, -1),  # time going backwards
    st.integers(200_000, 10**10),  # huge gaps (up to about 3 h)
    st.sampled_from([-(10**12), 10**12]),
)
_stick = st.one_of(
    st.just((0.0, 0.0)),
    st.tuples(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0)),
    st.tuples(st.floats(0.3, 1.0), st.floats(-0.3, 0.3)),
    st.tuples(st.one_of(_NASTY, st.floats(-1.0, 1.0)), st.one_of(_NASTY, st.floats(-1.0, 1.0))),
)


@st.composite
def step_plans(draw: st.DrawFn) -> StepPlan:
    healthy = draw(st.integers(0, 3)) > 0
    forward, side = draw(_stick)
    return StepPlan(
        repeat=draw(st.integers(1, 80)),
        dt_us=PERIOD_US if healthy else draw(_dt),
        present=_ALL if healthy else draw(st.frozensets(st.sampled_from(CHAIR_MESSAGES))),
        forward=forward,
        side=side,
        buttons=0.0 if healthy else draw(st.one_of(st.sampled_from([0.0, 1.0, 2.0, 3.0]), _NASTY)),
        stamp_offset_us=0 if healthy else draw(st.integers(-3_000_000, 3_000_000)),
        safe_state=False if healthy else draw(st.booleans()),
        battery_percent=80.0 if healthy else draw(st.one_of(st.floats(0.0, 100.0), _NASTY)),
        tilt_deg=0.0 if healthy else draw(st.sampled_from([0.0, 10.0, 20.0, 90.0])),
        encoder_jump_rad=0.0 if healthy else draw(st.sampled_from([0.0, 0.0, 1.5, -3.0])),
        override=None
        if healthy
        else draw(
            st.none() | st.tuples(st.sampled_from(_SIGNALS), _NASTY).map(lambda x: (*x[0], x[1]))
        ),
        reject=None
        if healthy
        else draw(
            st.none()
            | st.tuples(st.none() | st.sampled_from(CHAIR_MESSAGES), st.sampled_from(RejectReason))
        ),
        bus_ok=True if healthy else draw(st.booleans()),
        shutdown=False if healthy else draw(st.integers(0, 9)) == 0,
        reload=None
        if healthy
        else draw(
            st.none()
            | st.builds(
                Reload,
                st.none() | st.one_of(st.floats(0.0, 30.0), _NASTY),
                st.none() | st.integers(-2, 20),
            )
        ),
    )


def _wrap(angle_rad: float) -> float:
    return math.atan2(math.sin(angle_rad), math.cos(angle_rad))


class PerfectChair:
    """A chair whose wheels follow the command exactly: the fuzz's sensor source."""

    def __init__(self) -> None:
        self.left_rad = 0.0
        self.right_rad = 0.0
        self.left_radps = 0.0
        self.right_radps = 0.0
        self.omega_radps = 0.0

    def frames(self, now_us: int, plan: StepPlan) -> list[Decoded | Rejected]:
        t = now_us + plan.stamp_offset_us
        tilt = math.radians(plan.tilt_deg)
        values: dict[str, dict[str, float]] = {
            "Joystick": {
                "Forward": plan.forward,
                "Side": plan.side,
                "ForwardInv": -plan.forward,
                "SideInv": -plan.side,
                "Buttons": plan.buttons,
            },
            "WheelEncoders": {
                "LeftAngle": _wrap(self.left_rad + plan.encoder_jump_rad),
                "RightAngle": _wrap(self.right_rad),
            },
            "WheelSpeeds": {"LeftSpeed": self.left_radps, "RightSpeed": self.right_radps},
            "ImuGyro": {"GyroX": 0.0, "GyroY": 0.0, "GyroZ": self.omega_radps},
            "ImuAccel": {
                "AccelX": GRAVITY_MPS2 * math.sin(tilt),
                "AccelY": 0.0,
                "AccelZ": GRAVITY_MPS2 * math.cos(tilt),
            },
            "ChairStatus": {
                "BatteryPercent": plan.battery_percent,
                "PowerOn": 1.0,
                "SafeState": 1.0 if plan.safe_state else 0.0,
                "SpeedMode": 0.0,
                "ErrorCode": 0.0,
            },
        }
        if plan.override is not None:
            message, signal, value = plan.override
            values[message][signal] = value
        events: list[Decoded | Rejected] = []
        for name in CHAIR_MESSAGES:
            if name in plan.present:
                arb = CODEC.arbitration_id(name)
                events.append(Decoded(name, arb, t, values[name], 0))
        if plan.reject is not None:
            name, reason = plan.reject
            arb = CODEC.arbitration_id(name) if name is not None else 0x7FF
            events.append(Rejected(reason, arb, t, "fuzz", name))
        return events

    def follow(self, left_radps: float, right_radps: float, omega: float, dt_us: int) -> None:
        self.left_radps, self.right_radps, self.omega_radps = left_radps, right_radps, omega
        if dt_us > 0:
            dt_s = dt_us / 1e6
            self.left_rad = _wrap(self.left_rad + left_radps * dt_s)
            self.right_rad = _wrap(self.right_rad + right_radps * dt_s)


def _worst_stop_deadline_s(v: float, w: float, a: float, alpha: float) -> float:
    """The stop deadline under the slowest stop any active limit set can run (profiles, low
    battery, tilt), with no motor lag: the commanded profile itself must be at zero by then."""
    mon, prof = CFG.monitor, CFG.profiles
    candidates: list[Limits] = []
    for level in prof.levels:
        for tilted in (False, True):
            speed = level.speed_scale * (mon.tilt_reduce_scale if tilted else 1.0)
            candidates.append(
                scale_limits(CFG.limits, speed=speed, yaw=level.yaw_scale, accel=level.accel_scale)
            )
    return max(
        stop_deadline_s(
            v,
            lim,
            0.0,
            PERIOD_US / 1e6,
            yaw_rate_radps=w,
            accel_mps2=a,
            alpha_radps2=alpha,
        )
        for lim in candidates
    )


@dataclass(slots=True)
class OpenStop:
    deadline_s: float
    progress_s: float = 0.0


def run_tick_fuzz(plans: Sequence[StepPlan]) -> dict[str, int]:
    """Drive ``tick`` through the plans and check every property on every tick."""
    state = initial_state(SETTINGS)
    chair = PerfectChair()
    lim = CFG.limits
    joystick_timeout_us = CFG.timing.joystick_timeout_ms * 1e3
    chair_timeout_us = CFG.timing.chair_status_timeout_ms * 1e3
    now_us = 0
    last_tick_us: int | None = None
    joy_t: int | None = None
    chair_t: int | None = None
    stop: OpenStop | None = None
    was_stopping = False
    counts = {"ticks": 0, "stops": 0, "stops_done": 0, "moving_ticks": 0}
    for plan in plans:
        for _ in range(plan.repeat):
            now_us += plan.dt_us
            events = chair.frames(now_us, plan)
            for ev in events:
                if isinstance(ev, Decoded) and ev.name == "Joystick":
                    joy_t = ev.t_us
                if isinstance(ev, Decoded) and ev.name == "ChairStatus":
                    chair_t = ev.t_us
            before = state.gate
            out = tick(
                state,
                TickInputs(
                    events=events, bus_ok=plan.bus_ok, reload=plan.reload, shutdown=plan.shutdown
                ),
                now_us,
            )
            counts["ticks"] += 1
            cmd = out.command
            values = (out.left_radps, out.right_radps, cmd.v_mps, cmd.omega_radps)
            assert all(math.isfinite(x) for x in values), out
            assert out.violations == () and state.limit_violations == 0, out.violations
            # The static envelope, restated (the tightest profile only ever lowers it).
            assert -lim.max_reverse_mps - 1e-9 <= cmd.v_mps <= lim.max_forward_mps + 1e-9
            assert abs(cmd.omega_radps) <= lim.max_yaw_rate_radps + 1e-9
            assert abs(cmd.v_mps * cmd.omega_radps) <= lim.max_lateral_accel_mps2 + 1e-9
            # Enable = 0 (brake and hold) only at an exact zero command, and always there.
            assert out.enable == (cmd != STOP)
            # No motion on stale data: a stick or a chair status older than its timeout (or
            # stamped further ahead than it, a clock that went backwards) is a stop.
            for t, timeout_us in ((joy_t, joystick_timeout_us), (chair_t, chair_timeout_us)):
                if t is None or abs(now_us - t) > timeout_us:
                    assert out.stopping, (now_us, t, out.fault_bits)
            if out.enable:
                counts["moving_ticks"] += 1
            # Stop deadlines, on the tick's clock of progress (a held step is no progress).
            if out.stopping and not was_stopping and before.command != STOP:
                b = before
                stop = OpenStop(
                    _worst_stop_deadline_s(
                        b.command.v_mps, b.command.omega_radps, b.accel_mps2, b.alpha_radps2
                    )
                )
                counts["stops"] += 1
            if stop is not None:
                dt_s = PERIOD_US / 1e6 if last_tick_us is None else (now_us - last_tick_us) / 1e6
                if dt_s >= 1e-6:
                    stop.progress_s += min(dt_s, lim.max_step_s)
                if not out.stopping:
                    stop = None  # the user took over again after a neutral stick
                elif not out.enable:
                    assert stop.progress_s <= stop.deadline_s + 1e-9, stop
                    counts["stops_done"] += 1
                    stop = None
                else:
                    assert stop.progress_s <= stop.deadline_s + 1e-9, (stop, cmd)
            was_stopping = out.stopping
            last_tick_us = now_us
            chair.follow(
                out.left_radps if out.enable else 0.0,
                out.right_radps if out.enable else 0.0,
                cmd.omega_radps,
                plan.dt_us,
            )
    return counts


@_settings(120)
@given(st.lists(step_plans(), min_size=1, max_size=25))
def test_tick_on_arbitrary_sequences_keeps_the_envelope_and_the_deadlines(
    plans: list[StepPlan],
) -> None:
    run_tick_fuzz(plans)


def test_tick_fuzz_driver_reaches_driving_and_stopping() -> None:
    """The fuzz's driver is not vacuous: a healthy start-up drives, and a dropout stops."""

    def plan(repeat: int, forward: float, present: frozenset[str] = _ALL) -> StepPlan:
        return StepPlan(
            repeat, PERIOD_US, present, forward, 0.0, 0.0, 0, False, 80.0, 0.0, 0.0,
            None, None, True, False, None,
        )  # fmt: skip

    counts = run_tick_fuzz(
        [plan(20, 0.0), plan(200, 0.9), plan(150, 0.9, _ALL - {"Joystick"}), plan(100, 0.0)]
    )
    assert counts["moving_ticks"] > 150
    assert counts["stops"] >= 1 and counts["stops_done"] >= 1


def test_a_clock_that_jumps_back_does_not_keep_stale_input_fresh() -> None:
    """The fuzz's time-going-backwards property, on the case that broke it: after the clock
    jumped back, frames stamped before the jump looked younger than any timeout for as long
    as the jump (an hour here), so a dropout then went unseen and the chair drove on."""

    def plan(repeat: int, dt_us: int, present: frozenset[str]) -> StepPlan:
        return StepPlan(
            repeat, dt_us, present, 0.9, 0.0, 0.0, 0, False, 80.0, 0.0, 0.0,
            None, None, True, False, None,
        )  # fmt: skip

    neutral = dataclasses.replace(plan(20, PERIOD_US, _ALL), forward=0.0)
    run_tick_fuzz(
        [neutral, plan(150, PERIOD_US, _ALL), plan(1, -3_600_000_000, frozenset()),
         plan(200, PERIOD_US, frozenset())]
    )  # fmt: skip


# ============================================================================= config fuzz

_scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(10**30), 10**30),
    st.sampled_from([2**63, 2**64, 10**308, 10**400]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=12),
    st.sampled_from(["blf", "paper", "default", "socketcan", "1e3", ".inf", "~"]),
)


def _keys() -> st.SearchStrategy[Any]:
    names = {f.name for cls in _SECTION_CLASSES for f in dataclasses.fields(cls)}
    names |= {"preset", "assist_at_start", "levels", "n", "R_v", "T"}
    return st.one_of(st.sampled_from(sorted(names)), st.text(max_size=8), st.integers(0, 3))


def _section_classes() -> list[type[Any]]:
    cfg = Config()
    out: list[type[Any]] = []
    for name in SECTIONS:
        value = getattr(cfg, name)
        if dataclasses.is_dataclass(value):
            out.append(type(value))
    out.append(type(cfg.profiles.levels[0]))
    out.append(type(cfg.controller.params))
    out.append(type(cfg.controller.config))
    return out


_SECTION_CLASSES = _section_classes()
_values = st.recursive(
    _scalars,
    lambda children: st.one_of(
        st.lists(children, max_size=4), st.dictionaries(_keys(), children, max_size=5)
    ),
    max_leaves=20,
)
_documents = st.dictionaries(
    st.one_of(st.sampled_from(SECTIONS), st.text(max_size=6)),
    st.one_of(st.dictionaries(_keys(), _values, max_size=8), _values),
    max_size=6,
)


def _load(doc: Any) -> Config | None:
    try:
        return config_from_document(doc)
    except ConfigError as exc:
        assert exc.problems and all(isinstance(p, str) and p for p in exc.problems)
        return None


@_settings(300)
@given(_documents)
def test_arbitrary_config_documents_give_a_config_or_a_clean_error(doc: dict[Any, Any]) -> None:
    cfg = _load(doc)
    if cfg is not None:
        assert isinstance(cfg, Config)


@_settings(150)
@given(text=st.text(max_size=200))
def test_arbitrary_yaml_text_gives_a_config_or_a_clean_error(
    text: str, tmp_path_factory: Any
) -> None:
    path = Path(tmp_path_factory.mktemp("cfg")) / "fuzz.yaml"
    path.write_text(text, encoding="utf-8")
    try:
        doc = read_yaml(path)
    except ConfigError as exc:
        assert exc.problems
        return
    _load(doc)


@_settings(150)
@given(doc=_documents)
def test_config_documents_survive_a_yaml_round_trip(
    doc: dict[Any, Any], tmp_path_factory: Any
) -> None:
    try:
        text = yaml.safe_dump(doc)
    except yaml.YAMLError:
        return
    path = Path(tmp_path_factory.mktemp("cfg")) / "doc.yaml"
    path.write_text(text, encoding="utf-8")
    try:
        parsed = read_yaml(path)
    except ConfigError:
        return
    _load(parsed)


# Defects the config fuzz found (fixed in daemon/config/loader.py and daemon/config/settings.py):
# each must
# now be a clean ConfigError.


def _read(tmp_path: Path, text: str) -> Config:
    path = tmp_path / "c.yaml"
    path.write_text(text, encoding="utf-8")
    return config_from_document(read_yaml(path))


def test_known_defect_impossible_date_is_a_clean_error(tmp_path: Path) -> None:
    with pytest.raises(ConfigError):
        _read(tmp_path, "limits: 2001-13-14\n")


def test_known_defect_deep_nesting_is_a_clean_error(tmp_path: Path) -> None:
    with pytest.raises(ConfigError):
        _read(tmp_path, "[" * 5000)


def test_known_defect_unhashable_preset_is_a_clean_error() -> None:
    with pytest.raises(ConfigError):
        config_from_document({"controller": {"preset": []}})


def test_known_defect_huge_integer_is_a_clean_error() -> None:
    with pytest.raises(ConfigError):
        config_from_document({"limits": {"max_forward_mps": 10**400}})


@_settings(200)
@given(st.lists(st.text(max_size=30), max_size=4))
def test_arbitrary_overrides_give_a_config_or_a_clean_error(overrides: list[str]) -> None:
    base = read_yaml(DEFAULT_CONFIG_PATH)
    try:
        doc = apply_overrides(base, overrides)
    except ConfigError as exc:
        assert exc.problems
        return
    _load(doc)


# ================================================================================== atheris


def _atheris_one_input(data: bytes) -> None:
    """One atheris input: a stream of frames through the daemon's receiver and core."""
    core = DaemonCore(SETTINGS, CODEC)
    ids = sorted(CODEC.by_id)
    t_us = 0
    i = 0
    while i + 2 <= len(data):
        head, length = data[i], data[i + 1] % 13
        body = data[i + 2 : i + 2 + length]
        i += 2 + length
        arbitration_id = ids[head % len(ids)] if head < 0xF0 else (head << 3) | (length & 7)
        verdict = core.on_frame(
            arbitration_id,
            body,
            t_us,
            is_extended=bool(head & 0x80 and head >= 0xF8),
            is_remote=head == 0xF1,
            is_error=head == 0xF2,
        )
        _check_verdict(core.receiver, verdict, arbitration_id, t_us)
        t_us += 1_000 + 997 * (head & 0x0F)
        if head & 0x10:
            core.run_tick(t_us)
    stats = core.receiver.stats
    assert stats.frames == stats.accepted + stats.rejected_total


def _atheris_available() -> bool:
    try:
        import atheris  # noqa: F401
    except ImportError:
        return False
    return True


# The daemon's and the drivers' modules are imported under atheris' instrumentation (only
# them: instrumenting numpy and cantools as well costs minutes), then this file's harness runs.
ATHERIS_BOOTSTRAP = """
import sys
import atheris
with atheris.instrument_imports(include=["daemon", "drivers"]):
    import daemon.protocol.framed, daemon.core.tick, drivers.can.receiver, drivers.can.e2e
sys.path.insert(0, sys.argv.pop(1))
import test_fuzz
atheris.Setup(sys.argv, test_fuzz._atheris_one_input)
atheris.Fuzz()
"""


def atheris_command(*flags: str) -> list[str]:
    tests = str(Path(__file__).resolve().parent)
    return [sys.executable, "-c", ATHERIS_BOOTSTRAP, tests, *flags]


@pytest.mark.skipif(not _atheris_available(), reason="atheris is not installed (optional)")
def test_atheris_coverage_guided_fuzz_of_the_frame_path() -> None:
    runs = _examples(6000)
    proc = subprocess.run(
        atheris_command(f"-runs={runs}", "-seed=1", "-max_total_time=20"),
        capture_output=True,
        text=True,
        timeout=120,
        cwd=Path(__file__).resolve().parents[2],
    )
    assert proc.returncode == 0, proc.stderr[-4000:]
    assert "Done" in proc.stderr, proc.stderr[-2000:]
    assert "no interesting inputs" not in proc.stderr, "the target was not instrumented"


if __name__ == "__main__":
    # python tests/integration/test_fuzz.py [libFuzzer flags], e.g. -max_total_time=600
    sys.exit(subprocess.call(atheris_command(*sys.argv[1:])))
