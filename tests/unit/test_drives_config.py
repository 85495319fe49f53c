"""The drives section: the issue's keys, defaults, files and range checks."""

from __future__ import annotations

from dataclasses import replace

import pytest

from drivers.drive_config import DrivesConfig
from mower_base.params import build
from mower_ctl.config import CONFIG_DIR, Config, ConfigError, load_config
from tests.vehicle_file import filled_vehicle_file

ISSUE_EXAMPLE = {
    "can": {"interface": "socketcan", "channel": "can0", "bitrate": 500000},
    "controller_heartbeat_ms": 100,
    "drive_heartbeat_timeout_ms": 500,
    "nodes": [
        {
            "node_id": 1,
            "profile": "zlac8015d",
            "channels": {1: {"wheel": "front_left"}, 2: {"wheel": "front_right", "invert": True}},
        },
        {
            "node_id": 2,
            "profile": "zlac8015d",
            "channels": {1: {"wheel": "rear_left"}, 2: {"wheel": "rear_right", "invert": True}},
        },
    ],
    "wheel": {"radius_m": 0.15, "gear_ratio": 1.0, "counts_per_rev": 4096},
    "track_width_m": 0.60,
    "accel_mps2": 0.5,
    "decel_mps2": 1.0,
}


def test_default_is_the_issue_example_on_the_vehicle_bus():
    cfg = build(DrivesConfig, ISSUE_EXAMPLE)
    assert cfg == DrivesConfig() == Config().drives
    assert cfg.can.interface == "socketcan" and cfg.can.channel == "can0"
    assert cfg.nodes[0].channels[2].invert and not cfg.nodes[0].channels[1].invert
    assert cfg.drive_heartbeat_period_ms == 100 and cfg.consumer_timeout_ms == 300


def test_files():
    mower = load_config(filled_vehicle_file()).drives  # config/mower.yaml, filled in
    sim = load_config(CONFIG_DIR / "sim.yaml").drives
    assert mower == DrivesConfig()
    assert sim.can.interface == "virtual"
    assert sim.nodes == mower.nodes


def bad(patch, match):
    data = {**ISSUE_EXAMPLE, **patch}
    with pytest.raises(ConfigError, match=match):
        build(DrivesConfig, data, "drives.yaml")


def node(i, profile="zlac8015d", channels=None):
    return {"node_id": i, "profile": profile, "channels": channels}


def test_rejections_name_the_problem():
    bad(
        {"controller_heartbeat_ms": 0},
        r"drives.yaml: controller_heartbeat_ms: must be >= 10 and <= 10000 \(got 0\)",
    )
    bad({"can": {"interface": "socketcan", "channel": "can0", "bitrate": 123}}, "can.bitrate")
    bad({"wheel": {"radius_m": -1}}, r"wheel.radius_m: must be >= 0.02 and <= 1.0 \(got -1\)")
    bad({"nodes": [node(0, channels={1: {"wheel": "front_left"}})]}, r"nodes\[0\].node_id")
    bad({"nodes": [node(1, channels={1: {"wheel": "left_front"}})]}, "must be one of front_left")
    bad(
        {"nodes": [node(1, channels={1: {"wheel": "front_left"}, 2: {"wheel": "rear_left"}})]},
        "the right side needs at least one wheel",
    )
    bad(
        {
            "nodes": [
                node(1, channels={1: {"wheel": "front_left"}}),
                node(1, channels={1: {"wheel": "front_right"}}),
            ]
        },
        r"nodes: node id 1 is used twice \(the wheel drives \[1, 1\]",
    )
    bad(
        {"nodes": [node(1, "cia402", channels={2: {"wheel": "front_left"}})]},
        "profile cia402 has channels",
    )
    bad(
        {"nodes": [node(1, channels={1: {"wheel": "front_left"}, 2: {"wheel": "front_left"}})]},
        "each wheel is turned by one channel",
    )
    bad({"wheel": {"counts_per_rev": 1000}}, "zlac8015d reports 4096")
    bad(
        {"nodes": [node(127, channels={1: {"wheel": "front_left"}, 2: {"wheel": "front_right"}})]},
        r"node id 127 is used twice \(the wheel drives \[127\], controller heartbeat 127\)",
    )
    bad({"consumer_heartbeat_ms": 50}, "consumer_heartbeat_ms must be longer")
    bad({"unknown_key": 1}, "unknown key")
    bad({"blade": {"node_id": 1}}, r"node id 1 is used twice .*blade 1\)")


def test_blade_and_cia402_vehicle():
    cfg = build(
        DrivesConfig,
        {
            **ISSUE_EXAMPLE,
            "nodes": [
                node(10 + i, "cia402", channels={1: {"wheel": w}})
                for i, w in enumerate(("front_left", "rear_left", "front_right", "rear_right"))
            ],
            "wheel": {"radius_m": 0.2, "gear_ratio": 30, "counts_per_rev": 2000},
            "blade": {"node_id": 20, "rpm": 2800},
        },
    )
    assert cfg.blade.profile == "cia402" and cfg.blade.rpm == 2800.0
    assert len(cfg.nodes) == 4


def test_derived_heartbeat_periods_are_the_sections():
    """The defaults derived from other keys exist in one place: the section's properties."""
    base = DrivesConfig()
    assert replace(base, drive_heartbeat_timeout_ms=1000).drive_heartbeat_period_ms == 200
    assert replace(base, drive_heartbeat_timeout_ms=40).drive_heartbeat_period_ms == 10
    assert replace(base, drive_heartbeat_ms=50).drive_heartbeat_period_ms == 50
    assert replace(base, controller_heartbeat_ms=200).consumer_timeout_ms == 600
    assert replace(base, consumer_heartbeat_ms=250).consumer_timeout_ms == 250
    with pytest.raises(ValueError, match="drive_heartbeat_ms must be shorter"):
        replace(base, drive_heartbeat_timeout_ms=100, drive_heartbeat_ms=100)
