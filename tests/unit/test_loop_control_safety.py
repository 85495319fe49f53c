"""The loop's deadlines and overruns, the tracker's limits, the supervisor and the gate."""

import itertools
import math

import numpy as np
import pytest

from drivers.ntrip_config import NtripConfig
from mower_base.clock import SimClock
from mower_ctl.config.control import ControlConfig, SafetyConfig
from mower_ctl.config.planner import PAPER_FIELD
from mower_ctl.control import (
    MotionLimiter,
    ReferencePlanner,
    RowPose,
    _differences,
    approach_speed_mps,
    corridor_polygon,
    pure_pursuit_curvature,
)
from mower_ctl.guard import corrections_stale
from mower_ctl.loop import Loop, Task
from mower_ctl.obstacles import ObstacleMemory
from mower_ctl.safety import (
    Decision,
    Inputs,
    IntrusionMonitor,
    Reason,
    State,
    Supervisor,
    gate,
)

# ------------------------------------------------------------------ loop


def test_tasks_run_at_their_rates_with_absolute_deadlines():
    calls = {"fast": [], "slow": []}
    fake = (0.001 * k for k in itertools.count())  # each timer read advances 1 ms
    loop = Loop(
        0.02,
        [
            Task("fast", 0.02, 0.005, lambda now: calls["fast"].append(now)),
            Task("slow", 0.1, 0.0005, lambda now: calls["slow"].append(now)),
        ],
        timer=lambda: next(fake),
    )
    clock = SimClock()
    for _ in range(500):  # 10 s
        loop.tick(clock.now())
        clock.advance(0.02)
    assert len(calls["fast"]) == 500
    assert len(calls["slow"]) == 100  # 10 Hz out of a 50 Hz loop, no drift
    assert np.allclose(np.diff(calls["slow"]), 0.1)
    s = loop.summary()
    assert s["slow"]["overruns"] == 100 and s["fast"]["overruns"] == 0  # 1 ms vs budgets


def test_a_late_loop_counts_skipped_deadlines_and_does_not_replay_them():
    n = []
    loop = Loop(0.02, [Task("t", 0.02, 1.0, lambda now: n.append(now))])
    loop.tick(0.0)
    loop.tick(0.2)  # 9 deadlines missed
    loop.tick(0.22)
    assert len(n) == 3 and loop.task("t").stats.skipped == 9


def test_after_each_runs_between_the_tasks_that_ran():
    seen = []
    loop = Loop(
        0.02,
        [
            Task("a", 0.02, 1.0, lambda now: seen.append("a")),
            Task("b", 0.1, 1.0, lambda now: seen.append("b")),
        ],
        after_each=lambda: seen.append("|"),
    )
    loop.tick(0.0)
    loop.tick(0.02)  # b is not due
    assert seen == ["a", "|", "b", "|", "a", "|"]


def test_run_paces_on_the_clock():
    clock = SimClock()
    n = []
    loop = Loop(0.02, [Task("t", 0.02, 1.0, lambda now: n.append(now))])
    loop.run(clock, should_stop=lambda: clock.now() >= 1.0 - 1e-9)
    assert len(n) == 50 and max(loop.tick_jitter_s) < 1e-9


# ------------------------------------------------------------------ control


def test_pure_pursuit_curvature_of_an_arc():
    R = 2.0
    a = np.linspace(0, 1.0, 200)
    path = np.stack([R * np.sin(a), R * (1 - np.cos(a))], 1)  # left turn, radius 2
    k = pure_pursuit_curvature(path, RowPose(0.0, 0.0, 0.0), 0.8)
    assert k == pytest.approx(1 / R, rel=0.02)
    assert pure_pursuit_curvature(path * [1, -1], RowPose(0, 0, 0), 0.8) == pytest.approx(
        -1 / R, rel=0.02
    )


def test_limiter_respects_acceleration_yaw_rate_and_wheel_speed():
    cfg = ControlConfig(cruise_mps=0.5, accel_mps2=0.5, max_yaw_rate_radps=0.4, max_wheel_mps=0.55)
    lim = MotionLimiter(cfg, track_width_m=0.6)
    vs = [lim.step(1.0, 0.0, 0.02).v_mps for _ in range(100)]
    assert np.all(np.diff(vs) <= 0.5 * 0.02 + 1e-12) and vs[-1] == pytest.approx(0.5)
    m = lim.step(0.5, 2.0, 0.02)  # curvature 2/m at 0.5 m/s would be 1 rad/s
    assert abs(m.omega_radps) <= 0.4 + 1e-12 and m.omega_radps / m.v_mps == pytest.approx(2.0)
    left, right = lim.wheels(m)
    assert max(abs(left), abs(right)) <= 0.55 + 1e-12
    assert (right - left) / 0.6 / ((right + left) / 2) == pytest.approx(2.0)  # same curvature


