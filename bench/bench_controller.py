"""Controller benchmark: lockstep speed, real-time jitter, CPU, and scan-to-command latency.

    python bench/bench_controller.py [--realtime-s 60] [--lockstep-runs 3] [--scenario FILE]

1. Lockstep speed: simulated seconds per wall second for paper field 1 (goal >= 10), each of
   a few runs, their median, and the fastest run step by step (the host's stalls removed),
   beside how often the host held up a busy loop in the same command.
2. A real-time run (the simulator and the controller in one process, paced on the wall
   clock) with the black box recording to MCAP, the operator link publishing to a real
   Mosquitto on 127.0.0.1 (started here, as the tests start it) and the row fit on: tick
   period jitter p99, overruns per task (goal: none in 60 s), the CPU share of one core used
   by the controller (its tasks and frame sinks on the loop thread's CPU clock, and its own
   threads; goal <= 12 %) and by the whole process (controller plus simulator), the loop
   thread's wall time in the controller beside it (the CPU plus the waits for the GIL that
   the recorder's and the link's threads hold), the recorder's queue depth.
3. Latency from the last UDP packet of a scan to the wheel command that used that scan
   going onto the CAN bus: p50 and p99 (goal p99 < 8 ms). The simulator sends the packets
   of each 20 ms step at its start, then waits for the wall clock; the tick that follows
   is when the step's last packet would have left a real sensor, so the latency is taken
   from the start of that tick. A real sensor's packet waits in the socket until the next
   tick: up to one loop period (20 ms) more, printed beside the measured numbers.

Printed, never asserted; ratios are against the simulated time of the same run, and the
latency tail against an anchor in the same command: a fixed workload as long as the median
scan-to-command chain, run as often, shows how much of the tail is the machine itself.
"""

from __future__ import annotations

import argparse
import functools
import math
import os
import resource
import shutil
import statistics
import sys
import tempfile
import threading
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # tests.mqtt_broker

from mower_base.rtproc import keep_freed_memory
from mower_ctl.app import LOOP_PERIOD_S
from mower_ctl.config import load_config, load_scenario
from mower_ctl.sim import DEFAULT_CONFIG, DEFAULT_SCENARIO, SimRun, public


def cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def minor_faults() -> int:
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt


def steal_s() -> float:
    """CPU time the hypervisor took from this virtual machine (all CPUs; /proc/stat's steal
    column in USER_HZ ticks), or NaN where the kernel does not tell."""
    try:
        with open("/proc/stat") as f:
            fields = f.readline().split()
        return int(fields[8]) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return float("nan")


def lockstep(scenario, cfg, runs: int = 3) -> None:
    """``runs`` whole lockstep runs; each one's speed, their median, and the speed of the
    fastest of the runs step by step: the runs are identical (same seed, same work), so per
    step the fastest run is the one the host disturbed least; that sum is what this code
    does on an undisturbed machine (it also drops a step's cache misses, so it is a bound)."""
    speeds = []
    steps: list[np.ndarray] = []
    for _ in range(runs):
        run = SimRun(scenario, cfg)
        marks: list[float] = []
        tick = run.ctl.loop.tick

        def marked(now, tick=tick, marks=marks):
            marks.append(time.perf_counter())  # one mark per simulated step and tick
            tick(now)

        run.ctl.loop.tick = marked
        t0 = time.perf_counter()
        s = public(run.run())
        wall = time.perf_counter() - t0
        speeds.append(s["sim_time_s"] / wall)
        steps.append(np.diff(np.array(marks)))
        print(
            f"lockstep: {scenario.name}: {s['sim_time_s']:.1f} simulated s in {wall:.1f} wall "
            f"s = {speeds[-1]:.2f} x real time; success {s['success']}"
        )
    median = statistics.median(speeds)
    n = min(len(d) for d in steps)
    fastest = np.min(np.stack([d[:n] for d in steps]), axis=0)
    print(
        f"lockstep: median of {runs} runs {median:.2f} x real time (goal >= 10); step by step "
        f"the fastest of the {runs}: {n * LOOP_PERIOD_S / fastest.sum():.2f} x"
    )
    host_stalls()


