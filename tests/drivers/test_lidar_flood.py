"""LiDAR receiver under floods: bounded polls, the newest scan only, counted drops, the flood
report, the source port check and the bind address. Loopback only; no wall-clock asserts (the
budget is driven by an injected timer where a test depends on it)."""

from __future__ import annotations

import ipaddress
import itertools
import socket
import threading

import numpy as np
import pytest

from drivers import vlp16
from drivers.lidar import LidarReceiver
from mower_base.params import ConfigError, build
from mower_ctl.config import load_config
from mower_ctl.config.lidar import LidarConfig
from mower_ctl.config.scenario import scenario_from_mapping
from sim_hw.lidar_emitter import LidarEmitter, SensorPose
from sim_hw.world import OrchardWorld

LOOP = "127.0.0.1"
FOREIGN = "127.0.0.2"  # another loopback address: another host to the receiver
TICK_S = 0.02
DROP_REASONS = (
    "dropped_foreign_source",
    "dropped_foreign_port",
    "dropped_bad_size",
    "dropped_bad_flag",
    "dropped_bad_mode",
)


@pytest.fixture(scope="module")
def world() -> OrchardWorld:
    sc = scenario_from_mapping(
        {"name": "flood", "planner": "paper_field", "obstacles": [{"at": [4, 0.6]}]}
    )
    return OrchardWorld.from_scenario(sc)


def _packets(world: OrchardWorld, seconds: float, rpm: float = 600.0) -> list[bytes]:
    x, y = world.frame.to_enu(0.0, 0.0)
    pose = SensorPose(float(x), float(y), 0.9, 0.0, 0.0, world.frame.yaw_rad)
    data = LidarEmitter(world, send=False, rpm=rpm, seed=5).render(0.0, seconds, pose)
    size = vlp16.PACKET_SIZE
    return [data[o : o + size] for o in range(0, len(data), size)]


def _udp(host: str = LOOP) -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind((host, 0))
    return s


@pytest.fixture()
def sensor():
    """The sensor's socket: the receivers below accept its address and its port only."""
    s = _udp()
    yield s
    s.close()


def _rx(sensor: socket.socket, **kw) -> LidarReceiver:
    """A receiver of ``sensor``'s datagrams (``timer=lambda: 0.0``: the budget never ends).
    Not connected to the sensor unless asked: these tests count what its own filter drops."""
    kw.setdefault("cut_azimuth_deg", 90.0)
    kw.setdefault("connect_to_source", False)
    kw.setdefault("rcvbuf_bytes", 4 << 20)  # bursts larger than the vehicle's 0.3 s buffer
    return LidarReceiver(
        bind_address=LOOP,
        bind_port=0,
        source_address=LOOP,
        source_port=sensor.getsockname()[1],
        min_range_m=0.0,
        **kw,
    )


def _conserved(c: dict[str, int]) -> bool:
    """Every datagram read is a packet or a drop by one reason."""
    return c["datagrams"] == c["packets"] + sum(c[k] for k in DROP_REASONS)


def _tick(rx: LidarReceiver, now: float, polls: list[tuple[int, int, int]]) -> float:
    """One poll 20 ms after ``now``; records (datagrams read, scans returned, packets kept)."""
    before = rx.counters["datagrams"]
    now += TICK_S
    scans = rx.poll(now)
    polls.append((rx.counters["datagrams"] - before, len(scans), rx.buffered_packets))
    return now


def _drain(rx: LidarReceiver, now: float, polls: list[tuple[int, int, int]]) -> float:
    for _ in range(10_000):
        now = _tick(rx, now, polls)
        if polls[-1][0] == 0:
            return now
    raise AssertionError("the socket never emptied")


