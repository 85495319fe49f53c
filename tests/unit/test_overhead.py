"""What passes over the vehicle (perception.overhead_m, overhead.reach_up): returns at the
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
from mower_ctl.clusters import VLP16_RING_STEP_DEG, ring_step_rad
from mower_ctl.config import ConfigError, load_config
from mower_ctl.config.lidar import MountPose, PerceptionConfig
from mower_ctl.overhead import reach_up

MOUNT = MountPose()
CFG = PerceptionConfig()
OVER = CFG.overhead_m  # 1.1 m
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
    leaves = sheet(1.0, 1.6, -0.3, 0.4, OVER + 0.02)  # the block's turns: 1.06-1.26 m
    res, zone = run([ground(), leaves])
    assert zone == 0 and res.obstacles == ()
    off, zone_off = run([ground(), leaves], dataclasses.replace(CFG, overhead_m=0.0))
    assert zone_off >= len(leaves) // 2 and len(off.obstacles) >= 1  # what they made before


def test_a_branch_below_the_overhead_height_still_stops_the_robot():
    branch = sheet(1.5, 2.5, -0.3, 0.3, OVER - 0.03)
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
    crown = sheet(2.6, 3.4, -0.4, 0.4, OVER + 0.05)  # 0.8 m above: no step of a ring or two
    res, zone = run([ground(), clump, crown])
    (ob,) = res.obstacles
    assert ob.height_m < 0.4 and not ob.could_be_person
    assert zone == len(clump[np.abs(clump[:, 1]) <= 0.5])  # the clump's returns, no leaf


def test_a_trunk_under_its_crown_stays_a_trunk_and_no_person():
    """The block's false person: a trunk 0.2 m wide whose crown's leaves beside it, down to
    1.05 m, joined its cluster into one 1.1 m wide, a person's size, off the row line."""
    trunk = column(3.0, 1.0, 0.1, 0.0, 1.0)
    leaves = sheet(2.5, 3.6, 0.5, 1.6, OVER + 0.06)
    rows = P.RowGeometry(0.0, 0.0, 90.0, 2.0)  # rows along x at y = +-1: the trunk on one
    alone = P.perceive(np.vstack([ground(), trunk]).astype(np.float32), POSE, MOUNT, CFG, rows)
    both = np.vstack([ground(), trunk, leaves]).astype(np.float32)
    res = P.perceive(both, POSE, MOUNT, CFG, rows)
    (ob,), (ref,) = res.row_members, alone.row_members
    assert res.obstacles == ()  # no person, no obstacle
    assert ob.radius_m == pytest.approx(ref.radius_m, abs=0.01) and ob.radius_m < 0.15
    assert math.hypot(ob.x_m - ref.x_m, ob.y_m - ref.y_m) < 0.01
    off = P.perceive(both, POSE, MOUNT, dataclasses.replace(CFG, overhead_m=0.0), rows)
    assert max(o.radius_m for o in off.obstacles + off.row_members) > 0.4  # the leaves' doing


@pytest.mark.parametrize("distance_m", [3.0, 6.0, 10.0])
def test_a_person_side_on_keeps_the_width_of_the_upper_body(distance_m):
    """Legs 0.2 m across up to the overhead height, the torso 0.3 m above it: the width the
    person test reads comes from the torso too."""
    legs = column(distance_m, 0.0, 0.1, 0.0, OVER - 0.01)
    torso = column(distance_m, 0.0, 0.15, OVER, 1.7)
    res, _ = run([ground(), legs, torso])
    (ob,) = res.obstacles
    assert ob.could_be_person
    assert ob.height_m == pytest.approx(torso[:, 2].max() + MOUNT.z_m, abs=0.02)
    assert ob.radius_m < 0.13  # its disc: the legs, what the vehicle can meet (docs/canopy.md)
    assert ob.x_m - MOUNT.x_m == pytest.approx(distance_m, abs=0.1)
    off, _ = run([ground(), legs, torso], dataclasses.replace(CFG, overhead_m=0.0))
    assert off.obstacles[0].could_be_person


@pytest.mark.parametrize("distance_m", [3.0, 4.0])
@pytest.mark.parametrize("side", [1.0, -1.0])
def test_a_person_with_an_arm_out_beside_a_post_stays_a_person(distance_m, side):
    """A narrow person (torso 0.2 m across) with an arm out toward a post 0.45 m beside
    them: the arm's returns over the cells between the two are the person's as much as the
    post's, on either side (the clusters' labels come in either order)."""
    legs = column(distance_m, 0.0, 0.1, 0.0, OVER - 0.01)
    torso = column(distance_m, 0.0, 0.1, OVER, 1.75)
    arm = column(distance_m, side * 0.2, 0.05, 1.45, 1.6)
    post = column(distance_m, side * 0.45, 0.1, 0.0, 1.0)
    alone, _ = run([ground(), legs, torso, arm])
    assert [o.could_be_person for o in alone.obstacles] == [True]
    res, _ = run([ground(), legs, torso, arm, post])
    assert any(o.could_be_person and abs(o.y_m) < 0.1 for o in res.obstacles)


def test_a_narrow_person_beside_a_post_keeps_the_torso():
    """Legs 0.2 m across 10 m out, a post 0.25 m beside them: the torso's returns over the
    empty cells between the two belong to both. The person stays one (the post, with the
    torso's returns, reads as one too: an error toward a person)."""
    legs = column(10.0, 0.0, 0.1, 0.0, OVER - 0.01)
    torso = column(10.0, 0.0, 0.15, OVER, 1.7)
    post = column(10.0, 0.45, 0.1, 0.0, 1.0)
    res, _ = run([ground(), legs, torso, post])
    people = [o for o in res.obstacles if o.could_be_person]
    assert any(abs(o.y_m) < 0.1 for o in people)