def host_stalls(seconds: float = 5.0) -> None:
    """What the host does to a busy loop meanwhile: gaps between two clock reads (the
    process was not running) over 5 and 15 ms, per second (the anchor of the speeds above)."""
    gaps = []
    t_end = time.perf_counter() + seconds
    last = time.perf_counter()
    while last < t_end:
        t = time.perf_counter()
        if t - last > 0.002:
            gaps.append(t - last)
        last = t
    g = np.array(gaps)
    print(
        f"host: a busy loop of {seconds:.0f} s was held up {np.sum(g > 0.005) / seconds:.1f} "
        f"times a second for > 5 ms, {np.sum(g > 0.015) / seconds:.1f} for > 15 ms "
        f"(longest {1e3 * g.max() if len(g) else 0.0:.1f} ms)"
    )


def breakdown(scenario, cfg) -> None:
    """One lockstep run with a timer around each part of a step: where the time goes."""
    run = SimRun(scenario, cfg)
    spent: dict[str, float] = {}

    def timed(name, fn):
        def wrapper(*args, **kwargs):
            t0 = time.perf_counter()
            out = fn(*args, **kwargs)
            spent[name] = spent.get(name, 0.0) + time.perf_counter() - t0
            return out

        return wrapper

    o, ctl = run.orchard, run.ctl
    o.lidar.render = timed("simulator: VLP-16 render", o.lidar.render)
    o.drives.step = timed("simulator: drive emulators", o.drives.step)
    o.gnss.step = timed("simulator: GNSS", o.gnss.step)
    o.imu.step = timed("simulator: IMU", o.imu.step)
    o.step = timed("simulator (all)", o.step)
    ctl.dev.lidar.poll = timed("sense: LiDAR receive and decode", ctl.dev.lidar.poll)
    ctl.ekf.handle = timed("sense: EKF", ctl.ekf.handle)
    for t in ctl.loop.tasks:
        t.fn = timed(f"controller task {t.name}", t.fn)
    t0 = time.perf_counter()
    public(run.run())
    wall = time.perf_counter() - t0
    print(f"lockstep breakdown ({wall:.1f} s wall, shares of it):")
    for name, sec in sorted(spent.items()):
        print(f"  {name:<34} {sec:6.2f} s {100 * sec / wall:5.1f} %")


SIM_THREADS = ("sim-", "Thread-")  # the simulator's threads (its caster's server, its pacer)


