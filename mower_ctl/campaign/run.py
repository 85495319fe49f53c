"""One orchard of a campaign through the full lockstep simulation, to a JSON-able result.

:func:`run_orchard` draws the orchard (orchards.py), writes its map, plans it
(mission/plan.py) and drives it with ``mission_sim.BlockRun``: the controller's real drivers
against sim_hw, as ``mower-ctl --sim --map`` does, with the orchard's canopy, its fault (and an
operator's reset after a drive fault's cause has passed) and a cap on the simulated time.
Besides the block's measures the result counts row crossings: the true path of the reference
point across a row's trunk line, between its first and last tree.

Whatever goes wrong in one orchard (a map or a plan the generator got wrong, a run that
raises) is that orchard's failed result with its error, never the campaign's end. The result
holds nothing that depends on the wall clock or the machine, so a campaign's results are
the same wherever they ran.
"""

from __future__ import annotations

import json
import logging
import math
import tempfile
import traceback
from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mower_base.messages import Pose2D
from mower_base.scenario import ObstacleSpec
from mower_ctl.campaign.orchards import Orchard, draw_orchard, fault_mix_text, orchard_geojson
from mower_ctl.config import Config, load_config
from mower_ctl.config.lidar import blind_reach_m
from mower_ctl.geo import RowFrame, vehicle_to_world_xy
from mower_ctl.mission.geomap import map_from_geojson
from mower_ctl.mission.plan import MissionPlan, plan_mission
from mower_ctl.mission_sim import BlockRun
from mower_ctl.sim import public
from sim_hw.orchard import Fault

RESET_AFTER_S = 2.0  # the operator resets a drive fault this long after its cause passed
SIM_CAP_FACTOR = 1.5  # a run may take this times its planned time ...
SIM_CAP_EXTRA_S = 30.0  # ... and this long besides (start-up, the fault's own time)
STALL_S = 30.0  # a run ends when the robot has not moved STALL_M in this long
STALL_M = 0.3
START_CHECK_MARGIN_M = 0.5  # the operator's look before a start clears this beyond the blind reach
QUIET_LOGGERS = ("mower_ctl", "drivers", "sim_hw", "mower_base")


@dataclass(frozen=True)
class CampaignSettings:
    """What every run of a campaign shares (pickled to the workers)."""

    seed: int
    fault_mix: Mapping[str, float]
    config_text: str  # the controller's configuration file, its text (a worker may be elsewhere)
    config_arg: str | None = None  # the --config FILE given, for the reproducing command
    out_dir: str | None = None  # where each orchard's map and summary are written
    sim_cap_s: float | None = None  # every run's simulated time at most (else from its plan)

    def config(self) -> Config:
        """The configuration, loaded once per process (a Config does not pickle)."""
        cfg = _CONFIGS.get(self.config_text)
        if cfg is None:
            with tempfile.TemporaryDirectory(prefix="mower-campaign-") as tmp:
                path = Path(tmp) / (Path(self.config_arg or "sim.yaml").name)
                path.write_text(self.config_text, encoding="utf-8")
                cfg = _CONFIGS[self.config_text] = load_config(path)
        return cfg


_CONFIGS: dict[str, Config] = {}


def reproduce_command(settings: CampaignSettings, index: int) -> str:
    """The command that runs this one orchard again (no file needed but the configuration)."""
    cmd = (
        f"mower-ctl campaign --seed {settings.seed} --index {index} "
        f"--fault-mix {fault_mix_text(settings.fault_mix)}"
    )
    if settings.sim_cap_s is not None:
        cmd += f" --sim-cap-s {settings.sim_cap_s:g}"
    return cmd + (f" --config {settings.config_arg}" if settings.config_arg else "")


def planned_time_s(plan: MissionPlan, cfg: Config, speed_scale: float = 1.0) -> float:
    """The plan's working distance at cruise speed and its turns at turn speed (both times
    ``speed_scale``)."""
    return (
        plan.plan.working_m / cfg.control.cruise_mps
        + plan.plan.non_working_m / cfg.mission.turn_speed_mps
    ) / speed_scale


def fault_args(o: Orchard, planned_s: float) -> tuple[tuple[Fault, ...], tuple[float, ...]]:
    """The orchard's fault at its share of the planned time, and the operator's resets a
    drive fault needs (its cause passed, RESET_AFTER_S later)."""
    if o.fault is None:
        return (), ()
    f = o.fault
    fault = Fault.parse(f"{f.kind}@{round(f.at_share * planned_s, 2):g}+{f.lasts_s:g}")
    resets = (fault.t_end_s + RESET_AFTER_S,) if f.kind.startswith("drive-") else ()
    return (fault,), resets


