"""The perception section (``perception:``) and the LiDAR rules perception relies on. Pure data.

The ``lidar:`` section is the driver's own (drivers/lidar_config.py); the perception functions
take :class:`PerceptionConfig` and the mounting pose (mower_base.robot.MountPose).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from drivers import vlp16
from drivers.lidar_config import MODELS, LidarConfig
from mower_base.params import param
from mower_base.robot import MountPose

__all__ = ["LOWEST_BEAM_ELEVATION_DEG", "LidarConfig", "PerceptionConfig", "blind_reach_m"]

# The lowest beam's elevation (degrees, sensor frame) of each model, from the codec's beam
# table. The load-time checks use it to refuse a mount and range limits with which the lowest
# ring cannot see the ground (config/checks.py).
LOWEST_BEAM_ELEVATION_DEG = {m: float(min(vlp16.beam_table(m).elevation_deg)) for m in MODELS}


def lowest_beam_ground_hit_m(model: str, mount: MountPose) -> tuple[float, float] | None:
    """Where the lowest beam, at the azimuth that points straight ahead of the vehicle, meets
    flat ground: (slant range, horizontal distance) from the sensor; None if it never does.

    Rotation as perception's mounting transform: R = Rz(yaw) Ry(pitch) Rx(roll), sensor ->
    vehicle (a positive pitch tilts the beams down).
    """
    e = math.radians(LOWEST_BEAM_ELEVATION_DEG[model])
    r, p, y = (math.radians(a) for a in (mount.roll_deg, mount.pitch_deg, mount.yaw_deg))
    cr, sr, cp, sp, cy, sy = (
        math.cos(r),
        math.sin(r),
        math.cos(p),
        math.sin(p),
        math.cos(y),
        math.sin(y),
    )
    rows = (
        (cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr),
        (sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr),
        (-sp, cp * sr, cp * cr),
    )
    best: tuple[float, float, float] | None = None
    for k in range(3600):  # the sensor azimuth whose beam heads closest to +x
        a = math.radians(k / 10.0)
        u = (math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e))
        v = tuple(sum(m * c for m, c in zip(row, u, strict=True)) for row in rows)
        heading = v[0] / (math.hypot(v[0], v[1]) or 1e-12)
        if best is None or heading > best[0]:
            best = (heading, math.hypot(v[0], v[1]), v[2])
    assert best is not None
    _, horizontal, down = best
    if down >= -1e-9 or mount.z_m <= 0:
        return None
    slant = mount.z_m / -down
    return slant, slant * horizontal


def blind_reach_m(model: str, mount: MountPose, height_m: float) -> float:
    """How far from the sensor (horizontally, flat ground) the lowest beam still passes above
    an object ``height_m`` tall straight ahead: nearer than this such an object is in no
    scan. 0 when the sensor is no higher than the object; inf when the lowest beam never
    descends."""
    hit = lowest_beam_ground_hit_m(model, mount)
    if hit is None:
        return math.inf
    if height_m >= mount.z_m:
        return 0.0
    return hit[1] * (1.0 - height_m / mount.z_m)


# An obstacle is seen whole while its near face is beyond the lowest beam's reach over a
# return just off the ground (perception.ground_threshold_m), and this much more. Nearer, a
# short obstacle is seen in part (the lowest ring meets the far side of its top) or not at
# all: the centre of what is seen moves away from the robot as it closes in (0.27-0.34 m on
# campaign orchards of seed 1, where the robot drove into the obstacle's real place).
SEEN_WHOLE_MARGIN_M = 0.5


def seen_whole_from_m(model: str, mount: MountPose, ground_threshold_m: float) -> float:
    """How far from the sensor (horizontally) an obstacle's near face must be for a scan to
    see all of its outline (SEEN_WHOLE_MARGIN_M): 2.9 + 0.5 m for a VLP-16 0.9 m up."""
    return blind_reach_m(model, mount, ground_threshold_m) + SEEN_WHOLE_MARGIN_M


@dataclass(frozen=True, slots=True)
class RowFitConfig:
    """The fit of the two trunk rows bounding the lane (mower_ctl/rowfit.py, issue 20)."""

    enabled: bool = param(True, doc="fit the rows (off: row members by the pose, no fusion)")
    min_trunks: int = param(4, ge=2, le=1000, doc="fewer trunks on the two rows: no fit")
    min_spread_m: float = param(
        3.0, gt=0, le=100, doc="the trunks used must span this much along the row for a heading"
    )
    max_trunk_radius_m: float = param(
        0.35, gt=0, le=2, doc="a wider cluster is no trunk (a person, a bush, a crown's bottom)"
    )
    gate_m: float = param(
        0.30, gt=0, le=5, doc="clusters farther than this from both row lines are not used"
    )
    trunk_sigma_m: float = param(
        0.03, gt=0, le=1, doc="floor of a trunk centre's lateral error (else the residuals' RMS)"
    )
    max_range_m: float = param(12.0, gt=0, le=100, doc="trunks farther along the row are not used")
    along_from_map: bool = param(
        True, doc="match the fitted trunks to the map's for the position along the row"
    )
    along_min_trunks: int = param(3, ge=1, le=1000, doc="fewer matched trunks: no along-row fix")
    along_gate_m: float = param(
        0.30, gt=0, le=5, doc="a trunk this far from the others' match is not the map's tree"
    )
    along_sigma_m: float = param(
        0.06, gt=0, le=1, doc="floor of one trunk centre's along-row error (else the RMS)"
    )
    along_sigma_floor_m: float = param(
        0.02, gt=0, le=1, doc="floor of the along-row fix's sigma, whatever the trunk count"
    )


@dataclass(frozen=True, slots=True)
class ObstacleMemoryConfig:
    """The obstacle memory (mower_ctl/obstacles.py): detections kept across scans."""

    match_m: float = param(
        0.35, gt=0, le=5, doc="a detection this near a remembered one refreshes it"
    )
    memory_s: float = param(
        4.0, gt=0, le=600, doc="an obstacle not seen for this long is forgotten (see hold_range_m)"
    )
    alpha: float = param(0.3, gt=0, le=1, doc="smoothing of a refreshed obstacle's position")
    hold_range_m: float = param(
        5.0, ge=0, le=50,
        doc="nearer the robot an obstacle is forgotten only once its place was seen free (ground "
        "returns inside it): a low one drops below the lowest beam as the robot closes in",
    )  # fmt: skip
    free_min_points: int = param(
        2, ge=1, le=1000, doc="ground returns inside a remembered obstacle that show it gone"
    )
    free_min_rays: int = param(
        5,
        ge=1,
        le=10000,
        doc="or, never taken for a person, returns beyond it on rays that crossed its place "
        "below its top (it would have been seen there)",
    )
    free_view_margin_m: float = param(
        0.2, ge=0, le=2, doc="such a ray crosses this far below the tallest it was seen, or more"
    )
    free_view_after_s: float = param(
        0.25, ge=0, le=10, doc="and only once it has not been seen for this long"
    )


@dataclass(frozen=True, slots=True)
class PerceptionConfig:
    """Ground removal, clustering and the row/obstacle split (docs/architecture.md, "The tick")."""

    roi_x_min_m: float = param(-3.0, ge=-50, le=0, doc="vehicle frame region of interest")
    roi_x_max_m: float = param(25.0, gt=0, le=100)
    roi_y_min_m: float = param(-8.0, ge=-50, le=0)
    roi_y_max_m: float = param(8.0, gt=0, le=50)
    min_range_m: float = param(0.6, ge=0, le=10, doc="points closer to the sensor are the robot")
    max_height_m: float = param(
        2.5, gt=0, le=20,
        doc="ignore points higher above the ground: under crowns, below their lowest leaves",
    )  # fmt: skip
    overhang_min_height_m: float = param(
        1.0, ge=0, le=20,
        doc="a point this high or higher (and never below person_min_height_m + 0.1) that the "
        "beam of the ring below passed under (its return farther, or none from a rising beam) "
        "hangs: a crown's or a branch's underside, not an obstacle; 0 turns the test off "
        "(perception.overhanging)",
    )  # fmt: skip
    overhead_m: float = param(
        1.1, ge=0, le=20,
        doc="returns this high above the ground (square to its fitted plane) or higher pass "
        "over the vehicle: no obstacle is made of them and no safety zone counts them; they "
        "give what stands below them its height and width for the person test, and one seen "
        "only above something nearer may be a person (mower_ctl/overhead.py). Set it above the "
        "vehicle's highest part (the LiDAR, a mast, an antenna) by the ground fit's error; "
        "0 turns this off",
    )  # fmt: skip
    ground_cell_m: float = param(1.0, gt=0.1, le=5, doc="cell of the lowest-point ground seeds")
    ground_threshold_m: float = param(0.12, gt=0, le=1, doc="non-ground: above the ground by more")
    ground_outlier_m: float = param(0.2, gt=0, le=2, doc="seed residual rejected by the plane fit")
    ground_iterations: int = param(4, ge=1, le=20)
    max_ground_tilt_deg: float = param(20.0, gt=0, le=45, doc="reject a steeper fitted plane")
    cluster_cell_m: float = param(0.15, gt=0.02, le=1, doc="grid cell of the 2D clustering")
    cluster_min_points: int = param(3, ge=1, le=10_000)
    row_band_m: float = param(
        0.35, gt=0, le=5,
        doc="row member: ||d| - L/2| within this band; beyond the lane's rows, a cluster this "
        "near a tree of the block's map is that tree",
    )  # fmt: skip
    max_obstacle_radius_m: float = param(
        2.0, gt=0, le=20, doc="bigger clusters are split by the grid"
    )
    # the proof that a scan sees (mower_ctl/visibility.py)
    visible_max_ground_range_m: float = param(
        12.0, gt=1, le=50, doc="lower rings that meet flat ground within this must return"
    )
    min_ground_return_share: float = param(
        0.5, gt=0, le=1, doc="of those rings' firings, returned: less is a blind scan"
    )
    # an obstacle that could be a person (not on a tree row): both bounds hold
    person_min_height_m: float = param(0.9, gt=0, le=3, doc="a crouching adult, a child")
    person_max_height_m: float = param(2.2, gt=0, le=3)
    person_min_width_m: float = param(0.25, gt=0, le=2, doc="a person seen from the side")
    person_max_width_m: float = param(1.2, gt=0, le=3, doc="two people side by side, arms out")
    person_off_trunk_m: float = param(
        0.5, gt=0, le=10,
        doc="on a trunk line, a person-sized cluster this far along the row from every mapped "
        "tree is a person, not a trunk; nearer, it is a trunk for the row fit too (with the "
        "map's trunks)",
    )  # fmt: skip
    row_fit: RowFitConfig = param(
        default_factory=RowFitConfig, doc="the lane's trunk rows fitted in each scan (rowfit.py)"
    )
    memory: ObstacleMemoryConfig = param(
        default_factory=ObstacleMemoryConfig, doc="obstacles kept across scans (obstacles.py)"
    )

    def __post_init__(self) -> None:
        problems = []
        if self.person_min_height_m >= self.person_max_height_m:
            problems.append("person_min_height_m: must be < person_max_height_m")
        if self.person_min_width_m >= self.person_max_width_m:
            problems.append("person_min_width_m: must be < person_max_width_m")
        if problems:
            raise ValueError("\n".join(problems))


def cluster_grid_shape(cfg: PerceptionConfig) -> tuple[int, int]:
    """Cells of perception's clustering grid over the region of interest, along x and y."""
    return (
        int(math.ceil((cfg.roi_x_max_m - cfg.roi_x_min_m) / cfg.cluster_cell_m)) + 1,
        int(math.ceil((cfg.roi_y_max_m - cfg.roi_y_min_m) / cfg.cluster_cell_m)) + 1,
    )
