"""What the operator link costs the loop per tick (printed, never asserted).

    .venv/bin/python bench/bench_operator_sink.py [--sim-s 120]

The example block driven in lockstep, with the operator link's frame sink attached as
``attach_operator`` attaches it (the Reporter with the row frame in force, the map, the mowed
track), but never started: no broker, so what is measured is only the work done in the loop's
thread (state and events every tick when due, the track's point per 0.25 m, the outbox). Each
tick's sink time is timed, and the anchor is the same tick's own work before the sinks (from
the tick's start, ``Frame.started_perf_s``, to the sink): the ratio is the share the link
adds. Then the publisher's side, off the loop: encoding the newest state and the mowed track
as the publisher thread does.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from dataclasses import replace  # noqa: E402

from mower_ctl.app import site_map  # noqa: E402
from mower_ctl.commands import CommandInbox  # noqa: E402
from mower_ctl.config import CONFIG_DIR, load_config  # noqa: E402
from mower_ctl.geo import LocalFrame  # noqa: E402
from mower_ctl.mission.geomap import load_map  # noqa: E402
from mower_ctl.mission.plan import plan_mission  # noqa: E402
from mower_ctl.mission_sim import BlockRun  # noqa: E402
from mower_ctl.mqtt_link import MqttLink  # noqa: E402
from mower_ctl.operator_api import Reporter  # noqa: E402


def pct(xs: list[float], q: float) -> float:
    xs = sorted(xs)
    return xs[min(len(xs) - 1, max(0, math.ceil(q * len(xs)) - 1))]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sim-s", type=float, default=120.0, help="simulated seconds to drive")
    args = ap.parse_args()
    cfg = load_config(CONFIG_DIR / "sim.yaml")
    plan = plan_mission(
        load_map(CONFIG_DIR / "maps" / "example_block.geojson"),
        cfg.mission,
        cfg.drives.track_width_m,
    )
    run = BlockRun(plan, cfg, duration_s=args.sim_s)
    ctl, site = run.ctl, run.sc.world
    op = replace(cfg.operator, broker_url="mqtt://mower1@127.0.0.1:1")  # never connected
    reporter = Reporter(op.robot_id, LocalFrame.from_world(site), ctl.supervisor, 0.0,
                        rows=lambda: ctl.rows, cruise_mps=cfg.control.cruise_mps)  # fmt: skip
    link = MqttLink(op, CommandInbox(4), reporter, lambda: 0.0,
                    lambda: ctl.telemetry.nearest_obstacle_m, site_map=site_map(ctl, site),
                    cut_width_m=cfg.mission.cut_width_m)  # fmt: skip
    sink_s: list[float] = []
    tick_s: list[float] = []

    def timed(f) -> None:
        t0 = time.perf_counter()
        link.sink(f)
        t1 = time.perf_counter()
        tick_s.append(t0 - f.started_perf_s)
        sink_s.append(t1 - t0)
        link._outbox.clear()  # no publisher: keep the outbox from filling

    ctl.add_frame_sink("operator", timed)
    run.run()
    n = len(sink_s)
    print(f"{n} ticks of the example block ({args.sim_s:g} s simulated), the link's sink in "
          "the loop's thread:")  # fmt: skip
    for name, xs in (("sink", sink_s), ("tick before the sinks (anchor)", tick_s)):
        print(f"  {name:32s} p50 {1e6 * pct(xs, 0.5):7.1f}  p99 {1e6 * pct(xs, 0.99):7.1f}  "
              f"max {1e6 * max(xs):7.1f} us")  # fmt: skip
    print(f"  sink / tick: {sum(sink_s) / sum(tick_s):.3f} of the tick's own work (mean)")
    # the publisher's side (its own thread): the newest state, the track so far
    state = link._state
    t0 = time.perf_counter()
    for _ in range(100):
        text = json.dumps(state)
    t_state = (time.perf_counter() - t0) / 100
    cov = link.coverage
    t0 = time.perf_counter()
    track = cov.payload_json(cov.count, 0.0)
    t_cov = time.perf_counter() - t0
    print(f"publisher: a state {len(text)} bytes encoded in {1e6 * t_state:.0f} us; the track "
          f"{cov.count} points, {len(track)} bytes, joined in {1e6 * t_cov:.0f} us")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