def test_a_flood_from_the_sensors_address_is_bounded_per_poll(world, sensor):
    """A sender thread replays the sensor's packets, from its address and port, as fast as
    it can (far faster than the sensor's 754/s): no poll reads more than the cap, returns more
    than one scan or keeps more than one scan in the making; every datagram sent is read or
    counted as dropped by the kernel."""
    packets = _packets(world, 1.0)
    total = 3000  # about 4 s of the sensor's packets
    cap = 64
    with _rx(sensor, max_datagrams_per_poll=cap) as rx:
        target = rx.address

        stream = itertools.islice(itertools.cycle(packets), total)
        for p in itertools.islice(stream, 4 * cap):  # a backlog before the first poll
            sensor.sendto(p, target)

        def flood() -> None:
            for p in stream:
                sensor.sendto(p, target)

        th = threading.Thread(target=flood)
        now, polls = 0.0, []
        th.start()
        try:
            while th.is_alive() and len(polls) < 100_000:
                now = _tick(rx, now, polls)
        finally:
            th.join()
        now = _drain(rx, now, polls)
        with _udp(FOREIGN) as tail:  # its datagram carries the kernel's final drop count
            tail.sendto(b"tail", target)
        now = _drain(rx, now, polls)
        c = rx.health(now).counters
    read, scans, kept = (np.array(v) for v in zip(*polls, strict=True))
    assert read.max() <= cap and scans.max() == 1 and kept.max() < rx.max_packets_per_scan
    assert c["polls_at_cap"] + c["polls_at_budget"] > 0  # the backlog took several polls
    assert c["datagrams"] + c["dropped_socket_full"] == total + 1
    assert _conserved(c) and c["dropped_foreign_source"] == 1
    assert c["packets"] == total - c["dropped_socket_full"]
    assert c["scans"] == scans.sum() > 0


def test_dropped_datagrams_are_counted_by_reason(world, sensor):
    """The sensor's packets, its address from another port, another address, bad sizes:
    read 32 a poll, each counted under its reason, nothing lost."""
    packets = _packets(world, 0.06)  # 46 packets
    rx = _rx(sensor, max_datagrams_per_poll=32, timer=lambda: 0.0)  # the cap only
    with rx, _udp() as other_port:
        with _udp(FOREIGN) as other_host:
            for i, p in enumerate(packets):
                sensor.sendto(p, rx.address)
                if i % 2:
                    other_port.sendto(p, rx.address)  # right address, wrong source port
                if i % 3 == 0:
                    other_host.sendto(p, rx.address)
                if i % 9 == 0:
                    sensor.sendto(p[:-1], rx.address)
        reads = []
        for k in range(8):
            before = rx.counters["datagrams"]
            rx.poll(TICK_S * (k + 1))
            reads.append(rx.counters["datagrams"] - before)
        c = rx.health(0.2).counters
    sent = len(packets) + len(packets) // 2 + (len(packets) + 2) // 3 + (len(packets) + 8) // 9
    assert reads[:4] == [32, 32, 27, 0] and sum(reads) == sent == 91
    assert c["packets"] == len(packets) == 46
    assert c["dropped_foreign_port"] == 23
    assert c["dropped_foreign_source"] == 16
    assert c["dropped_bad_size"] == 6
    assert c["dropped_socket_full"] == 0 and _conserved(c)
    assert c["polls_at_cap"] == 2


def test_a_poll_returns_only_the_newest_completed_scan(world, sensor):
    """Three revolutions waiting (1200 rpm): one poll, one scan, the newest; the two older
    ones are counted as superseded. Polled packet by packet, the same packets give all three
    scans, the last of them equal to the one above."""
    packets = _packets(world, 0.2, rpm=1200.0)  # cuts at 12.5, 62.5, 112.5, 162.5 ms
    with _rx(sensor, timer=lambda: 0.0, max_datagrams_per_poll=400) as rx:
        for p in packets:
            sensor.sendto(p, rx.address)
        scans = rx.poll(0.2)
        c = rx.counters
        assert (c["datagrams"], c["scans"], c["scans_superseded"]) == (len(packets), 1, 2)
    with _rx(sensor, timer=lambda: 0.0) as rx:
        one_by_one = []
        for i, p in enumerate(packets):
            sensor.sendto(p, rx.address)
            one_by_one += rx.poll(0.2 + i * 1e-3)
        assert rx.counters["scans_superseded"] == 0
    assert len(scans) == 1 and len(one_by_one) == 3
    newest, last = scans[0], one_by_one[-1]
    assert newest.device_time_s == last.device_time_s and newest.packets == last.packets
    np.testing.assert_array_equal(newest.points, last.points)


