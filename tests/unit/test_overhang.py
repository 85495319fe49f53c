"""perception.overhanging: what hangs over free space (a crown's underside) is no obstacle;
what stands, or what the rings below could not see under, stays."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mower_ctl.overhead import overhanging

SENSOR_M = 0.9
ELEV = tuple(float(e) for e in range(-15, 16, 2))  # VLP-16 rings, ring 0 lowest
DTYPE = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("azimuth_deg", "<f4"), ("ring", "u1")])


def cast(slab=None, walls=(), curtains=()):
    """A scan of flat ground, a horizontal ``slab`` (z, x_from, x_to), vertical ``walls``
    (x, half-angle in degrees, top z) and hanging ``curtains`` (x, half-angle, bottom z, top
    z): the nearest hit of every beam, azimuths -12 to 12 degrees every 0.2. Returns the
    points and their heights above the ground."""
    rows = []
    for ring, el in enumerate(ELEV):
        t = math.tan(math.radians(el))
        for az in np.arange(-12.0, 12.0001, 0.2):
            hits = []
            if t < 0:
                hits.append(SENSOR_M / -t)
            if slab is not None and t > 0:
                z, x0, x1 = slab
                rng = (z - SENSOR_M) / t
                if x0 <= rng <= x1:
                    hits.append(rng)
            for x, half_deg, top in walls:
                if abs(az) <= half_deg and 0.0 <= SENSOR_M + x * t <= top:
                    hits.append(x)
            for x, half_deg, bottom, top in curtains:
                if abs(az) <= half_deg and bottom <= SENSOR_M + x * t <= top:
                    hits.append(x)
            if not hits:
                continue  # a rising beam into the sky
            rng = min(hits)
            a = math.radians(az)
            rows.append((rng * math.cos(a), rng * math.sin(a), rng * t, az, ring))
    pts = np.array(rows, dtype=DTYPE)
    return pts, SENSOR_M + pts["z"].astype(float)


def test_a_crowns_underside_over_free_space_hangs_and_nothing_below_the_gate_does():
    pts, h = cast(slab=(1.3, 4.0, 6.0))
    hangs = overhanging(pts, h, ELEV, 1.0)
    slab = np.abs(h - 1.3) < 1e-3
    assert slab.sum() > 50 and hangs[slab].all()
    assert not hangs[h < 1.0].any()  # the ground


def test_a_face_hanging_over_free_space_hangs_ring_by_ring_up_from_its_lowest_leaves():
    """A crown's face from 1.0 to 2.0 m, 5 m out: the ring under its lowest return passes
    below it into the sky; each ring above meets the face at the same range as the one below
    it, which hangs (the chain, ring by ring)."""
    pts, h = cast(curtains=[(5.0, 6.0, 1.0, 2.0)])
    hangs = overhanging(pts, h, ELEV, 1.0)
    face = np.abs(np.hypot(pts["x"], pts["y"]) - 5.0) < 0.05
    assert len(set(pts["ring"][face])) >= 4  # rings +3, +5, +7 and +9 meet it
    assert hangs[face].all()


def test_a_person_by_a_crowns_edge_stands_on_the_returns_below_and_does_not_hang():
    """The person's high returns lie in one run along the ring with the crown's (the same
    range): the crown hangs, the person does not, since each ring below met the person."""
    pts, h = cast(slab=(1.3, 4.0, 6.0), walls=[(4.3, 1.0, 1.7)])
    hangs = overhanging(pts, h, ELEV, 1.0)
    rho = np.hypot(pts["x"], pts["y"])
    person = (np.abs(rho - 4.3 / np.cos(np.radians(pts["azimuth_deg"]))) < 0.02) & (h >= 1.0)
    assert person.sum() >= 5 and not hangs[person].any()
    # its ring +5 deg returns (1.28 m) and the crown's beside them (4.57 m) are one run
    at5 = pts["ring"] == ELEV.index(5.0)
    assert (person & at5).any() and (hangs & at5).any()
    crown = (np.abs(h - 1.3) < 0.02) & (np.abs(pts["azimuth_deg"]) > 2.0)
    assert crown.sum() > 20 and hangs[crown].all()


def test_a_trunk_stands_and_does_not_hang():
    pts, h = cast(walls=[(5.0, 1.0, 2.5)])
    hangs = overhanging(pts, h, ELEV, 1.0)
    trunk = np.abs(np.hypot(pts["x"], pts["y"]) - 5.0) < 0.05
    assert (trunk & (h >= 1.0)).sum() > 20 and not hangs.any()


def test_a_crown_strip_behind_a_post_hangs_with_the_rest_of_its_surface():
    """The rings below the strip met the post (nearer): alone, that strip could hide
    anything; along its ring it is one surface with the crown beside it, which hangs."""
    # the post at 3 m stops the ring below the slab (+3 deg, 1.06 m there), not the slab's own
    pts, h = cast(slab=(1.3, 4.0, 6.0), walls=[(3.0, 2.0, 1.1)])
    hangs = overhanging(pts, h, ELEV, 1.0)
    slab = np.abs(h - 1.3) < 1e-3
    behind = slab & (np.abs(pts["azimuth_deg"]) <= 2.0)
    assert behind.sum() > 5 and hangs[behind].all()
    post = np.abs(pts["x"] - 3.0) < 0.01
    assert post.any() and not hangs[post].any()


def test_a_head_above_a_bush_is_not_taken_for_a_crown():
    """The rings below met the bush, nearer: what stands behind it is not known, and the
    head is a surface of its own along its ring (the background beside it is far)."""
    pts, h = cast(walls=[(3.0, 3.0, 1.0), (3.3, 1.0, 1.7)])
    hangs = overhanging(pts, h, ELEV, 1.0)
    head = (np.abs(np.hypot(pts["x"], pts["y"]) - 3.3) < 0.05) & (h >= 1.0)
    assert head.sum() >= 5 and not hangs[head].any()


def test_off_or_without_rings_there_is_no_test():
    pts, h = cast(slab=(1.3, 4.0, 6.0))
    assert overhanging(pts, h, ELEV, 0.0) is None
    plain = np.column_stack([pts["x"], pts["y"], pts["z"]])
    assert overhanging(plain, h, ELEV, 1.0) is None
    assert overhanging(pts[:0], h[:0], ELEV, 1.0).shape == (0,)


def test_the_gate_never_drops_below_what_makes_a_person():
    import dataclasses

    from mower_ctl.config.lidar import PerceptionConfig
    from mower_ctl.overhead import overhang_gate_m

    cfg = PerceptionConfig()
    assert overhang_gate_m(cfg) == cfg.overhang_min_height_m == 1.0
    taller = dataclasses.replace(cfg, person_min_height_m=1.4, person_max_height_m=2.2)
    assert overhang_gate_m(taller) == pytest.approx(1.5)
    assert overhang_gate_m(dataclasses.replace(cfg, overhang_min_height_m=0.0)) == 0.0


def test_a_person_behind_a_wide_post_stands_where_the_rings_below_met_them():
    """Beside the post the rings below met the person (the same range): what was seen under
    stands, so the part behind the post does not hang either."""
    pts, h = cast(walls=[(3.0, 4.0, 1.1), (3.5, 6.0, 1.7)])
    hangs = overhanging(pts, h, ELEV, 1.0)
    rho = np.hypot(pts["x"], pts["y"])
    person = (np.abs(rho - 3.5 / np.cos(np.radians(pts["azimuth_deg"]))) < 0.02) & (h >= 1.0)
    assert person.sum() >= 10 and not hangs[person].any()


def test_a_person_hidden_behind_a_bush_beside_a_crowns_face_is_not_taken_for_leaves():
    """Nothing of the person is seen below the gate (the bush, 0.5 m nearer, hides it); a
    crown's face at the person's range beside them is one run with them along the rings, its
    leaves seen to hang. Those few must not decide for the person, whom nothing was seen
    under: a vote of the whole run keeps them (a vote of the returns seen under would not)."""
    pts, h = cast(walls=[(2.8, 4.0, 1.05), (3.3, 2.0, 1.7)], curtains=[(3.4, 6.0, 1.1, 2.0)])
    hangs = overhanging(pts, h, ELEV, 1.0)
    rho = np.hypot(pts["x"], pts["y"])
    person = (np.abs(rho - 3.3 / np.cos(np.radians(pts["azimuth_deg"]))) < 0.02) & (h >= 1.0)
    assert person.sum() >= 10 and not hangs[person].any()


def _points(rows):
    return np.array([(x, y, z, az, ring) for x, y, z, ring, az in rows], dtype=DTYPE)


def test_an_azimuth_out_of_range_is_binned_modulo_360_even_beside_a_nan():
    # ring 0's return at 359.6 deg is 10 m out; the high ring-1 return at -0.1 deg (the same
    # bin modulo 360) is at 5 m: the beam below passed under it. A NaN elsewhere in the scan
    # must not make the azimuths look in range.
    pts = _points([(10, 0, 0, 0, 359.6), (5, 0, 2, 1, -0.1), (5, 0, 0, 2, math.nan)])
    with np.errstate(invalid="ignore"):
        got = overhanging(pts, pts["z"].astype(float), (-15.0, -13.0, -11.0), 1.0)
    assert got.tolist() == [False, True, False]


def test_of_two_nearest_returns_at_one_range_in_a_bin_the_later_one_decides_above():
    # ring 1, bin 40: A (index 2) and B (index 6) both at 5 m, its nearest. C at 8 m between
    # them in azimuth splits them into two runs: B's run (with the free D, D2) hangs, A's
    # does not. E above (ring 2) met the same range, so it hangs as the bin's nearest does:
    # B's verdict, the later return's, as in the order the scan was taken.
    pts = _points(
        [
            (10, 0, 0, 0, 9.6),
            (2, 0, 0, 0, 10.3),
            (5, 0, 2, 1, 10.2),  # A
            (5.1, 0, 2, 1, 9.8),  # D2
            (5.1, 0, 2, 1, 9.9),  # D
            (8, 0, 2, 1, 10.15),  # C
            (5, 0, 2, 1, 10.1),  # B
            (5, 0, 2, 2, 10.1),  # E
        ]
    )
    got = overhanging(pts, pts["z"].astype(float), (-15.0, -13.0, -11.0), 1.0)
    assert got.astype(int).tolist() == [0, 0, 0, 1, 1, 0, 1, 1]
