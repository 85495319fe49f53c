"""The tick as data (issue 15): one frame per tick, filled by the stages in order.

Through the whole controller in lockstep on paper field 1, with the GNSS jump fault (fixes
0.5 m ahead for 6 s: the pose filter re-initializes its position twice): every tick's frame is
complete when its sinks see it, what was sent is what the gate let through, the gate never
adds to what the tracker wanted, and the filter's position jump arrives on the pose
(``Pose2D.reset_count``) and reaches the supervisor in the same tick. The same run shows
what the fault does to the robot: it slows, pauses over each reset and completes the row.
"""

from __future__ import annotations

import math

import pytest

from mower_base.scenario import paper_scenario_path
from mower_ctl.config import load_scenario
from mower_ctl.frame import Action, Frame, ScanOutcome
from mower_ctl.safety import Reason, State
from mower_ctl.sim import SimRun, public
from sim_hw.orchard import GNSS_JUMP_M, Fault
from tests.system.test_sim_controller import CFG, CRUISE, assert_blade_off_when_stopped, speed_at

# the tests share the module's run: one worker takes them all (--dist loadgroup)
pytestmark = [pytest.mark.timeout(300), pytest.mark.xdist_group(__name__)]


class Tape:
    """What a sink keeps of each frame: small numbers, never the scans themselves."""

    def __init__(self) -> None:
        self.rows: list[dict] = []
        self.incomplete: list[float] = []
        self.memory_before: list = []

    def __call__(self, f: Frame) -> None:
        parts = (f.drained, f.localized, f.seen, f.tracking, f.guarded, f.sent)
        if any(p is None for p in parts):
            self.incomplete.append(f.t_s)
            return
        g, loc = f.guarded, f.localized
        self.rows.append(
            {
                "t": f.t_s,
                "scans": len(f.drained.scans),
                "scan_stamp": f.drained.scan.stamp_s if f.drained.scan else None,
                "seen_stamp": f.seen.scan_stamp_s,
                "outcome": f.seen.outcome,
                "wanted": f.tracking.wanted_mps,
                "gated": (g.gated.left_mps, g.gated.right_mps),
                "sent": f.sent,
                "state": g.decision.state,
                "reasons": g.decision.reasons,
                "reset_count": loc.pose.reset_count,
                "shift": loc.reset_shift_row_m,
                "reset_shift_enu": loc.pose.reset_shift_enu_m,
                "obstacles": len(f.seen.obstacles_sd),
            }
        )


@pytest.fixture(scope="module")
def taped():
    sc = load_scenario(paper_scenario_path("paper_field_1"))
    r = SimRun(sc, CFG, faults=(Fault.parse("gnss-jump@8+6"),))
    tape = Tape()

    def broken(frame) -> None:  # a recorder whose disk is gone
        if frame.t_s > 2.0:
            raise OSError(28, "No space left on device")

    r.ctl.add_frame_sink("broken", broken)  # attached first: the tape comes after it
    r.ctl.add_frame_sink("tape", tape)
    s = public(r.run())
    assert s["success"], s  # the broken sink stopped nothing
    return r, tape, s


def test_every_frame_is_complete_and_the_command_flows_one_way(taped):
    r, tape, _ = taped
    rows = tape.rows
    assert tape.incomplete == []
    assert len(rows) == r.ctl.loop.ticks  # one frame a tick, each seen once
    # the sink after a failing one still ran every tick; the failures are counted by name
    assert r.ctl.sink_errors["tape"] == 0
    assert r.ctl.sink_errors["broken"] == sum(x["t"] > 2.0 for x in rows) > 1000
    assert [x["t"] for x in rows] == sorted({x["t"] for x in rows})
    # the scan the sight stage looked at is the tick's newest, never an older one
    for x in rows:
        assert x["seen_stamp"] == x["scan_stamp"]
        assert (x["outcome"] is ScanOutcome.NONE) == (x["scans"] == 0)
    assert sum(x["scans"] for x in rows) == r.ctl.telemetry.scans
    assert sum(x["outcome"] is ScanOutcome.PERCEIVED for x in rows) >= 0.9 * sum(
        x["scans"] > 0 for x in rows
    )
    # the gate only ever reduces; what was sent is what it let through; nothing moves
    # unless the decision of that tick is RUNNING
    sent = [x for x in rows if x["sent"].action is Action.COMMAND]
    assert len(sent) >= 0.95 * len(rows)
    for x in sent:
        for want, got in zip(x["wanted"], x["gated"], strict=True):
            assert abs(got) <= abs(want) + 1e-12
        assert (x["sent"].left_mps, x["sent"].right_mps) == x["gated"]
        if x["state"] is not State.RUNNING:
            assert x["gated"] == (0.0, 0.0)
    assert all(isinstance(r_, Reason) for x in rows for r_ in x["reasons"])
    # the last frame: the stop finished, the drives were shut down in that very tick
    assert rows[-1]["state"] is State.STOPPED
    assert any(x["sent"].shutdown for x in rows)


def test_a_position_jump_arrives_on_the_pose_and_pauses_in_the_same_tick(taped):
    r, tape, _ = taped
    jumps = [x for x in tape.rows if x["shift"] is not None]
    assert len(jumps) == 2 == r.ctl.ekf.counters["gnss_reset"]
    after = CFG.fusion.gnss_reset_after_s
    counts = [x["reset_count"] for x in tape.rows]
    for n, (j, onset, sign) in enumerate(zip(jumps, (8.0, 14.0), (1.0, -1.0), strict=True)):
        assert onset + after - 0.15 <= j["t"] <= onset + after + 0.15
        # the counter steps once, at that tick; the shift is the jump, along the row
        k = tape.rows.index(j)
        assert counts[k - 1] == n and counts[k] == n + 1
        ds, dd = j["shift"]
        assert ds == pytest.approx(sign * GNSS_JUMP_M, abs=0.06) and abs(dd) <= 0.06
        assert math.hypot(*j["reset_shift_enu"]) == pytest.approx(math.hypot(ds, dd), abs=1e-9)
        # the supervisor sees the reset in that same tick's decision
        assert Reason.POSE_RESET in j["reasons"]
    assert counts[-1] == 2


def test_a_gnss_jump_pauses_over_the_pose_reset_and_the_row_is_completed(taped):
    # Fixes that agree with one another 0.5 m ahead of the truth (a wrong RTK fix), and 6 s
    # later back: each time the gate rejects them until the filter re-initializes from them.
    r, _, s = taped
    assert s["success"], s
    after = CFG.fusion.gnss_reset_after_s
    resets = [st["t_s"] for st in s["stops"] if "pose_reset" in st["reason"]]
    assert len(resets) == 2
    assert resets[0] == pytest.approx(8.0 + after, abs=0.2)
    assert resets[1] == pytest.approx(14.0 + after, abs=0.2)
    # while every fix is refused: as without a fix (slow, blade off); paused over each jump
    assert speed_at(r, 9.5) <= CFG.safety.degraded_speed_scale * CRUISE + 0.03
    assert speed_at(r, 9.5) > 0.1
    for t in resets:
        assert speed_at(r, t + CFG.safety.pose_reset_pause_s - 0.2) == pytest.approx(0, abs=0.01)
    assert_blade_off_when_stopped(r)