def test_the_budget_stops_a_poll_and_the_rest_waits(sensor):
    """A timer 1 ms per reading and a 2 ms budget: each poll reads its first chunk (32) and
    starts no second one; the datagrams it leaves wait for the next poll. Stopping at the
    budget says only that the computer was slow: it does not make the link flooded (a slow
    moment of the vehicle computer would pause the robot; the rate and the cap tell a flood)."""
    ticks = itertools.count()
    with _rx(sensor, timer=lambda: 1e-3 * next(ticks), poll_budget_s=0.002) as rx:
        with _udp(FOREIGN) as other_host:
            for _ in range(120):
                other_host.sendto(bytes(1206), rx.address)
        reads, flooded = [], []
        for k in range(6):
            before = rx.counters["datagrams"]
            rx.poll(TICK_S * (k + 1))
            reads.append(rx.counters["datagrams"] - before)
            flooded.append(rx.flooded)
        c = rx.counters
    assert reads == [32, 32, 32, 24, 0, 0]
    assert flooded == [False] * 6
    assert c["polls_at_budget"] == 3 and c["polls_at_cap"] == 0
    assert c["dropped_foreign_source"] == 120


def test_health_says_flooded_during_a_flood_and_not_after(world, sensor):
    """Three polls in a row at the cap make the link flooded (ok false, the word in the
    detail); so does a rate over twice the sensor's (``flood_rate_factor``) that never reaches
    the cap. Polls that empty the socket and a window at the sensor's rate clear it."""
    stream = iter(_packets(world, 6.0))
    rx = _rx(sensor, max_datagrams_per_poll=64, flood_rate_factor=2.0, timer=lambda: 0.0)
    with rx, _udp(FOREIGN) as other_host:
        now = 0.0
        states = []

        def tick(flood: int) -> None:
            nonlocal now
            for _ in range(15):  # the sensor's 20 ms
                sensor.sendto(next(stream), rx.address)
            for _ in range(flood):
                other_host.sendto(b"x" * 1206, rx.address)
            now += TICK_S
            rx.poll(now)
            h = rx.health(now)
            states.append((rx.flooded, h.ok, "flooded" in h.detail))

        for _ in range(30):  # 0.6 s of the sensor alone
            tick(0)
        assert states[-1] == (False, True, False)
        for _ in range(10):  # a burst far over the cap: limited polls
            tick(150)
        assert states[-8] == (True, False, True) and rx.counters["flood_onsets"] == 1
        for _ in range(100):  # drain (30 polls), then two windows of the sensor alone
            tick(0)
        assert states[-1] == (False, True, False)
        over_cap = rx.counters["polls_at_cap"]
        for _ in range(60):  # 2500 datagrams/s, under the cap of each poll
            tick(35)
        assert rx.counters["polls_at_cap"] == over_cap  # never limited ...
        assert states[-1] == (True, False, True)  # ... but flooded by its rate
        assert rx.arrival_rate_hz == pytest.approx(50 * 50, rel=0.05)
        for _ in range(60):
            tick(0)
        assert states[-1] == (False, True, False)
        assert rx.counters["flood_onsets"] == 2


def test_position_packets_are_bounded_per_poll(sensor):
    with _rx(sensor, position_port=0) as rx:
        nmea = "$GPRMC,214106,A,3707.8178,N,12139.2690,W,010.3,188.2,230715,013.8,E,D*05"
        for i in range(40):
            sensor.sendto(vlp16.encode_position_packet(i, 2, nmea), rx.position_address)
        rx.poll(0.02)
        first = rx.counters["position_packets"]
        rx.poll(0.04)
        rx.poll(0.06)
    assert first == 16 and rx.counters["position_packets"] == 40


