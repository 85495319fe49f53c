"""How the simulator's cost per lockstep step grows (printed, never asserted).

    .venv/bin/python bench/bench_sim_cost.py [--steps 100] [--repeat 3]

One lockstep step is 20 ms of simulated time. Three tables, each row the mean wall time per
step (what a run of them costs; a step whose blocks face the obstacles costs more than one
facing away), the median of ``--repeat`` runs of ``--steps`` steps, beside the anchor (a
fixed mix of numpy and Python work run in the same command, between the rows) as a ratio,
so hosts compare:

1. obstacles: paper field 1's lane (its trunks) with 6, 60 and 600 random obstacles (cylinders,
   boxes and people, seeded) in and beside the lane: the VLP-16 render of each step with the
   sensor driving up the lane, and the whole simulator's step (``SimOrchard.step``: drives,
   GNSS, IMU, the truth, the render and the UDP packets; the robot stands, no controller);
2. points per step: the VLP-16 in single return and in dual return (twice the points per
   second: a 32-line sensor's worth; the emitter has no 32-line model), 60 obstacles;
3. lanes of trunks: blocks of 3, 12 and 48 parallel 25 m lanes, the sensor in the first.

The last column is the time per step of the last tenth of the steps over that of the first
tenth: near 1 where nothing grows with the length of a run (the simulator rows: the robot
stands); the render rows move the sensor up the lane, so their scene changes on the way.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import statistics
import sys
import tempfile
import time
import uuid
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from drivers import vlp16  # noqa: E402
from mower_ctl.config import load_scenario  # noqa: E402
from mower_ctl.sim import DEFAULT_RIG, DEFAULT_SCENARIO  # noqa: E402
from sim_hw.lidar_emitter import LidarEmitter, SensorPose  # noqa: E402
from sim_hw.orchard import SimOrchard  # noqa: E402
from sim_hw.rig import RigCan, load_rig  # noqa: E402
from sim_hw.world import KIND_TRUNK, OrchardWorld, Solid  # noqa: E402
from tests.unit.lidar_reference import random_obstacles  # noqa: E402

STEP_S = 0.02
SPEED_MPS = 0.8


def fixed_work(n: int = 200) -> float:
    """The anchor's unit: a fixed mix of numpy and Python work."""
    a = np.arange(4096, dtype=np.float64)
    acc = 0.0
    for _ in range(n):
        acc += float(np.sqrt(a * 1.0001 + 1.0).sum())
    return acc


def anchor_s() -> float:
    t0 = time.perf_counter()
    fixed_work()
    return time.perf_counter() - t0


def with_obstacles(world: OrchardWorld, n: int, seed: int = 1) -> OrchardWorld:
    """``world`` with ``n`` random obstacles (people, cylinders, boxes) in the lane and a little
    beyond its rows, 2 to 25 m along it."""
    half = world.frame.width_m / 2.0
    rng = np.random.default_rng(seed)
    extra = random_obstacles(world, n, rng, (2.0, 25.0), (-half - 0.5, half + 0.5))
    return OrchardWorld(world.frame, [*world.solids, *extra], world.ground_slope_deg)


def lanes_world(base: OrchardWorld, lanes: int, length_m: float = 25.0) -> OrchardWorld:
    """``lanes`` parallel lanes of ``base``'s width (lanes + 1 rows of trunks every 2 m), the
    first one ``base``'s own lane."""
    width = base.frame.width_m
    solids = []
    for row in range(lanes + 1):
        d = width / 2.0 - row * width
        for s in np.arange(0.0, length_m + 1e-9, 2.0):
            x, y = base.frame.to_enu(float(s), d)
            solids.append(Solid(float(x), float(y), 0.1, 0.0, 2.5, KIND_TRUNK, False, s, d))
    return OrchardWorld(base.frame, solids, base.ground_slope_deg)


def sensor_path(world: OrchardWorld, steps: int) -> list[SensorPose]:
    """The sensor 0.9 m up, driving along the lane's centre from s = 1 m, weaving a little."""
    out = []
    for k in range(steps + 1):
        t = k * STEP_S
        x, y = world.frame.to_enu(1.0 + SPEED_MPS * t, 0.1 * math.sin(t))
        out.append(SensorPose(float(x), float(y), 0.9, 0.0, 0.0, world.frame.yaw_rad))
    return out


