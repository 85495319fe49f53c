"""The start-up procedure (drivers.cia402.startup) against emulated drives, in lockstep."""

from __future__ import annotations

import pytest

from drivers import canopen_codec as co
from drivers.motors import DriveStartError
from tests.drivers.drive_rig import Rig, zlac_config


def test_a_drive_in_fault_at_start_is_reset_then_enabled():
    rig = Rig(zlac_config())
    try:
        rig.advance(0.001)  # boot
        rig.sim.emulator(2).inject_overcurrent()
        rig.ds.start(timeout_s=1.0)
        assert rig.sim.emulator(2).first_event("fault_reset") is not None
        assert rig.sim.emulator(1).first_event("fault_reset") is None
        assert all(e.state == co.Cia402State.OPERATION_ENABLED for e in rig.sim.nodes())
    finally:
        rig.close()


@pytest.mark.parametrize(
    ("emulator_kw", "message"),
    [
        (
            {"state_delay_s": 10.0},  # the drive does not follow the controlword
            r"drive node 1: after controlword 0x06 the statusword 0x6041 is 0x0240 "
            r"\(SWITCH_ON_DISABLED\), wanted READY_TO_SWITCH_ON",
        ),
        (
            {"mode_switch_delay_s": 10.0},  # nor switches to profile velocity
            r"drive node 1: 0x6061 modes of operation display is 0, wanted 3 "
            r"\(profile velocity\)",
        ),
    ],
    ids=["state", "mode"],
)
def test_a_drive_that_does_not_come_up_is_named_in_bounded_time(emulator_kw, message):
    rig = Rig(zlac_config(), **emulator_kw)
    try:
        with pytest.raises(DriveStartError, match=message):
            rig.ds.start(timeout_s=0.3)
        assert 0.3 <= rig.clock.t <= 0.32
        assert not rig.ds.heartbeat.on and not rig.ds.started
    finally:
        rig.close()
