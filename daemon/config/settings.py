"""The whole configuration: sections, cross-field rules, and ``load_config``.

Sections (``config/default.yaml`` documents every key; ``wheelassist check-config`` runs this
validation alone):

- ``vehicle``    geometry (``daemon.core.vehicle.Vehicle``)
- ``controller`` ``preset`` (``paper`` | ``default``), any of the paper's parameters
                 (``daemon.core.controller.ControllerParams``: R_v, mu_r, sigma, T, lambda_t, v_m,
                 n)
                 and of the controller layer (``ControllerConfig``), plus ``assist_at_start``
- ``limits``     the hard envelope (``daemon.core.safety.Limits``)
- ``estimator``  ``daemon.core.estimator.EstimatorParams``
- ``profiles``, ``timing``, ``monitor``, ``recording``: ``daemon.config.sections``
- ``bus``        ``drivers.can.busconfig.BusConfig``
- ``simulation`` the offline tools' settings (``daemon.config.sections.Simulation``): only
                 ``load_config(..., simulation=True)`` (sim, evaluate, replay, ``check-config
                 --simulation``) accepts it; ``lift_limits`` lets the envelope's limits past the
                 chair's maxima, up to their simulation ceilings. ``run`` refuses the section.

A preset fixes the controller's parameters and layer switches; keys given beside it override
single values. Everything is refused with exit status 2 and a message naming the key.
"""

from __future__ import annotations

import dataclasses
import math
import os
import typing
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from importlib.resources.abc import Traversable
from pathlib import Path
from typing import Any

from daemon.config.controllerrules import controller_problems
from daemon.config.loader import (
    ConfigError,
    apply_overrides,
    build,
    check_scalar,
    load_yaml_text,
    read_yaml,
)
from daemon.config.sections import Recording, Simulation
from daemon.core.controller import PRESETS, ControllerConfig, ControllerParams, preset
from daemon.core.estimator import EstimatorParams
from daemon.core.safety import Limits, check_consistency
from daemon.core.sections import Monitor, Profiles, Timing
from daemon.core.tick import Settings
from daemon.core.vehicle import Vehicle
from drivers.can.busconfig import BusConfig
from drivers.can.packagedata import DEFAULT_CONFIG_NAME, resource

DEFAULT_CONFIG_PATH: Traversable = resource(DEFAULT_CONFIG_NAME)
"""The packaged annotated default configuration (``config/default.yaml`` in the repository,
``drivers.can.packagedata``): what ``wheelassist default-config`` prints and what the offline
tools use without ``--config``."""
SERVICE_CONFIG_PATH = Path("/etc/wheelassist/config.yaml")
"""Where ``run`` reads the chair's configuration unless ``--config`` names another file (the
shipped unit passes it explicitly). ``run`` never falls back to the built-in defaults."""


@dataclass(frozen=True, slots=True)
class ControllerSection:
    preset: str
    params: ControllerParams
    config: ControllerConfig
    assist_at_start: bool = True


@dataclass(frozen=True, slots=True)
class Config:
    vehicle: Vehicle = field(default_factory=Vehicle)
    controller: ControllerSection = field(
        default_factory=lambda: ControllerSection("default", *preset("default"))
    )
    limits: Limits = field(default_factory=Limits)
    estimator: EstimatorParams = field(default_factory=EstimatorParams)
    profiles: Profiles = field(default_factory=Profiles)
    timing: Timing = field(default_factory=Timing)
    monitor: Monitor = field(default_factory=Monitor)
    recording: Recording = field(default_factory=Recording)
    bus: BusConfig = field(default_factory=BusConfig)
    simulation: Simulation = field(default_factory=Simulation)

    def tick_settings(self) -> Settings:
        return Settings(
            vehicle=self.vehicle,
            controller_params=self.controller.params,
            controller_config=self.controller.config,
            limits=self.limits,
            timing=self.timing,
            monitor=self.monitor,
            profiles=self.profiles,
            estimator=self.estimator,
            assist_at_start=self.controller.assist_at_start,
        )


_PLAIN_SECTIONS: dict[str, type[Any]] = {
    "vehicle": Vehicle,
    "limits": Limits,
    "estimator": EstimatorParams,
    "profiles": Profiles,
    "timing": Timing,
    "monitor": Monitor,
    "recording": Recording,
    "bus": BusConfig,
}
SECTIONS = ("vehicle", "controller", *[k for k in _PLAIN_SECTIONS if k != "vehicle"])
OFFLINE_SECTIONS = ("simulation",)
"""Sections only ``load_config(..., simulation=True)`` accepts."""

