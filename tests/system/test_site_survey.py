"""``mower-ctl site record-row-end`` against sim_hw's GNSS emitter on a pty: it waits for RTK
fixed, averages, and prints the point in WGS84 and in the site's row frame."""

from __future__ import annotations

import json
import math
import threading
import time

import pymap3d
import yaml

from mower_ctl.cli import main
from sim_hw.gnss_emitter import Degradation, GnssEmitter, GnssSimParams
from sim_hw.pty_device import PtyDevice
from sim_hw.state import TrueState
from tests.vehicle_file import filled_vehicle_file

DATUM = (36.2, 117.1, 150.0)  # tests/vehicle_file.py's site; its row runs north from the datum


class Receiver:
    """The simulated receiver standing at ENU ``(x_m, y_m)``, paced on the wall clock."""

    def __init__(self, x_m: float, y_m: float, schedule=(), mode="rtk_fixed"):
        self.device = PtyDevice()
        self.emitter = GnssEmitter(
            GnssSimParams(datum=DATUM, schedule=tuple(schedule), mode=mode), self.device
        )
        self.state = TrueState(x_m, y_m, math.pi / 2)
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        t0, t = time.monotonic(), 0.0
        while not self._done.is_set():
            now = time.monotonic() - t0
            self.emitter.step(t, now, self.state)
            t = now
            time.sleep(0.02)

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._done.set()
        self._thread.join(5)
        self.device.close()


def config_for(tmp_path, device_path: str, site: bool = True):
    raw = yaml.safe_load(filled_vehicle_file(tmp_path).read_text())
    raw["gnss"]["port"] = device_path
    if not site:
        raw["site"]["datum"]["lat_deg"] = "CHANGEME"  # the datum is what is being recorded
    p = tmp_path / "survey.yaml"
    p.write_text(yaml.safe_dump(raw))
    return p


def test_it_waits_for_rtk_fixed_and_prints_the_point_in_both_frames(tmp_path, capsys):
    # 0.7 s of float first: those positions (metres off) must not enter the average
    with Receiver(-0.5, 20.0, [Degradation(0.0, 0.7, "rtk_float")]) as rx:
        cfg = config_for(tmp_path, rx.device.device_path)
        argv = ["site", "record-row-end", "--config", str(cfg), "--seconds", "1.5", "--json"]
        assert main(argv) == 0
    out, err = capsys.readouterr()
    r = json.loads(out)
    assert "RTK fixed after" in err
    lat, lon, alt = pymap3d.enu2geodetic(-0.5, 20.0, 0.0, *DATUM)
    w = r["wgs84"]
    e, n, _ = pymap3d.geodetic2enu(w["lat_deg"], w["lon_deg"], w["alt_m"], *DATUM)
    assert math.hypot(e + 0.5, n - 20.0) < 0.05  # RTK fixed: 1.5 cm sigma
    assert abs(w["alt_m"] - alt) < 0.15
    assert 10 <= r["fixes"] <= 20 and r["spread_m"] < 0.05  # 10 Hz for 1.5 s
    # the row runs north from the datum: s along it, d to its left (west is +d)
    assert abs(r["row"]["s_m"] - 20.0) < 0.05 and abs(r["row"]["d_m"] - 0.5) < 0.05


def test_without_a_site_it_prints_wgs84_and_says_why_no_row_frame(tmp_path, capsys):
    with Receiver(3.0, 4.0) as rx:
        cfg = config_for(tmp_path, rx.device.device_path, site=False)
        assert main(["site", "record-row-end", "--config", str(cfg), "--seconds", "1"]) == 0
    out = capsys.readouterr().out
    assert "WGS84 (the antenna): lat 36.2000" in out
    assert "row frame: - (the site still has placeholders: site.datum.lat_deg)" in out
    assert "datum: {lat_deg: 36.2000" in out


def test_no_rtk_fixed_in_time_is_a_failed_run(tmp_path, capsys):
    with Receiver(0.0, 0.0, mode="rtk_float") as rx:
        cfg = config_for(tmp_path, rx.device.device_path)
        argv = ["site", "record-row-end", "--config", str(cfg), "--wait", "1", "--seconds", "1"]
        assert main(argv) == 1
    err = capsys.readouterr().err
    assert "no RTK fixed within 1 s (quality 5:" in err


def test_a_missing_device_is_a_failed_run_and_a_bad_file_bad_usage(tmp_path, capsys):
    cfg = config_for(tmp_path, "/dev/does-not-exist-gnss")
    assert main(["site", "record-row-end", "--config", str(cfg)]) == 1
    assert "/dev/does-not-exist-gnss" in capsys.readouterr().err
    bad = tmp_path / "bad.yaml"
    bad.write_text("gnss: {baud: 7}\n")
    assert main(["site", "record-row-end", "--config", str(bad)]) == 2
    assert f"{bad}: gnss.baud: must be one of" in capsys.readouterr().err
