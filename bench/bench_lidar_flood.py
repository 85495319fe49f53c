"""LiDAR floods against the receiver's poll (printed, never asserted in tests).

    .venv/bin/python bench/bench_lidar_flood.py [--seconds 5]

The loop's view: one ``LidarReceiver.poll`` every 20 ms (50 Hz, paced on absolute deadlines)
while a sender *process* (not a thread: a thread would share the GIL with the poll) sends
VLP-16 packets rendered by sim_hw's emitter over 127.0.0.1. Phases, in one process:

1. anchor: the sensor alone at its rate (754 packets/s, single return);
2. foreign address: the sensor's stream plus a flood, as fast as one process can send, from
   127.0.0.2 (another loopback address, so another host to the receiver);
3. foreign port: the sensor's stream plus a flood as fast as possible from the sensor's
   address but another UDP source port;
4. valid flood: valid packets from the sensor's own address and port at 10x its rate;
5. valid flood at full rate: the same as fast as the sender can (the issue's replay: one poll
   of the old receiver lasted the whole flood and held every scan of it).

As the controller on the vehicle (``systemd/mower-ctl.service``, ``mower_base/rtproc.py``), the
polling process runs SCHED_FIFO at priority 40 where it may (the senders do not: reset on
fork) and keeps freed memory in its heap; ``--no-fifo`` leaves the policy alone.

Per phase: polls, mean / p99 / worst poll duration (wall clock), the worst CPU time of a poll
(``time.thread_time``: the wall clock also counts the time the machine ran other processes in
the middle of a poll), polls over the receiver's budget (wall, CPU), scans delivered (and
superseded), datagrams read, datagrams the kernel dropped (socket full), the share of polls
reported flooded, and RSS at the start and its peak. Then the ratios to the anchor, and the
issue's goals as PASS/FAIL, by wall clock and by CPU time: a foreign flood at full rate costs
a poll less than 2 ms (worst), every poll within its budget, memory flat (RSS peak within 5 MB
of the phase start), the valid floods reported. The receiver is the vehicle's: connected to
the sensor's address and port (``connect_to_source``), so the kernel never queues a foreign
flood; the last goal checks that it did not reach the receiver at all. On a loaded machine
the anchor itself has polls over the budget (the first chunk of a poll always runs): read the
budget lines against the anchor's count.

A poll decodes nothing (drivers/lidar.py); the loop decodes ahead once its command is sent
and perception decodes the rest of a scan it looks at. The tick's whole LiDAR work, those
three, is printed per phase as well (CPU time), beside the poll's.
"""

from __future__ import annotations

import argparse
import math
import multiprocessing as mp
import os
import socket
import statistics
import sys
import time
from dataclasses import dataclass
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from drivers import vlp16  # noqa: E402
from drivers.lidar import LidarReceiver  # noqa: E402
from mower_base.journal import configure_logging  # noqa: E402
from mower_base.rtproc import keep_freed_memory  # noqa: E402
from mower_ctl.config.scenario import scenario_from_mapping  # noqa: E402
from sim_hw.lidar_emitter import LidarEmitter, SensorPose  # noqa: E402
from sim_hw.world import OrchardWorld  # noqa: E402

LOOP = "127.0.0.1"
FOREIGN = "127.0.0.2"
TICK_S = 0.02
SENSOR_HZ = 1.0 / vlp16.PACKET_TIME_SINGLE_S  # 753.5 packets/s
FOREIGN_FLOOD_GOAL_S = 0.002
FLAT_RSS_MB = 5.0
PAGE = os.sysconf("SC_PAGE_SIZE")


def rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * PAGE / 1e6