# Trees the black box may not write into (resolved, so /usr/../etc is /etc), and "/" itself.
_SYSTEM_TREES = ("bin", "boot", "dev", "etc", "proc", "sbin", "sys", "usr")


def _fields(cls: type[Any]) -> dict[str, dataclasses.Field[Any]]:
    return {f.name: f for f in dataclasses.fields(cls)}


def _build_controller(data: Any, problems: list[str]) -> ControllerSection | None:
    if data is None:
        data = {}
    if not isinstance(data, Mapping):
        problems.append("controller: expected a mapping")
        return None
    name = data.get("preset", "default")
    if not isinstance(name, str) or name not in PRESETS:
        problems.append(f"controller.preset: {name!r} is not one of {', '.join(PRESETS)}")
        return None
    base_params, base_config = preset(name)
    p_fields, c_fields = _fields(ControllerParams), _fields(ControllerConfig)
    p_hints = typing.get_type_hints(ControllerParams)
    c_hints = typing.get_type_hints(ControllerConfig)
    p_over: dict[str, Any] = {}
    c_over: dict[str, Any] = {}
    assist_at_start = True
    before = len(problems)
    for key, value in data.items():
        dotted = f"controller.{key}"
        if key == "preset":
            continue
        if key == "assist_at_start":
            if isinstance(value, bool):
                assist_at_start = value
            else:
                problems.append(f"{dotted}: expected true or false, got {value!r}")
        elif key in p_fields:
            found = check_scalar(value, p_hints[key], p_fields[key], dotted)
            problems.extend(found)
            if not found:
                p_over[key] = float(value)
        elif key in c_fields:
            found = check_scalar(value, c_hints[key], c_fields[key], dotted)
            problems.extend(found)
            if not found:
                c_over[key] = float(value) if c_hints[key] is float else value
        else:
            allowed = ", ".join(["preset", "assist_at_start", *sorted(p_fields), *sorted(c_fields)])
            problems.append(f"{dotted}: unknown key (allowed: {allowed})")
    if len(problems) > before:
        return None
    try:
        params = dataclasses.replace(base_params, **p_over)
        config = dataclasses.replace(base_config, **c_over)
    except ValueError as exc:  # the dataclasses' own cross-checks
        problems.append(f"controller: {exc}")
        return None
    return ControllerSection(name, params, config, assist_at_start)


def _cross_checks(cfg: Config) -> list[str]:
    problems = [f"limits: {p}" for p in check_consistency(cfg.limits)]
    problems.extend(controller_problems(cfg.controller.params, cfg.controller.config))
    levels = len(cfg.profiles.levels)
    if levels > 16:
        problems.append(f"profiles.levels: {levels} profiles, at most 16 (Profile is a uint4)")
    for key in ("active", "low_battery"):
        index = getattr(cfg.profiles, key)
        if index >= levels:
            problems.append(
                f"profiles.{key}: {index} is out of range, allowed [0, {levels - 1}]"
                f" (there are {levels} profiles)"
            )
    mon = cfg.monitor
    if not mon.tilt_reduce_deg < mon.tilt_stop_deg:
        problems.append(
            f"monitor.tilt_reduce_deg ({mon.tilt_reduce_deg:g}) must be below "
            f"monitor.tilt_stop_deg ({mon.tilt_stop_deg:g})"
        )
    veh, lim = cfg.vehicle, cfg.limits
    # The tilt compensation may be wrong by at most its clamp (the tick clamps the chair's own
    # specific force to the envelope's accelerations): a tolerance below that could take real
    # gravity, read through a wrong speed estimate, for a sensor fault (ACCEL_IMPLAUSIBLE) and
    # leave a real slope unjudged.
    clamp_mps2 = math.hypot(
        max(lim.max_linear_accel_mps2, lim.max_linear_decel_mps2), lim.max_lateral_accel_mps2
    )
    if not mon.accel_magnitude_tolerance_mps2 > clamp_mps2:
        problems.append(
            f"monitor.accel_magnitude_tolerance_mps2 ({mon.accel_magnitude_tolerance_mps2:g}) "
            f"must exceed {clamp_mps2:.3g} m/s^2, the most the tilt compensation can be off "
            "(hypot of max(limits.max_linear_accel_mps2, limits.max_linear_decel_mps2) and "
            "limits.max_lateral_accel_mps2)"
        )
    smallest_radius_m = veh.wheel_radius_m * min(
        veh.left_radius_multiplier, veh.right_radius_multiplier
    )
    if lim.max_wheel_rim_mps / smallest_radius_m > 32.767:
        problems.append(
            f"limits.max_wheel_rim_mps ({lim.max_wheel_rim_mps:g}) on a "
            f"{smallest_radius_m:g} m wheel exceeds 32.767 rad/s, the most WheelCommand can carry"
        )
    tm = cfg.timing
    if tm.status_hz > tm.tick_hz:
        problems.append(
            f"timing.status_hz ({tm.status_hz:g}) must not exceed timing.tick_hz ({tm.tick_hz:g})"
        )
    problems.extend(_recording_directory_problems(cfg.recording.directory))
    return problems


