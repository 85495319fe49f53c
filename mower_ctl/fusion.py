"""Pose EKF: wheel odometry + gyro + RTK GNSS + dual-antenna heading + IMU yaw.

Pure: messages in, :class:`Pose2D` out; no I/O, no clock (time is the messages' ``stamp_s``).

State (ENU, SI): ``[x, y, yaw, v, w, b_g, k]`` - position of the vehicle reference point,
yaw (ccw from east), speed along the body x axis, yaw rate, gyro z bias, odometry scale.

Process model (constant speed and yaw rate over a sub-step ``dt``, mid-point yaw)::

    x += v cos(yaw + w dt/2) dt,  y += v sin(yaw + w dt/2) dt,  yaw += w dt
    v, w, b_g, k: random walks (accel_noise, yaw_accel_noise, gyro_bias_walk, odo_scale_walk)

Wheel odometry and the gyro enter at their own rates as direct observations of the motion
states (``k v = v_odo``, ``w = w_odo``, ``w + b_g = gyro_z``), and the prediction integrates
them; between any two inputs the filter predicts only, and the covariance grows with the
process noise (honestly: nothing is frozen when an input stops). Absolute updates:

* GNSS position of the antenna: ``p + R(yaw) lever`` with noise from GST (floored), else by
  fix quality (``fusion.sigma_by_quality_m``; unlisted qualities, e.g. 6 dead reckoning, are
  not used). Only RTK fixed (``gst_trusted_qualities``) may claim a GST sigma below its
  quality's table value: a float solution's GST understates its error under trees.
  Fixes without a position never reach here (the NMEA codec drops quality 0).
* Dual-antenna heading: ``yaw = pi/2 - radians(heading - heading_offset)``.
* IMU yaw (absolute, magnetometer-aided): ``yaw + imu_yaw_offset``, rate-limited.
* The lane's trunk rows fitted in a scan (rowfit.py): the reference point's lateral offset in
  the lane's row frame and the yaw relative to the lane, ``[d(x, y), yaw - lane yaw]``, with
  the fit's covariance; a fit a tick or two old is carried forward by the filter's own motion.
  Where the map has the lane's trunks, the fit's trunks matched to them give the position
  along the row, ``s(x, y)``, one more update (``rows_along``); it is used only while the
  filter's own along-row sigma is below a third of the match's aliasing distance (half the
  gap between trees), so that a match cannot have picked the neighbouring tree
  (``rows_along_ambiguous`` counts the ones left out). Without it the position along the row
  stays with GNSS and odometry.

The filter's algebra is :class:`KalmanState`: the extended Kalman update in Joseph form,
the same equations as filterpy's ``ExtendedKalmanFilter.update`` (which this module used
before; tests/unit/test_fusion_core.py keeps it as the reference and compares the two on
simulated runs), without the generic call's copies, inverse and bookkeeping.

Every update passes a Mahalanobis gate (chi-square, 1 or 2 dof) first: an RTK jump or a
multipath outlier is rejected and counted in ``counters`` (``<source>_rejected``).

The gate cannot lock the filter out: when every fix has been rejected for
``fusion.gnss_reset_after_s``, the filter (not the receiver) is taken to be wrong and the
position is re-initialized from the fix (``gnss_reset``; yaw is kept, so the jump is a pure
translation), unless the map's trunks held the position along and across the row within
that time and the fix is not RTK fixed: under a canopy it is the float's multipath jump
that disagrees, not the filter (``gnss_reset_refused_trunks``). The row fits cannot be locked
out either: a float solution's error wanders over seconds, a filter that takes its fixes as
independent follows the wander and grows sure of it, and then refuses every fit of the rows
that disagrees (the missions' canopy block: 0.37 m off, sigma 0.02 m, every fit refused for
280 s). When every fit has been refused for ``fusion.rows_reset_after_s``, no RTK fixed fix
has been used meanwhile and the refused fits agree across the lane (within
``rows_reset_spread_m`` of their median, which is at most ``rows_reset_max_m``: farther is
another lane's rows), the filter's variance across the lane is opened to the median's square
and the fit's lateral offset taken (``rows_reset``). Only a run of fits on both rows, one
after another, over some of the row counts (``ROWS_RESET_*``): a robot standing still, or a
fit on one row, never moves the filter; with RTK fixed in use the fits are wrong
(``rows_reset_refused_fixed``). Every :class:`Pose2D` says so
(``reset_count``, ``reset_stamp_s``, ``reset_shift_enu_m``): the supervisor pauses the robot
over the jump, and what was mapped with the old position moves with it.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import linalg

from mower_base.messages import (
    GnssFix,
    GnssHeading,
    GnssVelocity,
    Health,
    ImuSample,
    Odometry,
    Pose2D,
)
from mower_base.scenario import Datum
from mower_ctl.config import Config
from mower_ctl.config.pose import FusionConfig, GnssConfig, ImuConfig
from mower_ctl.geo import LocalFrame, heading_deg_to_yaw_rad, wrap_pi
from mower_ctl.rowfit import RowMeasurement

IX, IY, IYAW, IV, IW, IB, IK = range(7)
N = 7
# A GST sigma above the Earth's radius locates nothing (the NMEA codec drops such a GST); a
# bound also keeps sigma**2 finite: 1e200 m raised OverflowError in the update.
GST_SIGMA_MAX_M = 6.371e6
# The row fits' escape from the gate (module text): the refused fits it judges rest on both
# rows, follow one another (a gap longer than this starts the run again: a headland, a blind
# scan), number this many at least, and were taken over this much of the row.
ROWS_RESET_MAX_GAP_S = 0.5
ROWS_RESET_MIN_FITS = 5
ROWS_RESET_MIN_TRAVEL_M = 0.3
ROWS_RESET_MAX_FITS = 300  # a run that has not travelled keeps this many (30 s of scans)
ROWS_REUSE_MIN_TRAVEL_M = 1e-3  # below this the robot stands: rows_reuse_max applies
SAME_EPOCH_S = 0.05  # a fix and a heading this close are one epoch's (GNSS at 10 Hz)
MIN_STEP_BUDGET_M = 1e-4  # an epoch's step spent: its next update moves next to nothing
# a place along a lane's rows: their origin (ENU), their bearing, the filter's s along them
_RowPlace = tuple[tuple[float, float], float, float]


_EYE = np.eye(N)
_EYE.setflags(write=False)


def _row_axes(bearing_deg: float) -> tuple[tuple[float, float], tuple[float, float]]:
    """(left, along): the unit vectors in ENU of rows of this bearing (+s clockwise from
    north): +d, the rows' left, and +s."""
    b = math.radians(bearing_deg)
    return (-math.cos(b), math.sin(b)), (math.sin(b), math.cos(b))