def real_time_policy() -> str:
    """SCHED_FIFO 40 for this process, not for its children (the vehicle's unit does so)."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO | os.SCHED_RESET_ON_FORK, os.sched_param(40))
    except (OSError, AttributeError) as exc:
        return f"default policy (SCHED_FIFO refused: {exc})"
    return "SCHED_FIFO 40 (the sender processes: default policy)"


def sensor_packets(seconds: float) -> list[bytes]:
    """``seconds`` of the simulated VLP-16 in an orchard lane, packet by packet."""
    sc = scenario_from_mapping(
        {"name": "flood", "planner": "paper_field", "obstacles": [{"at": [4, 0.6]}]}
    )
    world = OrchardWorld.from_scenario(sc)
    x, y = world.frame.to_enu(0.0, 0.0)
    pose = SensorPose(float(x), float(y), 0.9, 0.0, 0.0, world.frame.yaw_rad)
    data = LidarEmitter(world, send=False).render(0.0, seconds, pose)
    size = vlp16.PACKET_SIZE
    return [data[o : o + size] for o in range(0, len(data), size)]


def _send(
    target: tuple[str, int],
    valid: socket.socket,
    packets: list[bytes],
    valid_hz: float | None,
    flood_from: tuple[str, int] | None,
    seconds: float,
) -> None:
    """The sender process: ``packets`` from ``valid`` paced at ``valid_hz`` (None: as fast as
    it can), and between them (with ``flood_from``) packets as fast as the socket takes them
    from that address."""
    flood = None
    if flood_from is not None:
        flood = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        flood.bind(flood_from)
    t0 = time.perf_counter()
    sent = 0
    n = len(packets)
    while (elapsed := time.perf_counter() - t0) < seconds:
        due = sent + 64 if valid_hz is None else int(elapsed * valid_hz)
        while sent < due:
            _send_one(valid, packets[sent % n], target)
            sent += 1
        if flood is not None:
            for k in range(64):
                _send_one(flood, packets[(sent + k) % n], target)
        elif valid_hz is not None:
            time.sleep(0.0005)
    if flood is not None:
        flood.close()


def _send_one(sock: socket.socket, payload: bytes, target: tuple[str, int]) -> None:
    try:
        sock.sendto(payload, target)
    except OSError:  # ENOBUFS on a loaded loopback: the flood goes on
        pass


@dataclass
class Phase:
    name: str
    polls: int
    mean_s: float
    p99_s: float
    worst_s: float
    worst_cpu_s: float
    over_budget: int
    over_budget_cpu: int
    scans: int
    superseded: int
    datagrams: int
    kernel_dropped: int
    flooded_share: float
    rss_start_mb: float
    rss_peak_mb: float
    # the tick's whole LiDAR work (CPU): the poll, the loop's decode_ahead after its command,
    # and the decoding of a scan perception looks at (not a flooded link's)
    work_mean_s: float
    work_p99_s: float
    work_worst_s: float

    @property
    def rss_growth_mb(self) -> float:
        return self.rss_peak_mb - self.rss_start_mb


def run_phase(
    name: str,
    packets: list[bytes],
    valid_hz: float | None,
    flood_from: tuple[str, int] | None,
    seconds: float,
) -> Phase:
    valid = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    valid.bind((LOOP, 0))
    rx = LidarReceiver(
        bind_address=LOOP,
        bind_port=0,
        source_address=LOOP,
        source_port=valid.getsockname()[1],
        min_range_m=0.0,
    )
    ctx = mp.get_context("fork")  # the child inherits the valid source socket
    proc = ctx.Process(
        target=_send, args=(rx.address, valid, packets, valid_hz, flood_from, seconds)
    )
    durations: list[float] = []
    cpu: list[float] = []
    work: list[float] = []
    flooded = scans = 0
    rss0 = peak = rss_mb()
    c0 = dict(rx.counters)
    proc.start()
    next_tick = time.perf_counter()
    end = next_tick + seconds + 0.3  # drain what is left after the sender stops
    try:
        while time.perf_counter() < end:
            t, tc = time.perf_counter(), time.thread_time()
            got = rx.poll(time.monotonic())
            durations.append(time.perf_counter() - t)
            cpu.append(time.thread_time() - tc)
            scans += len(got)
            if got and not rx.flooded:  # perception reads the points (the sight stage)
                len(got[-1].points)
            rx.decode_ahead()  # the loop's, once its command is on the bus
            work.append(time.thread_time() - tc)
            flooded += rx.flooded
            peak = max(peak, rss_mb())
            next_tick += TICK_S
            time.sleep(max(0.0, next_tick - time.perf_counter()))
    finally:
        proc.join(timeout=seconds + 5)
        if proc.is_alive():
            proc.terminate()
        valid.close()
        c = {k: v - c0.get(k, 0) for k, v in rx.counters.items()}
        budget = rx.poll_budget_s
        rx.close()
    durations.sort()
    work.sort()
    return Phase(
        name=name,
        polls=len(durations),
        mean_s=statistics.fmean(durations),
        p99_s=durations[min(len(durations) - 1, math.ceil(0.99 * len(durations)) - 1)],
        worst_s=durations[-1],
        worst_cpu_s=max(cpu),
        over_budget=sum(d > budget for d in durations),
        over_budget_cpu=sum(d > budget for d in cpu),
        scans=scans,
        superseded=c["scans_superseded"],
        datagrams=c["datagrams"],
        kernel_dropped=c["dropped_socket_full"],
        flooded_share=flooded / len(durations),
        rss_start_mb=rss0,
        rss_peak_mb=peak,
        work_mean_s=statistics.fmean(work),
        work_p99_s=work[min(len(work) - 1, math.ceil(0.99 * len(work)) - 1)],
        work_worst_s=work[-1],
    )


def idle_cost(packets: list[bytes], polls: int = 300) -> tuple[float, float]:
    """The same poll (15 of the sensor's packets, sent from this process just before) mean
    CPU seconds back to back and after a 20 ms sleep: what this machine charges the first
    work after idle, whatever the poll does."""
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tx.bind((LOOP, 0))
    rx = LidarReceiver(bind_address=LOOP, bind_port=0, source_address=LOOP,
                       source_port=tx.getsockname()[1], min_range_m=0.0)  # fmt: skip
    k = 0
    out = []
    try:
        for sleep_s in (0.0, TICK_S):
            cpu = []
            for _ in range(polls):
                for _ in range(15):
                    tx.sendto(packets[k % len(packets)], rx.address)
                    k += 1
                time.sleep(sleep_s)
                t = time.thread_time()
                rx.poll(time.monotonic())
                cpu.append(time.thread_time() - t)
                rx.decode_ahead()
            out.append(statistics.fmean(cpu))
    finally:
        rx.close()
        tx.close()
    return out[0], out[1]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=5.0, help="length of each phase (s)")
    ap.add_argument("--no-fifo", action="store_true", help="leave the scheduling policy alone")
    args = ap.parse_args()
    if not (math.isfinite(args.seconds) and 0.5 <= args.seconds <= 120):
        print("--seconds: must be in [0.5, 120]", file=sys.stderr)
        return 2
    configure_logging()  # as the controller: log lines written by a thread, never in a poll
    print(f"allocator: freed memory kept in the process: {keep_freed_memory()}")
    print(f"poller: {'default policy' if args.no_fifo else real_time_policy()}")
    packets = sensor_packets(2.0)
    probe = LidarReceiver(bind_address=LOOP, bind_port=0, source_address=LOOP)
    budget_s, cap = probe.poll_budget_s, probe.max_datagrams_per_poll
    probe.close()
    print(
        f"receiver defaults: poll budget {budget_s * 1e3:.1f} ms, at most {cap} datagrams a poll;"
        f" {args.seconds:g} s per phase, a poll every {TICK_S * 1e3:.0f} ms"
    )
    s = args.seconds
    phases = [
        run_phase("anchor: the sensor alone", packets, SENSOR_HZ, None, s),
        run_phase("foreign address flood", packets, SENSOR_HZ, (FOREIGN, 0), s),
        run_phase("foreign port flood", packets, SENSOR_HZ, (LOOP, 0), s),
        run_phase("valid flood at 10x", packets, 10 * SENSOR_HZ, None, s),
        run_phase("valid flood at full rate", packets, None, None, s),
    ]
    anchor = phases[0]
    print(
        f"{'phase':24s} {'polls':>5s} {'mean ms':>7s} {'p99 ms':>6s} {'worst ms':>8s}"
        f" {'cpu worst':>9s} {'>budget':>7s} {'scans':>5s} {'supers.':>7s} {'datagrams':>9s}"
        f" {'kernel drop':>11s} {'flooded':>7s} {'RSS MB':>13s}"
    )
    for p in phases:
        print(
            f"{p.name:24s} {p.polls:5d} {p.mean_s * 1e3:7.3f} {p.p99_s * 1e3:6.3f}"
            f" {p.worst_s * 1e3:8.3f} {p.worst_cpu_s * 1e3:9.3f}"
            f" {p.over_budget:3d}/{p.over_budget_cpu:<3d} {p.scans:5d} {p.superseded:7d}"
            f" {p.datagrams:9d} {p.kernel_dropped:11d} {100 * p.flooded_share:6.0f}%"
            f" {p.rss_start_mb:6.1f}->{p.rss_peak_mb:5.1f}"
        )
    print("(>budget: polls over the budget by wall clock / by CPU time)")
    print("the tick's whole LiDAR work, CPU (poll + decode ahead + the looked-at scan's decode):")
    for p in phases:
        print(
            f"  {p.name:26s} mean {p.work_mean_s * 1e3:6.3f} p99 {p.work_p99_s * 1e3:6.3f}"
            f" worst {p.work_worst_s * 1e3:6.3f} ms"
            f"  (mean x{p.work_mean_s / anchor.work_mean_s:5.2f} the anchor's)"
        )
    print("ratios to the anchor (mean poll, worst poll, RSS growth in MB):")
    for p in phases[1:]:
        print(
            f"  {p.name:26s} mean x{p.mean_s / anchor.mean_s:6.2f}"
            f"  worst x{p.worst_s / anchor.worst_s:6.2f}"
            f"  RSS {p.rss_growth_mb:+.1f} MB (anchor {anchor.rss_growth_mb:+.1f} MB)"
        )
    foreign = [p for p in phases if p.name.startswith("foreign")]
    goals = [
        (
            f"a foreign flood costs a poll < {FOREIGN_FLOOD_GOAL_S * 1e3:.0f} ms (worst, wall)",
            all(p.worst_s < FOREIGN_FLOOD_GOAL_S for p in foreign),
        ),
        (
            f"a foreign flood costs a poll < {FOREIGN_FLOOD_GOAL_S * 1e3:.0f} ms (worst, CPU)",
            all(p.worst_cpu_s < FOREIGN_FLOOD_GOAL_S for p in foreign),
        ),
        (
            f"every poll within its budget ({budget_s * 1e3:.1f} ms, wall)",
            all(p.over_budget == 0 for p in phases),
        ),
        (
            f"every poll within its budget ({budget_s * 1e3:.1f} ms, CPU)",
            all(p.over_budget_cpu == 0 for p in phases),
        ),
        (
            f"memory flat (RSS peak within {FLAT_RSS_MB:.0f} MB of each phase's start)",
            all(p.rss_growth_mb <= FLAT_RSS_MB for p in phases),
        ),
        (
            "the valid floods are reported (flooded in most of their polls)",
            all(p.flooded_share > 0.5 for p in phases if p.name.startswith("valid")),
        ),
        (
            "a foreign flood never reaches the receiver (connected to the sensor: the datagrams"
            " read within 1 % of the anchor's, none dropped by the kernel)",
            all(
                abs(p.datagrams - anchor.datagrams) <= 0.01 * anchor.datagrams
                and p.kernel_dropped == 0
                for p in foreign
            ),
        ),
    ]
    for text, ok in goals:
        print(f"  {'PASS' if ok else 'FAIL'}  {text}")
    hot, cold = idle_cost(packets)
    print(
        f"the same poll back to back {hot * 1e3:.3f} ms, after a 20 ms sleep {cold * 1e3:.3f} ms"
        f" (x{cold / hot:.1f}): this machine's cost of the first work after idle"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
