"""Sections ``control``, ``safety`` and ``mission`` of the controller's configuration."""

from __future__ import annotations

from dataclasses import dataclass

from mower_base.params import param
from mower_base.robot import Outline
from mower_base.scenario import MAX_ROW_LENGTH_M


@dataclass(frozen=True, slots=True)
class ControlConfig:
    method: str = param("improved-plus", choices=("improved", "improved-plus"))
    planner_set: str = param("paper_field", doc="a named set of the planner section")
    lookahead_m: float = param(5.0, gt=0.5, le=30, doc="planner rollout ahead of the pose")
    horizon_m: float = param(
        30.0, gt=1, le=200, doc="the navigation grid reaches this far ahead (or to the goal)"
    )
    pursuit_m: float = param(0.6, gt=0.05, le=5, doc="pure-pursuit look-ahead distance")
    cruise_mps: float = param(0.5, ge=0.05, le=3, doc="mowing speed")
    max_yaw_rate_radps: float = param(0.8, ge=0.05, le=5)
    accel_mps2: float = param(0.5, ge=0.05, le=5)
    decel_mps2: float = param(1.0, ge=0.05, le=10)
    max_wheel_mps: float = param(1.2, ge=0.05, le=5)
    half_width_m: float = param(
        0.35, ge=0.05, le=2, doc="the robot's half width and a margin: the rows move in by this"
    )
    obstacle_inflation_m: float = param(
        0.35,
        ge=0.05,
        le=3,
        doc="obstacles are inflated by this for the planner (improved-plus keeps its grid's "
        "hard clearance beyond): its paths must pass outside safety.stop_zone's band",
    )
    goal_tolerance_m: float = param(0.15, ge=0.01, le=2, doc="a row pass ends within this")
    replan_period_s: float = param(
        0.02,
        ge=0.02,
        le=2,
        doc="how often the planner looks for changed obstacles (rebuilds only on a change)",
    )


@dataclass(frozen=True, slots=True)
class ZoneConfig:
    """A band of ``half_width_m`` along the planned path, from ``x_min_m`` to ``x_max_m`` of
    path length ahead of the vehicle (a box straight ahead when there is no plan)."""

    x_min_m: float = param(0.5, ge=-5, le=20)
    x_max_m: float = param(1.4, gt=-5, le=30)
    half_width_m: float = param(0.42, gt=0, le=5)
    min_points: int = param(5, ge=1, le=10000, doc="non-ground points that count as occupied")

    def __post_init__(self) -> None:
        if self.x_max_m <= self.x_min_m:
            raise ValueError("x_max_m: must be > x_min_m")

    def polygon(self) -> tuple[tuple[float, float], ...]:
        w = self.half_width_m
        return ((self.x_min_m, -w), (self.x_max_m, -w), (self.x_max_m, w), (self.x_min_m, w))


@dataclass(frozen=True, slots=True)
class SafetyConfig:
    lidar_timeout_s: float = param(0.3, gt=0, le=10)
    imu_timeout_s: float = param(0.2, gt=0, le=10)
    drive_heartbeat_timeout_s: float = param(0.5, gt=0, le=10)
    pose_timeout_s: float = param(1.0, gt=0, le=10)
    gnss_no_fix_stop_s: float = param(
        3.0, gt=0, le=60, doc="no fix the pose filter used for this long: stop"
    )
    pose_reset_pause_s: float = param(
        1.0, ge=0, le=60, doc="stop this long when the pose filter re-initializes its position"
    )
    degraded_speed_scale: float = param(0.5, gt=0, le=1, doc="below RTK fixed: slow down")
    # under the canopy (issue 20): the lane's trunk rows hold the robot where GNSS cannot
    lane_hold_lateral_sigma_m: float = param(
        0.05, gt=0, le=1, doc="a row fit this good holds the lane: below RTK fixed, mow on"
    )
    lane_hold_fit_age_s: float = param(
        0.5, gt=0, le=10, doc="the lane is held while the pose filter took such a fit this recently"
    )
    unheld_drive_max_m: float = param(
        20.0,
        gt=0,
        le=1000,
        doc="a block's turn below RTK fixed and not held by a lane: drive at most this far, "
        "then stop until either returns",
    )
    slow_speed_scale: float = param(0.4, gt=0, le=1, doc="something in the slow zone")
    max_sigma_xy_m: float = param(
        0.25, gt=0, le=10,
        doc="worse pose uncertainty: stop (in a held lane under RTK float, off a turn: the "
        "uncertainty across its rows)",
    )  # fmt: skip
    blade_max_sigma_xy_m: float = param(0.1, gt=0, le=10)
    stop_zone: ZoneConfig = param(default_factory=ZoneConfig)
    slow_zone: ZoneConfig = param(
        default_factory=lambda: ZoneConfig(x_min_m=0.5, x_max_m=2.5, half_width_m=0.45)
    )
    intrusion_zone: ZoneConfig = param(
        default_factory=lambda: ZoneConfig(x_min_m=0.3, x_max_m=3.0, half_width_m=1.0),
        doc="an obstacle that appears in here (not seen before) stops the vehicle",
    )
    intrusion_match_m: float = param(0.4, gt=0, le=5, doc="same obstacle as before within")
    intrusion_history_scans: int = param(5, ge=1, le=100, doc="scans seen before judging")
    zone_debounce_scans: int = param(2, ge=1, le=50, doc="scans in a row to enter a zone")
    zone_clear_scans: int = param(10, ge=1, le=500, doc="clear scans in a row to leave it")
    resume_delay_s: float = param(1.0, ge=0, le=60, doc="wait this after a pause clears")
    # people (an obstacle that could be a person, perception's bounds): LCAS's human-aware
    # row traversal on Thorvald stops at 1 m
    person_clearance_m: float = param(
        1.0, ge=0.5, le=5, doc="never pass a person closer (footprint to person)"
    )
    person_stop_distance_m: float = param(
        3.0, gt=0.5, le=20, doc="a person this far along the planned path stops the robot"
    )
    blade_danger_radius_m: float = param(
        3.0, gt=0.5, le=20, doc="a person this close to the blade stops the blade"
    )
    person_memory_s: float = param(1.0, gt=0, le=10, doc="a person not seen for this long has gone")


