"""The NTRIP client (drivers/ntrip.py) against the simulated caster (sim_hw/ntrip_caster.py)
over real TCP on 127.0.0.1: NTRIP 1 and 2, GGA back to the caster, and each failure with
its one log line, its count and a reconnect with backoff."""

from __future__ import annotations

import logging
import time

import pytest

from drivers.ntrip import Dechunker, NtripClient, NtripFailure
from drivers.ntrip_config import NtripConfig, parse_caster_url
from drivers.rtcm3 import Rtcm3Stream
from mower_base.messages import GnssFix
from sim_hw.ntrip_caster import SimCaster

FAST = dict(read_timeout_s=0.6, connect_timeout_s=1.0, backoff_min_s=0.1, backoff_max_s=0.4)
FIX = GnssFix(stamp_s=0.0, lat_deg=36.2, lon_deg=117.1, alt_m=150.0, quality=4, num_sats=18)


def _wait(cond, timeout_s: float = 5.0) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.01)
    return False


@pytest.fixture
def caster():
    c = SimCaster(users={"mower": "secret"}, seed=3)
    c.start(rate_hz=10.0)  # the client's read timeout is 0.6 s
    yield c
    c.close()


def _client(url: str, password: str = "secret", **kw) -> NtripClient:
    return NtripClient(NtripConfig(url=url, **{**FAST, **kw}), password)


@pytest.mark.parametrize("version", [1, 2])
def test_streams_good_frames_and_sends_gga(caster, version):
    cl = _client(caster.url(), version=version, gga_period_s=0.2)
    cl.offer_fix(FIX)
    cl.start()
    try:
        got = Rtcm3Stream()
        assert _wait(lambda: got.feed(cl.take()) is not None and got.stats.frames[1087] >= 2)
        assert got.stats.frames[1005] >= 2 and got.stats.frames[1077] >= 2
        assert not got.stats.rejects and got.stats.garbage_bytes == 0
        assert caster.answers == {f"streaming_v{version}": 1}
        assert _wait(lambda: caster.gga_received >= 2)
        assert caster.last_gga.startswith(b"$GPGGA,") and b",3612.0000" in caster.last_gga
        h = cl.health()
        assert h.ok and h.detail == "streaming" and h.counters["connects"] == 1
    finally:
        cl.close()


def _failure(cl: NtripClient, word: str, n: int = 2) -> None:
    cl.start()
    assert _wait(lambda: cl.failures[word] >= n), dict(cl.failures)


def _log_lines(caplog, word_in: str) -> list[str]:
    return [r.getMessage() for r in caplog.records if word_in in r.getMessage()]


def test_unreachable_caster_backs_off(caplog):
    c = SimCaster()
    url = c.url()
    c.close()  # nothing listens on its port now
    cl = _client(url)
    caplog.set_level(logging.WARNING, logger="drivers.ntrip")
    try:
        _failure(cl, "unreachable", 3)
        lines = _log_lines(caplog, "caster unreachable")
        assert len(lines) >= 3 and "Connection refused" in lines[0]
        # the waits double: 0.1, 0.2, 0.4, then at most 0.4
        assert "reconnecting in 0.1 s" in lines[0] and "reconnecting in 0.2 s" in lines[1]
        assert "reconnecting in 0.4 s" in lines[2]
        assert not cl.health().ok and "unreachable" in cl.health().detail
    finally:
        cl.close()


@pytest.mark.parametrize("version", [1, 2])
def test_wrong_password_is_401(caster, caplog, version):
    caplog.set_level(logging.WARNING, logger="drivers.ntrip")
    cl = _client(caster.url(), password="wrong", version=version)
    try:
        _failure(cl, "unauthorized")
        (line, *_) = _log_lines(caplog, "401")
        assert "401 Unauthorized for user 'mower'" in line and "password_file" in line
        assert caster.answers["unauthorized"] >= 2 and cl.take() == b""
    finally:
        cl.close()


@pytest.mark.parametrize(
    ("version", "table", "said"),
    [(1, False, "source table"), (2, False, "404"), (2, True, "the source table")],
)
def test_unknown_mountpoint(caster, caplog, version, table, said):
    caster.sourcetable_v2 = table
    caplog.set_level(logging.WARNING, logger="drivers.ntrip")
    cl = _client(caster.url(mountpoint="NOPE"), version=version)
    try:
        _failure(cl, "unknown_mountpoint")
        (line, *_) = _log_lines(caplog, "no mountpoint 'NOPE'")
        assert said in line
    finally:
        cl.close()


