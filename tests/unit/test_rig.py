"""The robot's nominal description (mower_base/robot.py) and the simulator's rig (sim_hw/rig.py):
the controller's defaults and the rig's are the nominal robot; a rig file gives the simulated
robot its own truth; the shipped rigs are wired as the configurations they run against."""

from __future__ import annotations

import dataclasses
import itertools

import pytest

from drivers import drive_config as drives_config
from mower_base.params import ConfigError
from mower_base.robot import NOMINAL, WHEEL_NAMES
from mower_base.scenario import load_scenario
from mower_ctl.cli import main as mower_ctl
from mower_ctl.config import CONFIG_DIR, Config, load_config
from mower_ctl.sim import DEFAULT_RIG, DEFAULT_SCENARIO
from sim_hw.cli import Standalone, build_parser
from sim_hw.cli import main as mower_sim
from sim_hw.gnss_emitter import GnssSimParams
from sim_hw.imu_emitter import ImuSimParams
from sim_hw.lidar_emitter import RANGE_NOISE_M
from sim_hw.orchard import SimOrchard
from sim_hw.rig import Rig, load_rig

_buses = itertools.count()


def values(obj) -> dict:
    """A section's fields by name (sections of different types compare by their values)."""
    return {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)}


def wiring(nodes) -> list:
    return [
        (n.node_id, n.profile, {ch: (c.wheel, c.invert) for ch, c in n.channels.items()})
        for n in nodes
    ]


def blade(b) -> tuple | None:
    return None if b is None else (b.node_id, b.profile)


def write(tmp_path, text: str, name: str = "rig.yaml"):
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


# ------------------------------------------------------------------ one nominal robot


def test_the_controllers_defaults_are_the_nominal_robot():
    # what the controller believes by default is the robot as designed (mower_base/robot.py)
    c, n = Config(), NOMINAL
    assert values(c.drives.wheel) == values(n.wheel)
    assert c.drives.track_width_m == n.track_width_m
    assert values(c.lidar.mount) == values(n.lidar_mount)
    a = n.antenna
    assert (c.gnss.lever_arm_x_m, c.gnss.lever_arm_y_m) == (a.lever_arm_x_m, a.lever_arm_y_m)
    assert c.gnss.heading_offset_deg == a.heading_offset_deg
    assert c.imu.yaw_offset_deg == n.imu_yaw_offset_deg
    assert wiring(c.drives.nodes) == wiring(n.drives) and c.drives.blade is None
    assert drives_config.WHEEL_NAMES == WHEEL_NAMES
    # the controller inflates obstacles by at least the body's half width
    assert c.control.half_width_m >= n.outline.half_width_m


def test_the_default_rig_is_the_nominal_robot_with_the_emitters_noise():
    r = Rig()
    assert r.drives.wheel == NOMINAL.wheel and r.drives.track_width_m == NOMINAL.track_width_m
    assert r.lidar.mount == NOMINAL.lidar_mount and r.gnss.antenna == NOMINAL.antenna
    assert r.imu.yaw_offset_deg == NOMINAL.imu_yaw_offset_deg and r.outline == NOMINAL.outline
    assert wiring(r.drives.nodes) == wiring(NOMINAL.drives) and r.drives.blade is None
    assert r.lidar.range_noise_m == RANGE_NOISE_M
    g, i = GnssSimParams(), ImuSimParams()
    assert dict(r.gnss.sigma_by_mode_m) == g.sigma_by_mode_m
    assert r.gnss.heading_sigma_deg == g.heading_sigma_deg
    for name in ("gyro_bias_radps", "gyro_noise_radps", "accel_noise_mps2", "yaw_noise_deg"):
        assert getattr(r.imu, name) == getattr(i, name), name
    assert r.imu.yaw_error_sigma_deg == i.yaw_error_sigma_deg


# ------------------------------------------------------------------ rig files


