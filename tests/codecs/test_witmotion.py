"""WitMotion codec: the protocol's example, round trips, resync, fuzz."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.witmotion import (
    ANGLE,
    WitMotionStream,
    encode_accel,
    encode_angle,
    encode_frame,
    encode_gyro,
    encode_quat,
    encode_sample,
)
from mower_base.messages import ImuSample

EXAMPLE = bytes.fromhex("55 53 00 00 00 00 00 40 00 00 E8")


def test_protocol_example_is_yaw_90_deg() -> None:
    s = WitMotionStream()
    out = s.feed(EXAMPLE)
    assert len(out) == 1
    roll, pitch, yaw = out[0].rpy_rad
    assert (roll, pitch) == (0.0, 0.0)
    assert yaw == pytest.approx(math.pi / 2, abs=1e-12)
    assert encode_angle((0.0, 0.0, math.pi / 2)) == EXAMPLE


def test_group_round_trip_in_si_units() -> None:
    sample = ImuSample(
        stamp_s=0.0,
        accel_mps2=(0.5, -1.25, 9.80665),
        gyro_radps=(0.01, -0.02, 0.3),
        rpy_rad=(0.02, -0.01, -2.5),
        quat_wxyz=(0.9, 0.1, -0.2, 0.3),
        temperature_c=31.5,
    )
    data = encode_sample(sample, with_quat=True)
    assert len(data) == 44
    s = WitMotionStream()
    (got,) = s.feed(data, stamp_s=2.0)
    assert got.stamp_s == 2.0
    for a, b in zip(got.accel_mps2, sample.accel_mps2, strict=True):
        assert a == pytest.approx(b, abs=16 * 9.81 / 32768)
    for a, b in zip(got.gyro_radps, sample.gyro_radps, strict=True):
        assert a == pytest.approx(b, abs=math.radians(2000) / 32768)
    for a, b in zip(got.rpy_rad, sample.rpy_rad, strict=True):
        assert a == pytest.approx(b, abs=math.pi / 32768)
    assert got.quat_wxyz is not None
    for a, b in zip(got.quat_wxyz, sample.quat_wxyz, strict=True):
        assert a == pytest.approx(b, abs=1 / 32768)
    assert got.temperature_c == pytest.approx(31.5)
    assert dict(s.stats.frames) == {0x51: 1, 0x52: 1, 0x59: 1, 0x53: 1}


def test_each_frame_encoder_matches_the_raw_layout() -> None:
    assert encode_gyro((math.radians(2000.0) * 0.5, 0.0, 0.0))[2:4] == (16384).to_bytes(2, "little")
    assert encode_accel((-16 * 9.80665 * 0.25, 0.0, 0.0), 0.0)[2:4] == (-8192).to_bytes(
        2, "little", signed=True
    )
    assert encode_quat((1.0, 0.0, 0.0, 0.0))[2:4] == (32767).to_bytes(2, "little")
    f = encode_frame(ANGLE, (1, 2, 3, 4))
    assert f[10] == sum(f[:10]) & 0xFF


def test_resync_after_bad_sum_and_junk() -> None:
    good = encode_angle((0.0, 0.0, 1.0))
    broken = bytearray(good)
    broken[5] ^= 0xFF
    s = WitMotionStream()
    out = s.feed(b"\x55\x55\x00" + bytes(broken) + good[:4])
    out += s.feed(good[4:] + good)
    assert len(out) == 2
    assert all(o.rpy_rad[2] == pytest.approx(1.0, abs=1e-4) for o in out)
    assert s.stats.bad_sum >= 1 and s.stats.samples == 2


def test_byte_by_byte_equals_whole() -> None:
    data = b"".join(
        encode_sample(ImuSample(0.0, (0.0, 0.0, 9.8), (0.0, 0.0, 0.01 * i), (0.0, 0.0, 0.1 * i)))
        for i in range(20)
    )
    a = WitMotionStream().feed(data)
    s = WitMotionStream()
    b = [x for i in range(len(data)) for x in s.feed(data[i : i + 1])]
    assert a == b and len(a) == 20


def test_emit_on_gyro() -> None:
    s = WitMotionStream(emit_on="gyro")
    out = s.feed(encode_gyro((0.0, 0.0, 0.5)) + encode_gyro((0.0, 0.0, 0.25)))
    assert [o.gyro_radps[2] for o in out] == pytest.approx([0.5, 0.25], abs=1e-3)


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=500))
def test_random_bytes_never_raise(data: bytes) -> None:
    s = WitMotionStream()
    s.feed(data)
    out = s.feed(b"\x00" * 11 + EXAMPLE)
    # A false frame starting in the junk reaches at most 10 bytes into the NULs: the example
    # that follows is always found.
    assert out and out[-1].rpy_rad[2] == pytest.approx(math.pi / 2)