def time_render(world: OrchardWorld, steps: int, dual: bool = False) -> list[float]:
    """Wall seconds of each step's render, moving along the lane."""
    mode = vlp16.ReturnMode.DUAL if dual else vlp16.ReturnMode.STRONGEST
    em = LidarEmitter(world, send=False, return_mode=mode)
    path = sensor_path(world, steps)
    out = []
    for k in range(steps):
        t0 = time.perf_counter()
        em.render(k * STEP_S, (k + 1) * STEP_S, path[k], path[k + 1])
        out.append(time.perf_counter() - t0)
    return out


def time_simulator(scenario, world: OrchardWorld, steps: int) -> list[float]:
    """Wall seconds of each ``SimOrchard.step`` (every device end; no controller listens)."""
    rig = load_rig(DEFAULT_RIG)
    can = RigCan("virtual", f"bench-sim-{uuid.uuid4().hex[:8]}", 500_000)
    rig = dataclasses.replace(rig, drives=dataclasses.replace(rig.drives, can=can))
    with tempfile.TemporaryDirectory(prefix="bench-sim-") as tmp:
        orchard = SimOrchard(
            scenario,
            rig,
            lidar_target=("127.0.0.1", 9),  # the discard port: nobody reads
            device_file=Path(tmp) / "devices.json",
            world=world,
        )
        try:
            out = []
            for k in range(steps):
                t0 = time.perf_counter()
                orchard.step(k * STEP_S, (k + 1) * STEP_S)
                out.append(time.perf_counter() - t0)
            return out
        finally:
            orchard.close()


def row(name: str, runs: list[list[float]], anchor: float) -> None:
    per = statistics.median(statistics.fmean(r) for r in runs)
    tenth = max(1, len(runs[0]) // 10)
    growth = statistics.median(
        statistics.fmean(r[-tenth:]) / statistics.fmean(r[:tenth]) for r in runs
    )
    print(
        f"  {name:<34} {per * 1e3:7.3f} ms/step  {per / anchor:6.2f} x anchor  "
        f"{STEP_S / per:7.1f} x real time  last/first tenth {growth:4.2f}"
    )


def measure(fn, repeat: int) -> tuple[list[list[float]], float]:
    """``repeat`` runs of ``fn``, each after an anchor run; the runs and the median anchor."""
    runs, anchors = [], []
    for _ in range(repeat):
        anchors.append(anchor_s())
        runs.append(fn())
    return runs, statistics.median(anchors)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    sc = load_scenario(DEFAULT_SCENARIO)
    lane = OrchardWorld.from_scenario(sc)
    trunks = OrchardWorld(lane.frame, lane.trunks, lane.ground_slope_deg)
    fixed_work()  # warm up
    print(
        f"anchor: a fixed workload, {statistics.median(anchor_s() for _ in range(5)) * 1e3:.2f} ms"
    )
    print(f"1. obstacles ({len(trunks.solids)} trunks of {sc.name}):")
    for n in (6, 60, 600):
        w = with_obstacles(trunks, n)
        runs, anc = measure(lambda w=w: time_render(w, a.steps), a.repeat)
        row(f"{n} obstacles: VLP-16 render", runs, anc)
        runs, anc = measure(lambda w=w: time_simulator(sc, w, a.steps), a.repeat)
        row(f"{n} obstacles: whole simulator step", runs, anc)
    print("2. points per step (60 obstacles):")
    w = with_obstacles(trunks, 60)
    for dual, name in ((False, "VLP-16, 384 points a packet"), (True, "dual return: 2x points")):
        runs, anc = measure(lambda dual=dual: time_render(w, a.steps, dual), a.repeat)
        row(name, runs, anc)
    print("3. lanes of trunks (no obstacle):")
    for lanes in (3, 12, 48):
        w = lanes_world(trunks, lanes)
        runs, anc = measure(lambda w=w: time_render(w, a.steps), a.repeat)
        row(f"{lanes} lanes, {len(w.solids)} trunks: render", runs, anc)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
