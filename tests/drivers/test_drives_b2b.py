"""Back-to-back: the DriveSet against the emulated drives over a real python-can bus.

One suite, run on python-can ``virtual`` always and on ``socketcan`` when MOWER_VCAN names a
vcan interface (the same test class, subclassed per interface, as python-can's own
back-to-back tests do). Lockstep with a simulated clock: timing assertions are exact to one
emulator step.
"""

from __future__ import annotations

import math
import time

import can
import pytest

from drivers import canopen_codec as co
from drivers.motors import DriveStartError
from drivers.odometry import SkidSteerOdometry, integrate
from tests.drivers.drive_rig import VCAN, Rig, cia402_config, drain, sniffer, zlac_config

PROFILES = ("zlac8015d", "cia402")


class DrivesBackToBack:
    INTERFACE = "virtual"

    def config(self, profile: str, **kw):
        if profile == "zlac8015d":
            return zlac_config(self.INTERFACE, **kw)
        return cia402_config(self.INTERFACE, **kw)

    @pytest.fixture
    def make_rig(self):
        rigs: list[Rig] = []

        def make(profile: str = "zlac8015d", cfg_kw=None, **kw) -> Rig:
            rig = Rig(self.config(profile, **(cfg_kw or {})), **kw)
            rigs.append(rig)
            return rig

        yield make
        for r in rigs:
            r.close()

    def started(self, make_rig, profile: str = "zlac8015d", **kw) -> Rig:
        rig = make_rig(profile, **kw)
        rig.ds.start(timeout_s=2.0)
        return rig

    # ------------------------------------------------------------ start-up

    @pytest.mark.parametrize("profile", PROFILES)
    def test_start_configures_and_enables(self, make_rig, profile):
        rig = make_rig(profile)
        rig.ds.start(timeout_s=2.0)
        assert rig.clock.t < 0.5  # sim seconds: SDO round trips of one emulator step each
        cfg = rig.cfg
        for node in cfg.nodes:
            emu = rig.sim.emulator(node.node_id)
            assert emu.nmt == co.NmtState.OPERATIONAL
            assert emu.state == co.Cia402State.OPERATION_ENABLED
            assert emu.read(co.OD_MODES) == 3
            assert emu.read(co.OD_MODES_DISPLAY) == 3
            assert emu.read(co.OD_PRODUCER_HEARTBEAT) == 20
            assert emu.read(co.OD_CONSUMER_HEARTBEAT, 1) == (127 << 16) | 60
            assert emu.read(co.OD_ABORT_CONNECTION) == 3
            prof = emu.profile
            for number, pdo_map in prof.tpdo_maps().items():
                assert emu.read(co.OD_TPDO_MAP + number - 1, 0) == len(pdo_map)
                got = [emu.read(co.OD_TPDO_MAP + number - 1, s + 1) for s in range(len(pdo_map))]
                assert got == [e.mapping_value for e in pdo_map]
                assert emu.read(co.OD_TPDO_COMM + number - 1, 1) == co.tpdo_cob_id(
                    number, node.node_id
                )
                assert emu.read(co.OD_TPDO_COMM + number - 1, 5) == 20
            # vendor default TPDO4/RPDO3-4 left disabled
            assert emu.read(co.OD_TPDO_COMM + 3, 1) & co.PDO_COB_INVALID
            assert emu.read(co.OD_RPDO_COMM + 2, 1) & co.PDO_COB_INVALID
            # accel: 0.5 m/s^2 at the wheel as the profile's unit
            rpm_per_s = rig.ds.units.mps_to_rpm(0.5)
            assert emu.read(co.OD_PROFILE_ACCEL, prof.subindex(1)) == prof.accel_value(
                rpm_per_s, cfg.wheel.counts_per_rev
            )
        rig.run(0.2)
        h = rig.ds.health()
        assert h.ok, h.detail
        assert all(n.nmt_state == "OPERATIONAL" for n in h.nodes)
        assert all(n.heartbeat_age_s <= 0.03 for n in h.nodes)
        assert all(n.frames["tpdo2"] >= 9 for n in h.nodes)  # 20 ms event timer over 0.2 s

    def test_late_boot_is_awaited(self, make_rig):
        rig = make_rig(boot_delay_s={2: 0.3})
        rig.ds.start(timeout_s=2.0)
        assert rig.clock.t >= 0.3
        assert rig.sim.emulator(2).state == co.Cia402State.OPERATION_ENABLED

    def test_never_booting_node_is_a_clear_error_in_bounded_time(self, make_rig):
        rig = make_rig(boot_delay_s={2: math.inf})
        wall = time.perf_counter()
        with pytest.raises(DriveStartError, match=r"node\(s\) \[2\] did not boot within 0.50 s"):
            rig.ds.start(timeout_s=0.5)
        assert 0.5 <= rig.clock.t <= 0.52
        assert not rig.ds.heartbeat.on and not rig.ds.started
        assert time.perf_counter() - wall < 5.0

    # ------------------------------------------------------------ speed and odometry

    @pytest.mark.parametrize("profile", PROFILES)
    def test_commanded_speeds_come_back_within_1pct(self, make_rig, profile):
        rig = self.started(make_rig, profile)
        # ZLAC takes whole rpm: command speeds that are whole rpm so the 1 % is the loop's
        left, right = rig.ds.units.rpm_to_mps(20), rig.ds.units.rpm_to_mps(32)
        if profile == "cia402":
            left, right = 0.30, -0.45
        rig.run(2.0, left, right)  # ramps done (0.5 m/s^2)
        states = rig.run(1.0, left, right)
        want = {"left": left, "right": right}
        by_wheel: dict[str, list] = {}
        for s in states:
            by_wheel.setdefault(s.wheel, []).append(s)
        assert len(by_wheel) == 4
        m_per_count = (
            2
            * math.pi
            * rig.cfg.wheel.radius_m
            / (rig.cfg.wheel.counts_per_rev * rig.cfg.wheel.gear_ratio)
        )
        for wheel, ss in by_wheel.items():
            target = want["left" if wheel.endswith("_left") else "right"]
            mean_v = sum(s.velocity_mps for s in ss) / len(ss)
            assert mean_v == pytest.approx(target, rel=0.01), wheel
            counts = ss[-1].position_counts - ss[0].position_counts
            enc_v = counts * m_per_count / (ss[-1].stamp_s - ss[0].stamp_s)
            assert enc_v == pytest.approx(target, rel=0.01), wheel
        # the emulated wheels (what moves the vehicle) agree too
        true_l, true_r = rig.sim.side_speeds_mps()
        assert true_l == pytest.approx(left, rel=0.01)
        assert true_r == pytest.approx(right, rel=0.01)

    @pytest.mark.parametrize("profile", PROFILES)
    def test_odometry_of_an_arc_matches_its_geometry(self, make_rig, profile):
        rig = self.started(make_rig, profile)
        odo = SkidSteerOdometry.from_config(rig.cfg)
        left, right = rig.ds.units.rpm_to_mps(20), rig.ds.units.rpm_to_mps(32)
        pose = (0.0, 0.0, 0.0)
        v0 = (rig.vehicle.x_m, rig.vehicle.y_m, rig.vehicle.yaw_rad)
        assert v0 == (0.0, 0.0, 0.0)
        steady: list[tuple[float, float, float]] = []
        t_end = rig.clock.t + 6.0
        while rig.clock.t < t_end:
            rig.ds.command(left, right)
            inc = odo.update(rig.ds.poll(rig.clock.t))
            if inc is not None:
                pose = integrate(pose, inc)
                if rig.clock.t > t_end - 3.0:
                    steady.append(pose)
            for _ in range(5):
                rig.advance(0.002)
        track = rig.cfg.track_width_m
        v, w = (left + right) / 2, (right - left) / track
        radius = v / w
        # steady arc: all points on one circle of the commanded radius
        x0, y0, yaw0 = steady[0]
        cx, cy = x0 - radius * math.sin(yaw0), y0 + radius * math.cos(yaw0)
        for x, y, _ in steady:
            assert math.hypot(x - cx, y - cy) == pytest.approx(radius, abs=0.01)
        dyaw = steady[-1][2] - steady[0][2]
        arc = radius * dyaw
        assert dyaw == pytest.approx(w * 3.0, rel=0.02)
        assert arc == pytest.approx(v * 3.0, rel=0.02)
        # dead reckoning agrees with the true vehicle (same effective track)
        assert pose[0] == pytest.approx(rig.vehicle.x_m, abs=0.02)
        assert pose[1] == pytest.approx(rig.vehicle.y_m, abs=0.02)
        dyaw_err = math.atan2(
            math.sin(pose[2] - rig.vehicle.yaw_rad), math.cos(pose[2] - rig.vehicle.yaw_rad)
        )
        assert abs(dyaw_err) < 0.01

    # ------------------------------------------------------------ heartbeats

    def test_controller_heartbeat_loss_quick_stops_the_drives(self, make_rig):
        rig = self.started(make_rig)
        rig.run(1.5, 0.5, 0.5)
        emus = list(rig.sim.nodes())
        assert all(abs(e.motor_rpm(1)) > 30 for e in emus)
        last_hb = [e._consumer.last_s for e in emus]
        rig.run(1.0, controller=False)  # the controller died: no heartbeat, no commands
        for e, hb in zip(emus, last_hb, strict=True):
            lost = e.first_event("consumer_heartbeat_lost")
            qs = e.first_event("quick_stop")
            assert lost is not None and qs is not None
            assert lost.t_s - hb <= 0.060 + rig.dt_s + 1e-9  # consumer time 60 ms
            assert lost.t_s - hb > 0.060
            assert qs.t_s == lost.t_s
            assert all(abs(e.motor_rpm(c)) < 1e-6 for c in (1, 2))
            stopped = e.first_event("stopped")
            assert stopped is not None and stopped.t_s - qs.t_s < 0.05  # 10000 rpm/s quick stop
        # when the controller comes back it sees why (EMCY 0x8130) and the quick stop
        rig.run(0.1)
        h = rig.ds.health()
        assert not h.ok
        assert all(n.last_emcy_code == 0x8130 for n in h.nodes)
        assert all(n.cia402_state == "SWITCH_ON_DISABLED" for n in h.nodes)
        rig.ds.enable()
        rig.run(0.3)
        assert rig.ds.health().ok
        rig.run(1.5, 0.3, 0.3)
        assert all(abs(e.motor_rpm(1)) > 15 for e in emus)

    def test_keep_alive_between_tasks_holds_the_drives_through_a_long_tick(self, make_rig):
        rig = self.started(make_rig)
        rig.run(0.5, 0.3, 0.3)
        consumer_s = rig.cfg.consumer_timeout_ms / 1000.0
        end = rig.clock.t + 5 * consumer_s
        while rig.clock.t < end:  # one long tick: tasks of 10 ms, no poll, no command
            rig.ds.keep_alive()
            for _ in range(5):
                rig.advance(rig.dt_s)
        assert all(e.first_event("consumer_heartbeat_lost") is None for e in rig.sim.nodes())
        rig.run(0.1)
        assert rig.ds.health().ok

    def test_drive_heartbeat_loss_reported_within_timeout(self, make_rig):
        rig = self.started(make_rig)
        rig.run(0.5, 0.2, 0.2)
        node = rig.ds.nodes[2]
        rig.sim.emulator(2).disconnect()
        cut = rig.clock.t
        rig.run(0.5, 0.2, 0.2)
        assert node.heartbeat.lost
        last_hb = node.heartbeat.last_s  # poll-stamped reception of the last one
        assert node.heartbeat.lost_at_s - last_hb <= 0.100 + 0.010 + 1e-9  # timeout + one tick
        assert node.heartbeat.lost_at_s - cut <= 0.100 + 0.020 + 1e-9  # + stamping delay
        h = rig.ds.health()
        assert not h.ok and "node 2" in h.detail and "heartbeat lost" in h.detail
        n1, n2 = h.nodes
        assert n1.ok and not n1.heartbeat_lost
        assert n2.heartbeat_lost and n2.heartbeat_age_s >= 0.4 and n2.dropped_out
        assert not n1.dropped_out
        # the cut drive heard nothing from us either: it quick-stopped on its own
        assert rig.sim.emulator(2).first_event("quick_stop") is not None

    # ------------------------------------------------------------ faults

    def test_overcurrent_fault_emcy_and_reset(self, make_rig):
        rig = self.started(make_rig)
        rig.run(1.5, 0.4, 0.4)
        rig.sim.emulator(1).inject_overcurrent(channel=2)
        rig.run(0.3, 0.4, 0.4)
        h = rig.ds.health()
        n1 = h.nodes[0]
        assert not h.ok
        assert n1.fault and n1.cia402_state == "FAULT"
        assert n1.last_emcy_code == 0x2310 and n1.last_emcy_register == 0x03
        assert n1.last_emcy_name == "continuous over-current"
        assert n1.errors["faults"] == 1 and n1.errors["emcy"] == 1
        assert h.nodes[1].ok
        assert rig.sim.emulator(1).motor_rpm(1) == 0.0
        rig.ds.reset_fault()
        rig.run(0.1)
        n1 = rig.ds.health().nodes[0]
        assert not n1.fault and n1.cia402_state == "SWITCH_ON_DISABLED"
        assert n1.last_emcy_code == 0  # EMCY error reset
        rig.ds.enable()
        rig.run(0.2)
        assert rig.ds.health().ok
        rig.run(1.5, 0.4, 0.4)
        assert rig.sim.side_speeds_mps()[0] == pytest.approx(rig.ds.units.rpm_to_mps(25), rel=0.01)

    def test_quick_stop_command(self, make_rig):
        rig = self.started(make_rig)
        rig.run(1.5, 0.5, 0.5)
        rig.ds.quick_stop()
        rig.run(0.2, 0.5, 0.5)  # commands keep coming: quick stop wins
        assert all(abs(e.motor_rpm(1)) < 1e-6 for e in rig.sim.nodes())
        assert all(e.first_event("quick_stop") for e in rig.sim.nodes())

    def test_drive_reboot_while_running_is_reported(self, make_rig):
        rig = self.started(make_rig)
        rig.run(0.5, 0.2, 0.2)
        rig.sim.emulator(1)._boot()  # brown-out: configuration lost, boot-up sent
        rig.run(0.2, 0.2, 0.2)
        h = rig.ds.health()
        n1 = h.nodes[0]
        assert not h.ok and not n1.ok and n1.dropped_out
        assert n1.errors["bootups"] == 2 and n1.nmt_state == "PRE_OPERATIONAL"
        assert n1.feedback_age_s >= 0.19  # no TPDOs from a pre-operational node
        assert h.nodes[1].ok

    def test_drive_that_never_sends_wheel_feedback_drops_out(self, make_rig):
        """A drive that takes its PDO configuration, enables, sends its statusword and
        heartbeat, but never a velocity or position TPDO: the odometry would get nothing, so
        after the feedback timeout (100 ms here) it counts as dropped out, with the reason."""
        rig = make_rig()
        emu = rig.sim.emulator(2)
        send = emu._send_tpdo
        emu._send_tpdo = lambda number: send(number) if number == 1 else None
        rig.ds.start(timeout_s=2.0)
        rig.run(0.05, 0.2, 0.2)
        n2 = rig.ds.health().nodes[1]
        assert n2.cia402_state == "OPERATION_ENABLED" and not n2.dropped_out  # not yet
        rig.run(0.1, 0.2, 0.2)
        n1, n2 = rig.ds.health().nodes
        assert not n2.ok and n2.dropped_out and n2.feedback_age_s == math.inf
        assert n2.dropout_reason.startswith("no feedback in the ")
        assert 100 < int(n2.dropout_reason.split()[4]) <= 170  # ms since enabled
        assert n1.ok and not n1.dropped_out and n1.dropout_reason == ""
        assert n2.frames["tpdo1"] > 0  # the statusword alone is not wheel feedback

    # ------------------------------------------------------------ SDO errors

    def test_sdo_abort_names_node_and_object(self, make_rig):
        rig = self.started(make_rig)
        with pytest.raises(co.SdoAbortError) as exc:
            rig.ds.sdo_read(1, 0x2FFF, 0)
        assert exc.value.code == 0x06020000 and exc.value.node_id == 1
        assert str(exc.value) == (
            "node 1 object 0x2FFF:00: SDO abort 0x06020000 "
            "(object does not exist in the object dictionary)"
        )
        with pytest.raises(co.SdoAbortError, match="0x6041:00.*write a read only") as exc:
            rig.ds.sdo_write(2, co.OD_STATUSWORD, 0, 0, 2)
        assert exc.value.code == 0x06010002
        with pytest.raises(co.SdoAbortError) as exc:
            rig.ds.sdo_read(2, co.OD_TARGET_VELOCITY, 7)
        assert exc.value.code == 0x06090011
        with pytest.raises(co.SdoAbortError) as exc:  # 1 byte into a 32-bit object
            rig.ds.sdo_write(1, co.OD_TARGET_VELOCITY, 1, 5, 1)
        assert exc.value.code == 0x06070013
        assert rig.ds.counters["sdo_aborts"] == 4
        assert rig.ds.sdo_read(1, co.OD_DEVICE_TYPE) == 0x00020192

    def test_sdo_timeout_names_node_and_object(self, make_rig):
        rig = self.started(make_rig)
        rig.sim.emulator(2).disconnect()
        t0 = rig.clock.t
        with pytest.raises(
            co.SdoTimeoutError, match=r"node 2 object 0x6061:00: no SDO response within 50 ms"
        ):
            rig.ds.sdo_read(2, co.OD_MODES_DISPLAY)
        assert 0.05 <= rig.clock.t - t0 <= 0.055

    def test_start_refused_configuration_is_an_sdo_error(self, make_rig):
        rig = make_rig()
        emu = rig.sim.emulator(1)
        rig.advance(0.001)  # boot
        emu.od[(co.OD_ABORT_CONNECTION, 0)].access = "ro"
        with pytest.raises(co.SdoAbortError, match="node 1 object 0x6007:00"):
            rig.ds.start(timeout_s=1.0)

    # ------------------------------------------------------------ robustness

    def test_malformed_frames_and_unknown_nodes_are_counted(self, make_rig):
        rig = self.started(make_rig)
        rig.run(0.1)
        bad = sniffer(rig.cfg)
        try:
            frames = [
                can.Message(
                    arbitration_id=0x709, data=b"\x05", is_extended_id=False
                ),  # unknown node
                can.Message(
                    arbitration_id=0x189, data=b"\x00\x01", is_extended_id=False
                ),  # unknown
                can.Message(arbitration_id=0x701, data=b"\x05\x00\x00", is_extended_id=False),
                can.Message(arbitration_id=0x081, data=b"\x10\x23", is_extended_id=False),
                can.Message(arbitration_id=0x282, data=b"\x01\x02\x03", is_extended_id=False),
                can.Message(arbitration_id=0x701, data=b"\x42", is_extended_id=False),  # bad state
                can.Message(arbitration_id=0x18FF0001, data=b"\x00", is_extended_id=True),
                can.Message(arbitration_id=0x181, is_remote_frame=True, is_extended_id=False),
            ]
            for f in frames:
                bad.send(f)
            rig.ds.poll(rig.clock.t)
        finally:
            bad.shutdown()
        c = rig.ds.counters
        assert c["unknown_node"] == 2
        assert c["malformed"] == 4
        assert c["ignored_frames"] == 2
        errs = {n.node_id: n.errors for n in rig.ds.health().nodes}
        assert errs[1]["malformed"] == 3 and errs[2]["malformed"] == 1
        rig.run(0.2, 0.2, 0.2)  # and it goes on working
        assert rig.ds.health().ok

    def test_nonfinite_command_becomes_zero(self, make_rig):
        rig = self.started(make_rig)
        rig.run(1.0, 0.3, 0.3)
        rig.run(1.0, float("nan"), 0.3)
        assert rig.ds.counters["nonfinite_commands"] >= 90
        assert all(abs(e.motor_rpm(1)) < 1e-6 for e in rig.sim.nodes())

    def test_stop_disables_and_leaves_the_bus_quiet(self, make_rig):
        rig = self.started(make_rig)
        rig.run(1.0, 0.3, 0.3)
        rig.run(1.0, 0.0, 0.0)
        listen = sniffer(rig.cfg)
        try:
            rig.ds.stop()
            rig.run(0.1)
            drain(listen)
            rig.run(0.5)
            after = drain(listen)
        finally:
            listen.shutdown()
        assert all(e.nmt == co.NmtState.STOPPED for e in rig.sim.nodes())
        assert all(e.state == co.Cia402State.READY_TO_SWITCH_ON for e in rig.sim.nodes())
        ids = {m.arbitration_id for m in after}
        assert ids == {0x701, 0x702}  # only the drives' own heartbeats
        # and it can start again
        rig.ds.start(timeout_s=1.0)
        assert rig.ds.health().ok


class TestDrivesVirtual(DrivesBackToBack):
    INTERFACE = "virtual"


@pytest.mark.skipif(not VCAN, reason="set MOWER_VCAN to a vcan interface (e.g. vcan0)")
class TestDrivesSocketCan(DrivesBackToBack):
    INTERFACE = "socketcan"
