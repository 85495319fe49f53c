"""LiDAR emitter cost per lockstep step (printed, never asserted).

    .venv/bin/python bench/bench_lidar_emitter.py [--repeat 7]

The lockstep simulation renders the packets of each 20 ms step from the pose at its start to
the pose at its end (~15 packets, 5760 rays). This drives ``LidarEmitter.render`` that way
along paper field 1 (a 3 deg slope, so the sensor is pitched; four obstacles, one a box) for
2 s of simulated time, and, in the same run and interleaved with it, the anchor: the same
steps through the implementation before the fast path (``tests/unit/lidar_reference.py``).
Prints the median time per step of each, the ratio and the emitter's x real time.
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from mower_ctl.config.lidar import MountPose  # noqa: E402
from mower_ctl.config.planner import PAPER_SETS  # noqa: E402
from mower_ctl.config.scenario import scenario_from_mapping  # noqa: E402
from sim_hw.lidar_emitter import LidarEmitter, SensorPose  # noqa: E402
from sim_hw.world import OrchardWorld  # noqa: E402
from tests.unit.lidar_reference import reference_render  # noqa: E402

STEP_S = 0.02
SIM_S = 2.0


def paper_field_1() -> OrchardWorld:
    sc = scenario_from_mapping(
        {
            "name": "paper_field_1",
            "planner": "paper_field",
            "obstacles": [
                {"at": [4, 0.6]},
                {"at": [8, -0.8], "shape": "box", "radius_m": 0.3},
                {"at": [12, 0.5]},
                {"at": [16, -1.0]},
            ],
            "world": {
                "row_bearing_deg": 30.0,
                "row_origin_enu_m": [5.0, -3.0],
                "ground_slope_deg": 3.0,
            },
        },
        planner_sets=PAPER_SETS,
    )
    return OrchardWorld.from_scenario(sc)


def poses(world: OrchardWorld, n: int) -> list[SensorPose]:
    """Sensor poses of a vehicle driving up the lane at 0.8 m/s, weaving slightly."""
    mount, slope = MountPose(), math.radians(world.ground_slope_deg)
    out = []
    for k in range(n + 1):
        t = k * STEP_S
        s, d, dyaw = 1.0 + 0.8 * t, 0.1 * math.sin(t), 0.05 * math.sin(2.0 * t)
        x, y = world.frame.to_enu(s, d)
        yaw = world.frame.yaw_rad + dyaw
        z = float(world.ground_height(x, y))
        pitch = -math.atan(math.tan(slope) * math.cos(dyaw))
        out.append(SensorPose.from_vehicle(float(x), float(y), z, yaw, mount, pitch_rad=pitch))
    return out


def time_per_step(world: OrchardWorld, path: list[SensorPose], render) -> float:
    """Wall seconds per 20 ms step, rendering ``SIM_S`` of simulated time."""
    em = LidarEmitter(world, send=False)
    t0 = time.perf_counter()
    for k in range(len(path) - 1):
        render(em, k * STEP_S, (k + 1) * STEP_S, path[k], path[k + 1])
    return (time.perf_counter() - t0) / (len(path) - 1)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=7)
    args = ap.parse_args()
    world = paper_field_1()
    path = poses(world, round(SIM_S / STEP_S))
    fast, ref = [], []
    for _ in range(args.repeat):
        fast.append(time_per_step(world, path, LidarEmitter.render))
        ref.append(time_per_step(world, path, reference_render))
    t_fast, t_ref = statistics.median(fast), statistics.median(ref)
    ratios = statistics.median(f / r for f, r in zip(fast, ref, strict=True))
    print(f"world: {len(world.solids)} solids; {SIM_S:.0f} s simulated in 20 ms steps, moving")
    for name, t in (("reference (before)", t_ref), ("emitter", t_fast)):
        print(f"  {name:19s}: {t * 1e3:6.3f} ms per step ({STEP_S / t:5.1f}x real time)")
    print(
        f"  emitter / reference: {t_fast / t_ref:.3f} (median of per-repeat ratios {ratios:.3f},"
        f" {args.repeat} repeats)"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
