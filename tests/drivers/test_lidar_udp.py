"""LiDAR receiver on loopback with the simulated sensor: delivery, cuts, foreigners, bad input."""

from __future__ import annotations

import socket

import numpy as np
import pytest

from drivers import vlp16
from drivers.lidar import LidarReceiver
from mower_ctl.config.lidar import LidarConfig
from mower_ctl.config.scenario import scenario_from_mapping
from sim_hw.lidar_emitter import LidarEmitter, SensorPose
from sim_hw.world import OrchardWorld
from tests.datafiles import data_file

LOOP = "127.0.0.1"
FOREIGN = "127.0.0.2"
# the emitters and senders here send from ephemeral ports, and these tests are about decoding
# and cutting: their receivers accept any source port and never run out of poll budget (the
# port check, the bounded poll and the flood report: test_lidar_flood.py); they send bursts
# of more than the vehicle's 0.3 s socket buffer before the first poll, so theirs is larger
LOOSE = {"source_port": None, "timer": lambda: 0.0, "rcvbuf_bytes": 4 << 20}


@pytest.fixture(scope="module")
def world() -> OrchardWorld:
    sc = scenario_from_mapping(
        {"name": "udp", "planner": "paper_field", "obstacles": [{"at": [4, 0.6]}]}
    )
    return OrchardWorld.from_scenario(sc)


def _pose(world: OrchardWorld) -> SensorPose:
    x, y = world.frame.to_enu(0.0, 0.0)
    return SensorPose(float(x), float(y), 0.9, 0.0, 0.0, world.frame.yaw_rad)


@pytest.fixture()
def rx():
    r = LidarReceiver(
        bind_address=LOOP,
        bind_port=0,
        source_address=LOOP,
        **LOOSE,
        cut_azimuth_deg=90.0,
        min_range_m=0.0,
    )
    yield r
    r.close()


def _run(rx: LidarReceiver, em: LidarEmitter, pose: SensorPose, t_end: float, dt: float = 0.01):
    scans = []
    t = 0.0
    while t < t_end - 1e-9:
        em.step(t, t + dt, pose)
        t += dt
        scans += rx.poll(t)
    return scans


def test_every_packet_arrives_and_scans_cut_at_the_azimuth(world, rx):
    with LidarEmitter(world, target=rx.address, source=(LOOP, 0)) as em:
        scans = _run(rx, em, _pose(world), 0.55)
        h = rx.health(0.55)
    assert em.packets_sent == 415  # ceil(0.55 s / 1.327104 ms)
    assert h.counters["packets"] == em.packets_sent == h.counters["datagrams"]
    assert h.counters["lost_estimate"] == 0 and h.counters["out_of_order"] == 0
    # start azimuth 0, cut at 90 deg: cuts at t = 0.025, 0.125, ... 0.525 -> 5 whole scans
    assert len(scans) == 5 and h.counters["scans"] == 5 and h.counters["partial_scans"] == 1
    assert h.ok
    one_rev = vlp16.decode_packets(
        LidarEmitter(world, send=False, seed=1).render(0, 0.1, _pose(world))
    )
    for s in scans:
        phase = np.mod(s.points["azimuth_deg"] - 90.0, 360.0)
        assert phase.min() < 0.3 and phase.max() > 359.7
        assert np.all(np.diff(s.points["time_s"]) > 0)  # in firing order, each slot once
        assert s.points["time_s"].max() - s.points["time_s"].min() == pytest.approx(0.1, abs=0.002)
        assert abs(len(s.points) - len(one_rev)) < 0.01 * len(one_rev)
        assert 75 <= s.packets <= 77
    stamps = np.array([s.stamp_s for s in scans])
    assert np.allclose(np.diff(stamps), 0.1, atol=0.011)
    dev = np.array([s.device_time_s for s in scans])
    assert np.allclose(np.diff(dev), 0.1, atol=0.0014)
    # the scan boundary: the first point of a scan follows the last point of the previous one
    for a, b in zip(scans, scans[1:], strict=False):
        gap = (b.device_time_s + b.points["time_s"][0]) - (a.device_time_s + a.points["time_s"][-1])
        assert 0 < gap < 60e-6


