"""Soak: an hour of simulated mowing in lockstep, the whole controller through its drivers.

    python bench/bench_soak.py [--sim-s 3600] [--row-m 1800] [--sample-s 300]

Paper field 1's four obstacles in the first 16 m, then a free row long enough for the hour
at 0.5 m/s (1800 m: built in code, beyond the 1000 m a scenario file accepts). About
15-25 minutes of wall time; run it in the background with a log. Printed, never asserted:

1. Deviation, per 100 m of row: the largest distance of the true path from the lane centre,
   of the fused pose (what the controller believes), and between the two (the estimate's
   error); the summary's largest deviation from the offline reference.
2. Memory: the process's RSS every ``--sample-s`` simulated seconds, its growth per
   simulated second after the first sample beside the bytes the run's own records (truth,
   trace, fused track) add per second, and RSS and its high-water mark before and after
   the summary (which used to plan the whole row in one grid: +540 MB on 950 m). The heap
   is never trimmed, as in ``mower-ctl`` (rtproc.py): RSS holds the run's peak.
3. The loop: every task's runs, overruns, max and p99 (ctl.loop.summary()), and the wall
   time per simulated second of the last interval against the first (a loop that slows
   as the run grows shows here, whatever the machine's speed).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import time

import numpy as np

from mower_base.rtproc import keep_freed_memory
from mower_base.scenario import paper_scenario_path
from mower_ctl.config import load_config, load_scenario
from mower_ctl.sim import DEFAULT_CONFIG, SimRun, public

TRACK_S = 0.5  # sim seconds between samples of the true and fused pose
BIN_M = 100.0


def proc_status_kb(key: str) -> int:
    """A ``VmRSS``/``VmHWM`` line of /proc/self/status, in kB (-1 where there is none)."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith(key + ":"):
                    return int(line.split()[1])
    except OSError:
        pass
    return -1


class SoakRun(SimRun):
    """A SimRun that samples the poses and the process's memory as the clock advances."""

    def __init__(self, *args, sample_s: float, **kwargs):
        super().__init__(*args, **kwargs)
        self.sample_s = sample_s
        self.track: list[tuple[float, float, float, float, float]] = []  # t, s, d, fs, fd
        self.memory: list[tuple[float, float, int, int]] = []  # sim t, wall t, RSS, records
        self._next_track = 0.0
        self._next_memory = 0.0
        self.before_summary_kb = (-1, -1)

    def summary(self) -> dict:
        self.before_summary_kb = (proc_status_kb("VmRSS"), proc_status_kb("VmHWM"))
        return super().summary()

    def records_bytes(self) -> int:
        fused = len(self.ctl.telemetry.fused_xy) * 112  # a deque of 2-tuples of floats
        return self.orchard.truth.track.nbytes + self.trace.nbytes + fused

    def _advance(self, dt_s: float) -> None:
        super()._advance(dt_s)
        now = self.clock.now()
        pose = self.ctl.pose
        if now >= self._next_track and pose is not None and math.isfinite(pose.sigma_xy_m):
            self._next_track += TRACK_S
            s, d, _ = self.orchard.true_row_pose()
            fs, fd = self.ctl.rows.to_row(pose.x_m, pose.y_m)
            self.track.append((now, s, d, fs, fd))
        if now >= self._next_memory:
            self._next_memory += self.sample_s
            row = (now, self.wall.now(), proc_status_kb("VmRSS"), self.records_bytes())
            self.memory.append(row)
            s, d, _ = self.orchard.true_row_pose()
            print(  # progress for the log of a run in the background
                f"t {now:6.0f} s, wall {row[1] - self._wall_t0:6.0f} s: s,d {s:7.1f},{d:+.3f} m,"
                f" RSS {row[2] / 1024:.1f} MB",
                flush=True,
            )


def soak_scenario(row_m: float):
    base = load_scenario(paper_scenario_path("paper_field_1"))
    return dataclasses.replace(
        base,
        name=f"soak: paper field 1's obstacles, then a {row_m:g} m row",
        goal=(row_m - 5.0, 0.0),
        world=dataclasses.replace(base.world, row_length_m=row_m),
    )


