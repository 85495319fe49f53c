"""The GNSS driver writes RTCM 3 corrections to the receiver's port (drivers/gnss.py): only
good frames, whole, without blocking, interleaved with the NMEA it reads; the correction age."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from drivers.gnss import GnssDriver
from drivers.rtcm3 import Rtcm3Stream, frame, msg_1005
from mower_base.messages import GnssFix
from sim_hw.gnss_emitter import GnssEmitter, GnssSimParams
from sim_hw.pty_device import PtyDevice
from sim_hw.state import TrueState

F1005 = frame(msg_1005(11, (4.0e6, 1.0e6, 4.8e6)))
BIG = frame(bytes.fromhex("43c0") + bytes(range(256)) * 3)  # a 1084-like frame of 771 bytes


def _bad(f: bytes) -> bytes:
    b = bytearray(f)
    b[6] ^= 1
    return bytes(b)


def test_good_frames_reach_the_receiver_interleaved_with_nmea():
    dev = PtyDevice()
    emitter = GnssEmitter(GnssSimParams(), dev)
    gd = GnssDriver(port=dev.device_path)
    gd.start(0.0)
    st = TrueState(0.0, 0.0, 0.0, 0.0, 0.0)
    received, fixes = Rtcm3Stream(), []
    try:
        assert math.isinf(gd.correction_age_s(0.0))
        for k in range(50):
            t = (k + 1) * 0.02
            emitter.step(t - 0.02, t, st)
            if k % 10 == 0:  # 5 Hz of corrections: one good, one corrupt, garbage, one good
                gd.send_rtcm(F1005[:7], t)
                gd.send_rtcm(F1005[7:] + _bad(BIG) + b"\x00garbage" + BIG, t)
            fixes += [m for m in gd.poll(t) if isinstance(m, GnssFix)]
            received.feed(dev.read())
        assert len(fixes) == 10 and all(f.quality == 4 for f in fixes)
        assert received.stats.frames == {1005: 5, 1084: 5}
        assert received.stats.garbage_bytes == 0 and not received.stats.rejects
        h = gd.health(1.0)
        assert h.counters["rtcm_1005"] == 5 and h.counters["rtcm_1084"] == 5
        assert h.counters["rtcm_reject_bad_crc"] == 1 * 5
        assert h.counters["rtcm_written"] == 10 and h.counters["tx_dropped_bytes"] == 0
        # the last pair went out in the poll at t = 0.82
        assert gd.correction_age_s(1.0) == pytest.approx(h.counters["correction_age_ms"] / 1000)
        assert 0.17 < gd.correction_age_s(1.0) < 0.19
        assert "corrections 0.2 s old" in h.detail
    finally:
        gd.close()
        dev.close()


def test_a_receiver_that_does_not_read_makes_the_buffer_drop_whole_frames():
    dev = PtyDevice()
    gd = GnssDriver(port=dev.device_path)
    gd.start(0.0)
    try:
        gd.reader.tx_max_bytes = 4 * len(BIG)
        sent = 0
        for k in range(400):  # nobody reads the master: the pty fills, then the buffer
            sent += gd.send_rtcm(BIG, k * 0.02)
            gd.poll(k * 0.02)  # never blocks
        tx = gd.reader.tx_counters
        assert tx["tx_dropped_chunks"] == 400 - sent > 0
        assert tx["tx_dropped_bytes"] == (400 - sent) * len(BIG)
        assert gd.reader.tx_pending_bytes <= gd.reader.tx_max_bytes
        # what did reach the pty is whole frames, in order
        got = Rtcm3Stream()
        data = b""
        while chunk := dev.read():
            data += chunk
        frames = got.feed(data)
        assert frames and set(frames) == {BIG} and not got.stats.rejects
        assert len(frames) == gd.rtcm_written
    finally:
        gd.close()
        dev.close()


def test_a_reopened_port_drops_what_was_queued_and_goes_on(tmp_path: Path):
    link = tmp_path / "gnss"
    dev = PtyDevice(link_path=link)
    gd = GnssDriver(port=str(link))
    gd.start(0.0)
    try:
        gd.reader.tx_max_bytes = 64 * len(BIG)
        for _ in range(30):
            gd.send_rtcm(BIG, 0.0)  # more than the pty takes: some stay queued
        gd.poll(0.0)
        assert gd.reader.tx_pending_bytes > 0
        dev.unplug()
        for k in range(1, 10):
            gd.poll(k * 0.02)  # the read fails: the port is lost, its queue dropped
        assert gd.reader.counters["disconnects"] == 1
        assert gd.reader.tx_pending_bytes == 0
        assert gd.send_rtcm(F1005, 0.2) == 0  # closed: dropped, counted
        dev.replug()
        t = 0.2
        while not gd.reader.is_open and t < 5.0:
            t += 0.02
            gd.poll(t)
        assert gd.reader.is_open
        assert gd.send_rtcm(F1005, t) == 1
        gd.poll(t + 0.02)
        got = Rtcm3Stream()
        assert got.feed(dev.read()) == [F1005]
        assert gd.correction_age_s(t + 0.02) == 0.0
    finally:
        gd.close()
        dev.close()