@pytest.mark.parametrize("bush_m", [1.5, 3.0, 5.0, 6.0])
def test_a_person_seen_only_above_a_bush_is_a_person_and_no_zone_point(bush_m):
    """A bush up to the overhead height hides a person 2 m behind it below the line from the
    sensor over the bush: what is seen of the person stands above the overhead height, over
    nothing seen. (The scene leaves out what the bush hides.)"""
    at = bush_m + 2.0
    bush = column(bush_m, 0.0, 0.4, 0.0, OVER - 0.01)
    person = column(at, 0.0, 0.25, 0.9 + (OVER - 0.9) * at / (bush_m - 0.4), 1.75)
    res, zone = run([ground(), bush, person])
    # the bush itself is a person's size (1.1 m high, 0.8 m across)
    behind = [o for o in res.obstacles if o.could_be_person and o.x_m > bush_m + 1.0]
    assert len(behind) == 1 and behind[0].x_m - MOUNT.x_m == pytest.approx(at, abs=0.3)
    assert behind[0].height_m == pytest.approx(person[:, 2].max() + MOUNT.z_m, abs=0.02)
    alone, zone_alone = run([ground(), bush])
    assert len(alone.obstacles) == len(res.obstacles) - 1
    assert zone == zone_alone  # the person adds no zone point
    if at < ZONE[:, 0].max():  # where it would have: its returns inside the zone
        _, zone_off = run([ground(), bush, person], dataclasses.replace(CFG, overhead_m=0.0))
        assert zone_off > zone_alone


def test_a_crowns_underside_behind_an_obstacle_is_no_person():
    """Paper field 1 under its crowns: leaves 1.25 m up 9 m ahead, behind an obstacle 1.05 m
    high 5 m ahead that could hide what stands under them. Flat and deep: no upright body."""
    box = column(5.0, -0.5, 0.12, 0.0, 1.05)
    leaves = sheet(8.6, 9.4, -0.9, -0.3, OVER + 0.15, step=0.1)
    res, _ = run([ground(), box, leaves])
    assert [o.could_be_person for o in res.obstacles] == [False]


def test_leaves_seen_over_nothing_nearer_are_no_person():
    """The loose leaves of a crown (not over a cluster) with nothing nearer under them; a
    post elsewhere in the scan."""
    leaves = sheet(2.0, 2.6, -0.5, 0.2, OVER + 0.1)
    post = column(3.0, 2.0, 0.1, 0.0, 1.0)
    res, zone = run([ground(), leaves, post])
    assert [o.could_be_person for o in res.obstacles] == [False] and zone == 0


def test_reach_up_joins_upwards_until_a_step_too_high():
    labels = np.array([0, 0, 1])
    heights = np.array([0.5, 0.95, 0.3])
    over_labels = np.array([0, 0, 0, 0, 1, -1])
    over_h = np.array([1.05, 1.2, 1.9, 1.3, 1.1, 1.2])
    rng = np.full(6, 2.0)
    step = math.radians(2.0)  # allowed step: 0.1 + 2 * 2 m * 0.0349 = 0.24 m
    joined = reach_up(labels, heights, over_labels, over_h, rng, step)
    # cluster 0: 0.95 -> 1.05 -> 1.2 -> 1.3 join, 1.9 is 0.6 above 1.3: it and all above not
    # cluster 1: 0.3 -> 1.1 is a step of 0.8; -1 stands on no cluster
    assert joined.tolist() == [True, True, False, True, False, False]
    far = reach_up(labels, heights, over_labels, over_h, np.full(6, 12.0), step)
    assert far.tolist() == [True, True, True, True, True, False]  # 0.1 + 0.84 at 12 m
    # a later cluster joins after an earlier one broke
    joined = reach_up(
        np.array([0, 1]), np.array([0.3, 0.9]), np.array([0, 0, 1, 1]),
        np.array([1.2, 1.3, 1.1, 1.25]), np.full(4, 2.0), step,
    )  # fmt: skip
    assert joined.tolist() == [False, False, True, True]


def test_ring_step_from_the_scans_rings():
    assert ring_step_rad(tuple(ELEVATIONS_DEG)) == pytest.approx(math.radians(2.0))
    assert ring_step_rad((-25.0, -15.6, -8.0, -1.3, 0.0)) == pytest.approx(math.radians(9.4))
    assert ring_step_rad(()) == pytest.approx(math.radians(VLP16_RING_STEP_DEG))


@pytest.mark.parametrize(
    "text, problem",
    [
        ("perception: {overhead_m: 1.05}",
         "perception.overhead_m: must be at least the LiDAR's top, lidar.mount.z_m + 0.05, "
         "plus perception.ground_threshold_m (how far the fitted ground may be off) = 1.07: "
         "lower, what the vehicle's top meets may be taken to pass over it (got 1.05)"),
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


def test_on_a_slope_the_overhead_height_is_square_to_the_ground():
    """A ground rising 15 degrees ahead: a bar 1.12 m above it vertically is 1.08 m above it
    square to it, below the 1.1 m overhead height, so the vehicle's top meets it."""
    grade = math.tan(math.radians(15.0))
    g = ground()
    g[:, 2] += g[:, 0] * grade
    bar = sheet(1.5, 2.5, -0.3, 0.3, 1.12)
    bar[:, 2] += bar[:, 0] * grade
    res, zone = run([g, bar])
    assert res.ground.tilt_deg == pytest.approx(15.0, abs=0.5)
    assert zone == len(bar)
    flat = dataclasses.replace(CFG, overhead_m=1.12 * math.cos(math.radians(15.0)) - 0.01)
    _, zone_low = run([g, bar], flat)  # an overhead height just below the bar, square to it
    assert zone_low == 0
