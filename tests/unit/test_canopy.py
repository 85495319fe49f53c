"""The canopy model of the simulated receiver (sim_hw/canopy.py, issue 20)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mower_base.params import ConfigError, build
from sim_hw.canopy import CanopyParams, CanopyReceiver, Crowns, obstructed_share

RATE_HZ = 10.0


def lane_crowns(p: CanopyParams, half_width_m: float = 2.0, length_m: float = 40.0) -> Crowns:
    xs = np.arange(-length_m / 2, length_m / 2 + 1e-9, 2.0)
    return Crowns.over(np.array([(x, y) for x in xs for y in (-half_width_m, half_width_m)]), p)


def run(p: CanopyParams, shares, t0: float = 0.0):
    rx = CanopyReceiver(p)
    return rx, [rx.epoch(t0 + i / RATE_HZ, s) for i, s in enumerate(shares)]


def test_one_crown_overhead_hides_the_cap_it_subtends():
    """A sphere of radius 1 m centred 3 m above the antenna hides the directions within
    asin(1/3) of the zenith: (1 - cos) of the sky above a 15 degree mask's (1 - sin)."""
    c = Crowns(np.array([[0.0, 0.0]]), 1.0, 2.0, 4.0)
    expected = (1 - math.cos(math.asin(1 / 3))) / (1 - math.sin(math.radians(15)))
    assert obstructed_share(c, (0.0, 0.0), 0.0, 15.0) == pytest.approx(expected, rel=0.1)
    assert obstructed_share(c, (40.0, 0.0), 0.0, 15.0) == 0.0  # far away: open sky


def test_a_lane_hides_much_of_the_sky_the_headland_little():
    p = CanopyParams()
    cr = lane_crowns(p)
    mid = obstructed_share(cr, (0.0, 0.0), 1.0, p.elevation_mask_deg)
    assert p.fixed_below < mid < p.outage_above  # float in the lane, not dense
    left = obstructed_share(cr, (0.0, 0.3), 1.0, p.elevation_mask_deg)
    right = obstructed_share(cr, (0.0, -0.3), 1.0, p.elevation_mask_deg)
    assert left == pytest.approx(right, abs=1e-9)  # the lane is symmetric
    ends = [obstructed_share(cr, (x, 0.0), 1.0, p.elevation_mask_deg) for x in (18, 22, 26, 30)]
    assert ends == sorted(ends, reverse=True) and ends[-1] < p.fixed_below  # opens beyond the end
    wide = lane_crowns(p, half_width_m=3.0)  # a wider lane sees more sky
    assert obstructed_share(wide, (0.0, 0.0), 1.0, p.elevation_mask_deg) < mid
    bigger = lane_crowns(CanopyParams(crown_radius_m=1.8))
    assert obstructed_share(bigger, (0.0, 0.0), 1.0, p.elevation_mask_deg) > mid


def test_under_the_crowns_a_wandering_float_error_with_understated_sigma_and_jumps():
    p = CanopyParams(seed=7)
    share = 0.5
    seconds = 2000.0
    rx, fixes = run(p, [share] * int(seconds * RATE_HZ))
    assert {f.mode for f in fixes} == {"rtk_float"} and rx.outages == 0
    sigma = p.float_sigma_m * share / p.outage_above
    quiet = np.array([f.error_enu_m for f in fixes if not f.jumping])
    assert np.sqrt((quiet**2).mean(axis=0)) == pytest.approx([sigma, sigma], rel=0.2)
    assert all(f.reported_sigma_m == pytest.approx(p.reported_sigma_factor * sigma) for f in fixes)
    # correlated over the time constant: the autocorrelation at lag tau is about 1/e
    lag = int(p.float_tau_s * RATE_HZ)
    e = np.array([f.error_enu_m[0] for f in fixes])
    r = np.corrcoef(e[:-lag], e[lag:])[0, 1]
    assert r == pytest.approx(math.exp(-1), abs=0.15)
    expected = p.jump_rate_hz * share / p.outage_above * seconds
    assert 0.5 * expected < rx.jumps < 1.6 * expected
    jumped = np.array([math.hypot(*f.error_enu_m) for f in fixes if f.jumping])
    assert jumped.max() > p.jump_m[0]  # a jump is decimetres, beyond the wander


def test_dense_canopy_has_outages_of_the_configured_length():
    p = CanopyParams(seed=3)
    rx, fixes = run(p, [0.9] * int(3000 * RATE_HZ))
    runs, start = [], None
    for i, f in enumerate(fixes + [None]):
        out = f is not None and f.mode in ("no_fix", "single")
        if out and start is None:
            start = i
        elif not out and start is not None:
            runs.append((i - start) / RATE_HZ)
            start = None
    assert len(runs) == rx.outages > 10
    lo, hi = p.outage_s
    assert all(lo - 0.2 <= r <= hi + 0.2 for r in runs[:-1]), runs
    assert {"no_fix", "single"} <= {f.mode for f in fixes}