def cleared_at_start(o: Orchard, plan: MissionPlan, cfg: Config) -> frozenset[int]:
    """The operator's look before the start (docs/campaigns.md): the indices (into
    ``o.placed``) of the objects that stand, at the first pass's start, where the LiDAR cannot
    see them: nearer its sensor than the lowest beam's reach over their height
    (config/lidar.blind_reach_m), and START_CHECK_MARGIN_M. A person taken there is tall
    enough to be seen; an object there is moved away, as the operator would before a start."""
    x0, y0, yaw = plan.passes[0].start_pose()
    m = cfg.lidar.mount
    sx, sy = vehicle_to_world_xy(np.array([m.x_m, m.y_m]), Pose2D(0.0, x0, y0, yaw))
    block = RowFrame((0.0, 0.0), o.spec.bearing_deg)
    out = set()
    for k, p in enumerate(o.placed):
        if p.kind != "object":
            continue
        ex, ey = block.to_enu(p.s_m, p.d_m)
        edge_m = math.hypot(ex - sx, ey - sy) - p.radius_m
        if edge_m < blind_reach_m(cfg.lidar.model, m, p.height_m) + START_CHECK_MARGIN_M:
            out.add(k)
    return frozenset(out)


def block_obstacles(
    o: Orchard, plan: MissionPlan, skip: frozenset[int] = frozenset()
) -> list[ObstacleSpec]:
    """The orchard's obstacles and people in the frame of the plan's first lane (where
    BlockRun places a scenario's obstacles), but those of ``skip`` (indices into
    ``o.placed``)."""
    block = RowFrame((0.0, 0.0), o.spec.bearing_deg)
    lane0 = plan.lanes[0].frame
    out = []
    for k, p in enumerate(o.placed):
        if k in skip:
            continue
        s, d = lane0.to_row(*block.to_enu(p.s_m, p.d_m))
        out.append(
            ObstacleSpec(
                at=(float(s), float(d)),
                radius_m=p.radius_m,
                height_m=p.height_m,
                shape=p.shape,
                kind=p.kind,
            )
        )
    return out


def row_crossings(plan: MissionPlan, xy: np.ndarray) -> int:
    """Times the true path crosses a row's trunk line between its first and last tree: a
    step of the path that changes sides of the line (on the line counts as its left) where
    it meets the line between those trees."""
    xy = np.asarray(xy, float).reshape(-1, 2)
    if len(xy) < 2:
        return 0
    p0, step = xy[:-1], np.diff(xy, axis=0)
    n = 0
    for r in plan.map.rows:
        trees = r.trees_enu_m
        a, b = r.line_enu_m[[0, -1]] if len(trees) < 2 else trees[[0, -1]]
        ab = b - a
        side = (ab[0] * (xy[:, 1] - a[1]) - ab[1] * (xy[:, 0] - a[0])) >= 0
        k = np.flatnonzero(side[1:] != side[:-1])
        if not len(k):
            continue
        rel, st = p0[k] - a, step[k]
        denom = ab[0] * st[:, 1] - ab[1] * st[:, 0]
        t = (rel[:, 0] * st[:, 1] - rel[:, 1] * st[:, 0]) / np.where(denom == 0, np.inf, denom)
        n += int(((t >= 0) & (t <= 1)).sum())
    return n


class Stalled(Exception):
    """The robot has not moved STALL_M in STALL_S of simulated time, for the same reasons."""


class StallWatch:
    """Whether a robot stalls: STALL_S of simulated time without moving STALL_M while the
    supervisor's state and reasons (``why``) stay the same. A change (a hazard that cleared,
    another that came) starts the STALL_S again: a robot whose long fix outage ended just now
    is about to go on, not stalled."""

    def __init__(self) -> None:
        self._anchor: tuple[float, float, float, str] | None = None  # x, y, since t, why

    def stalled(self, x_m: float, y_m: float, now_s: float, why: str) -> bool:
        a = self._anchor
        if a is None or math.hypot(x_m - a[0], y_m - a[1]) >= STALL_M or why != a[3]:
            self._anchor = (x_m, y_m, now_s, why)
            return False
        return now_s - a[2] >= STALL_S


class OrchardRun(BlockRun):
    """A BlockRun that ends once the robot stalls (:class:`StallWatch`: it waits for a person
    that never leaves, a fault it does not recover from). Run without signal handlers (a
    campaign runs in worker processes and threads; the campaign's own process answers
    Ctrl-C)."""

    def __init__(self, plan: MissionPlan, cfg: Config, obstacles, **kw):
        self._stall = StallWatch()
        self.stalled_at_s: float | None = None
        super().__init__(plan, cfg, obstacles, **kw)

    def _advance(self, dt_s: float) -> None:
        v, now, d = self.orchard.vehicle, self.clock.now(), self.ctl.decision
        if self._stall.stalled(v.x_m, v.y_m, now, f"{d.state.value} {d.text}"):
            self.stalled_at_s = now
            raise Stalled
        super()._advance(dt_s)

    def run(self) -> dict:
        self._wall_t0 = self.wall.now()
        try:
            try:
                return self._run()
            except Stalled:
                decision = self.ctl.decision
                s = self.summary()
                if not s["success"]:
                    s["reason"] = f"stalled: {decision.state.value} {decision.text}".strip()
                self.ctl.shutdown()
                return s
        finally:
            self.close()


