"""NMEA stream decoder: real receiver logs (counts verified by hand), framing, renderers."""

from __future__ import annotations

import math
import random
from pathlib import Path

import pynmea2
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.nmea import (
    NmeaStream,
    frame,
    render_gga,
    render_gst,
    render_hdt,
    render_ksxt,
    render_rmc,
    render_ths,
)
from mower_base.messages import GnssFix, GnssHeading, GnssVelocity
from tests.datafiles import NMEA_DIR

LOGS = NMEA_DIR  # gpsd's regression captures (tests/data/nmea/SOURCE.md, BSD-2-Clause)


def receiver_bytes(path: Path) -> bytes:
    """The log as the receiver sent it: gpsd's '#' comment header lines removed (as gpsd does)."""
    raw = path.read_bytes()
    return b"".join(ln for ln in raw.splitlines(keepends=True) if not ln.startswith(b"#"))


# Counted by hand: grep/awk for GGA quality fields and a throwaway regex tokenizer with its own
# XOR checksum check (not this package's code). fixes: emitted GnssFix by GGA quality; no_fix:
# GGA without a position; headings valid/invalid by source; velocities by source; rejects.
EXPECTED = {
    "firefly-II.log": dict(
        fixes={}, no_fix=0, headings={}, velocities={"RMC": 23}, rejects={"bad_checksum": 23}
    ),
    "gp-320fw-2019-04-07-coldboot.log": dict(
        fixes={1: 2},
        no_fix=8,
        headings={},
        velocities={"RMC": 1, "VTG": 2},
        rejects={"bad_checksum": 33, "no_checksum": 8},
    ),
    "isync.log": dict(
        fixes={2: 12},
        no_fix=0,
        headings={},
        velocities={"RMC": 12, "VTG": 12},
        rejects={"no_checksum": 1},
    ),
    "nmea-rtk.log": dict(
        fixes={2: 104, 4: 18}, no_fix=0, headings={}, velocities={"RMC": 122}, rejects={}
    ),
    "polarx2.log": dict(
        fixes={1: 5}, no_fix=0, headings={}, velocities={"RMC": 5, "VTG": 5}, rejects={}
    ),
    "rst39.log": dict(
        fixes={2: 40}, no_fix=0, headings={"HDT": 4}, velocities={"RMC": 4}, rejects={}
    ),
    "skytraq-PX1172RH_DS.log": dict(
        fixes={5: 9},
        no_fix=0,
        headings={"THS": 9, "HDT": 9},
        velocities={"RMC": 9, "VTG": 9},
        rejects={},
    ),
    "skytraq-dgps.log": dict(
        fixes={2: 96}, no_fix=0, headings={}, velocities={"RMC": 96, "VTG": 96}, rejects={}
    ),
    "skytraq.log": dict(fixes={}, no_fix=17, headings={}, velocities={}, rejects={}),
    "ublox-f9p-hpnmea.log": dict(
        fixes={2: 9}, no_fix=0, headings={}, velocities={"RMC": 9, "VTG": 9}, rejects={}
    ),
    "ublox-zed-f9p-nmea.log": dict(
        fixes={1: 29}, no_fix=0, headings={}, velocities={"RMC": 29, "VTG": 29}, rejects={}
    ),
    "unicore-um621.log": dict(
        fixes={1: 16}, no_fix=4, headings={}, velocities={"RMC": 16}, rejects={}
    ),
}


