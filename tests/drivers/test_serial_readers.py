"""GNSS and IMU readers over real ptys fed by the simulated receivers; unplug and replug."""

from __future__ import annotations

import math
import socket
import threading
import time
from pathlib import Path

import pytest

from drivers.gnss import GnssDriver
from drivers.imu import ImuDriver
from drivers.nmea import NmeaStream, render_gga
from drivers.serial_port import DeviceNotFoundError, SerialReader
from mower_base.messages import GnssFix, GnssHeading, GnssVelocity, ImuSample
from mower_ctl.config import ConfigError, load_config
from sim_hw.gnss_emitter import Degradation, GnssEmitter, GnssSimParams
from sim_hw.imu_emitter import ImuEmitter
from sim_hw.pty_device import PtyDevice, write_device_paths
from sim_hw.state import TrueState

DT = 0.02


def _state(t: float) -> TrueState:
    return TrueState(x_m=0.5 * t, y_m=0.0, yaw_rad=0.0, speed_mps=0.5)


def _run(t0: float, t1: float, emitters, drivers) -> list:
    out = []
    n = round((t1 - t0) / DT)
    for i in range(n):
        a, b = t0 + i * DT, t0 + (i + 1) * DT
        for e in emitters:
            e.step(a, b, _state(b))
        for d in drivers:
            out += d.poll(b)
    return out


def test_gnss_and_imu_over_ptys() -> None:
    gdev, idev = PtyDevice(), PtyDevice()
    gnss = GnssEmitter(GnssSimParams(), gdev)
    imu = ImuEmitter(device=idev)
    gd = GnssDriver(port=gnss.device_path)
    idrv = ImuDriver(port=imu.device_path)
    gd.start(0.0)
    idrv.start(0.0)
    try:
        msgs = _run(0.0, 2.0, [gnss, imu], [gd, idrv])
        fixes = [m for m in msgs if isinstance(m, GnssFix)]
        heads = [m for m in msgs if isinstance(m, GnssHeading)]
        vels = [m for m in msgs if isinstance(m, GnssVelocity)]
        samples = [m for m in msgs if isinstance(m, ImuSample)]
        assert len(fixes) == 20 and len(heads) == 20 and len(vels) == 20
        assert len(samples) == 200
        assert all(f.quality == 4 and f.sigma_lat_m == pytest.approx(0.015) for f in fixes)
        assert all(abs(h.heading_deg - 90.0) < 1.0 for h in heads)
        assert all(abs(s.rpy_rad[2]) < math.radians(5) for s in samples)
        assert gd.health(2.0).ok and idrv.health(2.0).ok
        assert not gd.codec.stats.rejects
        assert idrv.codec.stats.bad_sum == 0
        assert gdev.dropped_bytes == 0 and idev.dropped_bytes == 0
        # Silence: the reader reports stale, does not die.
        assert gd.poll(3.0) == [] and not gd.health(3.0).ok
        assert "stale" in gd.health(3.0).detail
    finally:
        gd.close()
        idrv.close()
        gdev.close()
        idev.close()


def test_unplug_and_replug_recovers(tmp_path: Path) -> None:
    link = tmp_path / "gnss"
    dev = PtyDevice(link_path=link)
    gnss = GnssEmitter(GnssSimParams(), dev)
    gd = GnssDriver(port=str(link))
    gd.start(0.0)
    try:
        before = [m for m in _run(0.0, 1.0, [gnss], [gd]) if isinstance(m, GnssFix)]
        assert len(before) == 10 and gd.health(1.0).ok
        dev.unplug()
        during = _run(1.0, 2.0, [gnss], [gd])
        assert during == []
        h = gd.health(2.0)
        assert not h.ok and h.counters["disconnects"] == 1 and "disconnected" in h.detail
        assert h.counters["open_failures"] >= 1  # retried with backoff while unplugged
        dev.replug()
        assert link.resolve() == Path(dev.slave_path)
        after = [m for m in _run(2.0, 4.0, [gnss], [gd]) if isinstance(m, GnssFix)]
        # Reopened within the backoff (<= 2 s) and decoding again.
        assert len(after) >= 10
        assert gd.health(4.0).ok and gd.health(4.0).counters["opens"] == 2
    finally:
        gd.close()
        dev.close()


def test_imu_unplug_replug(tmp_path: Path) -> None:
    link = tmp_path / "imu"
    dev = PtyDevice(link_path=link)
    imu = ImuEmitter(device=dev)
    drv = ImuDriver(port=str(link))
    drv.start(0.0)
    try:
        assert len(_run(0.0, 0.5, [imu], [drv])) == 50
        dev.unplug()
        assert _run(0.5, 1.0, [imu], [drv]) == []
        assert not drv.health(1.0).ok
        dev.replug()
        assert len(_run(1.0, 3.0, [imu], [drv])) >= 100
        assert drv.health(3.0).ok
    finally:
        drv.close()
        dev.close()


