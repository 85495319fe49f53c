"""NMEA plausibility (drivers.nmea): a field outside its physical range drops the message or
is cleared, and is counted by name; proprietary sentences of any length are ignored."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.nmea import (
    ALT_MSL_MAX_M,
    ALT_MSL_MIN_M,
    ANGLE_MAX_DEG,
    DIFF_AGE_MAX_S,
    GEOID_SEP_ABS_MAX_M,
    HDOP_MAX,
    KNOT_MPS,
    NUM_SATS_MAX,
    SIGMA_MAX_M,
    SPEED_MAX_MPS,
    NmeaStream,
    frame,
)
from mower_base.messages import GnssFix, GnssHeading, GnssVelocity


def gga(
    time: str = "120000.00",
    pos: str = "3612.0,N,11706.0,E",
    quality: str = "4",
    sats: str = "12",
    hdop: str = "0.7",
    alt: str = "100.0",
    sep: str = "-8.5",
    age: str = "1.0",
) -> bytes:
    return frame(f"GPGGA,{time},{pos},{quality},{sats},{hdop},{alt},M,{sep},M,{age},0001")


def gst(
    time: str = "120000.00", lat: str = "0.012", lon: str = "0.015", alt: str = "0.03"
) -> bytes:
    return frame(f"GPGST,{time},0.2,0.015,0.012,0.0,{lat},{lon},{alt}")


def rmc(speed_kn: str, course: str = "87.5") -> bytes:
    return frame(f"GPRMC,120000.00,A,3612.0,N,11706.0,E,{speed_kn},{course},010125,,,R")


def vtg_kmh(speed: str, course: str = "87.5") -> bytes:
    return frame(f"GPVTG,{course},T,,M,,N,{speed},K,R")


def vtg_knots(speed: str, course: str = "87.5") -> bytes:
    return frame(f"GPVTG,{course},T,,M,{speed},N,,K,R")


def ksxt(heading: str, pitch: str = "1.5", heading_quality: str = "3") -> bytes:
    return frame(
        f"KSXT,20250101120000.00,117.1,36.2,150.0,{heading},{pitch},12.0,1.8,0.0,3,"
        f"{heading_quality},20,24,,,,,,,,"
    )


def decode(*sentences: bytes) -> tuple[NmeaStream, list]:
    s = NmeaStream()
    return s, s.feed(b"".join(sentences), stamp_s=1.0)


# ---------------------------------------------------------------- velocity


@pytest.mark.parametrize(
    "make,unit_mps", [(rmc, KNOT_MPS), (vtg_kmh, 1 / 3.6), (vtg_knots, KNOT_MPS)]
)
@pytest.mark.parametrize("speed", ["nan", "NaN", "inf", "-inf", "-0.1", "above"])
def test_speed_outside_its_range_drops_the_velocity(make, unit_mps: float, speed: str) -> None:
    text = f"{1.001 * SPEED_MAX_MPS / unit_mps:.3f}" if speed == "above" else speed
    s, out = decode(make(text))
    assert out == []
    assert dict(s.stats.rejects) == {"implausible_speed": 1}
    assert not s.stats.velocities and not s.stats.cleared


@pytest.mark.parametrize(
    "make,unit_mps", [(rmc, KNOT_MPS), (vtg_kmh, 1 / 3.6), (vtg_knots, KNOT_MPS)]
)
def test_speeds_within_the_range_are_kept(make, unit_mps: float) -> None:
    fast = 0.999 * SPEED_MAX_MPS / unit_mps
    s, out = decode(make("0.0"), make(f"{fast:.3f}"))
    assert [v.speed_mps for v in out] == [0.0, pytest.approx(0.999 * SPEED_MAX_MPS, rel=1e-5)]
    assert not s.stats.rejects


@pytest.mark.parametrize("make", [rmc, vtg_kmh])
@pytest.mark.parametrize("course", ["947291.5", "-0.5", "360.5", "nan", "inf"])
def test_course_outside_its_range_is_cleared(make, course: str) -> None:
    s, out = decode(make("1.0", course))
    (v,) = out
    assert isinstance(v, GnssVelocity) and v.speed_mps > 0.0 and math.isnan(v.course_deg)
    assert dict(s.stats.cleared) == {"course": 1} and not s.stats.rejects


def test_course_limits_are_inclusive_and_empty_is_not_counted() -> None:
    s, out = decode(rmc("1.0", "0.0"), vtg_kmh("1.0", f"{ANGLE_MAX_DEG:.1f}"), rmc("1.0", ""))
    assert [v.course_deg for v in out[:2]] == [0.0, ANGLE_MAX_DEG] and math.isnan(out[2].course_deg)
    assert not s.stats.cleared and not s.stats.rejects


# ---------------------------------------------------------------- GGA


@pytest.mark.parametrize(
    "alt,sep",
    [
        ("1e12", "0.0"),
        ("1000000000000.0", "0.0"),
        ("nan", "0.0"),
        ("inf", "0.0"),
        (f"{ALT_MSL_MIN_M - 0.1:.1f}", "0.0"),
        (f"{ALT_MSL_MAX_M + 0.1:.1f}", "0.0"),
    ],
)
def test_an_impossible_altitude_drops_the_fix(alt: str, sep: str) -> None:
    s, out = decode(gga(alt=alt, sep=sep))
    assert out == [] and dict(s.stats.rejects) == {"implausible_altitude": 1}
    assert not s.stats.fixes and not s.stats.cleared


@pytest.mark.parametrize("sep", ["121.0", "-121.0", "nan", "-inf"])
def test_an_impossible_geoid_separation_drops_the_fix(sep: str) -> None:
    s, out = decode(gga(sep=sep))
    assert out == [] and dict(s.stats.rejects) == {"implausible_geoid_separation": 1}


def test_height_limits_are_inclusive_and_an_empty_altitude_is_not_given() -> None:
    s, out = decode(
        gga(alt=f"{ALT_MSL_MIN_M:.1f}", sep=f"{-GEOID_SEP_ABS_MAX_M:.1f}"),
        gga(alt=f"{ALT_MSL_MAX_M:.1f}", sep=f"{GEOID_SEP_ABS_MAX_M:.1f}"),
        gga(alt="", sep=""),
    )
    assert [f.alt_m for f in out[:2]] == [
        ALT_MSL_MIN_M - GEOID_SEP_ABS_MAX_M,
        ALT_MSL_MAX_M + GEOID_SEP_ABS_MAX_M,
    ]
    assert math.isnan(out[2].alt_m)
    assert s.stats.fixes[4] == 3 and not s.stats.rejects and not s.stats.cleared


@pytest.mark.parametrize(
    "kw,reason",
    [
        (dict(pos="9100.0,N,11706.0,E"), "implausible_position"),
        (dict(pos="3612.0,N,18100.0,E"), "implausible_position"),
        (dict(quality="12"), "implausible_quality"),
        (dict(quality="-1"), "implausible_quality"),
        (dict(sats="1.5"), "bad_fields"),  # not a count at all
        (dict(hdop="fast"), "bad_fields"),
    ],
)
def test_position_and_quality_out_of_range_drop_the_fix(kw: dict, reason: str) -> None:
    s, out = decode(gga(**kw))
    assert out == [] and dict(s.stats.rejects) == {reason: 1}


@pytest.mark.parametrize(
    "kw,field,cleared",
    [
        (dict(sats="-5"), "num_sats", 0),
        (dict(sats=str(NUM_SATS_MAX + 1)), "num_sats", 0),
        (dict(hdop="-3"), "hdop", math.nan),
        (dict(hdop="nan"), "hdop", math.nan),
        (dict(hdop=f"{HDOP_MAX + 0.5:.1f}"), "hdop", math.nan),
        (dict(age="-1"), "age_s", math.nan),
        (dict(age="inf"), "age_s", math.nan),
        (dict(age=f"{DIFF_AGE_MAX_S + 1:.1f}"), "age_s", math.nan),
    ],
)
def test_descriptive_gga_fields_out_of_range_are_cleared(kw: dict, field: str, cleared) -> None:
    s, out = decode(gga(**kw))
    (f,) = out
    assert isinstance(f, GnssFix)
    assert (f.lat_deg, f.lon_deg, f.alt_m, f.quality) == (36.2, 117.1, 91.5, 4)
    got = getattr(f, field)
    assert got == cleared or (math.isnan(cleared) and math.isnan(got))
    name = {"age_s": "diff_age"}.get(field, field)
    assert dict(s.stats.cleared) == {name: 1} and not s.stats.rejects


def test_descriptive_gga_fields_at_their_limits_are_kept() -> None:
    s, out = decode(
        gga(sats=str(NUM_SATS_MAX), hdop=f"{HDOP_MAX:.1f}", age=f"{DIFF_AGE_MAX_S:.1f}"),
        gga(sats="0", hdop="0.0", age="0.0"),
    )
    assert (out[0].num_sats, out[0].hdop, out[0].age_s) == (NUM_SATS_MAX, HDOP_MAX, DIFF_AGE_MAX_S)
    # 0.0 is how receivers print an unknown HDOP: not given, not counted.
    assert out[1].num_sats == 0 and math.isnan(out[1].hdop) and out[1].age_s == 0.0
    assert not s.stats.cleared and not s.stats.rejects


@pytest.mark.parametrize("time", ["256199.00", "126099.00", "120061.00", "12000", "-12000.00"])
def test_an_impossible_gga_time_is_cleared_and_merges_no_gst(time: str) -> None:
    s, out = decode(gst(time="120000.00"), gga(time=time))
    (f,) = out
    assert f.quality == 4 and math.isnan(f.sigma_lat_m) and math.isnan(f.sigma_lon_m)
    assert dict(s.stats.cleared) == {"time": 1} and not s.stats.rejects
    s, out = decode(gst(time="120000.00"), gga(time="120000.00"))
    assert out[0].sigma_lat_m == 0.012  # the control: with a valid time the GST merges


def test_a_leap_second_is_a_valid_time() -> None:
    s, out = decode(gst(time="235960.50"), gga(time="235960.50"))
    assert out[0].sigma_lat_m == 0.012 and not s.stats.cleared and not s.stats.rejects


# ---------------------------------------------------------------- GST


@pytest.mark.parametrize(
    "kw,reason",
    [
        (dict(lat="-0.5"), "implausible_sigma"),
        (dict(lon="inf"), "implausible_sigma"),
        (dict(alt="nan"), "implausible_sigma"),
        (dict(lat="1e300"), "implausible_sigma"),
        (dict(lon=f"{1.01 * SIGMA_MAX_M:.0f}"), "implausible_sigma"),
        (dict(time="120000.00x"), "implausible_time"),
        (dict(time="250000.00"), "implausible_time"),
    ],
)
def test_an_implausible_gst_is_dropped_and_the_older_one_forgotten(kw: dict, reason: str) -> None:
    # A good GST one second earlier would merge (within gst_max_age_s) but for the bad one.
    s, out = decode(gst(time="115959.00"), gst(**kw), gga())
    (f,) = out
    assert math.isnan(f.sigma_lat_m) and math.isnan(f.sigma_lon_m) and math.isnan(f.sigma_alt_m)
    assert dict(s.stats.rejects) == {reason: 1}
    s, out = decode(gst(time="115959.00"), gga())
    assert out[0].sigma_lat_m == 0.012  # the control: without the bad GST it merges


def test_a_zero_sigma_is_not_given_and_not_counted() -> None:
    # SkyTraq prints sigmas with one decimal: 0.0 is a small sigma, not an impossible one.
    s, out = decode(gst(lat="0.0", lon="0.4", alt="1.4"), gga())
    assert math.isnan(out[0].sigma_lat_m) and out[0].sigma_lon_m == 0.4
    assert not s.stats.rejects and not s.stats.cleared


# ---------------------------------------------------------------- headings


@pytest.mark.parametrize(
    "sentence",
    [
        frame("GPHDT,nan,T"),
        frame("GPHDT,inf,T"),
        frame("GPHDT,-0.1,T"),
        frame("GPHDT,360.1,T"),
        frame("GNTHS,nan,A"),
        frame("GNTHS,947291.5,A"),
        ksxt("400.0"),
        ksxt("-inf"),
    ],
)
def test_a_valid_heading_outside_its_range_is_rejected(sentence: bytes) -> None:
    s, out = decode(sentence)
    assert out == [] and dict(s.stats.rejects) == {"implausible_heading": 1}
    assert not s.stats.headings and not s.stats.headings_invalid


def test_an_invalid_heading_is_not_read_and_a_bad_pitch_is_cleared() -> None:
    s, out = decode(frame("GNTHS,nan,V"), ksxt("400.0", heading_quality="2"), ksxt("12.5", "95"))
    assert [(h.source, h.valid) for h in out] == [("THS", False), ("KSXT", False), ("KSXT", True)]
    assert out[2].heading_deg == 12.5 and math.isnan(out[2].pitch_deg)
    assert dict(s.stats.cleared) == {"pitch": 1} and not s.stats.rejects
    s, out = decode(frame("GPHDT,0.0,T"), frame("GPHDT,360.0,T"), ksxt("12.5", "-90.0"))
    assert [h.heading_deg for h in out] == [0.0, 0.0, 12.5] and out[2].pitch_deg == -90.0
    assert not s.stats.cleared and not s.stats.rejects


# ---------------------------------------------------------------- addresses


def test_proprietary_sentences_of_any_length_are_ignored() -> None:
    proprietary = [
        "PSTMVER,GNSSLIB_8.4.18.25_ARM",
        "PSTMCPU,31.52,-1,98",
        "PSTMPRESSURESTATUS,1",  # longer than 10 characters: bad_address before
        "PSTMANTENNASTATUS,0",
        "PSTMSETPAROK,1201",
        "PGRMC,A,218.8,100,6378137.000,298.257223563,0.0,0.0,0.0,A,3,1,1,4,30",  # not an RMC
        "PGRMZ,246,f,3",
    ]
    s, out = decode(*(frame(p) for p in proprietary))
    assert out == [] and not s.stats.rejects and not s.stats.velocities
    assert s.stats.ignored == len(proprietary)
    assert s.stats.sentences["PSTMPRESSURESTATUS"] == 1


@pytest.mark.parametrize(
    "body",
    ["gpGGA,1", "GP GGA,1", "G,1", "ABCDEFGHIJK,1", "P1GRMZABCDEF,1", "PSTM_VER,1", "P,1", ",1"],
)
def test_other_addresses_stay_bad(body: str) -> None:
    s, out = decode(frame(body))
    assert out == [] and dict(s.stats.rejects) == {"bad_address": 1} and s.stats.ignored == 0


# ---------------------------------------------------------------- property


_NUMBER = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.floats(-1e4, 1e4).map(lambda v: f"{v:.3f}"),
    st.integers(-300, 300).map(str),
    st.sampled_from(["", "0", "0.0", "-0", "1e12", "nan", "-inf", "360", "99.99"]),
)


def _within(v: float, lo: float, hi: float) -> bool:
    return math.isnan(v) or lo <= v <= hi


def _check_limits(m: GnssFix | GnssVelocity | GnssHeading) -> None:
    if isinstance(m, GnssFix):
        lo, hi = ALT_MSL_MIN_M - GEOID_SEP_ABS_MAX_M, ALT_MSL_MAX_M + GEOID_SEP_ABS_MAX_M
        assert _within(m.alt_m, lo, hi)
        assert abs(m.lat_deg) <= 90.0 and abs(m.lon_deg) <= 180.0
        assert 0 <= m.num_sats <= NUM_SATS_MAX
        assert _within(m.hdop, 0.0, HDOP_MAX) and m.hdop != 0.0  # 0.0 is "unknown": NaN
        assert _within(m.age_s, 0.0, DIFF_AGE_MAX_S)
        for sig in (m.sigma_lat_m, m.sigma_lon_m, m.sigma_alt_m):
            assert _within(sig, 0.0, SIGMA_MAX_M) and sig != 0.0
    elif isinstance(m, GnssVelocity):
        assert 0.0 <= m.speed_mps <= SPEED_MAX_MPS
        assert _within(m.course_deg, 0.0, ANGLE_MAX_DEG)
    else:
        assert (0.0 <= m.heading_deg < 360.0) if m.valid else math.isnan(m.heading_deg)
        assert _within(m.pitch_deg, -90.0, 90.0)


@settings(max_examples=300, deadline=None)
@given(st.lists(_NUMBER, min_size=12, max_size=12))
def test_nothing_outside_the_limits_is_ever_emitted(f: list[str]) -> None:
    """Random numbers in every field we read: what comes out is within the limits (or NaN),
    and a sentence gives one message or one count, never both (a GGA always one of them)."""
    s = NmeaStream()
    sentences = [
        gst(time="120000.00", lat=f[0], lon=f[1], alt=f[2]),
        gga(sats=f[3], hdop=f[4], alt=f[5], sep=f[6]),
        gga(age=f[7]),
        rmc(f[8], f[9]),
        vtg_kmh(f[10], f[11]),
        frame(f"GPHDT,{f[0]},T"),
        ksxt(f[1], f[2]),
    ]
    for sentence in sentences:
        before = sum(s.stats.rejects.values()) + s.stats.no_fix
        out = s.feed(sentence)
        counted = sum(s.stats.rejects.values()) + s.stats.no_fix - before
        if b"GGA" in sentence:
            assert len(out) + counted == 1
        else:
            assert len(out) + counted <= 1
        for m in out:
            _check_limits(m)
