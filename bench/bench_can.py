"""CAN drive benchmarks (printed, not pass/fail).

1. Frames per second decoded by ``DriveSet.poll`` (TPDOs + heartbeats from 2 ZLAC8015D
   nodes), against the anchor of a bare python-can drain of the same frames on the same bus.
2. Time from ``DriveSet.command()`` to its frames being on the bus (one RPDO per node), seen
   by a second bus object: python-can's receive timestamp minus the time before the call.

Usage: python bench/bench_can.py [--interface virtual|socketcan] [--channel NAME] [--frames N]
"""

from __future__ import annotations

import argparse
import statistics
import time
import uuid
from dataclasses import replace

import can

from drivers import canopen_codec as co
from drivers.canbus import open_bus, to_message
from drivers.drive_config import CanBusConfig, DrivesConfig
from drivers.motors import DriveSet
from sim_hw.drives import SimDrives


class _Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def _feedback_frames(n: int) -> list[can.Message]:
    frames = []
    maps = {
        1: (co.PdoEntry(co.OD_STATUSWORD, 0, 16),),
        2: (
            co.PdoEntry(co.OD_VELOCITY_ACTUAL, 1, 32, True),
            co.PdoEntry(co.OD_VELOCITY_ACTUAL, 2, 32, True),
        ),
        3: (
            co.PdoEntry(co.OD_POSITION_ACTUAL, 1, 32, True),
            co.PdoEntry(co.OD_POSITION_ACTUAL, 2, 32, True),
        ),
    }
    values = {1: (0x0237,), 2: (250, -250), 3: (123456, -123456)}
    i = 0
    while len(frames) < n:
        node = 1 + i % 2
        for p in (1, 2, 3):
            frames.append(
                to_message(co.CanFrame(co.tpdo_cob_id(p, node), co.pack_pdo(maps[p], values[p])))
            )
        if i % 5 == 0:
            frames.append(to_message(co.encode_heartbeat(node, co.NmtState.OPERATIONAL)))
        i += 1
    return frames[:n]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--interface", default="virtual")
    ap.add_argument("--channel", default=f"bench-{uuid.uuid4().hex[:6]}")
    ap.add_argument("--frames", type=int, default=20000)
    ap.add_argument("--commands", type=int, default=2000)
    args = ap.parse_args()

    cfg = replace(DrivesConfig(), can=CanBusConfig(args.interface, args.channel, 500_000))
    clock = _Clock()
    sim = SimDrives(cfg)

    def advance(dt: float) -> None:
        sim.step(dt)
        clock.t += dt

    bus = open_bus(cfg.can)
    ds = DriveSet.from_config(cfg, bus, clock=clock, sleep=advance)
    ds.start(timeout_s=2.0)
    sim.shutdown()  # from here on, only the benchmark's own frames are on the bus
    ds.poll(clock.t)

    sender = open_bus(cfg.can)
    frames = _feedback_frames(args.frames)

    # anchor: bare python-can drain of the same frames
    for m in frames:
        sender.send(m)
    t0 = time.perf_counter()
    raw = 0
    while bus.recv(timeout=0.0) is not None:
        raw += 1
    raw_s = time.perf_counter() - t0

    for m in frames:
        sender.send(m)
    before = ds.counters["frames_rx"]
    t0 = time.perf_counter()
    states = ds.poll(clock.t + 0.001)
    dec_s = time.perf_counter() - t0
    decoded = ds.counters["frames_rx"] - before

    # pure codec: classify + unpack, no bus
    t0 = time.perf_counter()
    for m in frames:
        kind, node = co.classify(m.arbitration_id)
        if kind.startswith("tpdo"):
            co.unpack_pdo(ds.nodes[node].tpdo_maps[int(kind[4])], bytes(m.data))
    codec_s = time.perf_counter() - t0

    print(
        f"interface {args.interface}, {len(frames)} feedback frames (TPDO1-3 + heartbeats, 2 nodes)"
    )
    print(f"  anchor  python-can drain only : {raw / raw_s:12,.0f} frames/s")
    print(
        f"  DriveSet.poll decode          : {decoded / dec_s:12,.0f} frames/s "
        f"(ratio to anchor {decoded / dec_s / (raw / raw_s):.2f}; {len(states)} WheelState out)"
    )
    print(f"  codec only (classify+unpack)  : {len(frames) / codec_s:12,.0f} frames/s")
    assert decoded == raw == len(frames), (decoded, raw)
    assert ds.counters["malformed"] == 0

    # command() -> frames on the bus
    listen = open_bus(cfg.can)
    lat_us, call_us = [], []
    for i in range(args.commands):
        v = 0.1 + 0.001 * (i % 100)
        t_wall = time.time()
        t0 = time.perf_counter()
        ds.command(v, v)
        call_us.append((time.perf_counter() - t0) * 1e6)
        got = []
        while len(got) < len(cfg.nodes):
            m = listen.recv(timeout=1.0)
            if m is None:
                raise SystemExit("command frames never reached the bus")
            if m.arbitration_id in (0x301, 0x302):
                got.append(m)
        lat_us.append((max(m.timestamp for m in got) - t_wall) * 1e6)
    q = statistics.quantiles(lat_us, n=100)
    print(f"command() -> {len(cfg.nodes)} RPDOs on the bus, {args.commands} calls:")
    print(
        f"  latency  median {statistics.median(lat_us):7.1f} us, p99 {q[98]:7.1f} us, "
        f"max {max(lat_us):7.1f} us"
    )
    print(f"  command() call  median {statistics.median(call_us):7.1f} us")
    listen.shutdown()
    sender.shutdown()
    bus.shutdown()


if __name__ == "__main__":
    main()