def test_unknown_device_is_a_clear_error_at_start(tmp_path: Path) -> None:
    cfg_file = tmp_path / "mower.yaml"
    cfg_file.write_text("gnss:\n  port: /dev/does-not-exist-gnss\n", encoding="utf-8")
    cfg = load_config(cfg_file)
    g = cfg.gnss
    drv = GnssDriver(g)
    with pytest.raises(DeviceNotFoundError, match="/dev/does-not-exist-gnss.*gnss port"):
        drv.start(0.0)
    with pytest.raises(DeviceNotFoundError, match="imu"):
        ImuDriver(port="/dev/does-not-exist-imu").start(0.0)
    # Without must_exist it waits for the device instead (retrying, never raising).
    lazy = GnssDriver(port="/dev/does-not-exist-gnss", must_exist=False)
    lazy.start(0.0)
    assert lazy.poll(5.0) == [] and not lazy.health(5.0).ok
    # Bad values in the section are configuration errors naming the key.
    cfg_file.write_text("gnss:\n  baud: 0\nimu:\n  prot: /dev/x\n", encoding="utf-8")
    with pytest.raises(ConfigError) as exc:
        load_config(cfg_file)
    assert "gnss.baud" in str(exc.value) and "imu.prot" in str(exc.value)


def test_device_paths_published_for_the_sim_config(tmp_path: Path) -> None:
    gdev, idev = PtyDevice(), PtyDevice()
    try:
        f = write_device_paths(
            tmp_path / "devices.json", {"gnss": gdev.device_path, "imu": idev.device_path}
        )
        cfg_file = tmp_path / "sim.yaml"
        cfg_file.write_text(f"gnss:\n  port_file: {f}\nimu:\n  port_file: {f}\n", encoding="utf-8")
        cfg = load_config(cfg_file)
        gd = GnssDriver(cfg.gnss)
        idrv = ImuDriver(cfg.imu)
        gd.start(0.0)
        idrv.start(0.0)
        assert gd.reader.url == gdev.slave_path and idrv.reader.url == idev.slave_path
        gdev.write(render_gga(0.0, 36.2, 117.1, 4))
        assert len(gd.poll(0.1)) == 1
        gd.close()
        idrv.close()
        with pytest.raises(DeviceNotFoundError, match="no string entry"):
            GnssDriver(port_file=str(f), name="lidar").start(0.0)
    finally:
        gdev.close()
        idev.close()


def test_socket_url_on_loopback() -> None:
    srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    port = srv.getsockname()[1]
    payload = render_gga(0.0, 36.2, 117.1, 4) * 3
    done = threading.Event()
    opened = threading.Event()

    def serve() -> None:
        conn, _ = srv.accept()
        opened.wait(5.0)  # pyserial flushes the input buffer when it opens: send after that
        conn.sendall(payload)
        done.wait(5.0)
        conn.close()

    th = threading.Thread(target=serve, daemon=True)
    th.start()
    r = SerialReader("gnss", f"socket://127.0.0.1:{port}", NmeaStream())
    r.start(0.0)
    opened.set()
    got: list = []
    deadline = time.monotonic() + 5.0
    while len(got) < 3 and time.monotonic() < deadline:
        got += r.poll(time.monotonic())
        time.sleep(0.002)
    done.set()
    r.close()
    th.join(1.0)
    srv.close()
    assert len(got) == 3, (r.counters, r.codec.stats)


@pytest.mark.parametrize("heading", ["HDT", "THS", "KSXT"])
def test_emitter_epochs_and_degradations(heading: str) -> None:
    sched = (
        Degradation(1.0, 2.0, "rtk_float"),
        Degradation(2.0, 3.0, "single"),
        Degradation(3.0, 4.0, "no_fix"),
        Degradation(4.0, 5.0, "silent"),
    )
    em = GnssEmitter(GnssSimParams(heading=heading, schedule=sched))
    s = NmeaStream()
    msgs = s.feed(em.step(0.0, 6.0, _state(6.0)))
    assert dict(s.stats.fixes) == {4: 20, 5: 10, 1: 10}  # epochs 0.1-0.9 and 5.0-6.0 fixed
    assert s.stats.no_fix == 10 and not s.stats.rejects
    assert em.epochs == 50  # 60 epochs minus 10 silent
    heads = [m for m in msgs if isinstance(m, GnssHeading)]
    assert sum(h.valid for h in heads) == 20  # valid only while RTK fixed
    assert {h.source for h in heads} == {heading}
