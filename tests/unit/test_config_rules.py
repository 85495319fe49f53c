"""Every parameter bounded; the rules that span sections refuse what would crash, hang or
blind the LiDAR (issue 14, configuration)."""

from __future__ import annotations

import dataclasses
import math
import textwrap
import types
import typing
from collections.abc import Iterator, Mapping

import numpy as np
import pytest

from drivers import vlp16
from mower_base.messages import Pose2D
from mower_base.params import build
from mower_base.scenario import CONFIG_DIR, PAPER_SCENARIOS, Scenario, paper_scenario_path
from mower_ctl import perception
from mower_ctl.cli import main
from mower_ctl.config import Config, ConfigError, load_config, load_scenario
from mower_ctl.config.checks import (
    CONTROL_MAX_GRID_CELLS,
    PERCEPTION_MAX_CLUSTER_CELLS,
    PLAN_MAX_GRID_CELLS,
    PLAN_MAX_STEPS,
    cluster_grid_cells,
    config_problems,
    controller_window_m,
    navigation_grid_cells,
    plan_steps,
    run_problems,
)
from mower_ctl.config.control import ControlConfig
from mower_ctl.config.lidar import (
    LOWEST_BEAM_ELEVATION_DEG,
    LidarConfig,
    MountPose,
    PerceptionConfig,
    lowest_beam_ground_hit_m,
)
from mower_ctl.config.planner import PAPER_FIELD
from mower_ctl.config.pose import GGA_QUALITIES
from mower_ctl.control import ReferencePlanner, planner_lane_width_m
from mower_ctl.perception import sensor_to_vehicle
from mower_ctl.planning.apf import max_steps_for
from mower_ctl.planning.navgrid import Grid
from mower_ctl.visibility import MIN_PROOF_RINGS, proof_rings
from tests.vehicle_file import filled_vehicle_file

# the vehicle file as a site fills it in (tests/vehicle_file.py)
SHIPPED_CONFIGS = (CONFIG_DIR / "sim.yaml", filled_vehicle_file(), CONFIG_DIR / "hil.yaml")


def write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(textwrap.dedent(text), encoding="utf-8")
    return p


# ------------------------------------------------------------------ every parameter bounded


def _numeric(tp) -> bool:
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin in (typing.Union, types.UnionType, tuple):
        return any(_numeric(a) for a in args if a not in (type(None), Ellipsis))
    if origin is not None and issubclass(origin, Mapping):
        return _numeric(args[1])
    return tp in (int, float)


def _sections(tp) -> Iterator[type]:
    if dataclasses.is_dataclass(tp):
        yield tp
    for a in typing.get_args(tp):
        if a not in (type(None), Ellipsis):
            yield from _sections(a)


def walk_fields(root: type) -> Iterator[tuple[str, dataclasses.Field, object]]:
    """(Class.field, field, type) of every field of every section reachable from root."""
    seen, todo = set(), [root]
    while todo:
        cls = todo.pop()
        if cls in seen:
            continue
        seen.add(cls)
        hints = typing.get_type_hints(cls)
        for f in dataclasses.fields(cls):
            if f.init and f.name != "source":
                yield f"{cls.__name__}.{f.name}", f, hints[f.name]
                todo += list(_sections(hints[f.name]))


def _bounded(meta) -> bool:
    if meta.get("choices") is not None:
        return True
    lo = meta.get("gt") is not None or meta.get("ge") is not None
    hi = meta.get("lt") is not None or meta.get("le") is not None
    return lo and hi


def _variable_length(tp) -> bool:
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        return any(_variable_length(a) for a in args if a is not type(None))
    return (origin is tuple and len(args) == 2 and args[1] is Ellipsis) or (
        origin is not None and issubclass(origin, Mapping)
    )


def test_every_numeric_parameter_has_both_bounds():
    fields = [w for root in (Config, Scenario) for w in walk_fields(root)]
    numeric = [(name, f) for name, f, tp in fields if _numeric(tp)]
    assert len(numeric) > 150  # the walk reaches every section
    unbounded = [name for name, f in numeric if not _bounded(f.metadata)]
    assert unbounded == []
    # every list and mapping of variable length has a bounded length; numeric keys a range
    unlimited = [
        name
        for name, f, tp in fields
        if _variable_length(tp) and f.metadata.get("max_items") is None
    ]
    assert unlimited == []
    keyed = [
        (name, f)
        for name, f, tp in fields
        if typing.get_origin(tp) is not None
        and issubclass(typing.get_origin(tp), Mapping)
        and typing.get_args(tp)[0] is int
    ]
    assert [n for n, _ in keyed] == ["FusionConfig.sigma_by_quality_m", "NodeWiring.channels"]
    assert all(_bounded(f.metadata["keys"]) for _, f in keyed)


