"""Frames: pymap3d round trips against independent checks, the row frame, yaw conventions."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mower_ctl.geo import (
    LocalFrame,
    RowFrame,
    enu_to_geodetic,
    geodetic_to_enu,
    heading_deg_to_yaw_rad,
    wrap_pi,
    yaw_rad_to_heading_deg,
)

DATUM = (36.2, 117.1, 150.0)


def test_enu_small_offsets_match_local_radii() -> None:
    # Independent check: WGS84 meridian and prime-vertical radii at the datum latitude.
    a, f = 6378137.0, 1 / 298.257223563
    e2 = f * (2 - f)
    phi = math.radians(DATUM[0])
    rn = a / math.sqrt(1 - e2 * math.sin(phi) ** 2)
    rm = a * (1 - e2) / (1 - e2 * math.sin(phi) ** 2) ** 1.5
    dlat, dlon = 1e-5, 1e-5
    e, n, u = geodetic_to_enu(DATUM[0] + dlat, DATUM[1] + dlon, DATUM[2], DATUM)
    assert n == pytest.approx(math.radians(dlat) * (rm + DATUM[2]), rel=1e-5)
    assert e == pytest.approx(math.radians(dlon) * (rn + DATUM[2]) * math.cos(phi), rel=1e-5)
    assert abs(u) < 1e-3


@settings(max_examples=50, deadline=None)
@given(st.floats(-500, 500), st.floats(-500, 500), st.floats(-10, 10), st.floats(-80, 80))
def test_round_trip_is_exact(e: float, n: float, u: float, lat0: float) -> None:
    fr = LocalFrame(lat0, 117.1, 50.0)
    lat, lon, h = fr.to_geodetic(e, n, u)
    e2, n2, u2 = fr.to_enu(lat, lon, h)
    assert (e2, n2, u2) == pytest.approx((e, n, u), abs=1e-6)
    assert enu_to_geodetic(e, n, u, (lat0, 117.1, 50.0)) == pytest.approx((lat, lon, h))


def test_yaw_and_heading() -> None:
    assert heading_deg_to_yaw_rad(0.0) == pytest.approx(math.pi / 2)  # north
    assert heading_deg_to_yaw_rad(90.0) == pytest.approx(0.0)  # east
    assert heading_deg_to_yaw_rad(180.0) == pytest.approx(-math.pi / 2)
    assert yaw_rad_to_heading_deg(math.pi) == pytest.approx(270.0)
    for h in np.linspace(0, 359, 37):
        assert yaw_rad_to_heading_deg(heading_deg_to_yaw_rad(h)) == pytest.approx(h)
    assert wrap_pi(3 * math.pi) == pytest.approx(-math.pi)


def test_row_frame() -> None:
    # A row heading east (bearing 90) from (10, 5): +s east, +d north (left).
    rf = RowFrame((10.0, 5.0), 90.0)
    assert rf.to_row(13.0, 7.0) == pytest.approx((3.0, 2.0))
    assert rf.to_enu(3.0, 2.0) == pytest.approx((13.0, 7.0))
    assert rf.yaw_rad == pytest.approx(0.0)
    # Bearing 0 (north): +s north, +d west.
    rf = RowFrame((0.0, 0.0), 0.0)
    assert rf.to_row(-1.0, 4.0) == pytest.approx((4.0, 1.0))
    assert rf.yaw_to_row(math.pi / 2) == pytest.approx(0.0)
    assert rf.yaw_to_row(math.pi) == pytest.approx(math.pi / 2)  # facing west = towards +d
    rf = RowFrame((2.0, -3.0), 37.0)
    pts = np.random.default_rng(0).normal(size=(20, 2)) * 10
    sd = rf.to_row_array(pts)
    assert rf.to_enu_array(sd) == pytest.approx(pts)
    assert sd[3] == pytest.approx(rf.to_row(*pts[3]))
    assert rf.yaw_from_row(rf.yaw_to_row(1.0)) == pytest.approx(1.0)


def test_a_reversed_row_frame_is_the_same_line_the_other_way():
    from mower_ctl.geo import RowFrame

    f = RowFrame((3.0, -2.0), 37.0)
    back = f.reversed_at(12.0)
    assert back.bearing_deg == 217.0
    for s, d in ((0.0, 0.0), (5.0, 1.2), (12.0, -0.7)):
        x, y = f.to_enu(s, d)
        s2, d2 = back.to_row(x, y)
        assert (s2, d2) == pytest.approx((12.0 - s, -d), abs=1e-9)