def test_foreign_source_is_dropped_and_counted(world, rx):
    foreign = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    foreign.bind((FOREIGN, 0))
    try:
        with LidarEmitter(world, target=rx.address, source=(LOOP, 0)) as em:
            spoof = LidarEmitter(world, send=False, seed=9).render(0.0, 0.3, _pose(world))
            for off in range(0, len(spoof), 1206):
                foreign.sendto(spoof[off : off + 1206], rx.address)
            scans = _run(rx, em, _pose(world), 0.3)
    finally:
        foreign.close()
    c = rx.health(0.3).counters
    assert c["dropped_foreign_source"] == len(spoof) // 1206 == 227
    assert c["packets"] == em.packets_sent == 227
    assert c["lost_estimate"] == 0 and len(scans) == 2


def test_bad_payloads_are_counted_never_raised(world, rx):
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tx.bind((LOOP, 0))
    rng = np.random.default_rng(4)
    good = LidarEmitter(world, send=False).render(0.0, 0.02, _pose(world))
    pkt = bytearray(good[:1206])
    bad_flag = bytearray(pkt)
    bad_flag[300] = 0x12
    bad_mode = bytearray(pkt)
    bad_mode[1204] = 0x42
    try:
        for payload in (
            pkt[:1205],
            pkt + b"\0",
            bytes(3000),
            b"",
            bytes(bad_flag),
            bytes(bad_mode),
        ):
            tx.sendto(payload, rx.address)
        for _ in range(20):
            tx.sendto(rng.integers(0, 256, 1206, dtype=np.uint8).tobytes(), rx.address)
        tx.sendto(bytes(good[1206:2412]), rx.address)
        scans = rx.poll(1.0)
    finally:
        tx.close()
    c = rx.health(1.0).counters
    assert scans == []
    assert c["datagrams"] == 27
    assert c["dropped_bad_size"] == 4
    # random payloads almost never carry twelve FF EE flags: all of them are bad-flag drops
    assert c["dropped_bad_flag"] == 21 and c["dropped_bad_mode"] == 1
    assert c["packets"] == 1
    assert not rx.health(1.0).ok


def test_packet_loss_is_estimated_from_timestamp_gaps(world, rx):
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tx.bind((LOOP, 0))
    data = LidarEmitter(world, send=False).render(0.0, 0.2, _pose(world))
    packets = [data[i : i + 1206] for i in range(0, len(data), 1206)]
    skip = {10, 11, 12, 50, 100}
    try:
        for i, p in enumerate(packets):
            if i not in skip:
                tx.sendto(p, rx.address)
            if i % 20 == 0:
                rx.poll(i * 0.0013)
        rx.poll(0.2)
    finally:
        tx.close()
    c = rx.health(0.2).counters
    assert c["packets"] == len(packets) - len(skip)
    assert c["lost_estimate"] == len(skip)


def test_config_section_and_health_staleness(world):
    cfg = LidarConfig(
        bind_address=LOOP, bind_port=0, source_address=LOOP, source_port=None, cut_azimuth_deg=0.0
    )
    with LidarReceiver(cfg, position_port=0) as rx:
        assert rx.source_address == LOOP and rx.rcvbuf_bytes >= 65536
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        tx.bind((LOOP, 0))
        try:
            with LidarEmitter(
                world, target=rx.address, source=(LOOP, 0), start_azimuth_deg=300
            ) as em:
                scans = _run(rx, em, _pose(world), 0.25)
            nmea = "$GPRMC,214106,A,3707.8178,N,12139.2690,W,010.3,188.2,230715,013.8,E,D*05"
            tx.sendto(vlp16.encode_position_packet(123456, 2, nmea), rx.position_address)
            rx.poll(0.25)
        finally:
            tx.close()
        assert len(scans) == 2  # cuts at 0.0167 s, 0.1167 s, 0.2167 s
        assert rx.health(0.3).ok and not rx.health(0.3 + cfg.stale_after_s + 0.1).ok
        assert rx.last_position is not None and rx.last_position.nmea == nmea
        assert rx.last_position.pps == vlp16.PpsState.LOCKED
        assert rx.health(0.3).counters["position_packets"] == 1
    with pytest.raises(TypeError):
        LidarReceiver(bind_port=0, not_a_setting=1)