def _defaulted_sections() -> list[type]:
    out = []
    for root in (Config, Scenario):
        for _, _, tp in walk_fields(root):
            for cls in _sections(tp):
                try:
                    cls()
                except (TypeError, ValueError):  # required fields: checked through the walk
                    continue
                if cls not in out:
                    out.append(cls)
    return out


def test_bounds_refuse_values_beyond_either_end():
    checked = 0
    for cls in _defaulted_sections():
        hints = typing.get_type_hints(cls)
        for f in dataclasses.fields(cls):
            tp, m = hints[f.name], f.metadata
            scalars = [a for a in typing.get_args(tp) or (tp,) if a is not type(None)]
            base = scalars[0] if len(scalars) == 1 else None
            if base not in (int, float) or m.get("choices") is not None:
                continue
            hi = m["le"] if m.get("le") is not None else m["lt"]
            lo = m["ge"] if m.get("ge") is not None else m["gt"]
            for bad in (hi + abs(hi) + 1, lo - abs(lo) - 1):
                bad = int(math.ceil(bad)) if base is int else float(bad)
                with pytest.raises(ConfigError, match=rf"^<t>: {f.name}: must be"):
                    build(cls, {f.name: bad}, "<t>")
                checked += 1
    assert checked > 200


def test_issue_values_that_validated_and_then_crashed(tmp_path):
    cases = {
        "planner:\n  paper_field: {plus_grid_m: 1.0e-6}\n": (
            "planner.paper_field.plus_grid_m: must be >= 0.01 and <= 0.25 (got 1e-06)"
        ),
        "mission: {passes: []}\n": "mission.passes: must have >= 1 and <= 1000 entries (got 0)",
        "lidar: {rcvbuf_bytes: 100000000000000000000}\n": (
            "lidar.rcvbuf_bytes: must be >= 65536 and <= 268435456 (got 100000000000000000000)"
        ),
        "planner:\n  paper_field: {stall_window_steps: 100000000, max_length_factor: 1000000}\n": (
            "planner.paper_field.max_length_factor: must be >= 1 and <= 10 (got 1000000)"
        ),
        # found by the fuzz: R^2 underflows to 0 in eq. (4) (ZeroDivisionError in the plan)
        "planner:\n  paper_field: {robot_radius_m: 1.0e-300}\n": (
            "planner.paper_field.robot_radius_m: must be >= 0.01 and <= 5 (got 1e-300)"
        ),
        # 2e298 predict sub-steps per tick
        "fusion: {max_predict_step_s: 1.0e-300}\n": (
            "fusion.max_predict_step_s: must be >= 0.001 and <= 1.0 (got 1e-300)"
        ),
        # a 5 s simulation would be 8e301 s long by default (60 s + 4 x length / cruise)
        "control: {cruise_mps: 1.0e-300}\n": (
            "control.cruise_mps: must be >= 0.05 and <= 3 (got 1e-300)"
        ),
    }
    for text, expected in cases.items():
        p = write(tmp_path, "c.yaml", text)
        with pytest.raises(ConfigError) as e:
            load_config(p)
        assert f"{p}: {expected}" in str(e.value).splitlines()


def test_gga_quality_keys(tmp_path):
    assert GGA_QUALITIES == (1, 2, 3, 4, 5)
    p = write(tmp_path, "q.yaml", "fusion:\n  sigma_by_quality_m: {-7: 1.0, 6: 1.0, 4: 0.02}\n")
    with pytest.raises(ConfigError) as e:
        load_config(p)
    assert e.value.problems == [
        f"{p}: fusion.sigma_by_quality_m.-7 (key): must be one of 1, 2, 3, 4, 5 (got -7)",
        f"{p}: fusion.sigma_by_quality_m.6 (key): must be one of 1, 2, 3, 4, 5 (got 6)",
    ]
    ok = write(tmp_path, "ok.yaml", "fusion:\n  sigma_by_quality_m: {4: 0.02, 5: 0.3}\n")
    assert dict(load_config(ok).fusion.sigma_by_quality_m) == {4: 0.02, 5: 0.3}