def report_deviation(run: SoakRun, summary: dict) -> None:
    a = np.array(run.track)
    t, s, d, fs, fd = a.T
    err = np.hypot(fs - s, fd - d)
    print("1. deviation (m) per 100 m of row: true |d|, believed |d|, fused-true error")
    for lo in np.arange(0.0, s.max() + 1e-9, BIN_M):
        m = (s >= lo) & (s < lo + BIN_M)
        if m.any():
            print(
                f"   s {lo:6.0f}-{lo + BIN_M:<6.0f} true {np.abs(d[m]).max():.3f}  believed "
                f"{np.abs(fd[m]).max():.3f}  error {err[m].max():.3f}  (t {t[m][0]:6.0f} s)"
            )
    after = s >= 20.0
    print(
        f"   after the obstacles (s >= 20 m): true |d| max {np.abs(d[after]).max():.3f}, "
        f"mean {np.abs(d[after]).mean():.4f}; fused-true error max {err[after].max():.3f}; "
        f"max deviation from the offline reference {summary['max_deviation_m']:.3f} m "
        f"(reference {summary['reference_length_m']:.1f} m)"
    )


def report_memory(run: SoakRun, rss_before_kb: int, hwm_before_kb: int) -> None:
    mem = np.array(run.memory, dtype=float)
    print("2. memory: sim t (s), RSS (MB), the run's records (MB)")
    for t, _, rss, rec in mem:
        print(f"   t {t:6.0f}  RSS {rss / 1024:7.1f}  records {rec / 1e6:6.2f}")
    later = mem[1:]
    if len(later) >= 2:
        dt = later[-1, 0] - later[0, 0]
        rss_rate = (later[-1, 2] - later[0, 2]) * 1024 / dt
        rec_rate = (later[-1, 3] - later[0, 3]) / dt
        print(
            f"   growth after t {later[0, 0]:.0f} s: RSS {rss_rate / 1e3:.2f} kB per simulated s,"
            f" records {rec_rate / 1e3:.2f} kB/s (ratio {rss_rate / max(rec_rate, 1.0):.2f})"
        )
    rss_after, hwm_after = proc_status_kb("VmRSS"), proc_status_kb("VmHWM")
    print(
        f"   the summary: RSS {rss_before_kb / 1024:.1f} -> {rss_after / 1024:.1f} MB, "
        f"high-water mark {hwm_before_kb / 1024:.1f} -> {hwm_after / 1024:.1f} MB"
    )


def report_loop(run: SoakRun, summary: dict) -> None:
    print("3. loop (lockstep: budgets against this machine's wall time)")
    for name, st in summary["loop"].items():
        print(
            f"   {name:8s} runs {st['runs']:7d} overruns {st['overruns']:5d} skipped "
            f"{st['skipped']:3d} max {st['max_ms']:7.2f} ms p99 {st['p99_ms']:6.2f} ms "
            f"(budget {st['budget_ms']:.0f} ms)"
        )
    mem = np.array(run.memory, dtype=float)
    if len(mem) >= 3:
        first = (mem[1, 1] - mem[0, 1]) / (mem[1, 0] - mem[0, 0])
        last = (mem[-1, 1] - mem[-2, 1]) / (mem[-1, 0] - mem[-2, 0])
        print(
            f"   wall per simulated s: first interval {first:.3f}, last {last:.3f} "
            f"(ratio last/first {last / first:.2f})"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sim-s", type=float, default=3600.0, help="simulated seconds")
    ap.add_argument("--row-m", type=float, default=1800.0, help="row length")
    ap.add_argument("--sample-s", type=float, default=300.0, help="memory sample interval")
    args = ap.parse_args()
    # as mower-ctl does (rtproc.py): the heap is never trimmed, so RSS is the run's peak
    print(f"allocator: freed memory kept in the process: {keep_freed_memory()}", flush=True)
    cfg = load_config(DEFAULT_CONFIG)
    run = SoakRun(soak_scenario(args.row_m), cfg, duration_s=args.sim_s, sample_s=args.sample_s)
    wall0 = time.monotonic()
    summary = run.run()
    wall = time.monotonic() - wall0
    s = public(summary)
    print(
        f"{s['scenario']}: {s['reason']}; sim {s['sim_time_s']:.0f} s in {wall:.0f} s wall "
        f"({s['sim_time_s'] / wall:.2f}x), path {s['path_length_m']:.1f} m, final "
        f"{s['final_state']} at s,d {s['final_sd_m'][0]:.2f},{s['final_sd_m'][1]:+.3f}, "
        f"collisions {len(s['collisions'])}, row crossings {s['row_crossings']}, "
        f"stops {[st['reason'] for st in s['stops']]}"
    )
    report_deviation(run, summary)
    report_memory(run, *run.before_summary_kb)
    report_loop(run, summary)


if __name__ == "__main__":
    main()
