"""Issue 17's "Done when": in --sim the controller takes its RTK corrections from the
simulated caster over real TCP and is RTK fixed; the caster going down at t = 10 s leads to
degraded at the configured correction age (slow, blade off), then float in the simulated
receiver (the blade interlock holds the blade off), and its return restores fixed and mowing.
Lockstep, simulated times; the rig's receiver ages are the defaults (float after 10 s,
re-fixed 2 s after the corrections return)."""

from __future__ import annotations

import dataclasses

import pytest

from mower_base.scenario import paper_scenario_path
from mower_ctl.config import load_config, load_scenario
from mower_ctl.sim import DEFAULT_CONFIG, SimRun, public
from sim_hw.rig import Rig

pytestmark = pytest.mark.timeout(300)
SC = load_scenario(paper_scenario_path("paper_field_1"))
BASE = load_config(DEFAULT_CONFIG)
# quick reconnects (wall-clock waits of the client's thread): lockstep outruns real time
# without the lane hold (issue 20: a good row fit would let the blade mow under float): these
# tests follow the corrections' way to the receiver's mode and to the supervisor
CFG = dataclasses.replace(
    BASE,
    ntrip=dataclasses.replace(
        BASE.ntrip, backoff_min_s=0.05, backoff_max_s=0.1, read_timeout_s=1.0
    ),
    safety=dataclasses.replace(BASE.safety, lane_hold_lateral_sigma_m=1e-6),
)
AGE = CFG.ntrip.max_correction_age_s
RIG = Rig().gnss
CRUISE = CFG.control.cruise_mps
SLOW = CRUISE * CFG.safety.degraded_speed_scale


def _run(events, duration_s=None):
    r = SimRun(SC, CFG, caster_events=tuple(events), duration_s=duration_s)
    return r, public(r.run())


def _rows(r, t0, t1):
    return [row for row in r.trace if t0 <= row[0] <= t1]


def test_caster_down_at_10s_degrades_floats_and_recovers():
    r, s = _run([(10.0, "stop"), (25.0, "restart")])
    assert s["success"], s["reason"]
    # the last epoch went out at t = 9 s and was written to the receiver in that tick
    (spell,) = s["degraded"]
    assert spell["reason"] == "corrections_stale"
    assert spell["t_s"] == pytest.approx(9.0 + AGE, abs=0.03)
    # the receiver: fixed, float once its corrections are older than its limit, fixed
    # again refix_s after they return (its own reading is a step after the controller's)
    modes = [(c["t_s"], c["mode"]) for c in s["fix_changes"]]
    assert [m for _, m in modes] == ["rtk_fixed", "rtk_float", "rtk_fixed"]
    assert modes[1][0] == pytest.approx(9.02 + RIG.rtk_float_after_s, abs=0.03)
    back = spell["end_s"]  # the controller's age is fresh again: the first epoch after 25 s
    assert 25.0 < back <= 27.0
    assert modes[2][0] == pytest.approx(back + RIG.refix_s, abs=0.1)
    assert s["fix_time_s"]["rtk_float"] == pytest.approx(modes[2][0] - modes[1][0], abs=0.05)
    # mowing at cruise speed with the blade on before; degraded: slow, blade off; float: the
    # blade interlock (not RTK fixed) keeps it off until fixed again; then mowing again
    before = _rows(r, 6.0, spell["t_s"] - 0.05)
    assert all(row[1] == "RUNNING" and row[2] for row in before)
    assert max(row[3] for row in before) == pytest.approx(CRUISE, abs=0.03)
    degraded = _rows(r, spell["t_s"] + 0.05, back - 0.05)
    assert all(row[1] == "RUNNING" and not row[2] for row in degraded)
    assert max(row[3] for row in _rows(r, spell["t_s"] + 2.0, back)) <= SLOW + 0.02
    assert all(not row[2] for row in _rows(r, back, modes[2][0]))
    after = _rows(r, modes[2][0] + 0.5, modes[2][0] + 3.0)
    assert after and all(row[1] == "RUNNING" and row[2] for row in after)
    assert max(row[3] for row in after) == pytest.approx(CRUISE, abs=0.03)
    # nothing else stopped the robot; every good frame the caster sent was counted by type
    assert [st["reason"] for st in s["stops"]] == ["mission_complete"]
    assert set(s["rtcm_frames"]) == {"1005", "1077", "1087"}
    assert s["correction_age_max_s"] == pytest.approx(back - 9.0, abs=0.05)
    assert s["ntrip"]["fail_closed"] == 1 and s["ntrip"]["fail_unreachable"] >= 1


def test_garbage_on_the_stream_degrades_the_same_way():
    # (a silent stream is the same to the receiver; its reconnect: tests/drivers/test_ntrip_client)
    r, s = _run([(10.0, "garbage"), (22.0, "clean")], duration_s=27.0)
    (spell,) = s["degraded"]
    assert spell["t_s"] == pytest.approx(9.0 + AGE, abs=0.03)
    assert 22.0 < spell["end_s"] <= 24.0
    modes = [(c["t_s"], c["mode"]) for c in s["fix_changes"]]
    assert [m for _, m in modes] == ["rtk_fixed", "rtk_float", "rtk_fixed"]
    assert modes[1][0] == pytest.approx(9.02 + RIG.rtk_float_after_s, abs=0.03)
    # nothing of the garbage reached the receiver: only good frames, by type
    assert r.ctl.dev.gnss.rtcm.stats.rejects == {} and r.ctl.dev.gnss.rtcm.stats.garbage_bytes == 0
    assert all(not row[2] for row in _rows(r, spell["t_s"] + 0.05, spell["end_s"]))
