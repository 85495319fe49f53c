"""The safety stage: the supervisor's inputs from this tick's products, its decision, the gate.

Everything the supervisor (safety.py) looks at comes from the frame: the sensors' freshness
(localize, sight), the drives' health, the obstacle memory's people against the path the
robot would take (people.py), the intrusion monitor. An operator's fault reset waits here
until the drives agree (their faults cleared, heartbeats back) or its time runs out; its
outcome comes out on the product (``Guarded.reset_outcome``) in the tick it is known.
"""

from __future__ import annotations

import logging
import math

from drivers.ntrip_config import NtripConfig
from mower_base.messages import DrivesHealth
from mower_ctl.config import Config
from mower_ctl.config.control import SafetyConfig
from mower_ctl.frame import Guarded, Localized, Seen, Tracking
from mower_ctl.geo import RowFrame, enu_to_vehicle_xy
from mower_ctl.navigate import reference_vehicle
from mower_ctl.people import NOBODY, PeopleCheck, check_people
from mower_ctl.safety import STOPPED_SPEED_MPS, Inputs, State, Supervisor, gate

log = logging.getLogger(__name__)

RESET_WAIT_S = 2.0  # an operator's reset waits this long for the drives to clear their fault


def corrections_stale(age_s: float | None, ntrip: NtripConfig) -> bool:
    """RTK corrections older than ``ntrip.max_correction_age_s`` (never without a client)."""
    return age_s is not None and not age_s <= ntrip.max_correction_age_s


def lane_held(now: float, loc: Localized, safety: SafetyConfig) -> bool:
    """The pose filter took a good row fit recently (SafetyConfig.lane_hold_*)."""
    t = loc.rows_used_s
    return (
        t is not None
        and now - t <= safety.lane_hold_fit_age_s
        and loc.rows_lateral_sigma_m <= safety.lane_hold_lateral_sigma_m
    )


def drive_words(health: DrivesHealth | None) -> tuple[tuple[str, ...], float]:
    """(each faulty or dropped-out drive in words, the oldest heartbeat's age; inf if lost)."""
    nodes = health.nodes if health is not None else ()
    faults = tuple(
        f"drive node {n.node_id}: "
        + ("fault" if n.fault else n.dropout_reason)
        + (f" ({n.last_emcy_name})" if n.last_emcy_name else "")
        for n in nodes
        if n.fault or n.dropped_out  # a drive that stopped by itself is not running
    )
    age = max((n.heartbeat_age_s for n in nodes), default=math.inf)
    if any(n.heartbeat_lost for n in nodes):
        age = math.inf
    return faults, age


class Guard:
    def __init__(self, cfg: Config, rows: RowFrame, autostart: bool = False):
        self.cfg = cfg
        self.rows = rows
        self.supervisor = Supervisor(
            cfg.safety, blade_enabled=cfg.mission.blade, autostart=autostart
        )
        self._reset_until_s: float | None = None
        self._last_xy: tuple[float, float, int] | None = None  # the pose's, and its resets

    def ask_reset(self, now: float) -> bool:
        """The operator's reset: leave FAULT once the drives agree (within RESET_WAIT_S)."""
        if self.supervisor.state is not State.FAULT:
            return False
        self._reset_until_s = now + RESET_WAIT_S
        return True

    def update(
        self,
        now: float,
        loc: Localized,
        seen: Seen,
        tracking: Tracking,
        drives: DrivesHealth | None,
        drives_enabled: bool,
        lidar_flooded: bool,
        operator_link_lost: bool = False,
        correction_age_s: float | None = None,
    ) -> Guarded:
        c, sup = self.cfg, self.supervisor
        if seen.zone_points is not None:  # per scan: points in the stop and slow zones
            sup.zones(*seen.zone_points)
        people = self._people(loc, seen, tracking)
        faults, hb_age = drive_words(drives)
        fix, pose = loc.last_used_fix, loc.pose
        fresh_fix = fix is not None and now - fix.stamp_s <= c.gnss.stale_after_s
        inputs = Inputs(
            now_s=now,
            lidar_last_s=seen.lidar_last_s,
            imu_last_s=loc.imu_last_s,
            pose_last_s=loc.pose_update_s,
            gnss_quality=fix.quality if fresh_fix else 0,
            gnss_last_used_s=fix.stamp_s if fix is not None else None,
            pose_reset_s=pose.reset_stamp_s,
            pose_sigma_xy_m=pose.sigma_xy_m,
            pose_sigma_across_m=loc.sigma_across_rows_m,
            drives_enabled=drives_enabled,
            drive_heartbeat_age_s=hb_age,
            drive_faults=faults,
            intrusion=seen.intrusion,
            lidar_blind_last_s=seen.lidar_blind_last_s,
            lidar_flooded=lidar_flooded,
            person_ahead=people.ahead,
            person_near_blade=people.near_blade,
            standing=abs(pose.speed_mps) < STOPPED_SPEED_MPS,
            operator_link_lost=operator_link_lost,
            corrections_stale=corrections_stale(correction_age_s, c.ntrip),
            lane_held=lane_held(now, loc, c.safety),
            path_blocked=tracking.blocked,
            travelled_m=self._travelled_m(pose),
            turning=tracking.turning,
        )
        outcome: tuple[bool, str] | None = None
        if self._reset_until_s is not None:  # an operator's reset, once the drives agree
            if not faults and hb_age < math.inf:
                sup.reset()
                outcome = (True, "fault cleared")
                self._reset_until_s = None
            elif now > self._reset_until_s:
                remains = ", ".join(faults) or "drive heartbeat lost"
                log.error("fault reset refused: %s", remains)
                outcome = (False, f"fault remains: {remains}")
                self._reset_until_s = None
        d = sup.update(inputs)
        left, right = tracking.wanted_mps
        gated = gate(left, right, d, c.control.max_wheel_mps)
        return Guarded(inputs, people, d, gated, reset_outcome=outcome)

    def _travelled_m(self, pose) -> float:
        """The fused pose's distance since the last tick; 0 over a position reset (a jump is
        no travel) and without a position."""
        last, self._last_xy = self._last_xy, None
        if not (math.isfinite(pose.x_m) and math.isfinite(pose.y_m)):
            return 0.0
        self._last_xy = (pose.x_m, pose.y_m, pose.reset_count)
        if last is None or last[2] != pose.reset_count:
            return 0.0
        return math.hypot(pose.x_m - last[0], pose.y_m - last[1])

    def _people(self, loc: Localized, seen: Seen, tracking: Tracking) -> PeopleCheck:
        """People of the obstacle memory against the path the robot would take now."""
        if not len(seen.obstacles_sd) or not seen.persons.any():
            return NOBODY
        pose = loc.pose
        xy = enu_to_vehicle_xy(
            self.rows.to_enu_array(seen.obstacles_sd[seen.persons]),
            pose.x_m,
            pose.y_m,
            pose.yaw_rad,
        )
        return check_people(
            xy,
            seen.radii_m[seen.persons],
            reference_vehicle(tracking.reference_sd, pose, self.rows),
            self.cfg.safety,
            self.cfg.control.half_width_m,
        )