def _counts(items) -> dict[str, int]:
    return dict(sorted(Counter(items).items()))


def _result(s: dict, crossings: int, cap_s: float) -> dict:
    """The deterministic part of a block's summary, with the campaign's own measures."""
    success = bool(s["success"]) and crossings == 0
    reason = s["reason"]
    if crossings and reason in ("success", "block_not_done"):
        reason = "row_crossing"
    return {
        "success": success,
        "reason": reason,
        "error": None,
        "collisions": len(s["collisions"]),
        "collisions_by_kind": _counts(c["kind"] for c in s["collisions"]),
        "row_crossings": crossings,
        "fence_violations": s["fence_violations"],
        "coverage_fraction": s["coverage_fraction"],
        "largest_gap_m": s["largest_gap_m"],
        "passes_planned": s["passes_planned"],
        "passes_driven": s["passes_driven"],
        "passes_skipped": s["passes_skipped"],
        "passes_repeated": s["passes_repeated"],
        "detours": s["detours"],
        "stops_by_reason": _counts(st["reason"] for st in s["stops"]),
        "drive_faults": len(s["drive_faults"]),
        "final_state": s["final_state"],
        "min_clearance_m": _r(s["min_clearance_m"]),
        "min_person_clearance_m": _r(s["min_person_clearance_m"]),
        "sim_time_s": round(s["sim_time_s"], 2),
        "sim_cap_s": round(cap_s, 2),
        "faults": s["faults"],
    }


def _r(x: float | None) -> float | None:
    return None if x is None or not math.isfinite(x) else round(x, 4)


def _error_result(exc: BaseException) -> dict:
    tb = traceback.extract_tb(exc.__traceback__)
    where = f" (at {Path(tb[-1].filename).name}:{tb[-1].lineno})" if tb else ""
    return {
        "success": False,
        "reason": "error",
        "error": f"{type(exc).__name__}: {exc}{where}",
    }


def run_orchard(settings: CampaignSettings, index: int) -> dict:
    """Orchard ``index`` of the campaign: drawn, planned, driven; its result (an error is a
    failed result)."""
    for name in QUIET_LOGGERS:  # each run's warnings are in its result, not on the console
        logging.getLogger(name).setLevel(logging.ERROR)
    head = {"index": index, "command": reproduce_command(settings, index)}
    try:
        o = draw_orchard(settings.seed, index, settings.fault_mix)
        head["orchard"] = o.describe()
        return head | _drive(settings, o)
    except Exception as exc:  # noqa: BLE001 - one orchard's failure is its result
        return head | _error_result(exc)


def _drive(settings: CampaignSettings, o: Orchard) -> dict:
    cfg = settings.config()
    gj = orchard_geojson(o)
    name = f"campaign {settings.seed} orchard {o.index}"
    plan = plan_mission(map_from_geojson(gj, name), cfg.mission, cfg.drives.track_width_m)
    planned = planned_time_s(plan, cfg)
    faults, resets = fault_args(o, planned)
    cleared = cleared_at_start(o, plan, cfg)
    # the cap lets the whole block run at the speed below RTK fixed (under crowns the robot
    # can be slowed for most of it); a robot that stops is ended by the stall rule instead
    slowed = planned_time_s(plan, cfg, cfg.safety.degraded_speed_scale)
    cap = settings.sim_cap_s or (
        SIM_CAP_FACTOR * slowed + SIM_CAP_EXTRA_S + sum(f.duration_s for f in faults)
    )
    with tempfile.TemporaryDirectory(prefix="mower-campaign-") as tmp:
        run = OrchardRun(
            plan,
            cfg,
            block_obstacles(o, plan, cleared),
            canopy=o.canopy,
            faults=faults,
            resets_s=resets,
            seed=o.sim_seed,
            duration_s=cap,
            workdir=Path(tmp),
        )
        summary = run.run()
    crossings = row_crossings(plan, summary["_true_xy"])
    result = _result(summary, crossings, cap) | {"cleared_at_start": len(cleared)}
    if settings.out_dir:
        out = Path(settings.out_dir) / "orchards"
        out.mkdir(parents=True, exist_ok=True)
        stem = out / f"{o.index:05d}"
        stem.with_suffix(".geojson").write_text(json.dumps(gj) + "\n", encoding="utf-8")
        s = public(summary) | {"row_crossings": crossings}
        stem.with_suffix(".json").write_text(json.dumps(s, indent=2) + "\n", encoding="utf-8")
    return result