def test_every_log_is_covered() -> None:
    assert sorted(p.name for p in LOGS.glob("*.log")) == sorted(EXPECTED)


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_log_counts(name: str) -> None:
    exp = EXPECTED[name]
    s = NmeaStream()
    msgs = s.feed(receiver_bytes(LOGS / name), stamp_s=1.0)
    st_ = s.stats
    assert dict(st_.fixes) == exp["fixes"]
    assert st_.no_fix == exp["no_fix"]
    assert dict(st_.headings) == exp["headings"]
    assert dict(st_.headings_invalid) == {}
    assert dict(st_.velocities) == exp["velocities"]
    assert dict(st_.rejects) == exp["rejects"]
    assert dict(st_.cleared) == {}  # no real receiver's field is outside the physical limits
    fixes = [m for m in msgs if isinstance(m, GnssFix)]
    assert len(fixes) == sum(exp["fixes"].values())
    # Never a position without a fix, never pynmea2's 0.0 for an empty field.
    for f in fixes:
        assert f.quality >= 1
        assert abs(f.lat_deg) > 1.0 and abs(f.lon_deg) > 1.0
    assert len([m for m in msgs if isinstance(m, GnssHeading)]) == sum(exp["headings"].values())


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_log_chunking_is_invisible(name: str) -> None:
    data = receiver_bytes(LOGS / name)
    whole = NmeaStream()
    ref = whole.feed(data)
    rng = random.Random(name)
    s = NmeaStream()
    got = []
    i = 0
    while i < len(data):
        n = rng.choice((1, 2, 3, 7, 64, 500))
        got += s.feed(data[i : i + n])
        i += n
    assert got == ref
    assert s.stats == whole.stats


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_raw_file_with_comments_never_raises(name: str) -> None:
    s = NmeaStream(require_checksum=False)
    s.feed((LOGS / name).read_bytes())
    assert sum(s.stats.sentences.values()) > 0


def test_values_from_logs() -> None:
    # nmea-rtk: first GGA, 8-decimal minutes, geoid separation added to MSL altitude.
    msgs = NmeaStream().feed(receiver_bytes(LOGS / "nmea-rtk.log"))
    f0 = next(m for m in msgs if isinstance(m, GnssFix))
    assert f0.quality == 2 and f0.num_sats == 10 and f0.talker == "GN"
    assert f0.lat_deg == pytest.approx(41 + 34.49795459 / 60, abs=1e-12)
    assert f0.lon_deg == pytest.approx(-(93 + 45.03431408 / 60), abs=1e-12)
    assert f0.alt_m == pytest.approx(278.161 - 31.442)
    assert f0.age_s == pytest.approx(6.6) and f0.hdop == pytest.approx(0.9)
    assert math.isnan(f0.sigma_lat_m)  # no GST in this log
    # skytraq dual antenna: THS and HDT both 244.28 first.
    msgs = NmeaStream().feed(receiver_bytes(LOGS / "skytraq-PX1172RH_DS.log"))
    hd = [m for m in msgs if isinstance(m, GnssHeading)]
    assert hd[0].heading_deg == pytest.approx(244.28) and hd[0].valid
    assert {h.source for h in hd} == {"THS", "HDT"}
    # skytraq-dgps: GST after GGA -> merged from the previous epoch (1 s old).
    msgs = NmeaStream().feed(receiver_bytes(LOGS / "skytraq-dgps.log"))
    fx = [m for m in msgs if isinstance(m, GnssFix)]
    assert math.isnan(fx[0].sigma_lat_m)
    assert fx[1].sigma_lat_m == pytest.approx(0.4) and fx[1].sigma_lon_m == pytest.approx(0.6)
    assert fx[1].sigma_alt_m == pytest.approx(1.4)
    # polarx2: GST before GGA (same epoch), GGA without altitude.
    msgs = NmeaStream().feed(receiver_bytes(LOGS / "polarx2.log"))
    fx = [m for m in msgs if isinstance(m, GnssFix)]
    assert fx[0].sigma_lat_m == pytest.approx(317.563) and fx[0].sigma_lon_m == pytest.approx(
        10.659
    )
    assert math.isnan(fx[0].alt_m)
    # unicore: quality 0 GGAs still carry the last position; they must not be fixes.
    s = NmeaStream()
    msgs = s.feed(receiver_bytes(LOGS / "unicore-um621.log"))
    assert s.stats.no_fix == 4 and all(m.quality == 1 for m in msgs if isinstance(m, GnssFix))


# ---------------------------------------------------------------- framing


GGA = b"$GPGGA,184353.07,1929.045,S,02410.506,E,1,04,2.6,100.00,M,-33.9,M,,0000*6D\r\n"


def test_split_several_nul_runtogether_and_double_dollar() -> None:
    s = NmeaStream()
    assert s.feed(GGA[:10]) == []
    out = s.feed(GGA[10:] + GGA + b"\x00\x00" + GGA.rstrip() + b"$" + GGA)
    assert len(out) == 4
    out = s.feed(b"$" + GGA)  # $$ prefix
    assert len(out) == 1
    assert s.stats.fixes[1] == 5 and not s.stats.rejects


