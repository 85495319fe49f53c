"""`mower-ctl ctl status`'s one line of a state payload (ctl_client.state_line)."""

from __future__ import annotations

from mower_ctl.ctl_client import state_line

STATE = {
    "robot_id": "mower1",
    "state": "RUNNING",
    "reason": "",
    "mission": {"pass": 2, "passes": 5, "percent": 31.5},
    "gnss": {"fix": "rtk_float", "satellites": 14},
    "pose": {"sigma_m": 0.281, "lane_held": True, "sigma_across_rows_m": 0.013},
    "speed_mps": 0.5,
    "blade_on": True,
    "nearest_obstacle_m": None,
}


def test_a_held_lane_shows_the_sigma_across_its_rows_beside_the_largest():
    line = state_line(STATE)
    assert "gnss rtk_float (14 sats) sigma 0.281 m (across the rows 0.013 m) speed 0.5" in line
    assert line.startswith("mower1: RUNNING pass 2/5 31.5%") and line.endswith("nearest - m")


def test_without_a_held_lane_only_the_largest_sigma_is_shown():
    pose = {"sigma_m": 0.281, "lane_held": False, "sigma_across_rows_m": None}
    line = state_line(STATE | {"pose": pose})
    assert "sigma 0.281 m speed 0.5" in line and "across" not in line
