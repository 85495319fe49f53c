"""RTCM 3 framing (drivers/rtcm3.py): CRC-24Q, resynchronisation, counts, and the builders
checked against pyrtcm, an independent decoder."""

from __future__ import annotations

import random

import pytest
from pyrtcm import RTCMReader

from drivers import rtcm3
from drivers.rtcm3 import MsmSatellite, Rtcm3Stream, crc24q, frame, msg_1005, msg_msm7

# A 1005 frame (station 2003) as a base station sends it; pyrtcm decodes it to the same fields.
KNOWN_1005 = bytes.fromhex("d300133ed7d30202980edeef34b4bd62ac0941986f33360b98")

SATS = tuple(
    MsmSatellite(i, 20_000_000 + i * 123_456.789, -300.1234 + i * 50.5, (45.0, 38.5))
    for i in (3, 7, 12, 21)
)


def test_crc24q_check_value_and_known_frame():
    # the catalogue's check value of CRC-24/LTE-A (the same polynomial, init 0): "123456789"
    assert crc24q(b"123456789") == 0xCDE703
    assert crc24q(KNOWN_1005[:-3]) == int.from_bytes(KNOWN_1005[-3:], "big")
    s = Rtcm3Stream()
    assert s.feed(KNOWN_1005) == [KNOWN_1005]
    assert s.stats.frames == {1005: 1}


def test_1005_builder_against_pyrtcm():
    f = frame(msg_1005(2003, (1114104.5999, -4850729.7108, 3975521.4643)))
    m = RTCMReader.parse(f)
    assert m.identity == "1005" and m.DF003 == 2003
    assert m.DF025 == pytest.approx(1114104.5999, abs=1e-4)
    assert m.DF026 == pytest.approx(-4850729.7108, abs=1e-4)
    assert m.DF027 == pytest.approx(3975521.4643, abs=1e-4)
    # our 1005 carries the GPS and GLONASS bits; the known one only GPS: otherwise the same
    assert f[:5] == KNOWN_1005[:5]


@pytest.mark.parametrize("message", [1077, 1087])
def test_msm7_builder_against_pyrtcm(message):
    f = frame(msg_msm7(message, 2003, 345_000_000, SATS, (2, 16)))
    m = RTCMReader.parse(f)
    assert int(m.identity) == message
    assert m.NSat == 4 and m.NSig == 2 and m.NCell == 8
    ms_m = rtcm3.SPEED_OF_LIGHT_MPS / 1000.0
    for k, s in enumerate(SATS, start=1):
        assert int(getattr(m, f"PRN_{k:02d}")) == s.sat_id
        rough = getattr(m, f"DF397_{k:02d}") + getattr(m, f"DF398_{k:02d}")
        for j in (2 * k - 1, 2 * k):
            fine = getattr(m, f"DF405_{j:02d}")
            assert (rough + fine) * ms_m == pytest.approx(s.range_m, abs=0.01)
            rate = getattr(m, f"DF399_{k:02d}") + getattr(m, f"DF404_{j:02d}")
            assert rate == pytest.approx(s.range_rate_mps, abs=1e-3)
        assert getattr(m, f"DF408_{2 * k - 1:02d}") == 45.0
        assert getattr(m, f"DF408_{2 * k:02d}") == 38.5


def test_lock_time_indicator_round_trip():
    for ms in (0, 63, 64, 127, 1000, 60_000, 937_000):
        i = rtcm3._lock_indicator(ms)
        assert rtcm3.lock_time_ms(i) <= ms < rtcm3.lock_time_ms(i + 1)


def test_frame_refuses_an_oversize_payload():
    with pytest.raises(ValueError, match="exceeds 1023"):
        frame(b"\x00" * 1024)


def _frames() -> list[bytes]:
    return [
        frame(msg_1005(7, (4e6, 1e6, 4.8e6))),
        frame(msg_msm7(1077, 7, 1000, SATS, (2,))),
        frame(msg_msm7(1087, 7, 1000, SATS[:2], (2,))),
        frame(bytes.fromhex("4ce0") + b"\x00" * 6),  # 1230, GLONASS biases (a short one)
    ]


def test_stream_any_chunking_gives_the_same_frames():
    data = b"".join(_frames()) * 3
    rng = random.Random(5)
    for _ in range(20):
        s, out, pos = Rtcm3Stream(), [], 0
        while pos < len(data):
            k = rng.randint(1, 200)
            out += s.feed(data[pos : pos + k])
            pos += k
        assert out == _frames() * 3
        assert s.stats.frames == {1005: 3, 1077: 3, 1087: 3, 1230: 3}
        assert s.stats.garbage_bytes == 0 and not s.stats.rejects
        assert s.pending_bytes == 0


def test_stream_resyncs_after_garbage_and_counts_each_reason():
    good = _frames()
    bad_crc = bytearray(good[1])
    bad_crc[10] ^= 0x40
    reserved = bytes((0xD3, 0x04, 0x10)) + b"\x11" * 4  # reserved bits set: not a frame
    noise = b"\x00\x01NMEA?\xff" * 3
    s = Rtcm3Stream()
    out = s.feed(noise + good[0] + bytes(bad_crc) + reserved + good[2] + frame(b"\x3e") + good[3])
    assert out == [good[0], good[2], good[3]]
    assert s.stats.frames == {1005: 1, 1087: 1, 1230: 1}
    assert s.stats.rejects == {"bad_crc": 1, "oversize": 1, "empty": 1}
    # every byte that was in no good frame is garbage: the noise, the bad frame, the
    # reserved-bit candidate (the empty frame's bytes are a frame, refused by reason only)
    assert s.stats.garbage_bytes == len(noise) + len(bad_crc) + len(reserved)
    c = s.stats.as_counters()
    assert c["rtcm_frames"] == 3 and c["rtcm_reject_bad_crc"] == 1 and c["rtcm_1005"] == 1


def test_stream_max_payload_refuses_longer_frames_and_finds_the_next():
    big = frame(b"\x3e\xd0" + b"\x00" * 300)
    small = frame(msg_1005(1, (1.0, 2.0, 3.0)))
    s = Rtcm3Stream(max_payload=100)
    assert s.feed(big + small) == [small]
    assert s.stats.rejects["oversize"] == 1


def test_stream_random_bytes_never_raise_and_keep_at_most_one_frame():
    rng = random.Random(11)
    s = Rtcm3Stream()
    for _ in range(200):
        s.feed(bytes(rng.getrandbits(8) for _ in range(rng.randint(0, 300))))
        assert s.pending_bytes < rtcm3.MAX_FRAME
    good = _frames()[0]
    # after any garbage, a run of good frames is found again (one may be eaten by a
    # pending candidate that happened to look like a long frame: at most MAX_FRAME bytes)
    out = s.feed(good * 10)
    assert out and set(out) == {good}
