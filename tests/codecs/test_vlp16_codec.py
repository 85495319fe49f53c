"""VLP-16 codec: round trip, real captures, cross-check with velodyne-decoder, bad input, fuzz."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers import pcap, vlp16
from tests.datafiles import LIDAR_DIR

# real captures (tests/data/lidar/SOURCE.md); a missing one fails its tests
CAPTURE_2014 = LIDAR_DIR / "vlp16_2014_product0x21.pcap"
SINGLE = LIDAR_DIR / "vlp16_single_packet.pcap"
POSITION = LIDAR_DIR / "vlp16_position_packet.pcap"

ELEV = np.radians(np.array(vlp16.beam_table().elevation_deg))


def synthetic(n: int, *, seed: int = 0, mode: int = vlp16.ReturnMode.STRONGEST, empty=0.2):
    """n packets at 600 rpm with random distances (some no-returns); returns inputs and bytes."""
    rng = np.random.default_rng(seed)
    col_step = 2 if mode == vlp16.ReturnMode.DUAL else 1
    cols = np.arange(n * vlp16.BLOCKS_PER_PACKET) // col_step
    az = (123.45 + cols * 0.39813) % 360.0
    az = az.reshape(n, 12)
    dist = rng.uniform(0.3, 120.0, size=(n, 12, 32))
    dist[rng.random(dist.shape) < empty] = 0.0
    inten = rng.integers(0, 256, size=(n, 12, 32))
    stamp = 3_599_990_000 + np.arange(n) * (1327 if col_step == 1 else 664)  # crosses the hour
    payload = vlp16.encode_packets(az, dist, inten, stamp, mode)
    return az, dist, inten, stamp, payload


def test_layout_and_tables():
    assert vlp16.PACKET_DTYPE.itemsize == 1206
    bt = vlp16.beam_table("VLP16")
    # ring is the elevation rank: channel 0 (-15 deg) lowest, channel 15 (+15 deg) highest
    assert bt.ring[0] == 0 and bt.ring[15] == 15 and bt.ring[1] == 8 and bt.ring[14] == 7
    assert sorted(bt.ring.tolist()) == list(range(16))
    assert bt.vertical_offset_m[0] == pytest.approx(0.01123, abs=1e-4)
    assert bt.vertical_offset_m[15] == pytest.approx(-0.01123, abs=1e-4)
    t = vlp16.slot_time_offsets_s(dual=False)
    assert (
        t[0, 0] == 0.0
        and t[0, 16] == pytest.approx(55.296e-6)
        and t[11, 31] == pytest.approx(23 * 55.296e-6 + 15 * 2.304e-6)
    )


def test_round_trip_strongest_within_quantization():
    az, dist, inten, stamp, payload = synthetic(40)
    pts = vlp16.decode_packets(payload)
    assert len(payload) == 40 * 1206
    has = dist > 0
    assert len(pts) == int(has.sum())
    ref_az = vlp16.slot_azimuths_deg(np.rint(az * 100).astype(int) % 36000)[has]
    d = dist[has]
    ch = np.tile(np.arange(16), 2)[np.nonzero(has)[2]]
    assert np.abs(pts["distance_m"] - d).max() <= 0.001 + 2e-5  # half a 2 mm unit + float32
    daz = (pts["azimuth_deg"] - ref_az + 180) % 360 - 180
    assert np.abs(daz).max() < 0.001
    block_az = np.repeat(az.ravel(), 32)[has.ravel()]
    assert np.abs((pts["azimuth_deg"] - block_az + 180) % 360 - 180).max() < 0.45
    # xyz of the true point (unquantized distance, exact azimuth) within 2 mm
    a = np.radians(ref_az)
    x = d * np.cos(ELEV[ch]) * np.cos(a)
    y = -d * np.cos(ELEV[ch]) * np.sin(a)
    z = d * np.sin(ELEV[ch]) + vlp16.beam_table().vertical_offset_m[ch]
    err = np.sqrt((pts["x"] - x) ** 2 + (pts["y"] - y) ** 2 + (pts["z"] - z) ** 2)
    assert err.max() < 0.002
    assert np.array_equal(pts["intensity"], inten[has])
    assert np.array_equal(pts["ring"], vlp16.beam_table().ring[ch])
    assert np.all(pts["return_type"] == vlp16.RETURN_STRONGEST)
    # time: the stamps cross the top of the hour; time_s stays monotonic and correct
    k = np.nonzero(has)
    t_ref = (stamp[k[0]] - stamp[0]) * 1e-6 + vlp16.slot_time_offsets_s(False)[k[1], k[2]]
    assert np.abs(pts["time_s"] - t_ref).max() < 1e-9
    assert np.all(np.diff(pts["time_s"]) > 0)


def test_round_trip_last_and_forced_mode():
    _, dist, _, _, payload = synthetic(5, mode=vlp16.ReturnMode.LAST)
    pts = vlp16.decode_packets(payload)
    assert len(pts) == int((dist > 0).sum()) and np.all(pts["return_type"] == vlp16.RETURN_LAST)
    forced = vlp16.decode_packets(payload, return_mode="strongest")
    assert np.all(forced["return_type"] == vlp16.RETURN_STRONGEST)


def test_dual_return_pairs_and_dedup():
    rng = np.random.default_rng(3)
    n = 6
    az = ((10.0 + (np.arange(n * 12) // 2) * 0.39813) % 360).reshape(n, 12)
    dist = rng.uniform(1, 50, size=(n, 12, 32))
    dist[:, 1::2, :] = dist[:, 0::2, :]  # strongest == last everywhere ...
    dist[:, 1::2, :8] += 3.0  # ... except slots 0..7: a distinct strongest return
    dist[:, 0::2, 30:] = 0.0  # and no return at all in slots 30, 31
    dist[:, 1::2, 30:] = 0.0
    payload = vlp16.encode_packets(az, dist, np.full(dist.shape, 7), np.arange(n) * 664, 0x39)
    pts = vlp16.decode_packets(payload)
    # per column pair: 30 returns from the even block, 8 extra strongest from the odd block
    assert len(pts) == n * 6 * (30 + 8)
    rt = pts["return_type"]
    assert np.count_nonzero(rt == vlp16.RETURN_BOTH) == n * 6 * 22
    assert np.count_nonzero(rt == vlp16.RETURN_LAST) == n * 6 * 8
    assert np.count_nonzero(rt == vlp16.RETURN_STRONGEST) == n * 6 * 8
    # dual timing: a block pair shares the firing time; 12 blocks span 6 columns
    assert pts["time_s"].max() == pytest.approx(
        (n - 1) * 664e-6 + 11 * 55.296e-6 + 13 * 2.304e-6, abs=1e-9
    )


def test_product_byte_mismatch_is_counted_not_fatal():
    _, dist, _, _, payload = synthetic(3)
    other = bytearray(payload)
    for i in range(3):
        other[i * 1206 + 1205] = 0x21
    stats: dict[str, int] = {}
    pts = vlp16.decode_packets(bytes(other), model="VLP16", stats=stats)
    assert stats == {"product_mismatch": 3}
    assert len(pts) == int((dist > 0).sum())
    stats2: dict[str, int] = {}
    vlp16.decode_packets(payload, stats=stats2)
    assert stats2 == {}


def test_uint8_array_input_equals_bytes_input():
    *_, payload = synthetic(4)
    arr = np.frombuffer(payload, np.uint8).reshape(4, 1206)
    assert np.array_equal(vlp16.decode_packets(arr), vlp16.decode_packets(payload))
    assert len(vlp16.decode_packets(b"")) == 0


# ---------------------------------------------------------------- real captures


def test_2014_capture_counts_rings_ranges():
    recs = pcap.read_udp(CAPTURE_2014)
    data = [r for r in recs if r.dst_port == 2368]
    pos = [r for r in recs if r.dst_port == 8308]
    assert len(recs) == 100 and len(data) == 84 and len(pos) == 16
    assert all(len(r.payload) == 1206 for r in data) and all(len(r.payload) == 512 for r in pos)
    payload = b"".join(r.payload for r in data)
    rec = vlp16.packet_view(vlp16.as_packet_array(payload))
    assert set(rec["product_id"].tolist()) == {0x21} and set(rec["return_mode"].tolist()) == {0x37}
    assert set(np.diff(rec["stamp_us"].astype(int)).tolist()) <= {1327, 1328}  # VLP-16 timing
    stats: dict[str, int] = {}
    pts = vlp16.decode_packets(payload, model="VLP16", stats=stats)
    assert stats["product_mismatch"] == 84
    assert len(pts) == 19579
    assert set(np.unique(pts["ring"]).tolist()) == set(range(16))
    assert 0.5 < pts["distance_m"].min() and pts["distance_m"].max() < 120.0
    assert 3.0 < np.median(pts["distance_m"]) < 30.0
    # ring 0 (the -15 deg beam) sees the ground about 1-2 m below the sensor
    z0 = pts["z"][(pts["ring"] == 0) & (pts["distance_m"] < 10)]
    assert -2.5 < np.median(z0) < -0.5
    assert pts["time_s"].max() == pytest.approx(83 * 1327.1e-6 + 1.327e-3, abs=3e-4)
    for r in pos:
        p = vlp16.decode_position_packet(r.payload)
        assert p.nmea == "" and p.pps == vlp16.PpsState.ABSENT
        assert 332_900_000 < p.stamp_us < 333_100_000


def test_single_packet_and_position_packet():
    (rec,) = pcap.read_udp(SINGLE)
    pts = vlp16.decode_packets(rec.payload)
    assert len(pts) == 260 and rec.payload[1205] == 0x22
    assert pts["azimuth_deg"][0] == pytest.approx(229.70, abs=1e-4)
    (prec,) = pcap.read_udp(POSITION)
    p = vlp16.decode_position_packet(prec.payload)
    assert p.pps == vlp16.PpsState.LOCKED
    assert p.nmea == "$GPRMC,214106,A,3707.8178,N,12139.2690,W,010.3,188.2,230715,013.8,E,D*05"
    assert p.stamp_us == 0x930D1D33
    # encode/decode of position packets
    again = vlp16.decode_position_packet(vlp16.encode_position_packet(p.stamp_us, 2, p.nmea))
    assert again == p


# ---------------------------------------------------------------- independent decoder


def _velodyne_decoder_points(payloads: list[bytes]) -> np.ndarray:
    vd = pytest.importorskip("velodyne_decoder")
    dec = vd.StreamDecoder(vd.Config(model=vd.Model.VLP16))
    clouds = []
    for i, p in enumerate(payloads):
        r = dec.decode(1000.0 + i * 1.327e-3, p)
        if r is not None:
            clouds.append(r[1])
    r = dec.finish()
    if r is not None:
        clouds.append(r[1])
    return np.concatenate(clouds)


def _cross_check(payloads: list[bytes]) -> int:
    """Our points vs velodyne-decoder's, in the same order; returns the number compared."""
    ref = _velodyne_decoder_points(payloads)
    pts = vlp16.decode_packets(b"".join(payloads), model="VLP16")
    pts = pts[pts["distance_m"] >= 0.1]  # velodyne-decoder's default min_range
    assert len(pts) == len(ref)
    # velodyne-decoder rounds each interpolated azimuth to its 0.01-deg table: compare our
    # points with that rounding re-applied (exact), and our unrounded azimuth within 0.0051 deg
    a = np.radians(np.round(pts["azimuth_deg"].astype(np.float64) * 100.0) % 36000 / 100.0)
    h = pts["distance_m"] * np.cos(ELEV[pts["channel"]])
    x, y = h * np.cos(a), -h * np.sin(a)
    err = np.sqrt((x - ref[:, 0]) ** 2 + (y - ref[:, 1]) ** 2 + (pts["z"] - ref[:, 2]) ** 2)
    near_tie = np.abs((pts["azimuth_deg"] * 100.0) % 1.0 - 0.5) < 0.01  # float32 vs float ties
    assert np.percentile(err[~near_tie], 100) < 0.002
    ref_az = np.degrees(np.arctan2(-ref[:, 1], ref[:, 0])) % 360.0
    assert np.abs((pts["azimuth_deg"] - ref_az + 180) % 360 - 180).max() < 0.0051 + 1e-4
    assert np.abs(np.hypot(pts["x"], pts["y"]) - np.hypot(ref[:, 0], ref[:, 1])).max() < 0.002
    assert np.abs(pts["z"] - ref[:, 2]).max() < 0.002
    assert np.array_equal(pts["ring"], ref[:, 6].astype(int))
    assert np.array_equal(pts["intensity"], ref[:, 3].astype(int))
    return len(pts)


