"""LiDAR benchmarks (printed, never asserted): decode, perception, emitter.

    .venv/bin/python bench/bench_lidar.py

1. Decode throughput over one second of simulated packets (754, single return) with
   ``drivers.vlp16.decode_packets`` against velodyne-decoder's C++ ``StreamDecoder`` fed the
   same packets one by one in the same run (its normal use from Python); also our decoder
   per scan (76-packet batches, as the receiver calls it) and on the real 2014 capture.
2. Perception per scan (median): one simulated revolution of paper field 1, and two merged
   revolutions (~30k points, about a full VLP-16 revolution with every slot returning); each
   scan also without the row fit (``perception.row_fit.enabled`` off), and the time spent in
   the row fit and the along-row match themselves (their calls timed inside perception):
   what they add to a scan (issue 20's goal: at most 1 ms median). The two medians' difference
   says the same on a quiet machine; on a loaded one only the calls' own time is steady.
3. Emitter: simulated revolutions per wall second, render only and render + UDP send to a
   loopback socket.
"""

from __future__ import annotations

import dataclasses
import math
import socket
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from drivers import pcap, vlp16  # noqa: E402
from mower_base.messages import Pose2D  # noqa: E402
from mower_ctl import perception as P  # noqa: E402
from mower_ctl.config.lidar import MountPose, PerceptionConfig  # noqa: E402
from mower_ctl.config.planner import PAPER_SETS  # noqa: E402
from mower_ctl.config.scenario import scenario_from_mapping  # noqa: E402
from sim_hw.lidar_emitter import LidarEmitter, SensorPose  # noqa: E402
from sim_hw.world import OrchardWorld  # noqa: E402

CAPTURE = (  # a real capture, tests/data/lidar/SOURCE.md
    Path(__file__).resolve().parents[1] / "tests" / "data" / "lidar" / "vlp16_2014_product0x21.pcap"
)


def median_time(fn, repeat: int = 15) -> float:
    fn()
    ts = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return statistics.median(ts)


def paper_field_1():
    sc = scenario_from_mapping(
        {
            "name": "paper_field_1",
            "planner": "paper_field",
            "obstacles": [
                {"at": [4, 0.6]},
                {"at": [8, -0.8]},
                {"at": [12, 0.5]},
                {"at": [16, -1.0]},
            ],
            "world": {"row_bearing_deg": 30.0, "row_origin_enu_m": [5.0, -3.0]},
        },
        planner_sets=PAPER_SETS,
    )
    return sc, OrchardWorld.from_scenario(sc)


def sensor_pose(world: OrchardWorld, s: float, mount: MountPose) -> tuple[SensorPose, Pose2D]:
    x, y = world.frame.to_enu(s, 0.0)
    yaw = world.frame.yaw_rad
    sx = float(x) + mount.x_m * math.cos(yaw)
    sy = float(y) + mount.x_m * math.sin(yaw)
    return SensorPose(sx, sy, mount.z_m, 0.0, 0.0, yaw), Pose2D(0.0, float(x), float(y), yaw)


def bench_decode(world: OrchardWorld) -> None:
    import velodyne_decoder as vd

    em = LidarEmitter(world, send=False)
    pose, _ = sensor_pose(world, 0.0, MountPose())
    data = em.render(0.0, 1.0 - 1e-9, pose)
    n = len(data) // vlp16.PACKET_SIZE
    packets = [data[i * 1206 : (i + 1) * 1206] for i in range(n)]
    arr = np.frombuffer(data, np.uint8).reshape(n, 1206)

    def theirs(pk=packets):
        dec = vd.StreamDecoder(vd.Config(model=vd.Model.VLP16))
        for i, p in enumerate(pk):
            dec.decode(1000.0 + i * 1.327e-3, p)
        dec.finish()

    def ours_batch(a=arr):
        vlp16.decode_packets(a)

    def ours_per_scan(a=arr):
        for i in range(0, len(a), 76):
            vlp16.decode_packets(a[i : i + 76])

    t_vd = median_time(theirs)
    t_b = median_time(ours_batch)
    t_s = median_time(ours_per_scan)
    pts = len(vlp16.decode_packets(arr))
    print(f"decode, simulated orchard: {n} packets (1 s), {pts} points")
    print(f"  velodyne-decoder StreamDecoder : {n / t_vd:10.0f} packets/s ({t_vd * 1e3:.2f} ms)")
    print(
        f"  ours, one batch                : {n / t_b:10.0f} packets/s ({t_b * 1e3:.2f} ms)"
        f"  ratio {t_vd / t_b:.2f}"
    )
    print(
        f"  ours, per 76-packet scan       : {n / t_s:10.0f} packets/s ({t_s * 1e3:.2f} ms)"
        f"  ratio {t_vd / t_s:.2f}"
    )
    if CAPTURE.exists():
        real = [bytearray(r.payload) for r in pcap.read_udp(CAPTURE) if r.dst_port == 2368]
        for p in real:
            p[1205] = 0x22  # velodyne-decoder refuses the capture's 0x21 product byte
        real = [bytes(p) for p in (real * 9)[:754]]
        ra = np.frombuffer(b"".join(real), np.uint8).reshape(-1, 1206)
        t_vd = median_time(lambda: theirs(real))
        t_b = median_time(lambda: ours_batch(ra))
        print(f"decode, real 2014 capture tiled to {len(real)} packets")
        print(f"  velodyne-decoder StreamDecoder : {len(real) / t_vd:10.0f} packets/s")
        print(
            f"  ours, one batch                : {len(real) / t_b:10.0f} packets/s"
            f"  ratio {t_vd / t_b:.2f}"
        )