class KalmanState:
    """The state ``x`` ((N, 1)) and its covariance ``P`` ((N, N)), and the update.

    :meth:`correct` is the extended Kalman update with the Joseph-form covariance, the
    operations of filterpy's ``ExtendedKalmanFilter.update`` in its order (S inverted by
    scipy as there), so the numbers are the same to the bit::

        K = (P H') S^-1,  S = H (P H') + R,  x <- x + K y,
        P <- ((I - K H) P) (I - K H)' + (K R) K'

    given the innovation ``y`` (the caller gates on it). Each call binds new arrays to ``x``
    and ``P`` (an array taken from them before stays as it was)."""

    __slots__ = ("x", "P")

    def __init__(self, x: np.ndarray, P: np.ndarray) -> None:
        self.x = x
        self.P = P

    def correct(self, y: np.ndarray, H: np.ndarray, R: np.ndarray) -> None:
        dot, P = np.dot, self.P
        PHT = dot(P, H.T)
        S = dot(H, PHT) + R
        if S.shape == (1, 1):  # one quantity: S^-1 is 1 / S, the products are outer ones
            # (the same single roundings as the general matrix products below)
            K = PHT * (1.0 / S[0, 0])
            self.x = self.x + K * y[0, 0]
            ikh = _EYE - K * H
            self.P = dot(ikh, P).dot(ikh.T) + (K * R[0, 0]) * K.T
            return
        K = PHT.dot(linalg.inv(S))  # scipy's, as filterpy's: the same LU, the same bits
        self.x = self.x + dot(K, y)
        ikh = _EYE - dot(K, H)
        self.P = dot(ikh, P).dot(ikh.T) + dot(K, R).dot(K.T)