def thread_cpu_s() -> dict[tuple[int, str], float]:
    """CPU seconds (user + system) of each live thread but this one, by (native id, name):
    /proc/self/task/TID/stat's utime and stime (the kernel's own accounting)."""
    tick = os.sysconf("SC_CLK_TCK")
    me = threading.get_native_id()
    out = {}
    for t in threading.enumerate():
        tid = t.native_id
        if tid is None or tid == me:
            continue
        try:
            with open(f"/proc/self/task/{tid}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
        except OSError:  # ended meanwhile
            continue
        out[(tid, t.name)] = (int(fields[11]) + int(fields[12])) / tick
    return out


def realtime(scenario, cfg, seconds: float) -> None:
    """A real-time run with the black box recording (MCAP) and the operator link publishing
    to a real Mosquitto on 127.0.0.1 (tests/mqtt_broker.py, the shipped ACL), the row fit on
    (the configuration's default). The controller's CPU: in the loop's thread, its tasks and
    its frame sinks (the recorder's and the link's, timed); and the CPU of its own threads
    (the recorder's writer, the link's publisher and paho's network thread, the corrections'
    client), from the kernel's per-thread accounting. The simulator's share is the rest."""
    from tests.mqtt_broker import Broker

    tmp = Path(tempfile.mkdtemp(prefix="bench-controller-"))
    with Broker(tmp) as broker:
        op = replace(
            cfg.operator,
            broker_url=broker.url("mower1"),
            robot_id="mower1",
            password_file=str(broker.password_file("mower1")),
        )
        rcfg = replace(cfg, operator=op)
        run = SimRun(scenario, rcfg, realtime=True, duration_s=seconds, record=tmp / "run.mcap")
        _realtime(run, scenario, seconds)
        rec = run.record_stats
        size = (tmp / "run.mcap").stat().st_size
        print(
            f"  recording: {size / 1e6:.1f} MB written; "
            + ", ".join(f"{k} {v}" for k, v in sorted(vars(rec).items()) if isinstance(v, int))
            if rec is not None
            else "  recording: no stats"
        )
    shutil.rmtree(tmp, ignore_errors=True)


def _task_s(task) -> float:
    """A loop task's wall time over the whole run (the mean of its kept durations times its
    runs: the loop keeps the last 2048). It includes the waits for the GIL while another
    thread of the process (the recorder's writer, the link's publisher, paho) runs."""
    d = task.stats.durations_s
    return sum(d) / max(len(d), 1) * task.stats.runs


def cpu_anchor() -> str:
    """The fixed workload's time for 1000 units, best of 5: this host's speed beside the CPU
    shares (the same in every run of this bench, so hosts and hours compare)."""
    best = min(_timed(functools.partial(_fixed_work, 1000)) for _ in range(5))
    return f"anchor: the fixed workload of 1000 units took {1e3 * best:.1f} ms (best of 5)"


def _realtime(run: SimRun, scenario, seconds: float) -> None:
    ctl = run.ctl
    latencies: list[float] = []
    ticks: list[float] = []
    scans_seen = [0]
    command = ctl.dev.drives.command

    chain: list[tuple[float, float]] = []  # (sense, perceive) of each tick that used a scan

    faults: list[int] = []  # minor page faults of each tick that used a scan

    def timed_command(left, right, blade_rpm=0.0):
        command(left, right, blade_rpm)
        if ctl.telemetry.scans != scans_seen[0] and ticks:  # this tick used a new scan
            scans_seen[0] = ctl.telemetry.scans
            latencies.append(time.perf_counter() - ticks[-1])
            faults.append(minor_faults() - tick_faults[0])
            sense, perceive = ctl.loop.task("sense"), ctl.loop.task("perceive")
            chain.append((sense.stats.last_s, perceive.stats.last_s))

    ctl.dev.drives.command = timed_command
    tick = ctl.loop.tick

    tick_faults = [0]
    sinks_s = [0.0]
    sinks_cpu_s = [0.0]
    threads: dict[tuple[int, str], float] = {}
    queue_depth: list[int] = []
    queue_frames = [0]
    after = ctl.loop.after_tick

    def timed_sinks():
        c0, t0 = time.thread_time(), time.perf_counter()
        after()
        sinks_s[0] += time.perf_counter() - t0
        sinks_cpu_s[0] += time.thread_time() - c0
        if run.recorder is not None:
            queue_frames[0] = run.recorder.opt.queue_frames
            queue_depth.append(run.recorder._queue.qsize())  # frames the writer has yet to write
        if len(ticks) % 50 == 0:  # once a second: threads that end before the run does
            threads.update(thread_cpu_s())

    ctl.loop.after_tick = timed_sinks

    def timed_tick(now):
        ticks.append(time.perf_counter())
        tick_faults[0] = minor_faults()
        tick(now)

    ctl.loop.tick = timed_tick
    before = thread_cpu_s()
    c0, w0, st0 = cpu_s(), time.perf_counter(), steal_s()
    s = public(run.run())
    cpu, wall = cpu_s() - c0, time.perf_counter() - w0
    stolen = steal_s() - st0
    periods = np.diff(np.array(ticks[len(ticks) // 20 :]))  # past the start-up
    jitter = np.abs(periods - LOOP_PERIOD_S)
    task_s = sum(_task_s(t) for t in ctl.loop.tasks)
    task_cpu_s = sum(t.stats.cpu_s for t in ctl.loop.tasks)  # the loop thread's CPU clock
    own = {
        k: v - before.get(k, 0.0) for k, v in threads.items() if not k[1].startswith(SIM_THREADS)
    }
    own_s = sum(own.values())
    overruns = sum(st["overruns"] for st in s["loop"].values())
    print(f"\nreal time: {s['sim_time_s']:.1f} s of {scenario.name} ({s['reason']}), recording "
          f"to MCAP, publishing to a Mosquitto on 127.0.0.1, row fit "
          f"{'on' if ctl.cfg.perception.row_fit.enabled else 'off'}")  # fmt: skip
    print(
        f"  tick period {LOOP_PERIOD_S * 1e3:.0f} ms: jitter p50 "
        f"{np.percentile(jitter, 50) * 1e3:.2f} ms, p99 {np.percentile(jitter, 99) * 1e3:.2f} ms, "
        f"max {jitter.max() * 1e3:.2f} ms "
        f"over {len(periods)} ticks"
    )
    for name, st in s["loop"].items():
        print(
            f"  task {name:<9} runs {st['runs']:>5} overruns {st['overruns']:>4} "
            f"(budget {st['budget_ms']:.1f} ms) p99 {st['p99_ms']:.2f} ms max {st['max_ms']:.2f} ms"
        )
    print(f"  overruns in all: {overruns} in {wall:.0f} s (goal 0)")
    ctl_share = 100 * (task_cpu_s + sinks_cpu_s[0] + own_s) / wall
    print(
        f"  CPU of one core: controller {ctl_share:.1f} % (goal <= 12 %) = tasks "
        f"{100 * task_cpu_s / wall:.1f} % + frame sinks {100 * sinks_cpu_s[0] / wall:.1f} % + "
        f"its threads {100 * own_s / wall:.1f} % ("
        + ", ".join(f"{n} {100 * v / wall:.1f} %" for (_, n), v in sorted(own.items()))
        + f"); whole process incl. the simulator {100 * cpu / wall:.1f} %"
    )
    print(
        f"  the loop thread's wall time in the controller: tasks {100 * task_s / wall:.1f} % + "
        f"frame sinks {100 * sinks_s[0] / wall:.1f} % of the run (CPU above, plus its waits "
        "for the GIL and the host)"
    )
    print(f"  {cpu_anchor()}")
    if queue_depth:
        q = np.array(queue_depth)
        print(f"  recorder queue depth: p50 {np.percentile(q, 50):.0f}, p99 "
              f"{np.percentile(q, 99):.0f}, max {q.max()} frames (it holds "
              f"{queue_frames[0]})")  # fmt: skip
    print(
        f"  the hypervisor's steal over the run: {stolen:.2f} s of {os.cpu_count()} CPUs x "
        f"{wall:.1f} s ({100 * stolen / (wall * (os.cpu_count() or 1)):.1f} %)"
    )
    if latencies:
        lat = np.array(latencies) * 1e3
        print(
            f"  last scan packet -> wheel command on the bus: p50 {np.percentile(lat, 50):.2f} ms, "
            f"p99 {np.percentile(lat, 99):.2f} ms over {len(lat)} scans (goal p99 < 8 ms); "
            f"a real sensor adds 0-{LOOP_PERIOD_S * 1e3:.0f} ms of socket wait "
            f"(median {statistics.median([0, LOOP_PERIOD_S]) * 1e3:.0f} ms)"
        )
        sense_ms, perceive_ms = np.median(np.array(chain), axis=0) * 1e3
        print(
            f"  latency p99/p50 {np.percentile(lat, 99) / np.percentile(lat, 50):.2f}; "
            f"{100 * np.mean(lat > 8.0):.1f} % of scans over 8 ms; in the ticks that used a "
            f"scan, median sense {sense_ms:.2f} ms, perceive {perceive_ms:.2f} ms, the rest "
            f"(control to the bus) {np.percentile(lat, 50) - sense_ms - perceive_ms:.2f} ms"
        )
        f = np.array(faults)
        slow = lat > 8.0
        print(
            f"  page faults in the ticks that used a scan: {f.sum()} in all, "
            f"{np.count_nonzero(f)} ticks with any; in the ticks over 8 ms "
            f"{f[slow].mean() if slow.any() else 0.0:.1f} on average, in the others "
            f"{f[~slow].mean():.1f} (mower_base/rtproc.py)"
        )
        machine_anchor(float(np.percentile(lat, 50)), len(lat))


def _fixed_work(n: int) -> float:
    """A fixed mix of numpy and Python work (the anchor's unit)."""
    a = np.arange(4096, dtype=np.float64)
    acc = 0.0
    for _ in range(n):
        acc += float(np.sqrt(a * 1.0001 + 1.0).sum())
    return acc


def machine_anchor(chain_ms: float, runs: int) -> None:
    """The same command's anchor for the latency tail: a fixed workload as long as the median
    scan-to-command chain, run ``runs`` times one tick apart. Its p99 over its p50 is what
    this machine does to any work of that length (a noisy host stalls a process for tens of
    milliseconds a few times a second); the controller's tail compares against it."""
    n = 1
    while True:
        t0 = time.perf_counter()
        _fixed_work(n)
        if (time.perf_counter() - t0) * 1e3 >= chain_ms:
            break
        n *= 2
    per = (time.perf_counter() - t0) / n
    n = max(1, round(chain_ms * 1e-3 / per))
    d = []
    st0, w0 = steal_s(), time.perf_counter()
    for _ in range(runs):
        t0 = time.perf_counter()
        _fixed_work(n)
        d.append(time.perf_counter() - t0)
        time.sleep(LOOP_PERIOD_S)
    x = np.array(d) * 1e3
    print(
        f"  anchor: a fixed workload of the chain's median length, {runs} runs one tick apart: "
        f"p50 {np.percentile(x, 50):.2f} ms, p99 {np.percentile(x, 99):.2f} ms "
        f"(p99/p50 {np.percentile(x, 99) / np.percentile(x, 50):.2f}); "
        f"{100 * np.mean(x > 8.0):.1f} % of runs over 8 ms; steal meanwhile "
        f"{100 * (steal_s() - st0) / ((time.perf_counter() - w0) * (os.cpu_count() or 1)):.1f} %"
    )


def _tick_costs(run) -> tuple[list[float], dict]:
    """Run ``run`` in lockstep; the wall time of each controller tick (its tasks and its
    frame sinks, not the simulator's step) and the run's summary, with each task's mean
    cost per tick under ``tasks_ms``."""
    ctl = run.ctl
    costs: list[float] = []
    tick = ctl.loop.tick

    def timed(now):
        t0 = time.perf_counter()
        tick(now)
        costs.append(time.perf_counter() - t0)

    ctl.loop.tick = timed
    s = public(run.run())
    n = max(len(costs), 1)
    s["tasks_ms"] = {t.name: 1e3 * _task_s(t) / n for t in ctl.loop.tasks}
    return costs, s


def _cost_row(label: str, costs: list[float], summary: dict) -> None:
    c = np.array(costs) * 1e3
    tasks = " ".join(f"{k} {v:.2f}" for k, v in summary["tasks_ms"].items())
    print(
        f"  {label:<22} {len(c):>5} ticks  mean {c.mean():6.3f}  p50 {np.percentile(c, 50):6.3f}"
        f"  p99 {np.percentile(c, 99):6.3f} ms/tick; mean per task {tasks} "
        f"({summary.get('reason', '')})"
    )


def with_obstacles(scenario, n: int, seed: int = 0):
    """``scenario`` with ``n`` obstacles in all: its own, then thin stakes (r 5 cm, 0.6 m
    tall) drawn in the lane between the start and the goal, off the start's and goal's spot."""
    from mower_base.scenario import ObstacleSpec

    rng = np.random.default_rng(seed)
    have = list(scenario.obstacles)[:n]
    half = scenario.row.width_m / 2.0
    (s0, _), (s1, _) = scenario.start, scenario.goal
    while len(have) < n:
        at = (float(rng.uniform(s0 + 3.0, s1)), float(rng.uniform(-half + 0.15, half - 0.15)))
        if min(math.dist(at, scenario.start), math.dist(at, scenario.goal)) > 0.5:
            have.append(ObstacleSpec(at=at, radius_m=0.05, height_m=0.6))
    return replace(scenario, obstacles=tuple(have))


def block_run(cfg, lanes: int, duration_s: float):
    from mower_ctl.mission.blockgen import BlockSpec, block_geojson
    from mower_ctl.mission.geomap import map_from_geojson
    from mower_ctl.mission.plan import plan_mission
    from mower_ctl.mission_sim import BlockRun

    m = map_from_geojson(block_geojson(BlockSpec(lanes=lanes)), f"{lanes} lanes")
    plan = plan_mission(m, cfg.mission, cfg.drives.track_width_m)
    return BlockRun(plan, cfg, duration_s=duration_s)


def _doubled(points: np.ndarray) -> np.ndarray:
    """Twice the points of a scan: each one again 0.5 % further along its own ray (what a
    sensor of twice the resolution sees of the same surfaces)."""
    more = points.copy()
    for k in ("x", "y", "z", "distance_m"):
        more[k] *= np.float32(1.005)
    return np.concatenate([points, more])


def per_scan_costs(scenario, cfg, sim_s: float = 10.0, scans: int = 40) -> None:
    """The controller's per-scan work (decode, visibility, perception with the row fit) on
    scans of a lockstep run at 1x and 2x points: the packets decoded (n, then 2n packets),
    the perception on the points and on :func:`_doubled`."""
    import mower_ctl.sight as sight
    from drivers import vlp16

    got: list[tuple] = []
    real = sight.perceive

    def keep(points, *args, **kwargs):
        if len(got) < scans:
            got.append((points, args, kwargs))
        return real(points, *args, **kwargs)

    sight.perceive = keep
    try:
        run = SimRun(scenario, cfg, duration_s=sim_s)
        packets: list[bytes] = []
        poll = run.ctl.dev.lidar._receive

        def receive(limit, now, dev=run.ctl.dev.lidar):
            n0 = dev._n
            out = poll(limit, now)
            if len(packets) < 2000:
                packets.extend(bytes(p) for p in dev._pkts[n0 : dev._n])
            return out

        run.ctl.dev.lidar._receive = receive
        run.run()
    finally:
        sight.perceive = real
    print(f"per scan, {len(got)} scans of {scenario.name} (best of 5 per scan, summed):")
    raw = np.frombuffer(b"".join(packets[:76]), dtype=np.uint8).reshape(-1, vlp16.PACKET_SIZE)
    for k in (1, 2):
        batch = np.concatenate([raw] * k)
        best = min(_timed(lambda b=batch: vlp16.decode_packets(b, strict=False)) for _ in range(5))
        print(f"  decode {len(batch):>4} packets ({k}x a revolution)   {1e3 * best:7.3f} ms")
    for k in (1, 2):
        total, npts = 0.0, 0
        for points, args, kwargs in got:
            pts = points if k == 1 else _doubled(points)
            npts += len(pts)
            call = functools.partial(real, pts, *args, **kwargs)
            total += min(_timed(call) for _ in range(5))
        print(
            f"  perceive ({k}x, {npts / max(len(got), 1):7.0f} points a scan)    "
            f"{1e3 * total / max(len(got), 1):7.3f} ms a scan"
        )


def _timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def growth(scenario, cfg, sim_s: float, long_sim_s: float) -> None:
    """How the controller's per-tick cost grows (lockstep, each row its own run)."""
    print(
        f"\nhow cost grows: controller ticks in lockstep ({sim_s:g} simulated s a row); "
        f"{cpu_anchor()}"
    )
    for n in (6, 60, 600):
        costs, s = _tick_costs(SimRun(with_obstacles(scenario, n), cfg, duration_s=sim_s))
        _cost_row(f"{n} obstacles", costs, s)
    for lanes in (3, 12, 48):
        costs, s = _tick_costs(block_run(cfg, lanes, sim_s))
        _cost_row(f"block of {lanes} lanes", costs, s)
    costs, s = _tick_costs(block_run(cfg, 3, long_sim_s))
    k = max(1, len(costs) // 10)
    tenths = [np.array(costs[i * k : (i + 1) * k]) * 1e3 for i in range(10)]
    print(
        f"  a long run ({len(costs)} ticks, {s['sim_time_s']:.0f} s, 3 lanes), each tenth's "
        "p50/mean ms/tick: "
        + ", ".join(f"{np.median(t):.2f}/{t.mean():.2f}" for t in tenths if len(t))
        + f"; last tenth over first (medians) {np.median(tenths[-1]) / np.median(tenths[0]):.2f}"
        " (the tenths differ by what the robot does: in a lane, turning at its end)"
    )
    per_scan_costs(scenario, cfg)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenario", default=str(DEFAULT_SCENARIO))
    ap.add_argument("--realtime-s", type=float, default=60.0)
    ap.add_argument("--lockstep-runs", type=int, default=3)
    ap.add_argument("--growth-s", type=float, default=8.0, help="simulated s a growth row")
    ap.add_argument("--long-s", type=float, default=120.0, help="simulated s of the long run")
    ap.add_argument(
        "--only", choices=("lockstep", "breakdown", "realtime", "growth"), action="append"
    )
    a = ap.parse_args()
    print(f"allocator: freed memory kept in the process: {keep_freed_memory()}")
    sc = load_scenario(a.scenario)
    cfg = load_config(DEFAULT_CONFIG)
    parts = a.only or ("lockstep", "breakdown", "realtime", "growth")
    if "lockstep" in parts:
        lockstep(sc, cfg, a.lockstep_runs)
    if "breakdown" in parts:
        breakdown(sc, cfg)
    if "realtime" in parts:
        realtime(sc, cfg, a.realtime_s)
    if "growth" in parts:
        growth(sc, cfg, a.growth_s, a.long_s)


if __name__ == "__main__":
    main()