def test_approach_speed_stops_at_the_goal():
    cfg = ControlConfig()
    assert approach_speed_mps(cfg, cfg.goal_tolerance_m) == 0.0
    assert approach_speed_mps(cfg, 5.0) > cfg.cruise_mps


def test_reference_planner_goes_round_an_inflated_obstacle():
    cfg = ControlConfig()
    rp = ReferencePlanner(cfg, PAPER_FIELD, 4.0)
    rp.update((20.0, 0.0), np.array([[4.0, 0.05]]), np.array([0.1]), s_now=0.0)
    ref = rp.reference(RowPose(0.0, 0.0, 0.0))
    assert len(ref) == 51
    clearance = np.hypot(*(ref - [4.0, 0.05]).T).min()
    assert clearance >= 0.1 + cfg.half_width_m + 0.2 - 0.02  # hard clearance of improved-plus
    assert np.abs(ref[:, 1]).max() <= 2.0 - cfg.half_width_m - 0.2 + 1e-9


def test_reference_planner_rebuilds_exactly_when_the_field_would_change():
    rp = ReferencePlanner(ControlConfig(), PAPER_FIELD, 4.0)
    goal, obs, rad = (20.0, 0.0), np.array([[6.0, 0.3], [9.0, -0.4]]), np.array([0.1, 0.15])
    assert rp.update(goal, obs, rad, s_now=0.0, now_s=0.0)  # the first build
    jitter = obs + [[0.04, -0.03], [-0.05, 0.02]]  # perception noise: the same field
    steps = [rp.update(goal, jitter, rad, s_now=0.5 * k, now_s=0.1 * k) for k in range(1, 7)]
    assert steps == [False] * 6 and rp.builds == 1  # 3 m travelled, 0.6 s, nothing changed
    assert rp.update(goal, jitter, rad, s_now=3.1, now_s=0.7)  # near the window's far end
    b = rp.builds
    assert not rp.update(goal, jitter, rad, s_now=3.1, now_s=4.0)
    assert rp.update(goal, jitter, rad, s_now=3.1, now_s=5.8)  # the age backstop (5 s)
    assert rp.update(goal, jitter, rad, s_now=1.9, now_s=5.9)  # moved back 1.2 m (a reset)
    assert rp.update(goal, jitter[:1], rad[:1], s_now=1.9, now_s=6.0)  # one vanished
    assert rp.update(goal, jitter, rad, s_now=1.9, now_s=6.1)  # it came back
    drifted = jitter + [[0.06, 0.0], [0.0, 0.0]]
    assert not rp.update(goal, drifted, rad, s_now=1.9, now_s=6.2)  # 6 cm from the build
    assert rp.update(goal, drifted + [[0.05, 0.0], [0, 0]], rad, s_now=1.9, now_s=6.3)
    assert rp.update(goal, drifted, rad + [0.0, 0.12], s_now=1.9, now_s=6.4)  # grew
    assert rp.update((20.0, 0.5), drifted, rad, s_now=1.9, now_s=6.5)  # a new goal
    assert rp.builds == b + 7