def test_rtk_fixed_returns_after_the_refix_time_in_open_sky():
    p = CanopyParams(seed=1)
    shares = [0.5] * 600 + [0.0] * 200  # 60 s in the lane, then the headland
    _, fixes = run(p, shares)
    first_fixed = next(i for i, f in enumerate(fixes) if f.mode == "rtk_fixed")
    assert first_fixed / RATE_HZ == pytest.approx(60.0 + p.refix_s, abs=0.11)
    assert all(f.mode == "rtk_fixed" for f in fixes[first_fixed:])
    tail = np.array([f.error_enu_m for f in fixes[first_fixed:]])
    assert np.abs(tail).max() < 5 * 0.015


def test_seeded():
    shares = [0.6] * 3000
    a = [f.error_enu_m for f in run(CanopyParams(seed=5), shares)[1]]
    b = [f.error_enu_m for f in run(CanopyParams(seed=5), shares)[1]]
    c = [f.error_enu_m for f in run(CanopyParams(seed=6), shares)[1]]
    assert a == b and a != c


@pytest.mark.parametrize(
    "section, said",
    [
        ({"crown_base_m": 4.0, "crown_top_m": 3.0}, "crown_base_m: must be below crown_top_m"),
        ({"fixed_below": 0.8, "outage_above": 0.5}, "fixed_below: must not exceed outage_above"),
        ({"jump_m": [1.0, 0.2]}, "canopy.jump_m"),
        ({"crown_radius_m": -1}, "crown_radius_m"),
    ],
)
def test_a_bad_canopy_section_is_refused_naming_the_key(section, said):
    with pytest.raises(ConfigError, match=said):
        build(CanopyParams, section, "scenario.yaml", "canopy")


def test_the_simulated_receiver_reports_what_the_canopy_lets_it_see():
    """The emitter under a lane's crowns: float (quality 5) with the understated GST sigma
    between the rows, fixed (4) again ``refix_s`` after the antenna leaves them; the positions
    it reports carry the canopy's error."""
    from drivers.nmea import NmeaStream
    from mower_base.messages import GnssFix
    from sim_hw.gnss_emitter import GnssEmitter, GnssSimParams
    from sim_hw.state import TrueState

    p = CanopyParams(seed=2)
    crowns = lane_crowns(p)  # rows along x from -20 to 20 m
    em = GnssEmitter(GnssSimParams(canopy=p, crowns=crowns))
    rx = NmeaStream()
    speed = 1.0
    fixes: list[tuple[float, GnssFix]] = []
    canopy: dict[float, object] = {}  # the canopy receiver's epochs, by time
    t, dt = 0.0, 0.02
    while t < 40.0:  # from x = 0 (mid-lane) to x = 40 (20 m past the row end)
        st = TrueState(x_m=speed * t, y_m=0.0, yaw_rad=0.0, speed_mps=speed)
        for m in rx.feed(em.step(t, t + dt, st), t + dt):
            if isinstance(m, GnssFix):
                fixes.append((speed * (t + dt), m))
        if em.last_canopy_fix is not None:
            canopy[em.last_canopy_fix[0]] = em.last_canopy_fix[1]
        t += dt
    lane = [m for x, m in fixes if x < 15.0]
    assert lane and {m.quality for m in lane} == {5}
    inside = [f for t, f in canopy.items() if speed * t < 15.0]
    stated = [f.reported_sigma_m for f in inside]
    true = [f.true_sigma_m for f in inside]
    for m in lane:  # the GST states the canopy's understated sigma, not the true one
        assert min(stated) - 0.005 <= m.sigma_lat_m <= max(stated) + 0.005 < min(true)
    open_sky = [(x, m) for x, m in fixes if x > 27.0 + p.refix_s * speed + 0.5]
    assert open_sky and {m.quality for _, m in open_sky} == {4}
    first_fixed = min(x for x, m in fixes if m.quality == 4)
    assert 20.0 < first_fixed < 30.0 + p.refix_s * speed
    assert em.time_by_mode_s["rtk_float"] > 15.0 and em.time_by_mode_s["rtk_fixed"] > 5.0


def test_a_bad_canopy_in_a_scenario_is_exit_2_before_anything_runs(tmp_path, capsys):
    from mower_base.scenario import paper_scenario_path
    from mower_ctl.cli import main

    bad = tmp_path / "canopy.yaml"
    bad.write_text(
        paper_scenario_path("paper_field_1").read_text()
        + "canopy: {crown_base_m: 5.0, crown_top_m: 3.0}\n"
    )
    assert main(["--sim", "--scenario", str(bad)]) == 2
    assert "canopy.crown_base_m: must be below crown_top_m" in capsys.readouterr().err
