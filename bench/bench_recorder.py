"""Recorder benchmark: what the black box costs the loop, what it writes, how fast it replays.

    python bench/bench_recorder.py [--seconds 30] [--pairs 2] [--replays 3]

Side by side in one command, paper field 1 in real time (the simulator and the controller
in one process, paced on the wall clock, the sensors at their simulated rates: VLP-16 754
packets/s, GNSS 10 Hz, IMU and the drives' CAN both ways each tick), alternately without and
with ``--record``, ``--pairs`` times:

1. CPU share of one core of the whole process, each run and the difference (goal: recording
   adds at most 10 % of a core);
2. the latency from the start of the tick that got a scan's last packet to its wheel command
   on the bus, p50 and p99, and the p99 added by recording (goal <= 1 ms);
3. bytes per second written and the compression ratio (message bytes over file bytes);
4. replay of the last recording, ``--replays`` times: simulated seconds per wall second,
   each and the median (goal >= 10x), with bench_controller's fixed-workload anchor before
   and after (the host's speed drifts by tens of percent within minutes).

Printed, never asserted; each with-recording number is against the run without it just
before, in the same command (the anchor).
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
from bench_controller import cpu_anchor, cpu_s

from mower_ctl.config import load_config, load_scenario
from mower_ctl.recording.reading import info
from mower_ctl.recording.replay import replay
from mower_ctl.sim import DEFAULT_CONFIG, DEFAULT_SCENARIO, SimRun


def realtime_run(scenario, cfg, seconds: float, record: Path | None) -> dict:
    run = SimRun(scenario, cfg, realtime=True, duration_s=seconds, record=record)
    ctl = run.ctl
    latencies: list[float] = []
    tick_start = [0.0]
    scans = [0]
    command = ctl.dev.drives.command

    def timed_command(left, right, blade_rpm=0.0):
        command(left, right, blade_rpm)
        if ctl.telemetry.scans != scans[0]:  # this tick used a new scan
            scans[0] = ctl.telemetry.scans
            latencies.append(time.perf_counter() - tick_start[0])

    ctl.dev.drives.command = timed_command
    tick = ctl.loop.tick

    def timed_tick(now):
        tick_start[0] = time.perf_counter()
        tick(now)

    ctl.loop.tick = timed_tick
    c0, w0 = cpu_s(), time.perf_counter()
    summary = run.run()
    cpu, wall = cpu_s() - c0, time.perf_counter() - w0
    lat = np.array(latencies[len(latencies) // 20 :]) * 1e3  # past the start-up
    out = {
        "cpu": cpu / wall,
        "p50_ms": float(np.percentile(lat, 50)),
        "p99_ms": float(np.percentile(lat, 99)),
        "sim_s": summary["sim_time_s"],
        "scans": len(lat),
    }
    if record is not None:
        st = run.record_stats
        size = record.stat().st_size
        out.update(
            bytes_per_s=size / summary["sim_time_s"],
            ratio=st.bytes_raw / size,
            dropped=st.frames_dropped,
            derived_dropped=st.derived_dropped,
            messages=st.messages,
        )
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=30.0, help="each real-time run")
    ap.add_argument("--pairs", type=int, default=2, help="runs without and with recording")
    ap.add_argument("--replays", type=int, default=3, help="replays of the last recording")
    args = ap.parse_args()
    sc = load_scenario(DEFAULT_SCENARIO)
    cfg = load_config(DEFAULT_CONFIG)
    tmp = Path(tempfile.mkdtemp(prefix="bench-recorder-"))
    pairs = []
    for i in range(args.pairs):
        plain = realtime_run(sc, cfg, args.seconds, None)
        path = tmp / f"run{i}.mcap"
        rec = realtime_run(sc, cfg, args.seconds, path)
        pairs.append((plain, rec, path))
        print(
            f"pair {i + 1}: CPU of one core {100 * plain['cpu']:.1f} % -> "
            f"{100 * rec['cpu']:.1f} % recording (+{100 * (rec['cpu'] - plain['cpu']):.1f} "
            f"points, goal <= 10); scan -> command p50 {plain['p50_ms']:.2f} -> "
            f"{rec['p50_ms']:.2f} ms, p99 {plain['p99_ms']:.2f} -> {rec['p99_ms']:.2f} ms "
            f"(+{rec['p99_ms'] - plain['p99_ms']:.2f} ms, goal <= 1) over {rec['scans']} scans"
        )
        print(
            f"  written {rec['bytes_per_s'] / 1e6:.2f} MB/s of simulated time, compression "
            f"{rec['ratio']:.2f} x, {rec['messages']} messages, frames dropped "
            f"{rec['dropped']}, derived skipped {rec['derived_dropped']}"
        )
    added_cpu = statistics.median(r["cpu"] - p["cpu"] for p, r, _ in pairs)
    added_p99 = statistics.median(r["p99_ms"] - p["p99_ms"] for p, r, _ in pairs)
    print(
        f"median over {len(pairs)} pairs: recording adds {100 * added_cpu:.1f} % of a core, "
        f"{added_p99:+.2f} ms to the p99 scan -> command"
    )
    path = pairs[-1][2]
    rec_info = info(path)
    span = rec_info.last_s - rec_info.first_s
    print(f"  {cpu_anchor()}")
    speeds = []
    for _ in range(args.replays):
        t0 = time.perf_counter()
        rep = replay(path)
        wall = time.perf_counter() - t0
        speeds.append(span / wall)
        print(
            f"replay: {rep.ticks} ticks ({span:.1f} s of the run) in {wall:.2f} s wall = "
            f"{span / wall:.1f} x real time; {rep.ticks_matched} ticks matched"
        )
    print(
        f"replay median of {len(speeds)}: {statistics.median(speeds):.1f} x real time "
        f"(goal >= 10); {cpu_anchor()}"
    )


if __name__ == "__main__":
    main()