# ------------------------------------------------------------------ the shipped files pass


def test_shipped_files_and_defaults_pass_every_rule():
    assert config_problems(Config()) == []
    for path in SHIPPED_CONFIGS:
        load_config(path)
    for name in PAPER_SCENARIOS:
        sc = load_scenario(paper_scenario_path(name))
        assert run_problems(load_config(CONFIG_DIR / "sim.yaml"), sc) == []


# ------------------------------------------------------------------ the LiDAR sees


def test_lowest_beam_elevations_are_the_drivers():
    assert set(LOWEST_BEAM_ELEVATION_DEG) == set(vlp16.MODELS)
    assert set(LOWEST_BEAM_ELEVATION_DEG) == set(
        dataclasses.fields(LidarConfig)[0].metadata["choices"]
    )
    for model, elev in LOWEST_BEAM_ELEVATION_DEG.items():
        assert float(vlp16.beam_table(model).elevation_deg.min()) == elev


@pytest.mark.parametrize(
    "mount",
    [
        MountPose(),
        MountPose(z_m=1.4, pitch_deg=8.0),
        MountPose(z_m=0.6, pitch_deg=-5.0, roll_deg=3.0),
        MountPose(z_m=1.0, yaw_deg=90.0, pitch_deg=4.0, roll_deg=-6.0),
    ],
)
@pytest.mark.parametrize("model", sorted(LOWEST_BEAM_ELEVATION_DEG))
def test_ground_hit_agrees_with_perceptions_mounting_transform(model, mount):
    slant, ground = lowest_beam_ground_hit_m(model, mount)
    e = math.radians(LOWEST_BEAM_ELEVATION_DEG[model])
    az = np.radians(np.arange(0.0, 360.0, 0.1))
    beams = slant * np.column_stack(
        [np.cos(e) * np.cos(az), np.cos(e) * np.sin(az), np.full(len(az), np.sin(e))]
    )
    veh = sensor_to_vehicle(beams, mount).astype(np.float64)
    rel = veh[:, :2] - [mount.x_m, mount.y_m]
    ahead = int(np.argmax(rel[:, 0] / np.hypot(rel[:, 0], rel[:, 1])))
    assert abs(veh[ahead, 2]) < 1e-4  # the point at the slant range lies on the ground
    assert math.hypot(*rel[ahead]) == pytest.approx(ground, abs=1e-4)
    if mount == MountPose() and model == "VLP16":
        assert slant == pytest.approx(0.9 / math.sin(math.radians(15.0)))