@dataclass(frozen=True, slots=True)
class RowPass:
    """One pass along a row: its ends in the row frame, or in WGS84 (on the vehicle)."""

    start: tuple[float, float] | None = param(
        None, ge=-MAX_ROW_LENGTH_M, le=MAX_ROW_LENGTH_M, doc="(s, d) row frame, metres"
    )
    end: tuple[float, float] | None = param(None, ge=-MAX_ROW_LENGTH_M, le=MAX_ROW_LENGTH_M)
    start_wgs84: tuple[float, float] | None = param(None, ge=-180, le=180, doc="(lat_deg, lon_deg)")
    end_wgs84: tuple[float, float] | None = param(None, ge=-180, le=180)

    def __post_init__(self) -> None:
        for key in ("start", "end"):
            a, b = getattr(self, key), getattr(self, key + "_wgs84")
            if (a is None) == (b is None):
                raise ValueError(f"{key}: give exactly one of {key} and {key}_wgs84")
        for key in ("start_wgs84", "end_wgs84"):
            v = getattr(self, key)
            if v is not None and not (-90 <= v[0] <= 90 and -180 <= v[1] <= 180):
                raise ValueError(f"{key}: must be [lat -90..90, lon -180..180] (got {list(v)})")


@dataclass(frozen=True, slots=True)
class MissionConfig:
    """Row passes driven in turn (row frame of the world section's row)."""

    passes: tuple[RowPass, ...] = param(
        default_factory=lambda: (RowPass(start=(0.0, 0.0), end=(20.0, 0.0)),),
        min_items=1,
        max_items=1000,
    )
    row_width_m: float = param(4.0, gt=0.5, le=20)
    blade: bool = param(True, doc="mow while driving (the blade interlock still applies)")
    autostart: bool = param(
        False,
        doc="the vehicle starts the mission by itself when it comes up, never after an "
        "unclean end (crash, kill, watchdog, fault); else it waits IDLE for a start",
    )
    on_complete: str = param(
        "idle",
        choices=("idle", "end"),
        doc="after the last pass: idle (wait for the next start) or end (the service exits 0)",
    )
    state_dir: str = param(
        "/var/lib/mower-ctl",
        doc="where the vehicle notes that a run is under way (the unit's StateDirectory)",
    )
    # a block from a map (mower_ctl/mission, docs/missions.md)
    cut_width_m: float = param(0.6, gt=0.1, le=3, doc="the width the blade cuts")
    overlap_m: float = param(0.1, ge=0, le=1, doc="adjacent passes overlap by this")
    trunk_clearance_m: float = param(
        0.5, ge=0.1, le=3, doc="the mowable part of a lane ends this far from a trunk line"
    )
    edge_overlap_m: float = param(
        0.1,
        ge=0,
        le=1,
        doc="the outer passes cut this far past the mowable edge (towards the trunks): "
        "margin for the lateral tracking error",
    )
    turn_radius_m: float = param(0.8, gt=0.05, le=10, doc="the smallest turning radius")
    turn_speed_mps: float = param(0.4, ge=0.05, le=3, doc="speed of the centre in a turn")
    inner_wheel_min_mps: float = param(
        0.05, ge=0, le=3, doc="a planned turn keeps the inner wheel at least this fast forward"
    )
    allow_pivot: bool = param(False, doc="turn in place where the next pass is close (tears turf)")
    turn_clearance_m: float = param(
        0.15, ge=0, le=3, doc="a turn keeps the outline this far from trunks, fence, keep-outs"
    )
    align_lateral_m: float = param(
        0.2, gt=0, le=2, doc="a turn hands over to the lane within this of the pass line"
    )
    align_heading_deg: float = param(10.0, gt=0, le=45, doc="and within this of its heading")
    outline: Outline = param(default_factory=Outline, doc="the body the turns keep clear")
    pass_overrun_m: float = param(
        0.3,
        ge=0,
        le=3,
        doc="a block's pass runs this far past both lane ends (it ends within "
        "control.goal_tolerance_m): the blade covers the lane to its ends",
    )
    row_end_tolerance_m: float = param(
        0.5,
        gt=0,
        le=5,
        doc="a block's pass ends where the map says; the LiDAR's last trunks must agree "
        "within this, else the robot stops (row_end_mismatch)",
    )
    gap_report_m: float = param(0.2, gt=0, le=5, doc="unmowed gaps this wide or wider are listed")
    touch_up_min_band_m: float = param(
        0.1,
        ge=0,
        le=5,
        doc="a pass that swerved round an obstacle so far that the band beside it left "
        "unmowed (the swerve less overlap_m) is this wide or wider is followed by a touch-up "
        "round the obstacle (mission/touchup.py)",
    )