def test_cross_check_real_captures_with_velodyne_decoder():
    (single,) = pcap.read_udp(SINGLE)
    assert _cross_check([single.payload]) == 260
    # velodyne-decoder refuses the 0x21 product byte for a VLP-16 config: patch it to 0x22 in
    # this test's copy (the geometry is VLP-16; our decoder decodes the original bytes as is)
    data = [bytearray(r.payload) for r in pcap.read_udp(CAPTURE_2014) if r.dst_port == 2368]
    for p in data:
        p[1205] = 0x22
    assert _cross_check([bytes(p) for p in data]) == 19579


def test_cross_check_synthetic_packets_with_velodyne_decoder():
    *_, payload = synthetic(80, seed=5)
    packets = [payload[i : i + 1206] for i in range(0, len(payload), 1206)]
    assert _cross_check(packets) > 80 * 300


# ---------------------------------------------------------------- bad input


def test_bad_sizes_and_flags_raise_typed_errors_or_are_counted():
    *_, payload = synthetic(3)
    with pytest.raises(vlp16.FrameError):
        vlp16.decode_packets(payload[:-1])  # truncated
    with pytest.raises(vlp16.FrameError):
        vlp16.decode_packets(payload + b"\0")  # oversized
    with pytest.raises(vlp16.FrameError):
        vlp16.decode_packets(np.zeros((2, 1206), dtype=np.int16))
    bad = bytearray(payload)
    bad[1206 + 500] = 0x00  # block 5 of packet 1: flag FF EE -> 00 EE
    with pytest.raises(vlp16.FrameError):
        vlp16.decode_packets(bytes(bad))
    stats: dict[str, int] = {}
    pts = vlp16.decode_packets(bytes(bad), strict=False, stats=stats)
    assert stats == {"bad_flag": 1}
    good = vlp16.decode_packets(payload)
    assert len(pts) == len(good) - np.count_nonzero(
        (good["time_s"] >= 1.327e-3 - 1e-7) & (good["time_s"] < 2 * 1.327e-3 - 1e-7)
    )
    bad2 = bytearray(payload)
    bad2[1204] = 0x55  # unknown return mode
    stats = {}
    vlp16.decode_packets(bytes(bad2), strict=False, stats=stats)
    assert stats == {"bad_mode": 1}
    with pytest.raises(vlp16.FrameError):
        vlp16.decode_position_packet(b"\0" * 511)


