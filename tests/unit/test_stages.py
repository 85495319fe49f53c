"""The tick's stages one by one (issue 15): reasons as words, drive faults in the drives'
words, the sight stage following a position jump of the pose filter."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mower_base.messages import DriveNodeHealth, DrivesHealth, Pose2D
from mower_base.scenario import World
from mower_ctl.config import Config
from mower_ctl.frame import Localized, ScanOutcome
from mower_ctl.geo import RowFrame
from mower_ctl.guard import drive_words
from mower_ctl.perception import RowGeometry
from mower_ctl.safety import Reason, State, Supervisor, reasons_text
from mower_ctl.sight import Sight
from tests.unit.test_loop_control_safety import inputs, running_supervisor


def node(node_id: int, **kw) -> DriveNodeHealth:
    base = dict(
        node_id=node_id,
        profile="generic",
        ok=True,
        nmt_state="OPERATIONAL",
        cia402_state="OPERATION_ENABLED",
        statusword=0x27,
        fault=False,
        heartbeat_age_s=0.05,
        heartbeat_lost=False,
    )
    base.update(kw)
    return DriveNodeHealth(**base)


def test_a_drive_fault_is_one_reason_with_the_drives_own_words():
    h = DrivesHealth(
        1.0,
        False,
        nodes=(
            node(1, fault=True, last_emcy_name="overcurrent"),
            node(2, heartbeat_age_s=0.3),
            node(3, dropped_out=True, dropout_reason="rebooted"),
        ),
    )
    words, age = drive_words(h)
    assert words == ("drive node 1: fault (overcurrent)", "drive node 3: rebooted")
    assert age == pytest.approx(0.3)
    assert drive_words(DrivesHealth(1.0, False, nodes=(node(1, heartbeat_lost=True),)))[1] == (
        math.inf
    )
    sup = running_supervisor()
    d = sup.update(inputs(1.0, drive_faults=words, drive_heartbeat_age_s=9.0))
    assert d.state is State.FAULT
    assert d.reasons == (Reason.DRIVE_FAULT, Reason.DRIVE_HEARTBEAT_LOST)
    assert d.detail == words
    assert d.text == "drive node 1: fault (overcurrent),drive node 3: rebooted,drive_heartbeat_lost"
    assert sup.faults[-1].reason == d.text == sup.stops[-1].reason
    # latched with its words until a reset, whatever the inputs say meanwhile
    assert sup.update(inputs(1.1)).text == d.text


def test_reasons_are_their_words_everywhere():
    assert str(Reason.PERSON_AHEAD) == "person_ahead" == Reason.PERSON_AHEAD
    assert f"{Reason.LIDAR_BLIND}" == "lidar_blind"
    assert reasons_text((Reason.GNSS_LOST, Reason.POSE_RESET)) == "gnss_lost,pose_reset"
    sup = Supervisor(Config().safety)
    sup.request_stop("sigterm")
    assert sup.update(inputs(0.0)).reasons == (Reason.SIGTERM,)
    with pytest.raises(ValueError):
        Supervisor(Config().safety).request_stop("because")


def localized(x_m: float, shift=None, shift_enu=(0.0, 0.0), resets=0) -> Localized:
    pose = Pose2D(
        0.0, x_m, 0.0, 0.0, sigma_xy_m=0.02, reset_count=resets, reset_shift_enu_m=shift_enu
    )
    return Localized(
        pose,
        None,
        None,
        0.0,
        0.0,
        (0.0, 0.0),
        reset_shift_row_m=shift,
        reset_shift_enu_m=None if shift is None else shift_enu,
    )


def test_the_sight_stage_moves_its_memory_with_a_position_jump():
    site = World()
    rows = RowFrame.from_world(site)
    sight = Sight(Config(), rows, RowGeometry(0.0, 0.0, site.row_bearing_deg, 4.0))
    sight.memory.update(np.array([[5.0, 0.3]]), np.array([0.2]), 0.0, np.array([True]))
    sight.memory_changed()  # as after a perceived scan
    seen = sight.update(None, False, localized(0.0), None, 0.1)
    assert seen.outcome is ScanOutcome.NONE and seen.scan_stamp_s is None
    assert seen.obstacles_sd.tolist() == [[5.0, 0.3]] and seen.persons.tolist() == [True]
    seen = sight.update(None, False, localized(0.5, (0.5, -0.1), (0.1, 0.5), 1), None, 0.2)
    assert seen.obstacles_sd[0].tolist() == pytest.approx([5.5, 0.2])
    # the person was last seen 1.2 s ago: no longer counted as there (person_memory_s 1.0)
    assert sight.update(None, False, localized(0.5), None, 1.2).persons.tolist() == [False]


def test_two_resets_in_one_tick_move_the_memory_by_both():
    """A GNSS reset and a rows reset between two ticks: the pose stage hands on the sum of
    their jumps (it handed on the last one's only), and the memory moves by both."""
    from mower_ctl.frame import Drained
    from mower_ctl.fusion import PoseEkf
    from mower_ctl.localize import Localizer

    site = World()
    rows = RowFrame.from_world(site)
    ekf = PoseEkf.from_config(Config(), site.datum)
    stage = Localizer(ekf, rows)
    assert stage.update(Drained(), 0.0).reset_shift_row_m is None
    east, north = rows.to_enu(1.0, 0.0) - np.array(rows.to_enu(0.0, 0.0))  # +s in ENU
    ekf._note_reset(0.05, (0.3 * east, 0.3 * north), "from GNSS")
    ekf._note_reset(0.08, (-0.2 * north, 0.2 * east), "onto the trunk rows")  # +d: left
    loc = stage.update(Drained(), 0.1)
    assert loc.reset_shift_row_m == pytest.approx((0.3, 0.2), abs=1e-9)
    assert loc.reset_shift_enu_m == pytest.approx(
        (0.3 * east - 0.2 * north, 0.3 * north + 0.2 * east), abs=1e-9
    )
    assert ekf.last_reset_shift_m == pytest.approx((-0.2 * north, 0.2 * east))  # the journal's
    sight = Sight(Config(), rows, RowGeometry(0.0, 0.0, site.row_bearing_deg, 4.0))
    sight.memory.update(np.array([[5.0, 0.3]]), np.array([0.2]), 0.0, np.array([False]))
    sight.memory_changed()
    seen = sight.update(None, False, loc, None, 0.1)
    assert seen.obstacles_sd[0].tolist() == pytest.approx([5.3, 0.5])
    assert stage.update(Drained(), 0.12).reset_shift_row_m is None  # each jump handed on once