def test_real_capture_replayed_over_loopback():
    from drivers import pcap

    capture = data_file("lidar", "vlp16_2014_product0x21.pcap")
    data = [r.payload for r in pcap.read_udp(capture) if r.dst_port == 2368]
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tx.bind((LOOP, 0))
    # the capture turns from 250.35 deg through 403 deg: a cut at 270 deg gives one whole scan
    with LidarReceiver(
        bind_address=LOOP, bind_port=0, source_address=LOOP, cut_azimuth_deg=270.0, **LOOSE
    ) as rx:
        try:
            scans = []
            for i, p in enumerate(data):
                tx.sendto(p, rx.address)
                if i % 10 == 9:
                    scans += rx.poll(i * 1.327e-3)
            scans += rx.poll(0.2)
        finally:
            tx.close()
        c = rx.health(0.2).counters
    assert c["packets"] == 84 and c["product_mismatch"] == 84  # 0x21 counted, still decoded
    assert c["lost_estimate"] == 0 and c["partial_scans"] == 1
    assert len(scans) == 1
    pts = scans[0].points
    assert set(np.unique(pts["ring"]).tolist()) == set(range(16))
    phase = np.mod(pts["azimuth_deg"] - 270.0, 360.0)
    assert phase.min() < 0.5 and phase.max() > 359.5
    assert 15000 < len(pts) < 19579  # one revolution of the 84 packets' 19579 points


def test_emitter_real_time_mode_paces_by_the_clock(world, rx):
    clock = [100.0]

    def fake_clock() -> float:
        return clock[0]

    def fake_sleep(dt: float) -> None:
        clock[0] += dt
        rx.poll(clock[0])

    with LidarEmitter(world, target=rx.address, source=(LOOP, 0)) as em:
        sent = em.run_realtime(
            lambda t: _pose(world), 0.3, clock=fake_clock, sleep=fake_sleep, tick_s=0.01
        )
    rx.poll(clock[0])
    assert sent == em.packets_sent == 227 and rx.health(clock[0]).counters["packets"] == 227
    assert clock[0] == pytest.approx(100.31, abs=0.011)


def test_a_sensor_that_does_not_turn_overflows_without_scans(world):
    with LidarReceiver(
        bind_address=LOOP,
        bind_port=0,
        source_address=LOOP,
        **LOOSE,
        max_packets_per_scan=50,
    ) as rx:
        em = LidarEmitter(world, target=rx.address, source=(LOOP, 0), rpm=0.0)
        try:
            scans = _run(rx, em, _pose(world), 0.2)
        finally:
            em.close()
        c = rx.health(0.2).counters
    assert scans == [] and c["packets"] == 151 and c["scans"] == 0
    # no cut ever: the buffer is dropped once it holds >= 50 packets after a 10 ms drain
    # (after 53 and 106 packets), the last 45 of 151 wait
    assert c["scan_overflow"] == 2
    assert not rx.health(0.2).ok


def _one_shot(stream: list[bytes], first: int, count: int, cut_deg: float) -> np.ndarray:
    """A scan decoded in one call from its packets (the receiver decodes ahead in batches)."""
    packets = b"".join(stream[first : first + count])
    pts = vlp16.decode_packets(packets)
    n_lead = len(vlp16.decode_packets(stream[first]))
    n_trail = len(vlp16.decode_packets(stream[first + count - 1]))
    phase = np.mod(pts["azimuth_deg"] - np.float32(cut_deg), np.float32(360.0))
    keep = np.ones(len(pts), dtype=bool)
    keep[:n_lead] &= phase[:n_lead] < 180.0
    keep[len(pts) - n_trail :] &= phase[len(pts) - n_trail :] >= 180.0
    return pts[keep]