def test_a_stream_that_stops_reconnects(caster, caplog):
    caplog.set_level(logging.INFO, logger="drivers.ntrip")
    cl = _client(caster.url())
    cl.start()
    try:
        assert _wait(lambda: cl.counters["frames"] >= 3)
        caster.silent = True
        assert _wait(lambda: cl.failures["stream_stopped"] >= 1)
        assert _wait(lambda: _log_lines(caplog, "stream stopped"))  # logged after the count
        (line,) = _log_lines(caplog, "stream stopped")[:1]
        assert "no data for 0.6 s" in line or "no data for 0.7 s" in line
        # the session had delivered frames: the next try comes after the shortest wait
        assert "reconnecting in 0.1 s" in line
        caster.silent = False
        n = cl.counters["frames"]
        assert _wait(lambda: cl.counters["frames"] > n + 3)
        assert cl.counters["connects"] >= 2 and cl.health().ok
    finally:
        cl.close()


def test_garbage_on_the_stream_passes_nothing_and_reconnects(caster, caplog):
    caplog.set_level(logging.WARNING, logger="drivers.ntrip")
    cl = _client(caster.url())
    cl.start()
    try:
        assert _wait(lambda: cl.counters["frames"] >= 3)
        cl.take()
        caster.garbage = True
        assert _wait(lambda: cl.failures["garbage"] >= 1)
        # the client thread counts the failure, then logs it: wait for the line too
        assert _wait(lambda: _log_lines(caplog, "garbage on the stream"))
        (line, *_) = _log_lines(caplog, "garbage on the stream")
        assert "no good RTCM3 frame for 0.6 s" in line or "for 0.7 s" in line
        got = Rtcm3Stream()
        got.feed(cl.take())
        assert not got.stats.rejects and got.stats.garbage_bytes == 0  # only good frames
    finally:
        cl.close()


def test_caster_down_and_back_up(caster, caplog):
    caplog.set_level(logging.WARNING, logger="drivers.ntrip")
    cl = _client(caster.url())
    cl.start()
    try:
        assert _wait(lambda: cl.counters["frames"] >= 3)
        caster.stop()
        assert _wait(lambda: cl.failures["unreachable"] >= 2)
        assert _log_lines(caplog, "the caster closed the stream")
        caster.restart()
        n = cl.counters["frames"]
        assert _wait(lambda: cl.counters["frames"] > n + 2)
        assert cl.health().ok
    finally:
        cl.close()


def test_close_is_prompt_whatever_the_state(caster):
    for url in (caster.url(), caster.url(mountpoint="NOPE")):
        cl = _client(url, backoff_min_s=30.0, backoff_max_s=30.0)
        cl.start()
        time.sleep(0.3)
        t0 = time.monotonic()
        cl.close()
        assert time.monotonic() - t0 < 1.0 and cl.state == "closed"


def test_dechunker_any_split_and_bad_size():
    body = b"5\r\nhello\r\n3;ext\r\nabc\r\n0\r\n\r\n"
    for cut in range(1, len(body)):
        d = Dechunker()
        assert d.feed(body[:cut]) + d.feed(body[cut:]) == b"helloabc" and d.done
    with pytest.raises(NtripFailure, match="bad chunk size"):
        Dechunker().feed(b"zz\r\n")


def test_caster_urls():
    u = parse_caster_url("ntrip://mower1@caster.example:2102/MOUNT1")
    assert (u.host, u.port, u.username, u.mountpoint) == (
        "caster.example",
        2102,
        "mower1",
        "MOUNT1",
    )
    assert parse_caster_url("ntrip://127.0.0.1/M").port == 2101
    for bad, why in [
        ("http://h/M", "scheme"),
        ("ntrip://u:pw@h/M", "no password"),
        ("ntrip://h", "one mountpoint"),
        ("ntrip://h/a/b", "one mountpoint"),
        ("ntrip:///M", "no host"),
    ]:
        with pytest.raises(ValueError, match=why):
            parse_caster_url(bad)
    with pytest.raises(ValueError, match="url: the scheme"):
        NtripConfig(url="http://h/M")
