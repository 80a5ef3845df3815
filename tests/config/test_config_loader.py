"""The generic loader: refusals name their key and range; overrides pass the same checks."""

from __future__ import annotations

from pathlib import Path

import pytest

from daemon.config.loader import ConfigError, apply_overrides, build, describe, read_yaml
from daemon.config.sections import Recording
from daemon.core.sections import Profiles, Timing
from daemon.core.vehicle import Vehicle


def _build(cls: type, data: object) -> tuple[object, list[str]]:
    problems: list[str] = []
    return build(cls, data, "sec", problems), problems


def test_defaults_when_section_empty() -> None:
    obj, problems = _build(Timing, {})
    assert problems == [] and obj == Timing()


def test_unknown_key_named_with_allowed_keys() -> None:
    _, problems = _build(Timing, {"tick_hzz": 100})
    assert len(problems) == 1
    assert problems[0].startswith("sec.tick_hzz: unknown key")
    assert "tick_hz" in problems[0]


@pytest.mark.parametrize(
    ("value", "fragment"),
    [
        (5000.0, "out of range, allowed [20, 1000] Hz"),
        ("fast", "expected a number"),
        (True, "expected a number"),
        (float("nan"), "not a finite number"),
        (float("inf"), "not a finite number"),
    ],
)
def test_bad_float_values(value: object, fragment: str) -> None:
    _, problems = _build(Timing, {"tick_hz": value})
    assert len(problems) == 1 and problems[0].startswith("sec.tick_hz:")
    assert fragment in problems[0]


def test_int_field_refuses_float_and_bool() -> None:
    assert "expected an integer" in _build(Timing, {"max_counter_gap": 2.5})[1][0]
    assert "expected an integer" in _build(Timing, {"max_counter_gap": True})[1][0]


def test_int_accepted_for_float_field_and_converted() -> None:
    obj, problems = _build(Timing, {"tick_hz": 50})
    assert problems == [] and isinstance(obj, Timing)
    assert obj.tick_hz == 50.0 and isinstance(obj.tick_hz, float)


def test_choices_and_bool() -> None:
    assert "not one of blf, asc, log, csv" in _build(Recording, {"format": "mp3"})[1][0]
    assert "expected true or false" in _build(Recording, {"enabled": "yes"})[1][0]


def test_all_problems_reported_together() -> None:
    _, problems = _build(Vehicle, {"track_m": -1.0, "wheel_radius_m": "big", "x": 1})
    keys = sorted(p.split(":")[0] for p in problems)
    assert keys == ["sec.track_m", "sec.wheel_radius_m", "sec.x"]


def test_list_of_dataclasses_named_by_index() -> None:
    obj, problems = _build(
        Profiles, {"levels": [{"name": "a", "speed_scale": 0.5}, {"speed_scale": 2.0}]}
    )
    assert obj is None
    assert len(problems) == 1 and problems[0].startswith("sec.levels.1.speed_scale:")


def test_section_not_mapping() -> None:
    assert "expected a mapping" in _build(Timing, [1, 2])[1][0]


def test_overrides_parse_yaml_values_and_create_sections() -> None:
    doc = {"timing": {"tick_hz": 100}, "profiles": {"levels": [{"name": "a"}]}}
    out = apply_overrides(
        doc, ["timing.tick_hz=50", "recording.enabled=false", "profiles.levels.0.name=b"]
    )
    assert out["timing"]["tick_hz"] == 50
    assert out["recording"]["enabled"] is False
    assert out["profiles"]["levels"][0]["name"] == "b"
    assert doc["timing"]["tick_hz"] == 100, "the input document must not be modified"


@pytest.mark.parametrize(
    ("override", "fragment"),
    [
        ("timing.tick_hz", "expected dotted.key=value"),
        ("timing..x=1", "empty key segment"),
        ("profiles.levels.5.name=x", "index out of range"),
        ("timing.tick_hz.x=1", "is a value, not a section"),
        ("timing.tick_hz=[", "not valid YAML"),
    ],
)
def test_bad_overrides(override: str, fragment: str) -> None:
    doc = {"timing": {"tick_hz": 100}, "profiles": {"levels": [{"name": "a"}]}}
    with pytest.raises(ConfigError) as err:
        apply_overrides(doc, [override])
    assert fragment in str(err.value)


def test_read_yaml_errors_name_the_file(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("timing: [\n")
    with pytest.raises(ConfigError, match=r"bad\.yaml: not valid YAML"):
        read_yaml(bad)
    lst = tmp_path / "list.yaml"
    lst.write_text("- 1\n- 2\n")
    with pytest.raises(ConfigError, match="top level must be a mapping"):
        read_yaml(lst)
    with pytest.raises(ConfigError, match="cannot read"):
        read_yaml(tmp_path / "missing.yaml")


def test_describe_lists_every_declared_field() -> None:
    rows = describe(Timing, "timing")
    keys = {r[0] for r in rows}
    assert "timing.tick_hz" in keys and "timing.max_counter_gap" in keys
    tick = next(r for r in rows if r[0] == "timing.tick_hz")
    assert tick[2] == "[20, 1000] Hz" and tick[3]