def test_bind_address_is_honoured_and_the_wildcard_refused(sensor):
    def bind_beside(port: int) -> None:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind((FOREIGN, port))

    with _rx(sensor) as rx:
        host, port = rx.address
        assert host == LOOP
        bind_beside(port)  # the port is free on another address: the receiver holds one
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as wildcard:
        wildcard.bind(("0.0.0.0", 0))  # as the receiver did: the port is taken on every address
        with pytest.raises(OSError):
            bind_beside(wildcard.getsockname()[1])
    # the wildcard, the broadcast address, a host name, nothing: refused by the section before
    # any socket exists (nothing is ever sent to them; tests name no address off this machine,
    # so the multicast refusal stands on the same is_multicast rule, untested by name here)
    any_address, broadcast = str(ipaddress.IPv4Address(0)), str(ipaddress.IPv4Address(2**32 - 1))
    for bad in (any_address, broadcast, "lidar.local", ""):
        with pytest.raises(ValueError, match="bind_address"):
            LidarReceiver(bind_address=bad, bind_port=0, source_address=LOOP)
    with pytest.raises(ValueError, match="source_address"):
        LidarReceiver(bind_address=LOOP, bind_port=0, source_address=any_address)
    with pytest.raises(ConfigError) as err:
        build(LidarConfig, {"bind_address": any_address}, "x.yaml", "lidar")
    assert "x.yaml: lidar.bind_address: must be one unicast address, not 0.0.0.0" in str(err.value)


def test_the_vehicle_config_binds_the_lidar_network_and_checks_the_port(tmp_path):
    from mower_ctl.config import CONFIG_DIR
    from tests.vehicle_file import filled_vehicle_file

    lidar = load_config(filled_vehicle_file(tmp_path)).lidar  # config/mower.yaml, filled in
    # bound to this computer's own address on the sensor's network, not the wildcard
    bind = ipaddress.IPv4Address(lidar.bind_address)
    assert not bind.is_unspecified and bind != ipaddress.IPv4Address(lidar.source_address)
    assert bind in ipaddress.IPv4Network(f"{lidar.source_address}/24", strict=False)
    assert lidar.source_port == 2368
    assert LidarConfig().source_port == 2368  # the VLP-16 sends from its data port
    hil = load_config(CONFIG_DIR / "hil.yaml").lidar
    assert hil.bind_address == LOOP and hil.source_port is None  # mower-sim: ephemeral port


def test_connected_to_the_sensor_a_foreign_flood_cannot_crowd_it_out(world, sensor):
    """50 datagrams from another host before each of the sensor's 100: unconnected, the
    socket buffer fills with the flood and the kernel drops most of the sensor's packets;
    connected to the sensor (the vehicle's configuration), the kernel never queues the
    flood and every packet of the sensor arrives."""
    packets = _packets(world, 0.14)[:100]
    got = {}
    for connect in (False, True):
        with _rx(sensor, connect_to_source=connect, timer=lambda: 0.0, rcvbuf_bytes=1 << 18) as rx:
            assert rx.connected is connect
            with _udp(FOREIGN) as flood:
                for p in packets:
                    for _ in range(50):
                        flood.sendto(p, rx.address)
                    sensor.sendto(p, rx.address)
            now = _drain(rx, 0.0, [])
            # the kernel's drop count rides on the next datagram queued after the drops
            sensor.sendto(packets[0], rx.address)
            _drain(rx, now, [])
            got[connect] = dict(rx.counters)
    loose, tight = got[False], got[True]
    assert loose["dropped_socket_full"] > 1000 and loose["packets"] < 50
    assert tight["packets"] == 101 and tight["datagrams"] == 101
    assert tight["dropped_socket_full"] == 0 and tight["dropped_foreign_source"] == 0


def test_flush_discards_what_queued_and_assembly_starts_afresh(world, sensor):
    """What queued before the loop polls (while the drives come up) is discarded undecoded;
    the next revolutions arrive as scans at once, no flood reported."""
    packets = _packets(world, 0.6)
    with _rx(sensor) as rx:
        for p in packets[:300]:  # 0.4 s queued before the first poll
            sensor.sendto(p, rx.address)
        assert rx.flush() == 300
        assert rx.counters["flushed"] == 300 and rx.counters["datagrams"] == 0
        now, scans = 0.0, []
        for k in range(300, len(packets), 15):
            for p in packets[k : k + 15]:
                sensor.sendto(p, rx.address)
            now += TICK_S
            scans += rx.poll(now)
        assert len(scans) >= 1 and not rx.flooded
        assert rx.counters["polls_at_cap"] == rx.counters["polls_at_budget"] == 0
