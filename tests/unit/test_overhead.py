"""What passes over the vehicle (perception.overhead_m, perception.reach_up): returns at the
overhead height or higher make no obstacle and count in no safety zone; they only carry up
the height of what stands below them, for the person test. Synthetic scans: a ground of
returns and objects sampled as a VLP-16 0.9 m up samples them (its ring elevations, 0.2
degree steps in azimuth), as a plain (N, 3) array in the sensor frame."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from mower_base.messages import Pose2D
from mower_ctl import perception as P
from mower_ctl.config import ConfigError, load_config
from mower_ctl.config.lidar import MountPose, PerceptionConfig

MOUNT = MountPose()
CFG = PerceptionConfig()
ELEVATIONS_DEG = np.arange(-15.0, 16.0, 2.0)
POSE = Pose2D(0.0, 0.0, 0.0, 0.0)
ZONE = np.array([[0.6, -0.5], [4.0, -0.5], [4.0, 0.5], [0.6, 0.5]])  # ahead, the robot's width


def ground(x0=0.7, x1=15.0, y=5.0, step=0.2) -> np.ndarray:
    xs, ys = np.meshgrid(np.arange(x0, x1, step), np.arange(-y, y, step))
    return np.column_stack([xs.ravel(), ys.ravel(), np.full(xs.size, -MOUNT.z_m)])


def column(x, y, radius, bottom, top, rings=ELEVATIONS_DEG) -> np.ndarray:
    """The face of an upright cylinder toward the sensor, from ``bottom`` to ``top`` above
    the ground, where each ring meets it (sensor frame)."""
    rng_c = math.hypot(x, y)
    az0 = math.atan2(y, x)
    half = math.asin(min(1.0, radius / rng_c))
    out = []
    for az in np.arange(az0 - half, az0 + half, math.radians(0.2)):
        off = max(-1.0, min(1.0, rng_c * math.sin(az - az0) / radius))
        rho = rng_c - radius * math.cos(math.asin(off))
        for e in rings:
            z = rho * math.tan(math.radians(e))
            if bottom <= z + MOUNT.z_m <= top:
                out.append((rho * math.cos(az), rho * math.sin(az), z))
    return np.array(out).reshape(-1, 3)


def sheet(x0, x1, y0, y1, height, step=0.05) -> np.ndarray:
    """Leaves at one height over an area (a crown's underside), sensor frame."""
    xs, ys = np.meshgrid(np.arange(x0, x1, step), np.arange(y0, y1, step))
    return np.column_stack([xs.ravel(), ys.ravel(), np.full(xs.size, height - MOUNT.z_m)])


def run(points, cfg=CFG):
    res = P.perceive(np.vstack(points).astype(np.float32), POSE, MOUNT, cfg)
    return res, P.zone_count(res, ZONE)


def test_leaves_over_the_path_make_no_obstacle_and_no_zone_points():
    leaves = sheet(1.0, 1.6, -0.3, 0.4, 1.08)  # as in the block's turns: 1.06-1.26 m
    res, zone = run([ground(), leaves])
    assert zone == 0 and res.obstacles == ()
    off, zone_off = run([ground(), leaves], dataclasses.replace(CFG, overhead_m=0.0))
    assert zone_off >= len(leaves) // 2 and len(off.obstacles) >= 1  # what they made before


def test_a_branch_below_the_overhead_height_still_stops_the_robot():
    branch = sheet(1.5, 2.5, -0.3, 0.3, 0.95)
    res, zone = run([ground(), branch])
    assert zone == len(branch) and len(res.obstacles) >= 1


@pytest.mark.parametrize("distance_m", [2.0, 5.0, 8.0, 12.0])
def test_a_person_keeps_a_persons_height_at_every_range(distance_m):
    person = column(distance_m, 0.3, 0.25, 0.0, 1.7)
    res, _ = run([ground(), person])
    (ob,) = res.obstacles
    assert ob.could_be_person
    top = max(z for z in person[:, 2] + MOUNT.z_m)
    assert ob.height_m == pytest.approx(top, abs=0.02) and ob.height_m > 1.0


def test_a_clump_under_a_crown_keeps_its_own_height():
    clump = column(3.0, 0.0, 0.3, 0.15, 0.35)  # above the ground threshold
    crown = sheet(2.6, 3.4, -0.4, 0.4, 1.05)  # 0.7 m above it: no step of a ring or two
    res, zone = run([ground(), clump, crown])
    (ob,) = res.obstacles
    assert ob.height_m < 0.4 and not ob.could_be_person
    assert zone == len(clump[np.abs(clump[:, 1]) <= 0.5])  # the clump's returns, no leaf


def test_a_trunk_under_its_crown_stays_a_trunk_and_no_person():
    """The block's false person: a trunk 0.2 m wide whose crown's leaves beside it, down to
    1.05 m, joined its cluster into one 1.1 m wide, a person's size."""
    trunk = column(3.0, 1.0, 0.1, 0.0, 1.0)
    leaves = sheet(2.5, 3.6, 0.5, 1.6, 1.06)
    alone, _ = run([ground(), trunk])
    res, _ = run([ground(), trunk, leaves])
    (ob,) = res.obstacles
    (ref,) = alone.obstacles
    assert ob.radius_m == pytest.approx(ref.radius_m, abs=0.03) and ob.radius_m < 0.15
    assert math.hypot(ob.x_m - ref.x_m, ob.y_m - ref.y_m) < 0.03
    assert not ob.could_be_person
    off, _ = run([ground(), trunk, leaves], dataclasses.replace(CFG, overhead_m=0.0))
    assert max(o.radius_m for o in off.obstacles) > 0.4  # what the leaves did before


def test_reach_up_joins_upwards_until_a_step_too_high():
    labels = np.array([0, 0, 1])
    heights = np.array([0.5, 0.95, 0.3])
    over_labels = np.array([0, 0, 0, 0, 1, -1])
    over_h = np.array([1.05, 1.2, 1.9, 1.3, 1.1, 1.2])
    rng = np.full(6, 2.0)
    step = math.radians(2.0)  # allowed step: 0.1 + 2 * 2 m * 0.0349 = 0.24 m
    joined = P.reach_up(labels, heights, over_labels, over_h, rng, step)
    # cluster 0: 0.95 -> 1.05 -> 1.2 -> 1.3 join, 1.9 is 0.6 above 1.3: it and all above not
    # cluster 1: 0.3 -> 1.1 is a step of 0.8; -1 stands on no cluster
    assert joined.tolist() == [True, True, False, True, False, False]
    far = P.reach_up(labels, heights, over_labels, over_h, np.full(6, 10.0), step)
    assert far.tolist() == [True, True, True, True, False, False]  # 0.1 + 0.70 at 10 m


def test_ring_step_from_the_scans_rings():
    assert P.ring_step_rad(tuple(ELEVATIONS_DEG)) == pytest.approx(math.radians(2.0))
    assert P.ring_step_rad((-25.0, -15.6, -8.0, -1.3, 0.0)) == pytest.approx(math.radians(9.4))
    assert P.ring_step_rad(()) == pytest.approx(math.radians(P.VLP16_RING_STEP_DEG))


@pytest.mark.parametrize(
    "text, problem",
    [
        ("perception: {overhead_m: 0.9}",
         "perception.overhead_m: must be at least the LiDAR's top, lidar.mount.z_m + 0.05 = "
         "0.95: lower, what the vehicle's top meets is taken to pass over it (got 0.9)"),
        ("lidar: {mount: {z_m: 0.5}}\nperception: {overhead_m: 0.8}",
         "perception.overhead_m: must be at least perception.person_min_height_m + 0.1 = 1: "
         "a person near the robot keeps the returns that make a person below it (got 0.8)"),
        ("perception: {overhead_m: 2.6}",
         "perception.overhead_m: must not exceed perception.max_height_m = 2.5, above which "
         "returns are dropped anyway (got 2.6)"),
    ],
)  # fmt: skip
def test_the_overhead_height_is_checked(tmp_path, text, problem):
    p = tmp_path / "c.yaml"
    p.write_text(text + "\n", encoding="utf-8")
    with pytest.raises(ConfigError) as e:
        load_config(p)
    assert e.value.problems == [f"{p}: {problem}"]
    p.write_text("perception: {overhead_m: 0}\n", encoding="utf-8")
    assert load_config(p).perception.overhead_m == 0.0  # off is allowed