def _recording_directory_problems(directory: str) -> list[str]:
    """The black box rotates and deletes its files there: never a relative path (the service's
    working directory), ``/`` or a system directory, also when reached through ``..`` or a
    symbolic link."""
    key = "recording.directory"
    if not os.path.isabs(directory):
        return [f"{key}: {directory!r} is not an absolute path"]
    for resolved in dict.fromkeys((os.path.normpath(directory), os.path.realpath(directory))):
        top = resolved.lstrip("/").split("/", 1)[0]
        if top == "" or top in _SYSTEM_TREES or top.startswith("lib"):
            shown = "" if resolved == directory else f" (resolved: {resolved})"
            return [
                f"{key}: {directory!r}{shown} is / or a system directory; give the black box "
                "a directory of its own, such as /var/log/wheelassist"
            ]
    return []


def config_from_document(doc: Mapping[str, Any], *, simulation: bool = False) -> Config:
    """Validate a raw document (a parsed YAML mapping) into a Config, or raise ConfigError.

    ``simulation``: the caller is an offline tool (sim, evaluate, replay), which alone may
    carry a ``simulation`` section; without it the section is refused.
    """
    problems: list[str] = []
    allowed = (*SECTIONS, *OFFLINE_SECTIONS) if simulation else SECTIONS
    for key in doc:
        if key in OFFLINE_SECTIONS and not simulation:
            problems.append(
                f"{key}: only the offline tools (sim, evaluate, replay; check-config "
                "--simulation) accept this section; a chair is driven by its own limits"
            )
        elif key not in allowed:
            problems.append(f"{key}: unknown section (allowed: {', '.join(allowed)})")
    kwargs: dict[str, Any] = {}
    sim = Simulation()
    if simulation and "simulation" in doc:
        built = build(Simulation, doc["simulation"], "simulation", problems)
        kwargs["simulation"] = built
        sim = built or sim
    for name, cls in _PLAIN_SECTIONS.items():
        if name in doc:
            lifted = name == "limits" and sim.lift_limits
            kwargs[name] = build(cls, doc[name], name, problems, lifted=lifted)
    if "controller" in doc:
        kwargs["controller"] = _build_controller(doc["controller"], problems)
    if problems:
        raise ConfigError(problems)
    cfg = Config(**kwargs)
    cross = _cross_checks(cfg)
    if cross:
        raise ConfigError(cross)
    return cfg


def load_config(
    path: str | Path | None = None, overrides: Iterable[str] = (), *, simulation: bool = False
) -> Config:
    """Read, override (``--set dotted.key=value``) and validate a config file; without
    ``path``, the packaged default configuration (``DEFAULT_CONFIG_PATH``).

    Every refusal, of the file or of a value, is a ConfigError listing each problem (never any
    other exception). ``simulation``: accept the offline tools' ``simulation`` section (only
    sim, evaluate and replay pass it; the service never does).
    """
    doc = read_yaml(Path(path)) if path is not None else _default_document()
    return config_from_document(apply_overrides(doc, overrides), simulation=simulation)


def default_config_text() -> str:
    """The packaged ``default.yaml``, comments and all (``wheelassist default-config``)."""
    return DEFAULT_CONFIG_PATH.read_text(encoding="utf-8")