def test_corridor_polygon_is_the_band_swept_along_the_path():
    hw = 0.4
    # straight path: the rectangle [start, end] x [-hw, hw], extended past the path's end
    poly = corridor_polygon(np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]), 0.5, 3.0, hw)
    k = len(poly) // 2
    assert k == 26 and np.allclose(poly[:, 0].min(), 0.5) and np.allclose(poly[:, 0].max(), 3.0)
    assert np.allclose(poly[:k, 1], hw) and np.allclose(poly[k:, 1], -hw)
    assert np.all(np.diff(poly[:k, 0]) > 0) and np.all(np.diff(poly[k:, 0]) < 0)  # left fwd
    # an arc of radius 3 m turning left: left side at 3 - hw from the centre, right at 3 + hw
    a = np.linspace(0.0, 1.2, 60)
    arc = np.column_stack([3.0 * np.sin(a), 3.0 - 3.0 * np.cos(a)])
    poly = corridor_polygon(arc, 0.0, 3.0, hw)
    k = len(poly) // 2
    r = np.hypot(poly[:, 0], poly[:, 1] - 3.0)
    assert np.allclose(r[:k], 3.0 - hw, atol=2e-3) and np.allclose(r[k:], 3.0 + hw, atol=2e-3)
    # no usable path (a point, repeated points): the band straight ahead
    for degenerate in (np.zeros((1, 2)), np.zeros((4, 2))):
        poly = corridor_polygon(degenerate, 0.0, 1.0, hw)
        assert np.allclose(np.abs(poly[:, 1]), hw) and np.allclose(poly[:, 0].max(), 1.0)
    for n in (2, 3, 41):
        f = np.random.default_rng(n).normal(size=n)
        assert np.array_equal(_differences(f), np.gradient(f))


# ------------------------------------------------------------------ safety


def inputs(now, **kw):
    base = dict(
        now_s=now,
        lidar_last_s=now,
        imu_last_s=now,
        pose_last_s=now,
        gnss_quality=4,
        gnss_last_used_s=now,
        pose_sigma_xy_m=0.02,
        drives_enabled=True,
        drive_heartbeat_age_s=0.05,
    )
    base.update(kw)
    return Inputs(**base)


def running_supervisor():
    sup = Supervisor(SafetyConfig())
    assert sup.update(inputs(0.0)).state is State.IDLE
    sup.start()
    d = sup.update(inputs(0.02))
    assert d.state is State.RUNNING and d.blade_on and d.speed_scale == 1.0
    return sup


def test_every_stale_input_stops_never_all_clear():
    for key, timeout in [("lidar_last_s", 0.3), ("imu_last_s", 0.2), ("pose_last_s", 1.0)]:
        sup = running_supervisor()
        d = sup.update(inputs(10.0, **{key: 10.0 - timeout + 0.01}))
        assert d.state is State.RUNNING
        d = sup.update(inputs(10.0, **{key: 10.0 - timeout - 0.01}))
        assert d.state is State.PAUSED and not d.blade_on and d.speed_scale == 0.0
    sup = running_supervisor()
    assert sup.update(inputs(1.0, lidar_last_s=None)).state is State.PAUSED  # never seen
    sup = running_supervisor()
    assert sup.update(inputs(1.0, pose_sigma_xy_m=math.nan)).state is State.PAUSED


def test_gnss_degraded_slows_then_lost_stops():
    sup = running_supervisor()
    d = sup.update(inputs(1.0, gnss_quality=5))  # RTK float
    assert d.state is State.RUNNING and d.speed_scale == 0.5 and not d.blade_on
    d = sup.update(inputs(5.0, gnss_quality=0, gnss_last_used_s=2.1))
    assert d.state is State.RUNNING
    d = sup.update(inputs(5.2, gnss_quality=0, gnss_last_used_s=2.1))
    assert d.state is State.PAUSED and "gnss_lost" in d.reasons


def test_stale_corrections_degrade_without_pausing_and_a_start_is_not_refused():
    sup = running_supervisor()
    d = sup.update(inputs(1.0, corrections_stale=True))  # still RTK fixed by the receiver
    assert d.state is State.RUNNING and d.speed_scale == 0.5 and not d.blade_on
    assert d.degraded == (Reason.CORRECTIONS_STALE,) and d.reasons == ()
    d = sup.update(inputs(1.5, corrections_stale=True, gnss_quality=5))  # then float
    assert d.state is State.RUNNING and d.speed_scale == 0.5 and not d.blade_on
    d = sup.update(inputs(3.0))
    assert d.blade_on and d.speed_scale == 1.0 and d.degraded == ()
    assert sup.degradations == [{"t_s": 1.0, "end_s": 3.0, "reason": "corrections_stale"}]
    # IDLE with stale corrections: a start is accepted (the run is degraded, not refused)
    idle = Supervisor(SafetyConfig())
    assert idle.update(inputs(0.0, corrections_stale=True)).state is State.IDLE
    assert idle.command("start") == (True, "starting the mission")