def test_a_rig_file_gives_the_simulated_robot_its_own_truth(tmp_path):
    p = write(
        tmp_path,
        "drives:\n  wheel: {radius_m: 0.1545}\n  track_width_m: 0.62\n"
        "lidar:\n  mount: {yaw_deg: 1.0}\n  range_noise_m: 0.02\n"
        "gnss:\n  antenna: {lever_arm_y_m: 0.05}\n  sigma_by_mode_m: {rtk_fixed: 0.01}\n"
        "imu: {yaw_offset_deg: -2.0}\n"
        "outline: {half_width_m: 0.4}\n",
    )
    r = load_rig(p)
    assert r.drives.wheel.radius_m == 0.1545 and r.drives.track_width_m == 0.62
    assert r.drives.wheel.gear_ratio == NOMINAL.wheel.gear_ratio  # the rest stays nominal
    assert r.lidar.mount.yaw_deg == 1.0 and r.lidar.mount.x_m == NOMINAL.lidar_mount.x_m
    assert r.lidar.range_noise_m == 0.02
    assert r.gnss.antenna.lever_arm_y_m == 0.05 and r.gnss.antenna.lever_arm_x_m == 0.0
    assert dict(r.gnss.sigma_by_mode_m) == {"rtk_fixed": 0.01}
    assert r.imu.yaw_offset_deg == -2.0 and r.outline.half_width_m == 0.4
    assert wiring(r.drives.nodes) == wiring(NOMINAL.drives)


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("drives: {wheel: {radius: 0.2}}\n", "drives.wheel.radius: unknown key"),
        ("drives: {wheel: {radius_m: 5}}\n", "drives.wheel.radius_m: must be >= 0.02 and <= 1.0"),
        ("lidar: {mount: {yaw_deg: 200}}\n", "lidar.mount.yaw_deg"),
        ("gnss: {sigma_by_mode_m: {rtk: 0.1}}\n", "gnss.sigma_by_mode_m.rtk (key)"),
        ("lidar: {range_noise_m: .nan}\n", "lidar.range_noise_m: must be a finite number"),
        ("drives: {can: {interface: sockcan}}\n", "drives.can.interface: must be one of"),
        ("controller: {}\n", "controller: unknown key"),
        (
            "drives:\n  nodes:\n    - {node_id: 1, profile: cia402,\n"
            "       channels: {2: {wheel: rear_left}}}\n",
            "drives.nodes[0].channels: profile cia402 has channels [1] (got [2])",
        ),
        (
            "drives:\n  nodes:\n    - {node_id: 1, profile: zlac8015d,\n"
            "       channels: {1: {wheel: rear_left}}}\n",
            "drives.nodes: the right side needs at least one wheel",
        ),
        (
            "drives:\n  blade: {node_id: 2}\n",
            "drives.nodes: node id 2 is used twice (the wheel drives [1, 2], blade 2)",
        ),
        ("drives: {}\ndrives: {}\n", "a key may appear once"),
    ],
)
def test_a_bad_rig_file_is_refused_naming_the_file_and_the_key(tmp_path, text, expected):
    p = write(tmp_path, text)
    with pytest.raises(ConfigError) as exc:
        load_rig(p)
    assert str(exc.value).startswith(f"{p}:")
    assert expected in str(exc.value)


# ------------------------------------------------------------------ the shipped rigs


def test_the_lockstep_rig_is_wired_as_config_sim_yaml_and_otherwise_nominal():
    cfg, r = load_config(CONFIG_DIR / "sim.yaml").drives, load_rig(DEFAULT_RIG)
    assert wiring(r.drives.nodes) == wiring(cfg.nodes)
    assert blade(r.drives.blade) == blade(cfg.blade) == (3, "cia402")
    assert dataclasses.replace(r, drives=dataclasses.replace(r.drives, blade=None)) == Rig()


def test_mower_sims_default_rig_and_endpoints_are_config_hil_yamls():
    # tests/hil runs mower-sim (its default rig) against mower-ctl --config config/hil.yaml
    hil, r = load_config(CONFIG_DIR / "hil.yaml"), Rig()
    assert wiring(r.drives.nodes) == wiring(hil.drives.nodes)
    assert blade(r.drives.blade) == blade(hil.drives.blade)
    bus = (r.drives.can.interface, r.drives.can.channel, r.drives.can.bitrate)
    assert bus == (hil.drives.can.interface, hil.drives.can.channel, hil.drives.can.bitrate)
    args = build_parser().parse_args([])
    assert args.rig is None and args.lidar_port == hil.lidar.bind_port
    assert args.device_file == hil.gnss.port_file == hil.imu.port_file


