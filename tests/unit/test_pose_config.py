"""Pose configuration sections: defaults, the documented example, rejected values."""

from __future__ import annotations

from pathlib import Path

import pytest

from mower_ctl.config import Config, ConfigError, load_config


def test_vehicle_defaults() -> None:
    c = Config()
    assert (c.gnss.port, c.imu.port) == ("/dev/gnss", "/dev/imu")
    assert c.gnss.must_exist and c.gnss.require_checksum
    assert dict(c.fusion.sigma_by_quality_m) == {4: 0.02, 5: 0.3, 2: 0.8, 1: 2.5}


def test_example_and_errors(tmp_path: Path) -> None:
    f = tmp_path / "mower.yaml"
    f.write_text(
        "gnss:\n  lever_arm_x_m: 0.35\n  heading_offset_deg: 90.0\n"
        "imu:\n  use_yaw: false\n"
        "fusion:\n  sigma_by_quality_m: {4: 0.02, 5: 0.3}\n",
        encoding="utf-8",
    )
    c = load_config(f)
    assert c.gnss.lever_arm_x_m == 0.35 and c.gnss.heading_offset_deg == 90.0
    assert not c.imu.use_yaw and dict(c.fusion.sigma_by_quality_m) == {4: 0.02, 5: 0.3}
    f.write_text(
        "gnss:\n  lever_arm_x_m: 9\n  heading_sigma_deg: 0\n"
        "fusion:\n  sigma_by_quality_m: {4: -1}\n  gate_chi2_2dof: 0\n",
        encoding="utf-8",
    )
    with pytest.raises(ConfigError) as exc:
        load_config(f)
    text = str(exc.value)
    for key in (
        "gnss.lever_arm_x_m",
        "gnss.heading_sigma_deg",
        "fusion.sigma_by_quality_m.4",
        "fusion.gate_chi2_2dof",
    ):
        assert key in text