@pytest.mark.parametrize(
    "text, expected",
    [
        # the issue's blind configurations: fresh scans with nothing in them
        (
            "lidar: {min_range_m: 120.0}",
            [
                "lidar.min_range_m: must be < lidar.max_range_m = 100 (got 120)",
                "lidar.min_range_m: must not exceed the distance to the stop zone's near "
                "edge, safety.stop_zone.x_min_m = 0.5 (got 120)",
                "lidar.min_range_m, lidar.max_range_m: the lowest beam of the VLP16 meets the "
                "ground 3.48 m from the sensor (lidar.mount z_m 0.9, pitch_deg 0); the range "
                "limits must contain it (got [120, 100])",
            ],
        ),
        (
            "perception: {max_height_m: 0.000001}",
            [
                "perception.max_height_m: must exceed perception.ground_threshold_m = 0.12 by "
                "at least 1 m, a band in which a person is seen: >= 1.12 (got 1e-06)",
            ],
        ),
        (
            "perception: {max_height_m: 1.5, person_min_height_m: 1.6, person_max_height_m: 2.0}",
            [
                "perception.person_min_height_m: must be < perception.max_height_m = 1.5, "
                "points higher are dropped (got 1.6)",
            ],
        ),
        (
            "lidar: {max_range_m: 3.0}",
            [
                "lidar.min_range_m, lidar.max_range_m: the lowest beam of the VLP16 meets the "
                "ground 3.48 m from the sensor (lidar.mount z_m 0.9, pitch_deg 0); the range "
                "limits must contain it (got [0.3, 3])",
                "lidar.max_range_m: must reach the far edge of safety.slow_zone (3.47 m "
                "from the sensor) (got 3)",
                "lidar.max_range_m: must reach the far edge of safety.intrusion_zone (4.49 m "
                "from the sensor) (got 3)",
            ],
        ),
        (
            "lidar: {model: PuckHiRes, mount: {z_m: 2.0, pitch_deg: -12}}\n"
            "perception: {overhead_m: 2.2}",
            [
                "lidar.mount.pitch_deg: the lowest beam of the PuckHiRes must descend to the "
                "ground ahead (got -12 with z_m 2)",
            ],
        ),
        (
            "perception: {roi_x_max_m: 2.0}",
            [
                "perception.min_range_m, perception.roi_x_max_m: the lowest beam meets the "
                "ground 3.36 m ahead of the sensor (x = 3.76 m); perception must keep it (got "
                "min_range_m 0.6, roi_x_max_m 2)",
                "perception.roi_*: the region of interest must contain safety.slow_zone, x "
                "[0.5, 2.5] y [-0.45, 0.45] (got x [-3, 2] y [-8, 8])",
                "perception.roi_*: the region of interest must contain safety.intrusion_zone, "
                "x [0.3, 3] y [-1, 1] (got x [-3, 2] y [-8, 8])",
            ],
        ),
    ],
)
def test_lidar_configuration_must_see_what_safety_needs(tmp_path, capsys, text, expected):
    p = write(tmp_path, "c.yaml", text + "\n")
    with pytest.raises(ConfigError) as e:
        load_config(p)
    assert e.value.problems == [f"{p}: {line}" for line in expected]
    assert main(["check-config", str(p)]) == 2
    assert capsys.readouterr().out.splitlines() == e.value.problems


def test_the_clustering_grid_is_bounded(tmp_path, monkeypatch):
    per = PerceptionConfig(roi_x_min_m=-50, roi_x_max_m=100, roi_y_min_m=-50, cluster_cell_m=0.05)
    shapes = []
    real = perception.cluster_cells

    def spy(xy, cell_m, origin, shape):
        shapes.append(shape)
        return real(xy, cell_m, origin, shape)

    monkeypatch.setattr(perception, "cluster_cells", spy)
    points = np.array([[5.0, 0.0, 0.0], [6.0, 1.0, 0.5], [7.0, -1.0, 1.0]], dtype=np.float32)
    perception.perceive(points, Pose2D(0.0, 0.0, 0.0, 0.0), MountPose(), per)
    assert cluster_grid_cells(per) == shapes[0][0] * shapes[0][1] == 3001 * 1161
    p = write(
        tmp_path,
        "c.yaml",
        "perception: {roi_x_min_m: -50, roi_x_max_m: 100, roi_y_min_m: -50, "
        "cluster_cell_m: 0.05}\n",
    )
    with pytest.raises(ConfigError) as e:
        load_config(p)
    assert e.value.problems == [
        f"{p}: perception.cluster_cell_m: the clustering grid over the region of interest "
        f"(150 m x 58 m) must have at most {PERCEPTION_MAX_CLUSTER_CELLS} cells (got 0.05: "
        f"{3001 * 1161} cells)"
    ]


def test_no_ring_could_prove_a_scan_sees(tmp_path):
    p = write(
        tmp_path, "c.yaml",
        "lidar: {mount: {z_m: 3.2}}\nperception: {overhead_m: 3.4, max_height_m: 3.5}\n",
    )  # fmt: skip
    with pytest.raises(ConfigError) as e:
        load_config(p)
    slant = 3.2 / math.sin(math.radians(15.0))
    assert e.value.problems == [
        f"{p}: perception.visible_max_ground_range_m: the lowest beam of the VLP16 meets the "
        f"ground {slant:.2f} m from the sensor; a scan proves it sees by rings that meet it "
        f"within this: >= {slant:.2f} (got 12)"
    ]
    # the runtime proof agrees: no ring of the sensor qualifies with that mount
    mount = MountPose(z_m=3.2)
    elevations = tuple(vlp16.beam_table("VLP16").elevation_deg)
    assert len(proof_rings(elevations, mount, 0.3, 12.0)) == 0
    assert len(proof_rings(elevations, MountPose(), 0.3, 12.0)) >= MIN_PROOF_RINGS


