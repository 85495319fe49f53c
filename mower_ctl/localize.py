"""The pose stage: what the drivers gave this tick -> the fused pose (:class:`Localized`).

It owns the filter (fusion.py) and remembers what the supervisor judges freshness by: the
newest fix the filter used, the newest IMU sample, the newest measurement of any kind (a row
fit of the last tick's scan among them). A
position jump of the filter (a GNSS re-initialization) arrives on the pose itself
(``Pose2D.reset_count``); this stage turns it into the row frame's shift for the stages that
keep things in that frame.
"""

from __future__ import annotations

import logging
import math

from mower_base.messages import GnssFix, ImuSample
from mower_ctl.frame import Drained, Localized
from mower_ctl.fusion import PoseEkf
from mower_ctl.geo import RowFrame
from mower_ctl.rowfit import RowMeasurement

log = logging.getLogger(__name__)


class Localizer:
    def __init__(self, ekf: PoseEkf, rows: RowFrame):
        self.ekf = ekf
        self.rows = rows
        self._last_fix: GnssFix | None = None
        self._last_used_fix: GnssFix | None = None
        self._imu_last_s: float | None = None
        self._pose_update_s: float | None = None
        self._roll_pitch = (0.0, 0.0)
        self._resets_seen = 0
        self._shift_seen_m = (0.0, 0.0)  # the filter's reset_shift_sum_m at the last tick
        # (scan time, lateral sigma, the rows' bearing) of the newest fit the filter took
        self._rows_used: tuple[float, float, float] | None = None

    def update(self, d: Drained, now: float, rows: RowMeasurement | None = None) -> Localized:
        """``rows``: the lane's trunk rows fitted in the last tick's scan (sight stage)."""
        ekf = self.ekf
        fused = False
        if rows is not None:
            if ekf.on_rows(rows):
                self._rows_used = (rows.stamp_s, rows.fit.lateral_sigma_m, rows.rows.bearing_deg)
            fused = True
        for msg in d.gnss:
            used = ekf.handle(msg)
            if isinstance(msg, GnssFix):
                self._last_fix = msg
                if used:  # a fix the gate refuses is no better than none for safety
                    self._last_used_fix = msg
            fused = True
        for sample in d.imu:
            self._imu_last_s = sample.stamp_s
            if isinstance(sample, ImuSample) and math.isfinite(sample.rpy_rad[0]):
                self._roll_pitch = (sample.rpy_rad[0], sample.rpy_rad[1])
            ekf.handle(sample)
            fused = True
        if d.odometry is not None:
            ekf.handle(d.odometry)
            fused = True
        if fused:  # the fused pose is as fresh as its newest measurement
            self._pose_update_s = now
        pose = ekf.pose(now)
        shift = shift_enu = None
        if pose.reset_count != self._resets_seen:  # every reset since the last tick, summed
            n = pose.reset_count - self._resets_seen
            self._resets_seen = pose.reset_count
            (sx, sy), (seen_x, seen_y) = ekf.reset_shift_sum_m, self._shift_seen_m
            self._shift_seen_m = ekf.reset_shift_sum_m
            shift_enu = (sx - seen_x, sy - seen_y)
            s0, d0 = self.rows.to_row(0.0, 0.0)
            s1, d1 = self.rows.to_row(*shift_enu)
            shift = (s1 - s0, d1 - d0)
            log.warning(
                "pose re-initialized %s: moved %.2f m%s",
                ekf.last_reset_why,
                math.hypot(*shift_enu),
                f" ({n} resets)" if n > 1 else "",
            )
        used = self._rows_used
        return Localized(
            pose=pose,
            last_fix=self._last_fix,
            last_used_fix=self._last_used_fix,
            imu_last_s=self._imu_last_s,
            pose_update_s=self._pose_update_s,
            roll_pitch_rad=self._roll_pitch,
            reset_shift_row_m=shift,
            reset_shift_enu_m=shift_enu,
            rows_used_s=used[0] if used else None,
            rows_lateral_sigma_m=used[1] if used else math.inf,
            sigma_across_rows_m=ekf.sigma_across_m(used[2]) if used else math.inf,
        )