@pytest.mark.parametrize("batch", [1, 2, 9, 60])
def test_scans_do_not_depend_on_how_packets_arrive_in_polls(world, batch):
    """Decoding ahead, packet by packet or in batches, gives the points of a one-shot decode
    of the scan's packets, the straddling packet split at the cut."""
    pose = _pose(world)
    data = LidarEmitter(world, send=False, seed=3, range_noise_m=0.0).render(0.0, 0.45, pose)
    size = vlp16.PACKET_SIZE
    stream = [data[o : o + size] for o in range(0, len(data), size)]
    stamps = [int(vlp16.packet_view(np.frombuffer(p, np.uint8))["stamp_us"][0]) for p in stream]
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tx.bind((LOOP, 0))
    cut = 123.4
    with LidarReceiver(
        bind_address=LOOP,
        bind_port=0,
        source_address=LOOP,
        **LOOSE,
        cut_azimuth_deg=cut,
        min_range_m=0.0,
    ) as rx:
        try:
            scans = []
            for i in range(0, len(stream), batch):
                for p in stream[i : i + batch]:
                    tx.sendto(p, rx.address)
                scans += rx.poll(i * 1.327e-3)
        finally:
            tx.close()
    assert len(scans) == 4  # cuts at 34, 134, ... 434 ms; the partial first revolution dropped
    for s in scans:
        first = stamps.index(round(s.device_time_s * 1e6))
        want = _one_shot(stream, first, s.packets, cut)
        assert len(want) > 15000
        assert len(s.points) == len(want)
        for name in ("x", "y", "z", "distance_m", "azimuth_deg", "time_s", "ring"):
            np.testing.assert_array_equal(s.points[name], want[name], err_msg=name)


def test_polls_decode_nothing_and_decoding_ahead_leaves_only_the_newest_packet(world):
    """A poll only reads, checks and cuts; the loop's decode_ahead after its command decodes
    the scan in the making but for its newest packet (the scan's points are the same either
    way: the test above)."""
    pose = _pose(world)
    data = LidarEmitter(world, send=False, seed=3, range_noise_m=0.0).render(0.0, 0.25, pose)
    size = vlp16.PACKET_SIZE
    stream = [data[o : o + size] for o in range(0, len(data), size)]
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tx.bind((LOOP, 0))
    with LidarReceiver(
        bind_address=LOOP,
        bind_port=0,
        source_address=LOOP,
        **LOOSE,
        cut_azimuth_deg=123.4,
        min_range_m=0.0,
    ) as rx:
        try:
            states = []  # per poll: scans completed, packets buffered, packets decoded ahead
            for i in range(0, len(stream), 15):  # 15 packets a poll, as a 20 ms tick gets
                for p in stream[i : i + 15]:
                    tx.sendto(p, rx.address)
                scans = rx.poll(i * 1.327e-3)
                n, ahead_before = len(scans), rx._decoded
                assert all(not s.decoded for s in scans)  # a poll decodes nothing
                rx.decode_ahead()  # the loop's, after its command
                states.append((n, rx._n, rx._decoded, ahead_before))
        finally:
            tx.close()
    done = [k for k, (n, *_) in enumerate(states) if n]
    assert len(done) == 2  # cuts at 34 and 134 ms (the partial first revolution dropped)
    for k in done:
        _, buffered, ahead, before = states[k]
        assert before == 0  # the cut began the next scan: nothing of it decoded yet
        assert buffered > 1 and ahead == buffered - 1  # decoded ahead, all but the newest
    for _, buffered, ahead, _ in states[done[0] :]:
        assert ahead == buffered - 1  # after every tick, all but the newest