# ------------------------------------------------------------------ the rig in the simulator


def test_the_orchard_is_built_from_the_rig_not_from_a_configuration(tmp_path):
    p = write(
        tmp_path,
        f"drives:\n  can: {{interface: virtual, channel: rig-orchard-{next(_buses)}}}\n"
        "  wheel: {radius_m: 0.1545}\n  track_width_m: 0.62\n"
        "lidar: {mount: {yaw_deg: 1.0, z_m: 1.1}, range_noise_m: 0.0}\n"
        "gnss: {antenna: {lever_arm_x_m: 0.3, lever_arm_y_m: 0.05, heading_offset_deg: 90}}\n"
        "imu: {yaw_offset_deg: -2.0, gyro_bias_radps: 0.0}\n"
        "outline: {front_m: 0.6}\n",
    )
    rig = load_rig(p)
    o = SimOrchard(
        load_scenario(DEFAULT_SCENARIO),
        rig,
        lidar_target=("127.0.0.1", 9),
        device_file=tmp_path / "devices.json",
    )
    try:
        assert o.vehicle.track_width_m == 0.62
        assert o.drives.cfg.wheel.radius_m == 0.1545
        assert o.mount.yaw_deg == 1.0 and o._sensor_pose().z_m == pytest.approx(1.1)
        assert o.lidar.range_noise_m == 0.0
        assert o.gnss.p.lever_arm_m == (0.3, 0.05) and o.gnss.p.heading_offset_deg == 90
        assert o.imu.p.yaw_offset_deg == -2.0 and o.imu.p.gyro_bias_radps == 0.0
        assert o.footprint.front_m == 0.6 and o.footprint.rear_m == NOMINAL.outline.rear_m
        assert sorted(e.node_id for e in o.drives.nodes()) == [1, 2]
    finally:
        o.close()


def test_mower_sim_takes_its_robot_from_rig_and_the_flags_override_its_bus(tmp_path):
    p = write(tmp_path, "drives:\n  wheel: {radius_m: 0.16}\n  blade: {node_id: 3}\n")
    channel = f"rig-standalone-{next(_buses)}"
    args = build_parser().parse_args(
        [
            "--rig", str(p),
            "--can-interface", "virtual",
            "--can-channel", channel,
            "--device-file", str(tmp_path / "dev" / "devices.json"),
            "--lidar-port", "9",
        ]
    )  # fmt: skip
    sim = Standalone(args)
    try:
        assert sim.orchard.drives.cfg.wheel.radius_m == 0.16
        assert sorted(e.node_id for e in sim.orchard.drives.nodes()) == [1, 2, 3]
        can = sim.rig.drives.can
        assert (can.interface, can.channel) == ("virtual", channel)
    finally:
        sim.close()


def test_a_bad_rig_is_a_usage_error_of_both_commands(tmp_path, capsys):
    p = write(tmp_path, "drives: {track_width_m: -1}\n")
    assert mower_sim(["--rig", str(p), "--can-interface", "virtual"]) == 2
    err = capsys.readouterr().err
    assert f"mower-sim: {p}: drives.track_width_m: must be >= 0.1 and <= 5.0 (got -1)" in err
    assert mower_ctl(["--sim", "--rig", str(p)]) == 2
    err = capsys.readouterr().err
    assert f"mower-ctl: {p}: drives.track_width_m: must be >= 0.1 and <= 5.0 (got -1)" in err
    assert mower_ctl(["--sim", "--rig", str(tmp_path / "absent.yaml")]) == 2
    assert "absent.yaml: cannot read" in capsys.readouterr().err


def test_mower_sim_no_longer_reads_a_controller_configuration(capsys):
    with pytest.raises(SystemExit) as exc:
        build_parser().parse_args(["--config", str(CONFIG_DIR / "hil.yaml")])
    assert exc.value.code == 2
    assert "unrecognized arguments: --config" in capsys.readouterr().err
