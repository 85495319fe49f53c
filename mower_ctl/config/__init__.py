"""The controller's configuration: ``load_config(path)`` -> :class:`Config` (frozen, validated).

Each section is a frozen dataclass in its own module of this package; this module composes
them. A file may give any subset of sections; the rest keep their embedded defaults, so
``Config()`` alone is a runnable simulation configuration. A vehicle's file may not lean on
the defaults for its site and mission, and no file may keep a ``CHANGEME`` placeholder
(config/vehicle.py).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from drivers.drive_config import DrivesConfig
from drivers.ntrip_config import NtripConfig
from mower_base.params import STDIN, ConfigError, build, load_yaml, param
from mower_base.scenario import CONFIG_DIR, SCENARIO_DIR, Scenario, World
from mower_ctl.config.checks import config_problems, prefixed
from mower_ctl.config.control import ControlConfig, MissionConfig, SafetyConfig
from mower_ctl.config.lidar import LidarConfig, PerceptionConfig
from mower_ctl.config.operator import OperatorConfig
from mower_ctl.config.planner import MAX_PLANNER_SETS, PAPER_SETS, ApfParams
from mower_ctl.config.pose import FusionConfig, GnssConfig, ImuConfig
from mower_ctl.config.scenario import load_planner_sets, load_scenario
from mower_ctl.config.vehicle import placeholder_keys, vehicle_problems
from mower_ctl.config.web import WebConfig
from mower_ctl.recording.config import RecordingConfig

__all__ = [
    "CONFIG_DIR",
    "SCENARIO_DIR",
    "ApfParams",
    "Config",
    "ConfigError",
    "Scenario",
    "load_config",
    "load_planner_sets",
    "load_scenario",
]


@dataclass(frozen=True, slots=True)
class Config:
    """The whole controller configuration (config/mower.yaml, config/sim.yaml)."""

    planner: Mapping[str, ApfParams] = param(
        default_factory=lambda: dict(PAPER_SETS),
        max_items=MAX_PLANNER_SETS,
        doc="named APF parameter sets",
    )
    drives: DrivesConfig = param(default_factory=DrivesConfig, doc="CAN motor drives (issue 5)")
    control: ControlConfig = param(default_factory=ControlConfig, doc="path tracking")
    safety: SafetyConfig = param(default_factory=SafetyConfig, doc="the supervisor")
    mission: MissionConfig = param(default_factory=MissionConfig, doc="row passes")
    site: World = param(default_factory=World, doc="datum and row geometry of the orchard")
    gnss: GnssConfig = param(default_factory=GnssConfig, doc="RTK GNSS receiver")
    imu: ImuConfig = param(default_factory=ImuConfig, doc="WitMotion IMU")
    fusion: FusionConfig = param(default_factory=FusionConfig, doc="pose EKF")
    lidar: LidarConfig = param(default_factory=LidarConfig)
    perception: PerceptionConfig = param(default_factory=PerceptionConfig)
    operator: OperatorConfig = param(default_factory=OperatorConfig, doc="the MQTT link")
    ntrip: NtripConfig = param(default_factory=NtripConfig, doc="RTK corrections from a caster")
    web: WebConfig = param(default_factory=WebConfig, doc="the operator's page (mower-ctl web)")
    recording: RecordingConfig = param(
        default_factory=RecordingConfig, doc="the black box on the vehicle (docs/recording.md)"
    )


def load_config(path: str | Path, vehicle: bool = False) -> Config:
    """Read and validate a configuration file; ConfigError lists every problem found: the
    file's own text first (config/vehicle.py: any placeholder left and, for a ``vehicle``'s
    file, the site and mission keys it does not give), then each section's, then the rules
    that span sections (config/checks.py) once every section is valid. A key still holding
    its placeholder is named once, as that, not again for its type."""
    data = load_yaml(path)
    source = "<stdin>" if str(path) == STDIN else str(path)
    placeholders = placeholder_keys(data)
    problems = prefixed(source, vehicle_problems(data, vehicle))
    if isinstance(data, Mapping) and isinstance(data.get("planner"), Mapping):
        # Named sets given in the file extend (and may replace) the paper's defaults.
        data = {**data, "planner": {**PAPER_SETS, **data["planner"]}}
    try:
        cfg = build(Config, data, source)
    except ConfigError as exc:
        under = tuple(f"{source}: {k}{end}" for k in placeholders for end in (":", ".", "["))
        raise ConfigError(problems + [p for p in exc.problems if not p.startswith(under)]) from None
    problems += prefixed(source, config_problems(cfg))
    if problems:
        raise ConfigError(problems)
    return cfg