def test_corrections_stale_only_past_the_limit_and_never_without_a_client():
    cfg = NtripConfig(max_correction_age_s=5.0)
    assert not corrections_stale(None, cfg)  # no NTRIP client: nothing to judge
    assert not corrections_stale(5.0, cfg) and corrections_stale(5.01, cfg)
    assert corrections_stale(math.inf, cfg) and corrections_stale(math.nan, cfg)


def test_a_pose_reset_pauses_the_robot_over_the_jump():
    sup = running_supervisor()
    d = sup.update(inputs(5.0, pose_reset_s=5.0))
    assert d.state is State.PAUSED and "pose_reset" in d.reasons and not d.blade_on
    d = sup.update(inputs(5.0 + SafetyConfig().pose_reset_pause_s - 0.01, pose_reset_s=5.0))
    assert d.state is State.PAUSED
    t = 5.0 + SafetyConfig().pose_reset_pause_s + 0.01
    assert "pose_reset" not in sup.update(inputs(t, pose_reset_s=5.0)).reasons
    t += SafetyConfig().resume_delay_s + 0.02
    assert sup.update(inputs(t, pose_reset_s=5.0)).state is State.RUNNING


def test_pause_resumes_after_the_delay_and_records_the_stop():
    sup = running_supervisor()
    for _ in range(2):
        sup.zones(stop_points=50, slow_points=80)
    d = sup.update(inputs(3.0))
    assert d.state is State.PAUSED and d.reasons == ("obstacle_stop_zone",)
    for _ in range(10):
        sup.zones(0, 0)
    assert sup.update(inputs(3.5)).state is State.PAUSED  # clear, waiting resume_delay_s
    assert sup.update(inputs(4.49)).state is State.PAUSED
    assert sup.update(inputs(4.51)).state is State.RUNNING
    assert [(s.t_s, s.reason) for s in sup.stops] == [(3.0, "obstacle_stop_zone")]


def test_a_blocked_path_is_named_beside_the_stop_zone_and_alone_does_not_pause():
    sup = running_supervisor()
    assert sup.update(inputs(1.0, path_blocked=True)).state is State.RUNNING
    for _ in range(2):
        sup.zones(stop_points=50, slow_points=80)
    d = sup.update(inputs(1.1, path_blocked=True))
    assert d.state is State.PAUSED
    assert d.reasons == ("obstacle_stop_zone", "path_blocked")
    assert d.text == "obstacle_stop_zone,path_blocked"


def test_a_single_noisy_scan_does_not_stop():
    sup = running_supervisor()
    sup.zones(50, 0)
    sup.zones(0, 0)
    assert sup.update(inputs(1.0)).state is State.RUNNING


def test_faults_latch_until_reset():
    sup = running_supervisor()
    d = sup.update(inputs(1.0, drive_heartbeat_age_s=0.6))
    assert d.state is State.FAULT and d.reasons == ("drive_heartbeat_lost",) and not d.blade_on
    assert sup.update(inputs(2.0)).state is State.FAULT  # healthy again: still latched
    assert sup.reset()
    # the vehicle's way: a reset leaves it IDLE, an operator starts it again
    assert sup.update(inputs(2.1)).state is State.IDLE
    assert sup.command("start") == (True, "starting the mission")
    assert sup.update(inputs(2.2)).state is State.RUNNING
    d = sup.update(inputs(3.0, drive_faults=("node 1: fault (EMCY 0x2310)",)))
    assert d.state is State.FAULT
    # a simulation's: started by itself, it resumes by itself once reset
    auto = Supervisor(SafetyConfig(), autostart=True)
    assert auto.update(inputs(0.0)).state is State.IDLE
    assert auto.update(inputs(0.02)).state is State.RUNNING
    assert auto.update(inputs(1.0, drive_heartbeat_age_s=0.6)).state is State.FAULT
    assert auto.reset() and auto.update(inputs(1.1)).state is State.RUNNING


def test_controlled_stop():
    sup = running_supervisor()
    sup.request_stop("sigterm")
    d = sup.update(inputs(1.0))
    assert d.state is State.STOPPING and d.speed_scale == 0.0 and not d.blade_on
    sup.finished_stopping()
    assert sup.update(inputs(1.5)).state is State.STOPPED
    assert sup.stops[-1].reason == "sigterm"