def test_a_pitched_mount_that_still_sees_the_ground_passes(tmp_path):
    p = write(
        tmp_path, "c.yaml",
        "lidar: {mount: {z_m: 1.2, pitch_deg: 5}, min_range_m: 0.4}\n"
        "perception: {overhead_m: 1.4}\n",
    )  # fmt: skip
    cfg = load_config(p)
    slant, _ = lowest_beam_ground_hit_m("VLP16", cfg.lidar.mount)
    assert slant == pytest.approx(1.2 / math.sin(math.radians(20.0)))


# ------------------------------------------------------------------ bounded plans and ticks


def test_grid_cells_follow_navgrid():
    for length, width, cell in ((24.0, 4.0, 0.05), (36.0, 3.3, 0.013), (1004.0, 20.0, 0.25)):
        g = Grid.covering(0.0, length, -width / 2, width / 2, cell)
        assert navigation_grid_cells(length, width, cell) == g.ns * g.nd
    for factor, length, step in ((3.0, 20.0, 0.05), (10.0, 999.5, 0.01)):
        start, goal = np.zeros(2), np.array([length, 0.0])
        p = PAPER_FIELD.with_(max_length_factor=factor, step_m=step)
        assert plan_steps(factor, length, step) == max_steps_for(p, start, goal)


def test_controller_window_bounds_the_real_grid():
    c = ControlConfig(horizon_m=40.0, lookahead_m=6.0)
    params = PAPER_FIELD.with_(plus_grid_m=0.04)
    rp = ReferencePlanner(c, params, 4.0)
    lane = planner_lane_width_m(4.0, c.half_width_m)
    bound = navigation_grid_cells(controller_window_m(c), lane, params.plus_grid_m)
    for s_now, goal in ((0.0, (500.0, 0.0)), (10.0, (30.0, 0.5)), (0.0, (45.0, 0.0))):
        rp._built = None
        rp.update(goal, np.zeros((0, 2)), np.zeros(0), s_now)
        g = rp.field.nav.grid
        assert g.ns * g.nd <= bound
    assert g.ns * g.nd > 0.9 * bound  # the bound is near the real size, not loose


def test_controller_grid_and_rollout_are_bounded(tmp_path):
    p = write(
        tmp_path,
        "c.yaml",
        """
        planner:
          fine: {plus_grid_m: 0.01, step_m: 0.01}
        control: {planner_set: fine, horizon_m: 200, lookahead_m: 30}
        """,
    )
    with pytest.raises(ConfigError) as e:
        load_config(p)
    cells = navigation_grid_cells(204.0, 3.3, 0.01)
    assert cells > CONTROL_MAX_GRID_CELLS
    assert e.value.problems == [
        f"{p}: planner.fine.plus_grid_m: the controller's navigation grid (204 m of "
        f"control.horizon_m/lookahead_m x the 3.3 m lane) must have at most "
        f"{CONTROL_MAX_GRID_CELLS} cells (got 0.01: {cells} cells)",
        f"{p}: control.lookahead_m: at most 1000 steps of planner.fine.step_m = 0.01 m every "
        "tick: <= 10 (got 30)",
    ]
    # the same set unused by the controller is fine
    q = write(tmp_path, "q.yaml", "planner:\n  fine: {plus_grid_m: 0.01, step_m: 0.01}\n")
    assert load_config(q).planner["fine"].plus_grid_m == 0.01


def test_planner_set_lane_and_passes(tmp_path):
    p = write(
        tmp_path,
        "c.yaml",
        """
        control: {planner_set: paper_moon}
        """,
    )
    with pytest.raises(ConfigError) as e:
        load_config(p)
    assert e.value.problems == [
        f"{p}: control.planner_set: must name a set of the planner section: paper_field, "
        "paper_sim (got 'paper_moon')"
    ]
    narrow = write(tmp_path, "n.yaml", "mission: {row_width_m: 1.2}\n")
    with pytest.raises(ConfigError) as e:
        load_config(narrow)
    assert e.value.problems == [
        f"{narrow}: control.half_width_m: must leave a lane of at least 0.6 m in the 1.2 m row "
        "of mission.row_width_m: <= 0.3 (got 0.35)"
    ]
    far = write(
        tmp_path,
        "f.yaml",
        """
        site: {row_length_m: 25.0}
        mission:
          passes:
            - {start: [0.0, 0.0], end: [20.0, 0.0]}
            - {start: [20.0, 0.0], end: [26.0, 0.0]}
            - {start: [-1.0, 2.5], end: [10.0, 0.0]}
        """,
    )
    with pytest.raises(ConfigError) as e:
        load_config(far)
    assert e.value.problems == [
        f"{far}: mission.passes[1].end: must lie inside the row, 0 <= s <= site.row_length_m = "
        "25 and |d| < mission.row_width_m / 2 = 2 (got [26.0, 0.0])",
        f"{far}: mission.passes[2].start: must lie inside the row, 0 <= s <= "
        "site.row_length_m = 25 and |d| < mission.row_width_m / 2 = 2 (got [-1.0, 2.5])",
    ]