@settings(max_examples=150, deadline=None)
@given(st.binary(min_size=0, max_size=3 * 1206 + 7))
def test_fuzz_random_bytes_never_crash(data: bytes):
    try:
        pts = vlp16.decode_packets(data)
    except vlp16.FrameError:
        return
    assert np.all(np.isfinite(pts["x"])) and np.all(pts["ring"] < 16)


@settings(max_examples=150, deadline=None)
@given(st.lists(st.binary(min_size=1206, max_size=1206), min_size=1, max_size=4), st.booleans())
def test_fuzz_flagged_random_packets_decode(packets: list[bytes], dual: bool):
    fixed = []
    for p in packets:
        b = bytearray(p)
        for k in range(12):
            b[100 * k : 100 * k + 2] = b"\xff\xee"
            b[100 * k + 3] %= 0x8C  # azimuth < 36000
        fixed.append(bytes(b))
    stats: dict[str, int] = {}
    pts = vlp16.decode_packets(b"".join(fixed), 0x39 if dual else None, strict=False, stats=stats)
    for name in ("x", "y", "z", "azimuth_deg", "time_s"):
        assert np.all(np.isfinite(pts[name]))
    assert np.all((pts["azimuth_deg"] >= 0) & (pts["azimuth_deg"] < 360))
    assert np.all(pts["distance_m"] <= 65535 * 0.002 + 1e-3)
    assert len(pts) <= 384 * len(fixed)


def test_concat_and_select_points_equal_numpys_structured_copies():
    *_, payload = synthetic(6, seed=5)
    pts = vlp16.decode_packets(payload)
    parts = [pts[:100], pts[100:100], pts[100:1500], pts[1500:]]
    joined = vlp16.concat_points(parts)
    assert joined.dtype == vlp16.POINT_DTYPE and np.array_equal(joined, np.concatenate(parts))
    assert len(vlp16.concat_points([])) == 0
    mask = pts["distance_m"] > 40.0
    assert 0 < mask.sum() < len(pts)
    assert np.array_equal(vlp16.select_points(pts, mask), pts[mask])
    strided = pts[::3]  # not contiguous: copied first
    assert np.array_equal(
        vlp16.select_points(strided, strided["ring"] < 4), strided[strided["ring"] < 4]
    )
    assert len(vlp16.select_points(pts, np.zeros(len(pts), bool))) == 0
    with pytest.raises(TypeError, match="decoded points"):
        vlp16.concat_points([pts, np.zeros(3, dtype=[("x", "<f4")])])