class PoseEkf:
    """``handle(msg)`` for every sensor message; ``pose(now_s)`` for the current estimate."""

    def __init__(
        self,
        datum: tuple[float, float, float],
        fusion: FusionConfig | None = None,
        gnss: GnssConfig | None = None,
        imu: ImuConfig | None = None,
    ) -> None:
        self.cfg = fusion or FusionConfig()
        self.gnss_cfg = gnss or GnssConfig()
        self.imu_cfg = imu or ImuConfig()
        self.frame = LocalFrame(*datum)
        self.lever = (self.gnss_cfg.lever_arm_x_m, self.gnss_cfg.lever_arm_y_m)
        x0 = np.zeros((N, 1))
        x0[IK, 0] = 1.0
        c = self.cfg
        P0 = np.diag(
            [
                1e6,
                1e6,
                math.pi**2,
                1.0,
                0.5**2,
                c.init_gyro_bias_sigma_radps**2,
                c.init_odo_scale_sigma**2,
            ]
        )
        self.ekf = KalmanState(x0, P0)
        self.t_s: float | None = None
        self.have_position = False
        self.have_yaw = False
        self._worse_seen = False  # the last fix was worse than trusted (or none)
        self._recover_until_s = -math.inf  # fixes (and headings) until then are step-limited
        self._recover_spent = (-math.inf, 0.0)  # (epoch stamp, metres of the step used in it)
        self._last_step_m = 0.0  # the position's correction by the last step-limited update
        self.last_gnss_s = -math.inf
        self.reset_count = 0
        self.last_reset_s: float | None = None
        self.last_reset_shift_m = (0.0, 0.0)  # the position's jump (ENU) at that reset
        self.reset_shift_sum_m = (0.0, 0.0)  # all the resets' jumps (ENU): two in one tick
        self.last_reset_why = ""  # what moved it, in words (the journal's)
        self._rejected_since_s: float | None = None  # first fix of the current rejected run
        self.last_along_s: float | None = None  # the last along-row fix from the map's trunks
        self.last_trusted_fix_s = -math.inf  # the last fix used whose sigma is trusted
        self._rows_refused: list[tuple[float, float, float]] = []  # (stamp, innovation, along)
        self._rows_used_at: _RowPlace | None = None  # where a lateral fit was last used
        self._along_used_at: _RowPlace | None = None  # and an along match
        self._untrusted_used_s: float | None = None  # when a float (or worse) fix was
        self._last_imu_yaw_s = -math.inf
        self.counters: dict[str, int] = {}

    @classmethod
    def from_config(cls, cfg: Config, datum: Datum) -> PoseEkf:
        """From the controller configuration and the scenario's ``world.datum``."""
        return cls((datum.lat_deg, datum.lon_deg, datum.alt_m), cfg.fusion, cfg.gnss, cfg.imu)

    # ------------------------------------------------------------ bookkeeping

    def _count(self, key: str) -> None:
        self.counters[key] = self.counters.get(key, 0) + 1

    @property
    def x(self) -> np.ndarray:
        return self.ekf.x[:, 0]

    @property
    def P(self) -> np.ndarray:
        return self.ekf.P

    # ------------------------------------------------------------ predict

    def predict_to(self, t_s: float) -> None:
        """Predict to ``t_s`` in sub-steps (no-op for a time in the past)."""
        if self.t_s is None:
            self.t_s = t_s
            return
        dt_total = t_s - self.t_s
        if dt_total <= 0.0:
            return
        steps = max(1, math.ceil(dt_total / self.cfg.max_predict_step_s))
        dt = dt_total / steps
        for _ in range(steps):
            self._predict(dt)
        self.t_s = t_s

    def _predict(self, dt: float) -> None:
        c = self.cfg
        x = self.ekf.x
        yaw, v, w = float(x[IYAW, 0]), float(x[IV, 0]), float(x[IW, 0])
        ym = yaw + 0.5 * w * dt
        cy, sy = math.cos(ym), math.sin(ym)
        F = np.eye(N)
        F[IX, IYAW] = -v * sy * dt
        F[IX, IV] = cy * dt
        F[IX, IW] = -v * sy * 0.5 * dt * dt
        F[IY, IYAW] = v * cy * dt
        F[IY, IV] = sy * dt
        F[IY, IW] = v * cy * 0.5 * dt * dt
        F[IYAW, IW] = dt
        x[IX, 0] += v * cy * dt
        x[IY, 0] += v * sy * dt
        x[IYAW, 0] = wrap_pi(yaw + w * dt)
        Q = np.zeros((N, N))
        # Continuous white acceleration on v and w, integrated into position and yaw.
        qa, qw = c.accel_noise_mps2**2, c.yaw_accel_noise_radps2**2
        Q[IV, IV] = qa * dt
        Q[IW, IW] = qw * dt
        Q[IYAW, IYAW] = qw * dt**3 / 3.0
        Q[IYAW, IW] = Q[IW, IYAW] = qw * dt**2 / 2.0
        q3, q2 = qa * dt**3 / 3.0, qa * dt**2 / 2.0
        qpos = c.pose_noise_m**2 * dt
        Q[IX, IX] = qpos + q3 * cy * cy
        Q[IY, IY] = qpos + q3 * sy * sy
        Q[IX, IY] = Q[IY, IX] = q3 * cy * sy
        Q[IX, IV] = Q[IV, IX] = q2 * cy
        Q[IY, IV] = Q[IV, IY] = q2 * sy
        Q[IB, IB] = c.gyro_bias_walk_radps**2 * dt
        Q[IK, IK] = c.odo_scale_walk**2 * dt
        self.ekf.P = F @ self.ekf.P @ F.T + Q

    # ------------------------------------------------------------ gated update

    def _update(
        self,
        source: str,
        z: np.ndarray,
        H: np.ndarray,
        hx: np.ndarray,
        R: np.ndarray,
        gate: float,
        angle: bool = False,
        max_step_m: float = 0.0,
        repeats: float = 1.0,
    ) -> bool:
        """Gate, then correct. ``max_step_m`` > 0: a correction that would move the position
        further is scaled down to that length, by the measurement noise R' = S / rho - H P H'
        (rho = max_step_m / the step): then K' = rho K exactly, the whole state moves rho of
        the way, and the covariance update knows it took a weaker measurement. ``repeats``
        > 1: the measurement repeats earlier ones' error (the same trunks, the same float
        wander): the gate judges it by its own noise R, the update weighs it by repeats * R."""
        y = z - hx
        if angle:
            y[0, 0] = wrap_pi(float(y[0, 0]))
        HPH = H @ self.ekf.P @ H.T
        S = HPH + R
        judged = self._mahalanobis(source, y, S)
        if judged is None:
            return False
        s_inv_y, d2 = judged
        if not (math.isfinite(d2) and d2 <= gate):
            self._count(f"{source}_rejected")
            return False
        if repeats != 1.0:
            R = repeats * R
            S = HPH + R
        if max_step_m > 0.0:
            if repeats != 1.0:
                s_inv_y = np.linalg.solve(S, y)
            PHT = self.ekf.P @ H.T
            dx = PHT @ s_inv_y  # the correction K y the update would make
            step = math.hypot(float(dx[IX, 0]), float(dx[IY, 0]))
            self._last_step_m = min(step, max_step_m)
            if step > max_step_m:
                rho = max_step_m / step
                R = S / rho - H @ PHT
                self._count(f"{source}_step_limited")
        self.ekf.correct(y, H, R)
        self.ekf.x[IYAW, 0] = wrap_pi(float(self.ekf.x[IYAW, 0]))
        self._count(f"{source}_accepted")
        return True

    def _mahalanobis(
        self, source: str, y: np.ndarray, S: np.ndarray
    ) -> tuple[np.ndarray, float] | None:
        """(S^-1 y, y' S^-1 y), or None (counted) when S is singular."""
        if S.shape == (1, 1):  # one measured quantity (most updates): no solve needed
            s00 = float(S[0, 0])
            if not s00 > 0.0:
                self._count(f"{source}_singular")
                return None
            return y / s00, float(y[0, 0]) ** 2 / s00
        try:
            s_inv_y = np.linalg.solve(S, y)
        except np.linalg.LinAlgError:
            self._count(f"{source}_singular")
            return None
        return s_inv_y, (y.T @ s_inv_y).item()

    # ------------------------------------------------------------ inputs

    def handle(self, msg: object) -> bool:
        """Route one message (unknown types are ignored); True when a fix was used."""
        if isinstance(msg, Odometry):
            self.on_odometry(msg)
        elif isinstance(msg, ImuSample):
            self.on_imu(msg)
        elif isinstance(msg, GnssFix):
            return self.on_fix(msg)
        elif isinstance(msg, GnssHeading):
            self.on_heading(msg)
        elif isinstance(msg, RowMeasurement):
            self.on_rows(msg)
        elif isinstance(msg, GnssVelocity):
            pass  # RMC/VTG speed and course are useless at mowing speed
        return False

    def on_odometry(self, m: Odometry) -> None:
        self.predict_to(m.stamp_s)
        # the drives' measured speed and yaw rate (drivers.odometry): counts over the host's
        # receive-time gaps jitter with the host and made the gate refuse RTK fixes
        speed, rate = m.speed_mps, m.yaw_rate_radps
        if not (math.isfinite(speed) and math.isfinite(rate)):
            self._count("odometry_invalid")
            return
        c = self.cfg
        x = self.x
        k, v = float(x[IK]), float(x[IV])
        H = np.zeros((1, N))
        H[0, IV], H[0, IK] = k, v
        self._update(
            "odometry_speed",
            np.array([[speed]]),
            H,
            np.array([[k * v]]),
            np.array([[c.odo_speed_sigma_mps**2]]),
            c.gate_chi2_1dof,
        )
        H = np.zeros((1, N))
        H[0, IW] = 1.0
        self._update(
            "odometry_yaw_rate",
            np.array([[rate]]),
            H,
            np.array([[float(self.x[IW])]]),
            np.array([[c.odo_yaw_rate_sigma_radps**2]]),
            c.gate_chi2_1dof,
        )

    def on_imu(self, m: ImuSample) -> None:
        self.predict_to(m.stamp_s)
        ic = self.imu_cfg
        gz = m.gyro_radps[2]
        if ic.use_gyro and math.isfinite(gz):
            H = np.zeros((1, N))
            H[0, IW] = H[0, IB] = 1.0
            x = self.x
            self._update(
                "gyro",
                np.array([[gz]]),
                H,
                np.array([[float(x[IW] + x[IB])]]),
                np.array([[ic.gyro_sigma_radps**2]]),
                self.cfg.gate_chi2_1dof,
            )
        yaw = m.rpy_rad[2]
        if (
            ic.use_yaw
            and math.isfinite(yaw)
            and m.stamp_s - self._last_imu_yaw_s >= ic.yaw_update_period_s
        ):
            self._last_imu_yaw_s = m.stamp_s
            self._yaw_update(
                "imu_yaw",
                wrap_pi(yaw - math.radians(ic.yaw_offset_deg)),
                math.radians(ic.yaw_sigma_deg),
            )

    def on_heading(self, m: GnssHeading) -> None:
        if not self.gnss_cfg.use_heading:
            return
        if not m.valid or not math.isfinite(m.heading_deg):
            self._count("heading_invalid")
            return
        self.predict_to(m.stamp_s)
        yaw = heading_deg_to_yaw_rad(m.heading_deg - self.gnss_cfg.heading_offset_deg)
        step = self._recover_budget_m(m.stamp_s)
        if self._yaw_update("heading", yaw, math.radians(self.gnss_cfg.heading_sigma_deg), step):
            self._recover_spend(m.stamp_s, step)

    def _recover_budget_m(self, stamp_s: float) -> float:
        """What is left of fixed_return_max_step_m for this epoch's updates in the window
        after RTK fixed returns (``_note_recovery``): a heading's correction moves the position
        too (through its covariance with the yaw, broad after a float), and the fix and the
        heading of one epoch share the step. 0 (no limit) outside the window or with the
        limit off."""
        limit = self.cfg.fixed_return_max_step_m
        if limit <= 0.0 or stamp_s > self._recover_until_s:
            return 0.0
        t, spent = self._recover_spent
        left = limit - spent if abs(stamp_s - t) < SAME_EPOCH_S else limit
        return max(left, MIN_STEP_BUDGET_M)

    def _recover_spend(self, stamp_s: float, budget_m: float) -> None:
        """The update given ``budget_m`` (> 0) moved the position ``_last_step_m``: spent."""
        if budget_m <= 0.0:
            return
        t, spent = self._recover_spent
        spent = spent if abs(stamp_s - t) < SAME_EPOCH_S else 0.0
        self._recover_spent = (stamp_s, spent + self._last_step_m)

    def _yaw_update(self, source: str, yaw: float, sigma: float, max_step_m: float = 0.0) -> bool:
        if not self.have_yaw:
            self.ekf.x[IYAW, 0] = yaw
            P = self.ekf.P
            P[IYAW, :] = 0.0
            P[:, IYAW] = 0.0
            P[IYAW, IYAW] = sigma**2
            self.have_yaw = True
            self._count(f"{source}_init")
            return False
        H = np.zeros((1, N))
        H[0, IYAW] = 1.0
        return self._update(
            source,
            np.array([[yaw]]),
            H,
            np.array([[float(self.x[IYAW])]]),
            np.array([[sigma**2]]),
            self.cfg.gate_chi2_1dof,
            angle=True,
            max_step_m=max_step_m,
        )

    def on_rows(self, m: RowMeasurement) -> bool:
        """Use one row fit (see the module text); True when it passed the gate."""
        if not (self.have_position and self.have_yaw):
            self._count("rows_unusable")  # it says where in the lane, not where on Earth
            return False
        self.predict_to(m.stamp_s)
        x = self.x
        lag = max(0.0, (self.t_s or m.stamp_s) - m.stamp_s)
        v, w = float(x[IV]), float(x[IW])
        psi = m.fit.heading_rad + w * lag
        lateral = m.fit.lateral_m + v * math.sin(m.fit.heading_rad + 0.5 * w * lag) * lag
        (lx, ly), (ux, uy) = _row_axes(m.rows.bearing_deg)
        ox, oy = m.rows.origin_enu_m
        H = np.zeros((2, N))
        H[0, IX], H[0, IY] = lx, ly
        H[1, IYAW] = 1.0
        rel_yaw = wrap_pi(float(x[IYAW]) - m.rows.yaw_rad)
        hx = np.array([[(float(x[IX]) - ox) * lx + (float(x[IY]) - oy) * ly], [rel_yaw]])
        z = np.array([[lateral], [rel_yaw + wrap_pi(psi - rel_yaw)]])  # no wrap across pi
        along = (float(x[IX]) - ox) * ux + (float(x[IY]) - oy) * uy
        cov = np.array(m.fit.cov, dtype=float)
        here = (m.rows.origin_enu_m, m.rows.bearing_deg, along)
        reuse = self._rows_reuse(m, here, self._rows_used_at)
        used = self._update("rows", z, H, hx, cov, self.cfg.gate_chi2_2dof, repeats=reuse)
        if used:
            self._rows_refused.clear()
        elif self._rows_locked_out(m, float(z[0, 0] - hx[0, 0]), along):
            self._reopen_across(H[:1], hx[:1], z[:1], cov[:1, :1])
            used = True
        if used:
            self._rows_used_at = here
        if m.along is not None:
            if self._on_along(m, lag, self._rows_reuse(m, here, self._along_used_at)):
                self._along_used_at = here
        return used

    def _rows_reuse(self, m: RowMeasurement, here: _RowPlace, last: _RowPlace | None) -> float:
        """How many times over this fit's trunks have been fused already: its spread over the
        travel along the row from ``last`` (where the lateral fit, or the along match, was
        last used) to ``here``, at least 1, at most ``rows_reuse_max`` (see FusionConfig); 1
        for the first of a lane and after a position reset."""
        cap = self.cfg.rows_reuse_max
        if cap <= 1.0 or last is None or last[:2] != here[:2]:
            return 1.0
        travel = abs(here[2] - last[2])
        share = max(travel, ROWS_REUSE_MIN_TRAVEL_M) / max(m.fit.spread_m, 1e-9)
        return min(cap, max(1.0, 1.0 / share))

    def _rows_locked_out(self, m: RowMeasurement, lateral_m: float, along_m: float) -> bool:
        """One more refused fit (its innovation across the lane, the filter's place along
        it); True when the refused run says the filter is wrong across the lane (see the
        module text). The run counts fits on both rows only, ROWS_RESET_MAX_GAP_S apart at
        most, and judges once it holds ROWS_RESET_MIN_FITS of them over ROWS_RESET_MIN_TRAVEL_M
        along the row (a robot standing still sees one scene again and again)."""
        c = self.cfg
        if c.rows_reset_after_s <= 0.0:
            return False
        fit, stamp_s, run = m.fit, m.stamp_s, self._rows_refused
        if fit.trunks_left < 2 or fit.trunks_right < 2:
            return False
        if run and stamp_s - run[-1][0] > ROWS_RESET_MAX_GAP_S:
            run.clear()
        run.append((stamp_s, lateral_m, along_m))
        if stamp_s - run[0][0] < c.rows_reset_after_s or len(run) < ROWS_RESET_MIN_FITS:
            return False
        if self.last_trusted_fix_s >= run[0][0]:
            self._count("rows_reset_refused_fixed")
            run.clear()
            return False
        s_m = [a for _, _, a in run]
        if max(s_m) - min(s_m) < ROWS_RESET_MIN_TRAVEL_M:  # the run grows until it has
            if len(run) > ROWS_RESET_MAX_FITS:  # travelled (a slowed robot: seconds)
                run.pop(0)
            return False
        ys = np.array([y for _, y, _ in run])
        median = float(np.median(ys))
        if np.abs(ys - median).max() > c.rows_reset_spread_m or abs(median) > c.rows_reset_max_m:
            run.pop(0)  # the run goes on; its oldest fit leaves the judgement
            return False
        return True

    def _reopen_across(self, H: np.ndarray, hx: np.ndarray, z: np.ndarray, R: np.ndarray) -> None:
        """The refused run's verdict: the variance across the lane opened by the median
        innovation's square (the filter honestly unsure there), then this fit's lateral offset
        taken (its heading is not forced); a position reset as a GNSS reset is (the
        supervisor pauses over the jump)."""
        ys = np.array([y for _, y, _ in self._rows_refused])
        median = float(np.median(ys))
        self._rows_refused.clear()
        u = H[0].reshape(N, 1)  # across the lane, in the state's x and y
        P = self.ekf.P
        P += (median * median + float(ys.var())) * (u @ u.T)
        old_x, old_y = float(self.x[IX]), float(self.x[IY])
        if not self._update("rows", z, H, hx, R, math.inf):
            return
        self._count("rows_reset")
        self._note_reset(
            self.t_s,
            (float(self.x[IX]) - old_x, float(self.x[IY]) - old_y),
            f"onto the trunk rows after {self.cfg.rows_reset_after_s:.1f} s of refused fits",
        )

    def _note_reset(self, stamp_s: float | None, shift_m: tuple[float, float], why: str) -> None:
        """A position reset: counted, its jump (ENU) kept and added up, its cause in words."""
        self.reset_count += 1
        self.last_reset_s = stamp_s
        self.last_reset_shift_m = shift_m
        sx, sy = self.reset_shift_sum_m
        self.reset_shift_sum_m = (sx + shift_m[0], sy + shift_m[1])
        self.last_reset_why = why

    def _on_along(self, m: RowMeasurement, lag_s: float, reuse: float) -> bool:
        """The position along the lane from the map's trunks (see the module text), its
        variance scaled by ``reuse`` as the fit's."""
        a = m.along
        _, (ux, uy) = _row_axes(m.rows.bearing_deg)
        if not 3.0 * self._sigma_towards((ux, uy)) < a.alias_m:  # a NaN is ambiguous too
            self._count("rows_along_ambiguous")
            return False
        x = self.x
        v = float(x[IV])
        rel = m.fit.heading_rad + 0.5 * float(x[IW]) * lag_s
        s_now = a.s_m + v * math.cos(rel) * lag_s
        ox, oy = m.rows.origin_enu_m
        H = np.zeros((1, N))
        H[0, IX], H[0, IY] = ux, uy
        hx = np.array([[(float(x[IX]) - ox) * ux + (float(x[IY]) - oy) * uy]])
        R = np.array([[a.sigma_m**2]])
        if self._update("rows_along", np.array([[s_now]]), H, hx, R, self.cfg.gate_chi2_1dof,
                        repeats=reuse):  # fmt: skip
            self.last_along_s = m.stamp_s
            return True
        return False

    def fix_sigmas(self, m: GnssFix) -> tuple[float, float] | None:
        """(sigma east, sigma north) for a fix, or None when its quality is not used.

        Only qualities listed in ``sigma_by_quality_m`` are used; GST sigmas, when present,
        replace the table's value (floored at ``gst_sigma_floor_m``); GST sigmas that are not
        in (0, GST_SIGMA_MAX_M] make the fix unusable."""
        s = self.cfg.sigma_by_quality_m.get(int(m.quality))
        if s is None:
            return None
        floor = self.cfg.gst_sigma_floor_m
        if int(m.quality) not in self.cfg.gst_trusted_qualities:
            floor = max(floor, s)  # GST may say worse than the table, never better
        if math.isfinite(m.sigma_lat_m) and math.isfinite(m.sigma_lon_m):
            if not all(0.0 < v <= GST_SIGMA_MAX_M for v in (m.sigma_lat_m, m.sigma_lon_m)):
                return None
            return max(m.sigma_lon_m, floor), max(m.sigma_lat_m, floor)
        return s, s

    def _note_recovery(self, m: GnssFix) -> None:
        """A trusted fix (RTK fixed) after a worse one (float, single, no fix) opens the
        window in which fixes and headings are step-limited (``_recover_budget_m``)."""
        trusted = int(m.quality) in self.cfg.gst_trusted_qualities
        if trusted and self._worse_seen and self.have_position:
            self._recover_until_s = m.stamp_s + self.cfg.fixed_return_window_s
        self._worse_seen = not trusted

    def on_fix(self, m: GnssFix) -> bool:
        """Use one fix; True when it updated (or re-initialized) the position."""
        self._note_recovery(m)
        sig = self.fix_sigmas(m)
        if sig is None or m.quality <= 0:
            self._count("gnss_unusable")
            return False
        if not (math.isfinite(m.lat_deg) and math.isfinite(m.lon_deg)):
            self._count("gnss_unusable")
            return False
        self.predict_to(m.stamp_s)
        alt = m.alt_m if math.isfinite(m.alt_m) else self.frame.h0_m
        e, n, _u = self.frame.to_enu(m.lat_deg, m.lon_deg, alt)
        x = self.x
        yaw = float(x[IYAW])
        cy, sy = math.cos(yaw), math.sin(yaw)
        lx, ly = self.lever
        ax = lx * cy - ly * sy  # lever arm rotated into ENU
        ay = lx * sy + ly * cy
        if not self.have_position:
            self._set_position(m, e - ax, n - ay, sig, "gnss_init")
            return True
        H = np.zeros((2, N))
        H[0, IX] = H[1, IY] = 1.0
        H[0, IYAW] = -ay
        H[1, IYAW] = ax
        hx = np.array([[float(x[IX]) + ax], [float(x[IY]) + ay]])
        trusted = int(m.quality) in self.cfg.gst_trusted_qualities
        R = np.diag([sig[0] ** 2, sig[1] ** 2])
        reuse = 1.0 if trusted else self._untrusted_reuse(m)
        step = self._recover_budget_m(m.stamp_s)  # 0 outside the window
        if self._update(
            "gnss", np.array([[e], [n]]), H, hx, R, self.cfg.gate_chi2_2dof,
            max_step_m=step, repeats=reuse,
        ):  # fmt: skip
            self._recover_spend(m.stamp_s, step)
            self.last_gnss_s = m.stamp_s
            self._rejected_since_s = None
            if trusted:
                self.last_trusted_fix_s = m.stamp_s
            else:
                self._untrusted_used_s = m.stamp_s
            return True
        if self._rejected_since_s is None:
            self._rejected_since_s = m.stamp_s
        reset_after = self.cfg.gnss_reset_after_s
        if reset_after > 0.0 and m.stamp_s - self._rejected_since_s >= reset_after:
            if self._anchored(m, reset_after):
                self._count("gnss_reset_refused_trunks")
                self._rejected_since_s = m.stamp_s
                return False
            old_x, old_y = float(x[IX]), float(x[IY])
            self._set_position(m, e - ax, n - ay, sig, "gnss_reset")
            self._note_reset(
                m.stamp_s,
                (e - ax - old_x, n - ay - old_y),
                f"from GNSS after {reset_after:.1f} s of rejected fixes",
            )
            return True
        return False

    def _untrusted_reuse(self, m: GnssFix) -> float:
        """``untrusted_correlation_s`` over the time since the last untrusted fix used."""
        corr_s = self.cfg.untrusted_correlation_s
        if corr_s <= 0.0 or self._untrusted_used_s is None:
            return 1.0
        return max(1.0, corr_s / max(m.stamp_s - self._untrusted_used_s, 1e-3))

    def _anchored(self, m: GnssFix, window_s: float) -> bool:
        """The map's trunks held both axes within ``window_s`` and the fix is not one whose
        sigma can be trusted (RTK fixed): then the fix is wrong, not the filter."""
        t = self.last_along_s
        return (
            t is not None
            and m.stamp_s - t <= window_s
            and int(m.quality) not in self.cfg.gst_trusted_qualities
        )

    def _set_position(
        self, m: GnssFix, x_m: float, y_m: float, sig: tuple[float, float], counter: str
    ) -> None:
        """Position from one fix alone: its cross-covariances forgotten, its own variance."""
        P = self.ekf.P
        self.ekf.x[IX, 0] = x_m
        self.ekf.x[IY, 0] = y_m
        P[IX, :] = P[IY, :] = 0.0
        P[:, IX] = P[:, IY] = 0.0
        lx, ly = self.lever
        lever_var = 0.0 if self.have_yaw else lx * lx + ly * ly
        P[IX, IX] = sig[0] ** 2 + lever_var
        P[IY, IY] = sig[1] ** 2 + lever_var
        self.have_position = True
        self.last_gnss_s = m.stamp_s
        self._rejected_since_s = None
        # what was fused before is forgotten: the next fit counts whole, the next untrusted
        # fix counts as this one's repetition
        self._rows_used_at = self._along_used_at = None
        if int(m.quality) not in self.cfg.gst_trusted_qualities:
            self._untrusted_used_s = m.stamp_s
        self._count(counter)

    # ------------------------------------------------------------ output

    def pose(self, now_s: float | None = None) -> Pose2D:
        """The estimate at ``now_s`` (predicting to it), with its uncertainty."""
        if now_s is not None:
            self.predict_to(now_s)
        t = self.t_s if self.t_s is not None else (now_s or 0.0)
        x = self.x
        P = self.ekf.P
        sigma_xy = math.inf
        if self.have_position and np.isfinite(P[:2, :2]).all():  # a NaN never reads as sure
            sigma_xy = math.sqrt(max(0.0, float(np.linalg.eigvalsh(P[:2, :2])[-1])))
        sigma_yaw = math.sqrt(max(0.0, float(P[IYAW, IYAW]))) if self.have_yaw else math.inf
        return Pose2D(
            stamp_s=t,
            x_m=float(x[IX]),
            y_m=float(x[IY]),
            yaw_rad=float(x[IYAW]),
            speed_mps=float(x[IV]),
            yaw_rate_radps=float(x[IW]),
            sigma_xy_m=sigma_xy,
            sigma_yaw_rad=sigma_yaw,
            gnss_age_s=t - self.last_gnss_s,
            reset_count=self.reset_count,
            reset_stamp_s=self.last_reset_s,
            reset_shift_enu_m=self.last_reset_shift_m,
        )

    def sigma_across_m(self, bearing_deg: float) -> float:
        """The position's sigma across rows of this bearing (+s clockwise from north)."""
        return self._sigma_towards(_row_axes(bearing_deg)[0]) if self.have_position else math.inf

    def _sigma_towards(self, u: tuple[float, float]) -> float:
        """The position's sigma along the ENU unit vector ``u``; infinite when the covariance
        is not finite (max(0.0, nan) would read as sure)."""
        P, (ux, uy) = self.ekf.P, u
        var = float(ux * ux * P[IX, IX] + 2.0 * ux * uy * P[IX, IY] + uy * uy * P[IY, IY])
        return math.sqrt(max(0.0, var)) if math.isfinite(var) else math.inf

    @property
    def gyro_bias_radps(self) -> float:
        return float(self.x[IB])

    @property
    def odo_scale(self) -> float:
        return float(self.x[IK])

    def health(self) -> Health:
        ok = self.have_position and self.have_yaw
        return Health(
            name="fusion",
            ok=ok,
            counters=dict(self.counters),
            detail="ok" if ok else "waiting for a first GNSS fix and heading",
        )