def test_a_scenario_lane_too_narrow_for_the_configured_robot():
    # a wider robot: its obstacles inflated at least by its half width (a rule of its own)
    wider = dataclasses.replace(ControlConfig(), half_width_m=0.6, obstacle_inflation_m=0.6)
    cfg = dataclasses.replace(Config(), control=wider)
    sc = load_scenario(paper_scenario_path("paper_sim_1"))
    assert run_problems(cfg, sc) == []
    narrow = dataclasses.replace(sc, row=dataclasses.replace(sc.row, width_m=1.6))
    assert run_problems(cfg, narrow) == [
        "control.half_width_m: must leave a lane of at least 0.6 m in the 1.6 m row of the "
        "scenario's row.width_m: <= 0.5 (got 0.6)"
    ]


SCENARIO = """
name: t
planner: {planner}
start: {start}
goal: {goal}
world: {{row_length_m: {length}}}
"""


@pytest.mark.parametrize(
    "planner, start, goal, length, expected",
    [
        (
            "paper_sim",
            "[0, 0]",
            "[1000000.0, 0]",
            25,
            ["goal[0]: must be >= -1000.0 and <= 1000.0 (got 1000000.0)"],
        ),
        (
            "paper_sim",
            "[0, 0]",
            "[30, 0]",
            25,
            ["goal: must lie along the row, 0 <= s <= world.row_length_m = 25 (got [30.0, 0.0])"],
        ),
        (
            "paper_sim",
            "[-0.5, 0]",
            "[20, 0]",
            25,
            ["start: must lie along the row, 0 <= s <= world.row_length_m = 25 (got [-0.5, 0.0])"],
        ),
        (
            "{plus_grid_m: 0.01}",
            "[0, 0]",
            "[999, 0]",
            1000,
            [
                "planner.plus_grid_m: the plan's navigation grid (1003 m x 4 m) must have at "
                f"most {PLAN_MAX_GRID_CELLS} cells (got 0.01: "
                f"{navigation_grid_cells(1003, 4, 0.01)} cells)"
            ],
        ),
        (
            "{step_m: 0.01, max_length_factor: 10}",
            "[0, 0]",
            "[999, 0]",
            1000,
            [
                "planner.max_length_factor: a rollout of 999.0 m x max_length_factor / step_m "
                f"0.01 m must have at most {PLAN_MAX_STEPS} steps (got 10: "
                f"{plan_steps(10, 999, 0.01)} steps)"
            ],
        ),
    ],
)
def test_scenarios_refused(tmp_path, capsys, planner, start, goal, length, expected):
    p = write(
        tmp_path,
        "s.yaml",
        SCENARIO.format(planner=planner, start=start, goal=goal, length=length),
    )
    with pytest.raises(ConfigError) as e:
        load_scenario(p)
    assert e.value.problems == [f"{p}: {line}" for line in expected]
    assert main(["plan", "--scenario", str(p)]) == 2
    _, err = capsys.readouterr()
    assert err.splitlines() == e.value.problems


def test_a_long_row_within_the_bounds_plans(tmp_path, capsys):
    p = write(
        tmp_path,
        "s.yaml",
        SCENARIO.format(planner="paper_field", start="[0, 0]", goal="[400, 0]", length=1000),
    )
    sc = load_scenario(p)
    assert navigation_grid_cells(404, 4, sc.planner.plus_grid_m) < PLAN_MAX_GRID_CELLS
    assert main(["plan", "--scenario", str(p), "--method", "improved-plus", "--json"]) == 0
    assert '"success": true' in capsys.readouterr().out