def test_checksum_required_or_not() -> None:
    body = GGA[1 : GGA.index(b"*")]
    s = NmeaStream()
    assert s.feed(b"$" + body + b"\r\n") == []
    assert s.stats.rejects["no_checksum"] == 1
    assert len(NmeaStream(require_checksum=False).feed(b"$" + body + b"\r\n")) == 1
    bad = GGA.replace(b"*6D", b"*6E")
    s = NmeaStream(require_checksum=False)
    assert s.feed(bad) == [] and s.stats.rejects["bad_checksum"] == 1
    s.feed(b"$GPHDT,12.0,T*Z1\r\n" + b"x" * 300 + b"$GPHDT" + b"1" * 300)
    assert s.stats.rejects["malformed_checksum"] == 1
    assert s.stats.rejects["too_long"] == 1


def test_quality_zero_and_empty_fields_are_never_positions() -> None:
    s = NmeaStream()
    out = s.feed(
        render_gga(3600.0, 36.2, 117.1, 0)
        + frame("GPGGA,000001.00,,,,,1,08,1.0,10.0,M,,M,,")
        + frame("GPGGA,000001.00,3612.0,N,11706.0,E,,08,1.0,10.0,M,,M,,")
    )
    assert out == [] and s.stats.no_fix == 3


def test_bad_fields_are_counted() -> None:
    s = NmeaStream()
    out = s.feed(
        frame("GPGGA,000001.00,36x2.0,N,11706.0,E,4,08,1.0,10.0,M,,M,,")
        + frame("GPHDT,abc,T")
        + frame("GPRMC,000001.00,A,3612.0,N,11706.0,E,fast,,010125,,,A")
        + frame("KSXT,1,2,3")
    )
    assert out == [] and s.stats.rejects["bad_fields"] == 4


def test_heading_validity() -> None:
    s = NmeaStream()
    out = s.feed(
        frame("GNHDT,,T")
        + frame("GNTHS,12.5,V")
        + frame("GNTHS,12.5,A")
        + render_ksxt("20250101000000.00", 36.2, 117.1, 150.0, 33.0, heading_quality=2)
    )
    assert [(m.source, m.valid) for m in out] == [
        ("HDT", False),
        ("THS", False),
        ("THS", True),
        ("KSXT", False),
    ]
    assert out[2].heading_deg == 12.5


def test_rmc_nmea41_nav_status_v_is_still_a_velocity() -> None:
    # pynmea2's is_valid is False here; the status field says 'A'.
    line = frame("GNRMC,014500.00,A,4404.1306024,N,12118.8446777,W,0.013,,231221,,,D,V")
    assert not pynmea2.parse(line.decode().strip()).is_valid
    out = NmeaStream().feed(line)
    assert len(out) == 1 and isinstance(out[0], GnssVelocity)
    assert out[0].speed_mps == pytest.approx(0.013 * 1852 / 3600)


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=600))
def test_random_bytes_never_raise(data: bytes) -> None:
    s = NmeaStream(require_checksum=False)
    s.feed(data)
    s.feed(data + GGA)


_GARBAGE = receiver_bytes(LOGS / "gp-320fw-2019-04-07-coldboot.log") + receiver_bytes(
    LOGS / "unicore-um621.log"
)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.integers(0, len(_GARBAGE) - 1), st.integers(0, 255)), max_size=50))
def test_mutated_garbage_logs_never_raise(flips: list[tuple[int, int]]) -> None:
    data = bytearray(_GARBAGE)
    for i, b in flips:
        data[i] = b
    for req in (True, False):
        s = NmeaStream(require_checksum=req)
        out = s.feed(bytes(data))
        assert all(f.quality >= 1 for f in out if isinstance(f, GnssFix))


@settings(max_examples=200, deadline=None)
@given(st.lists(st.sampled_from(list(b"$!*,.0123456789ABCDEFGNPSTWHKXQ\r\n\x00 -")), max_size=400))
def test_nmea_like_garbage_never_raises(chars: list[int]) -> None:
    for req in (True, False):
        NmeaStream(require_checksum=req).feed(bytes(chars))


