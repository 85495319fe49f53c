"""The shared time dilation factor (MOWER_TIME_SCALE) and mower-sim's standalone run."""

from __future__ import annotations

import json
import time

import pytest

from mower_base.clock import MonotonicClock, ScaledClock, realtime_clock, time_scale_from_env
from sim_hw.cli import main as mower_sim


def test_time_scale_from_env():
    assert time_scale_from_env({}) == 1.0
    assert time_scale_from_env({"MOWER_TIME_SCALE": "12.5"}) == 12.5
    for bad in ("0.5", "abc", "inf", "nan", "5000"):
        with pytest.raises(ValueError, match="MOWER_TIME_SCALE"):
            time_scale_from_env({"MOWER_TIME_SCALE": bad})


def test_scaled_clock_runs_k_times_slower(monkeypatch):
    c = ScaledClock(4.0)
    t0, w0 = c.now(), time.monotonic()
    c.sleep_until(t0 + 0.02)
    assert time.monotonic() - w0 >= 0.08 - 1e-3
    assert c.now() - t0 == pytest.approx((time.monotonic() - w0) / 4.0, abs=1e-3)
    monkeypatch.delenv("MOWER_TIME_SCALE", raising=False)
    assert isinstance(realtime_clock(), MonotonicClock)
    monkeypatch.setenv("MOWER_TIME_SCALE", "3")
    clk = realtime_clock()
    assert isinstance(clk, ScaledClock) and clk.scale == 3.0


def test_mower_sim_standalone_writes_devices_and_summary(tmp_path):
    dev, out = tmp_path / "dev" / "devices.json", tmp_path / "summary.json"
    rc = mower_sim(
        [
            "--can-interface", "virtual",
            "--can-channel", f"mower-sim-test-{id(tmp_path)}",
            "--device-file", str(dev),
            "--lidar-port", "9",  # discard port on loopback: nobody listens
            "--duration", "0.5",
            "--time-scale", "2",
            "--summary-json", str(out),
            "--quiet",
        ]
    )  # fmt: skip
    assert rc == 0
    paths = json.loads(dev.read_text())
    assert set(paths) == {"gnss", "imu"}
    s = json.loads(out.read_text())
    assert s["exit"] == "duration" and s["time_scale"] == 2.0
    assert s["sim_time_s"] == pytest.approx(0.5, abs=0.011)
    assert s["wall_time_s"] >= 0.95
    assert s["collisions"] == [] and not s["reached_goal"]
    assert set(s["drives"]) == {"1", "2"}


def test_mower_sim_rejects_bad_fault(capsys):
    assert mower_sim(["--fault", "meteor@3", "--can-interface", "virtual"]) == 2
    assert "meteor" in capsys.readouterr().err