def _default_document() -> dict[str, Any]:
    doc = load_yaml_text(default_config_text(), f"packaged {DEFAULT_CONFIG_NAME}")
    if not isinstance(doc, dict):
        raise ConfigError([f"packaged {DEFAULT_CONFIG_NAME}: not a mapping of sections"])
    return doc


__all__ = [
    "DEFAULT_CONFIG_PATH",
    "OFFLINE_SECTIONS",
    "SECTIONS",
    "SERVICE_CONFIG_PATH",
    "Config",
    "ConfigError",
    "ControllerSection",
    "config_from_document",
    "default_config_text",
    "load_config",
]


def _yaml_scalar(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(round(value, 6))
    if isinstance(value, str):
        return f'"{value}"'
    return str(value)


def _emit_dataclass(obj: Any, indent: str, lines: list[str]) -> None:
    from daemon.core.params import spec_of

    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        spec = spec_of(f)
        if dataclasses.is_dataclass(value):
            lines.append(f"{indent}{f.name}:")
            _emit_dataclass(value, indent + "  ", lines)
            continue
        if isinstance(value, tuple):
            lines.append(f"{indent}{f.name}:")
            for item in value:
                sub: list[str] = []
                _emit_dataclass(item, indent + "    ", sub)
                sub[0] = indent + "  - " + sub[0].lstrip()
                lines.extend(sub)
            continue
        comment = ""
        if spec is not None:
            rng = ""
            if spec.choices:
                rng = " | ".join(spec.choices)
            elif spec.lo is not None or spec.hi is not None:
                rng = (
                    f"[{spec.lo:g}, {spec.hi:g}]"
                    if spec.lo is not None and spec.hi is not None
                    else ""
                )
            unit = f" {spec.unit}" if spec.unit not in ("", "1") else ""
            lift = f" (simulation.lift_limits: up to {spec.sim_hi:g})" if spec.sim_hi else ""
            comment = f"  # {spec.doc}" + (f"; {rng}{unit}{lift}" if rng else "")
        lines.append(f"{indent}{f.name}: {_yaml_scalar(value)}{comment}")


def default_yaml() -> str:
    """The shipped ``config/default.yaml``, generated from the declarations (see the test)."""
    cfg = Config()
    lines = [
        "# wheelassist configuration: the built-in defaults, annotated. Generated from the",
        "# parameter declarations (make docs writes config/default.yaml); the package carries",
        "# it and `wheelassist default-config` prints it. A chair's configuration starts as",
        "#   wheelassist default-config > /etc/wheelassist/config.yaml",
        "# with the limits its clinician chose set in it; `wheelassist run` reads that file and",
        "# never falls back to these defaults. Check it with",
        "#   wheelassist check-config /etc/wheelassist/config.yaml",
        "# Every key is optional (its default is shown); ranges are enforced at load.",
        "# Override any key on the command line with --set section.key=value.",
        "",
    ]
    for name in SECTIONS:
        if name == "controller":
            sec = cfg.controller
            lines.append("controller:")
            lines.append('  preset: "default"  # paper | default | remark1: the base parameter set')
            lines.append(
                "  assist_at_start: true  # assistance engaged at power-up (button bit 0 toggles)"
            )
            # Commented out: the preset sets them; a key given here overrides its value.
            lines.append("  # The paper's parameters (daemon.core.controller.ControllerParams),")
            lines.append("  # shown with the default preset's values; uncomment to override:")
            sub: list[str] = []
            _emit_dataclass(sec.params, "  ", sub)
            _emit_dataclass(sec.config, "  ", sub)
            lines.extend("  # " + line.lstrip() for line in sub)
        else:
            lines.append(f"{name}:")
            _emit_dataclass(getattr(cfg, name), "  ", lines)
        lines.append("")
    lines.extend(_simulation_comment(cfg))
    return "\n".join(lines)


def _simulation_comment(cfg: Config) -> list[str]:
    """The offline tools' section, commented out: a service's file must not carry it."""
    sub: list[str] = []
    _emit_dataclass(cfg.simulation, "  ", sub)
    return [
        "# Only the offline tools (sim, evaluate, replay; check-config --simulation) accept",
        "# this section; run and check-config refuse it:",
        "# simulation:",
        *("# " + line for line in sub),
        "",
    ]


if __name__ == "__main__":
    print(default_yaml(), end="")