@settings(max_examples=100, deadline=None)
@given(st.integers(0, len(GGA)), st.binary(max_size=40))
def test_damaged_sentence_never_raises(cut: int, junk: bytes) -> None:
    s = NmeaStream(require_checksum=False)
    s.feed(GGA[:cut] + junk + GGA)


# ---------------------------------------------------------------- renderers


def _pyparse(line: bytes) -> pynmea2.NMEASentence:
    return pynmea2.parse(line.decode("ascii").strip(), check=True)


@pytest.mark.parametrize(
    "lat,lon", [(36.2000001, 117.1), (-45.8775915, 170.500124833), (0.5, -0.5)]
)
def test_gga_gst_round_trip_and_pynmea2_agrees(lat: float, lon: float) -> None:
    gga = render_gga(
        45296.25, lat, lon, 4, num_sats=17, hdop=0.7, alt_msl_m=150.25, geoid_sep_m=-8.5, age_s=1.2
    )
    gst = render_gst(45296.25, 0.012, 0.015, 0.03, rms=0.2)
    s = NmeaStream()
    out = s.feed(gst + gga)
    assert len(out) == 1
    f = out[0]
    assert f.lat_deg == pytest.approx(lat, abs=1e-9) and f.lon_deg == pytest.approx(lon, abs=1e-9)
    assert (f.quality, f.num_sats) == (4, 17)
    assert f.alt_m == pytest.approx(141.75) and f.age_s == pytest.approx(1.2)
    assert (f.sigma_lat_m, f.sigma_lon_m, f.sigma_alt_m) == (0.012, 0.015, 0.03)
    p = _pyparse(gga)
    assert p.latitude == pytest.approx(lat, abs=1e-9) and p.longitude == pytest.approx(
        lon, abs=1e-9
    )
    assert p.gps_qual == 4 and int(p.num_sats) == 17 and p.timestamp.hour == 12
    g = _pyparse(gst)
    assert g.std_dev_latitude == 0.012 and g.std_dev_longitude == 0.015


def test_rmc_hdt_ksxt_round_trip_and_pynmea2_agrees() -> None:
    rmc = render_rmc(100.0, "131226", 36.2, 117.1, 0.5, 87.5)
    hdt = render_hdt(359.99)
    ksxt = render_ksxt("20261213000140.00", 36.2, 117.1, 150.0, 12.34, pitch_deg=1.5)
    out = NmeaStream().feed(
        rmc + hdt + ksxt + render_hdt(None) + render_ths(270.5) + render_ths(None)
    )
    v, h, k, inv, ths, ths_inv = out
    assert ths.source == "THS" and ths.valid and ths.heading_deg == pytest.approx(270.5)
    assert not ths_inv.valid
    assert v.speed_mps == pytest.approx(0.5, abs=1e-3) and v.course_deg == pytest.approx(87.5)
    assert h.heading_deg == pytest.approx(359.99) and h.valid
    assert k.heading_deg == pytest.approx(12.34) and k.pitch_deg == pytest.approx(1.5) and k.valid
    assert not inv.valid
    p = _pyparse(rmc)
    assert p.status == "A" and p.spd_over_grnd == pytest.approx(0.5 / (1852 / 3600), abs=1e-3)
    assert p.latitude == pytest.approx(36.2, abs=1e-9)
    assert float(_pyparse(hdt).heading) == pytest.approx(359.99)
    assert NmeaStream().feed(render_rmc(1.0, "010125", 0, 0, 0, None, valid=False)) == []


def test_rendered_checksums_verified_by_pynmea2() -> None:
    for line in (
        render_gga(1.0, 1.0, 2.0, 5),
        render_rmc(1.0, "010125", 1, 2, 0.1, 3),
        render_gst(1.0, None, None, None),
        render_hdt(10.0),
    ):
        assert line.endswith(b"\r\n")
        _pyparse(line)  # raises ChecksumError when wrong
    # pynmea2 1.19 raises on THS and $KSXT: check their XOR by hand.
    for line in (render_ksxt("20250101000000.00", 1, 2, 3, 4), render_ths(10.0)):
        body, ck = line.decode().strip()[1:].split("*")
        x = 0
        for c in body.encode():
            x ^= c
        assert int(ck, 16) == x