def bench_perception(sc, world: OrchardWorld) -> None:
    mount, cfg = MountPose(), PerceptionConfig()
    no_fit = dataclasses.replace(cfg, row_fit=dataclasses.replace(cfg.row_fit, enabled=False))
    rows = P.RowGeometry.from_scenario(sc)
    em = LidarEmitter(world, send=False)
    singles, merged = [], []
    for k in range(10):
        s = 0.5 * k
        pose_a, veh = sensor_pose(world, s, mount)
        pose_b, _ = sensor_pose(world, s + 0.05, mount)
        em.next_packet = 0
        a = vlp16.decode_packets(em.render(0.0, 0.1, pose_a))
        em.next_packet = 0
        b = vlp16.decode_packets(em.render(0.0, 0.1, pose_b))
        singles.append((a, veh))
        merged.append((np.concatenate([a, b]), veh))
    fit_lane, match, overhanging = P._fit_lane, P.match_along, P.overhanging
    elevations = tuple(sorted(float(e) for e in vlp16.beam_table("VLP16").elevation_deg))
    in_fit = [0.0]  # this scan's time in the two calls
    in_hang = [0.0]  # and in the overhang test

    def timed(f, into=in_fit):
        def call(*args):
            t = time.perf_counter()
            out = f(*args)
            into[0] += time.perf_counter() - t
            return out

        return call

    for name, scans in (("one revolution", singles), ("two merged revolutions", merged)):
        times, bare, per_scan, hang, fits = [], [], [], [], 0
        kw = {"ring_elevation_deg": elevations}
        for pts, veh in scans:
            fits += P.perceive(pts, veh, mount, cfg, rows, **kw).row_fit is not None
            for _ in range(5):
                t = time.perf_counter()
                P.perceive(pts, veh, mount, no_fit, rows, **kw)
                bare.append(time.perf_counter() - t)
            P._fit_lane, P.match_along = timed(fit_lane), timed(match)
            P.overhanging = timed(overhanging, in_hang)
            try:
                for _ in range(5):
                    in_fit[0] = in_hang[0] = 0.0
                    t = time.perf_counter()
                    P.perceive(pts, veh, mount, cfg, rows, **kw)
                    times.append(time.perf_counter() - t)
                    per_scan.append(in_fit[0])
                    hang.append(in_hang[0])
            finally:
                P._fit_lane, P.match_along, P.overhanging = fit_lane, match, overhanging
        npts = int(np.median([len(p) for p, _ in scans]))
        print(
            f"perception, {name} (~{npts} points): median {statistics.median(times) * 1e3:.2f} ms"
            f" per scan, p90 {np.percentile(times, 90) * 1e3:.2f} ms; without the row fit"
            f" {statistics.median(bare) * 1e3:.2f} ms; the row fit and the along-row match"
            f" inside it: median {statistics.median(per_scan) * 1e3:.3f} ms, p90"
            f" {np.percentile(per_scan, 90) * 1e3:.3f} ms ({fits}/{len(scans)} scans fitted);"
            f" the overhang test inside it: median {statistics.median(hang) * 1e3:.3f} ms"
        )


def bench_emitter(world: OrchardWorld) -> None:
    pose, _ = sensor_pose(world, 2.0, MountPose())
    em = LidarEmitter(world, send=False)
    revs = 20
    t = time.perf_counter()
    for k in range(revs):
        em.render(0.1 * k, 0.1 * (k + 1), pose)
    dt = time.perf_counter() - t
    print(
        f"emitter, render only: {revs / dt:.1f} revolutions per wall second"
        f" ({revs / dt / 10:.1f}x real time at 600 rpm)"
    )
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    sink.setblocking(False)
    with LidarEmitter(world, target=sink.getsockname()) as em2:
        t = time.perf_counter()
        for k in range(revs):
            em2.step(0.1 * k, 0.1 * (k + 1), pose)
            while True:
                try:
                    sink.recv(2048)
                except BlockingIOError:
                    break
        dt = time.perf_counter() - t
    sink.close()
    print(
        f"emitter, render + send to 127.0.0.1: {revs / dt:.1f} revolutions per wall second"
        f" ({revs / dt / 10:.1f}x real time)"
    )


def main() -> int:
    sc, world = paper_field_1()
    bench_decode(world)
    bench_perception(sc, world)
    bench_emitter(world)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