def test_gate_only_reduces_and_never_passes_nan():
    run = Decision(State.RUNNING, 0.5, (), True)
    g = gate(0.4, -0.2, run, max_wheel_mps=1.2)  # within 0.5 x 1.2: unchanged
    assert (g.left_mps, g.right_mps, g.blade_on) == (0.4, -0.2, True)
    g = gate(1.0, 0.5, run, max_wheel_mps=1.2)  # over the 0.6 cap: scaled as a whole
    assert (g.left_mps, g.right_mps) == pytest.approx((0.6, 0.3)) and g.reduced
    for bad in (math.nan, math.inf, -math.inf):
        g = gate(bad, 0.3, run, 1.2)
        assert (g.left_mps, g.right_mps, g.blade_on) == (0.0, 0.0, False)
    for st in (State.PAUSED, State.FAULT, State.STOPPING, State.IDLE):
        g = gate(0.4, 0.4, Decision(st, 1.0, (), True), 1.2)
        assert (g.left_mps, g.right_mps, g.blade_on) == (0.0, 0.0, False)
    rng = np.random.default_rng(0)
    for l, r, k in rng.uniform([-2, -2, -1], [2, 2, 2], size=(500, 3)):
        g = gate(l, r, Decision(State.RUNNING, k, (), False), 1.2)
        assert abs(g.left_mps) <= abs(l) and abs(g.right_mps) <= abs(r)
        assert g.left_mps * l >= 0 and g.right_mps * r >= 0
        assert max(abs(g.left_mps), abs(g.right_mps)) <= max(k, 0) * 1.2 + 1e-12


def test_intrusion_only_for_what_appears_close_and_clears_when_gone():
    cfg = SafetyConfig()
    mon = IntrusionMonitor(cfg)
    static = [(4.0, 0.1)]  # seen from afar, then approached
    for k in range(8):
        x = 4.0 - 0.3 * k
        assert not mon.update(static, [(x, 0.1)])
    person = (12.0, 0.0)
    assert mon.update(static + [person], [(1.0, 0.1), (2.0, 0.0)])
    for _ in range(20):  # stays while the person stands there (moving a little)
        assert mon.update(static + [(12.05, 0.1)], [(1.0, 0.1), (2.0, 0.1)])
    for _ in range(cfg.zone_clear_scans - 1):
        assert mon.update(static, [(1.0, 0.1)])
    assert not mon.update(static, [(1.0, 0.1)])
    # something new but far ahead or beside the lane is not an intrusion
    assert not mon.update(static + [(30.0, 0.0)], [(1.0, 0.1), (20.0, 0.0)])


def test_a_trunk_that_turns_from_a_row_member_into_an_obstacle_did_not_appear():
    """At a change of lane a row-end trunk of the last lane's rows is no member of the new
    lane's: it turns up among the obstacles, close ahead, having been seen all along
    (bench_mission seed 3 stood PAUSED for ever on two such trunks)."""
    cfg = SafetyConfig()
    mon = IntrusionMonitor(cfg)
    trunk = (10.0, 2.0)
    for _ in range(8):  # seen as a trunk of the rows, not an obstacle
        assert not mon.update([], [], [trunk])
    assert not mon.update([trunk], [(1.5, 0.0)])  # now an obstacle 1.5 m ahead
    # something that was in neither list still appears
    assert mon.update([trunk, (11.0, 2.0)], [(1.5, 0.0), (1.2, 0.1)])


def test_after_a_pose_jump_what_was_seen_moves_with_it():
    cfg = SafetyConfig()
    for shifted in (True, False):
        mon = IntrusionMonitor(cfg)
        for k in range(8):  # a post approached: 1.5 m ahead at the end
            assert not mon.update([(4.0, 0.1)], [(3.6 - 0.3 * k, 0.1)])
        # the pose jumps 0.5 m back along x: the same post is now placed 0.5 m further on
        if shifted:
            mon.shift(0.5, 0.0)
        assert mon.update([(4.5, 0.1)], [(1.5, 0.1)]) is (not shifted)
    memory = ObstacleMemory()
    memory.update(np.array([[4.0, 0.1]]), np.array([0.2]), 0.0)
    memory.shift(0.5, -0.2)
    memory.update(np.array([[4.5, -0.1]]), np.array([0.2]), 0.1)
    centres, radii = memory.arrays()
    assert centres.tolist() == [[4.5, pytest.approx(-0.1)]] and memory.items[0].hits == 2
