"""The wheel-side rule end to end: a left turn commanded is a left turn everywhere.

Every place that applies the rule is on this path: the configuration's wheel table, the drive
set's targets and feedback signs, the emulated drives' true wheel speeds, the odometry's sum
by side, the vehicle model. Swap the sides or a sign in any one of them and this fails.
"""

from __future__ import annotations

import pytest

from drivers.odometry import SkidSteerOdometry
from tests.drivers.drive_rig import Rig, cia402_config, zlac_config

TURN_MPS = (0.2, 0.4)  # the right side faster: a turn to the left (counterclockwise)


@pytest.mark.parametrize("make_config", [zlac_config, cia402_config], ids=["zlac", "cia402"])
def test_a_left_turn_is_a_left_turn_everywhere(make_config):
    rig = Rig(make_config())
    # whole motor rpm (a ZLAC8015D takes no fraction), so 2 % is the loop's, not the rounding's
    u = rig.ds.units
    left_mps, right_mps = (u.rpm_to_mps(round(u.mps_to_rpm(v))) for v in TURN_MPS)
    try:
        rig.ds.start(timeout_s=2.0)
        rig.run(1.5, left_mps, right_mps)  # ramps done
        odo = SkidSteerOdometry.from_config(rig.cfg)
        yaw0 = rig.vehicle.yaw_rad
        odo.update(rig.ds.poll(rig.clock.t))
        states, dyaw, dist = [], 0.0, 0.0
        for _ in range(50):  # 0.5 s of 10 ms ticks
            batch = rig.run(0.01, left_mps, right_mps)
            inc = odo.update(batch)
            states += batch
            if inc is not None:
                dyaw, dist = dyaw + inc.dyaw_rad, dist + inc.distance_m
        truth = rig.sim.wheel_speeds_mps()
        want = {w: left_mps if w.endswith("_left") else right_mps for w in truth}
        assert truth == pytest.approx(want, rel=0.02)
        assert rig.sim.side_speeds_mps() == pytest.approx((left_mps, right_mps), rel=0.02)
        for c in rig.cfg.wheel_channels:  # mirrored motors turn backwards for a wheel forward
            rpm = rig.sim.emulator(c.node_id).motor_rpm(c.channel)
            assert (rpm > 0) == (c.sign > 0), c
        fed = {s.wheel: s.velocity_mps for s in states}  # the last feedback of each wheel
        assert fed == pytest.approx(want, rel=0.02)
        track = rig.cfg.track_width_m
        assert dyaw == pytest.approx((right_mps - left_mps) / track * 0.5, rel=0.05)
        assert dist == pytest.approx(0.5 * (left_mps + right_mps) * 0.5, rel=0.05)
        assert rig.vehicle.yaw_rad - yaw0 == pytest.approx(dyaw, rel=0.05)
    finally:
        rig.close()
