"""Simulated RTK GNSS receiver: NMEA at 10 Hz from the true state, written to a pty.

Per epoch (in this order): GST, GGA, RMC, then HDT, THS or ``$KSXT`` (dual-antenna heading). The
antenna position is the vehicle reference point plus the lever arm rotated by the true yaw;
WGS84 comes from pymap3d directly (the simulator never imports the controller's geo code).

Noise per fix mode (``SIGMA_BY_MODE``): white noise plus a first-order Gauss-Markov error
(time constant ``gm_tau_s``), which is how RTK errors look: small and slowly wandering.
Degradations are scheduled intervals: ``rtk_float``, ``single``, ``no_fix`` (quality 0 GGA with
empty position), ``silent`` (nothing on the wire), ``implausible`` (RTK fixed with fields no
receiver can mean: altitude 1e12 m, -5 satellites, HDOP -3, age -1 s, NaN speed, a VTG course
of 947291.5 deg), and position jumps (an offset, as after a wrong ambiguity fix) that the
receiver still reports as RTK fixed.

Corrections (``GnssSimParams.corrections``, a :class:`CorrectionsModel`; None: the receiver is
in ``mode`` whatever it is sent): the receiver reads RTCM 3 from its port (what the driver
writes on the pty), checks each frame's CRC (drivers/rtcm3.py) and degrades as a real one
does when the good frames stop: RTK fixed while they are fresh, float once they are older than
``rtk_float_after_s``, DGPS after ``dgps_after_s``, single after ``single_after_s``; when they
come back it is float for ``refix_s`` (the ambiguities solved again), then fixed. It starts as
a receiver that has converged before the run: corrections of age 0 at t = 0. A scheduled
degradation's mode wins over the corrections' mode.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pymap3d

from drivers.nmea import (
    frame,
    render_gga,
    render_gst,
    render_hdt,
    render_ksxt,
    render_rmc,
    render_ths,
)
from drivers.rtcm3 import Rtcm3Stream
from sim_hw.canopy import CanopyFix, CanopyParams, CanopyReceiver, Crowns, obstructed_share
from sim_hw.pty_device import PtyDevice
from sim_hw.state import TrueState, emit_due

MODES = ("rtk_fixed", "rtk_float", "single", "dgps", "no_fix", "silent", "implausible")
QUALITY_BY_MODE = {
    "rtk_fixed": 4,
    "rtk_float": 5,
    "dgps": 2,
    "single": 1,
    "no_fix": 0,
    "implausible": 4,
}
# the ``implausible`` mode: RTK fixed by its word, with fields no receiver can mean (issue 14)
IMPLAUSIBLE_ALT_MSL_M = 1e12
IMPLAUSIBLE_COURSE_DEG = 947291.5
SIGMA_BY_MODE = {"rtk_fixed": 0.015, "rtk_float": 0.25, "dgps": 0.6, "single": 1.5, "no_fix": 0.0}
KSXT_POS_QUALITY = {4: 3, 5: 2, 2: 1, 1: 1, 0: 0}
# how bad a mode is: under a canopy the worse of the canopy's and the schedule's wins
BADNESS = {"rtk_fixed": 0, "rtk_float": 1, "dgps": 2, "single": 3, "no_fix": 4, "silent": 5}


@dataclass(frozen=True, slots=True)
class Degradation:
    """From ``t_start_s`` to ``t_end_s``: a mode, and/or a position offset (a jump) in ENU.
    ``mode=None`` (a jump alone) keeps whatever mode the receiver is in meanwhile."""

    t_start_s: float
    t_end_s: float
    mode: str | None = None
    offset_enu_m: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        if self.mode is not None and self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}")


@dataclass(frozen=True, slots=True)
class CorrectionsModel:
    """How the simulated receiver's fix follows the age of its RTCM corrections."""

    rtk_float_after_s: float = 10.0
    dgps_after_s: float = 30.0
    single_after_s: float = 60.0
    refix_s: float = 2.0

    def mode(self, age_s: float, fresh_for_s: float) -> str:
        if age_s <= self.rtk_float_after_s:
            return "rtk_fixed" if fresh_for_s >= self.refix_s else "rtk_float"
        if age_s <= self.dgps_after_s:
            return "rtk_float"
        return "dgps" if age_s <= self.single_after_s else "single"


@dataclass(frozen=True, slots=True)
class GnssSimParams:
    datum: tuple[float, float, float] = (36.2, 117.1, 150.0)  # lat, lon (deg), h (m)
    rate_hz: float = 10.0
    mode: str = "rtk_fixed"
    sigma_by_mode_m: dict[str, float] = field(default_factory=lambda: dict(SIGMA_BY_MODE))
    gm_fraction: float = 0.5  # share of the sigma that is slow (Gauss-Markov)
    gm_tau_s: float = 10.0
    sigma_alt_factor: float = 2.0
    heading: str = "HDT"  # HDT | THS | KSXT | none
    heading_sigma_deg: float = 0.15
    heading_offset_deg: float = 0.0  # reported = vehicle heading + offset (baseline mounting)
    lever_arm_m: tuple[float, float] = (0.0, 0.0)  # antenna in the vehicle frame (x fwd, y left)
    geoid_sep_m: float = -8.0
    utc_start_s: float = 12 * 3600.0  # UTC time of day at simulation time 0
    date_ddmmyy: str = "131226"
    talker: str = "GN"
    num_sats: int = 18
    schedule: tuple[Degradation, ...] = ()
    seed: int = 1
    corrections: CorrectionsModel | None = None  # None: no corrections needed (mode holds)
    canopy: CanopyParams | None = None  # None: open sky everywhere
    crowns: Crowns | None = None  # the crowns the canopy's receiver looks through


class GnssEmitter:
    """``step(t_from, t_to, state)`` emits every epoch due in (t_from, t_to]."""

    def __init__(self, params: GnssSimParams | None = None, device: PtyDevice | None = None):
        self.p = params or GnssSimParams()
        self.device = device
        self.rng = np.random.default_rng(self.p.seed)
        self._gm = np.zeros(3)
        self._gm_t = 0.0
        self.epochs = 0
        self.rtcm = Rtcm3Stream()  # what the receiver was sent, checked
        self.last_rtcm_s = 0.0  # converged before the run: fresh at t = 0
        self._fresh_since_s = -math.inf
        self.time_by_mode_s: dict[str, float] = {}
        self.mode_changes: list[tuple[float, str]] = []  # (t, the mode from then on)
        self.canopy: CanopyReceiver | None = None
        if self.p.canopy is not None:
            if self.p.crowns is None:
                raise ValueError("GnssSimParams.canopy needs the crowns")
            self.canopy = CanopyReceiver(self.p.canopy, fixed_sigma_m=self.sigma("rtk_fixed"),
                                         single_sigma_m=self.sigma("single"))  # fmt: skip
        self.last_mode = self.p.mode
        self.last_share = 0.0  # of the sky the crowns hid at the last epoch
        self.last_canopy_fix: tuple[float, CanopyFix] | None = None  # (t, what it reported)

    def sigma(self, mode: str) -> float:
        return self.p.sigma_by_mode_m.get(mode, 0.0)

    @property
    def device_path(self) -> str:
        return self.device.device_path if self.device is not None else ""

    def corrections_mode(self, t_s: float) -> str:
        """The fix the corrections allow at ``t_s`` (``mode`` without a corrections model)."""
        c = self.p.corrections
        if c is None:
            return self.p.mode
        return c.mode(t_s - self.last_rtcm_s, t_s - self._fresh_since_s)

    def _read_corrections(self, t_s: float) -> None:
        if self.device is None or self.p.corrections is None:
            return
        while data := self.device.read():
            if self.rtcm.feed(data, t_s):
                if t_s - self.last_rtcm_s > self.p.corrections.rtk_float_after_s:
                    self._fresh_since_s = t_s  # back after a loss: solve again
                self.last_rtcm_s = t_s

    def mode_at(self, t_s: float) -> tuple[str, tuple[float, float]]:
        mode, off = self.corrections_mode(t_s), (0.0, 0.0)
        for d in self.p.schedule:
            if d.t_start_s <= t_s < d.t_end_s:
                mode = d.mode if d.mode is not None else mode
                off = (off[0] + d.offset_enu_m[0], off[1] + d.offset_enu_m[1])
        return mode, off

    def step(self, t_from_s: float, t_to_s: float, state: TrueState) -> bytes:
        """All sentences due in the interval (also written to the device when there is one),
        after reading the corrections the driver wrote meanwhile."""
        self._read_corrections(t_to_s)
        out = emit_due(t_from_s, t_to_s, self.p.rate_hz, state, self.epoch, self.device)
        # under a canopy the mode is the last epoch's (it depends on where the antenna was)
        mode = self.last_mode if self.canopy is not None else self.mode_at(t_to_s)[0]
        if not self.mode_changes or self.mode_changes[-1][1] != mode:
            self.mode_changes.append((t_to_s, mode))
        self.time_by_mode_s[mode] = self.time_by_mode_s.get(mode, 0.0) + (t_to_s - t_from_s)
        return out

    def _under_canopy(self, t_s: float, mode: str, e_m: float, n_m: float) -> CanopyFix | None:
        """The canopy receiver's fix at the antenna when it is no better than ``mode`` (the
        schedule's, the corrections'), else None (``mode`` and its own error stand)."""
        if self.canopy is None or self.p.crowns is None or mode == "implausible":
            return None
        cp = self.p.canopy
        assert cp is not None
        self.last_share = obstructed_share(
            self.p.crowns, (e_m, n_m), cp.antenna_height_m, cp.elevation_mask_deg
        )
        fix = self.canopy.epoch(t_s, self.last_share)
        self.last_canopy_fix = (t_s, fix)  # the newest only: nothing grows with the run
        return fix if BADNESS[fix.mode] >= BADNESS.get(mode, 0) else None

    def _gauss_markov(self, t_s: float, sigma: float) -> np.ndarray:
        """Slow error: a unit Gauss-Markov process scaled by the current mode's sigma, so a
        change of mode (float -> fixed) changes the error at once, as a receiver does."""
        dt = max(0.0, t_s - self._gm_t)
        self._gm_t = t_s
        a = math.exp(-dt / self.p.gm_tau_s)
        self._gm = a * self._gm + math.sqrt(max(0.0, 1 - a * a)) * self.rng.standard_normal(3)
        return self._gm * sigma * self.p.gm_fraction

    def epoch(self, t_s: float, st: TrueState) -> bytes:
        p = self.p
        mode, off = self.mode_at(t_s)
        c, s = math.cos(st.yaw_rad), math.sin(st.yaw_rad)
        lx, ly = p.lever_arm_m
        e_true = st.x_m + c * lx - s * ly
        n_true = st.y_m + s * lx + c * ly
        under = self._under_canopy(t_s, mode, e_true, n_true)
        if under is not None:
            mode = under.mode
        self.last_mode = mode
        if mode == "silent":
            return b""
        self.epochs += 1
        tod = p.utc_start_s + t_s
        q = QUALITY_BY_MODE[mode]
        sigma = self.sigma(mode)
        out = bytearray()
        if q == 0:
            out += render_gst(tod, None, None, None, talker=p.talker)
            out += render_gga(tod, 0.0, 0.0, 0, num_sats=0, hdop=99.9, talker=p.talker)
            out += render_rmc(tod, p.date_ddmmyy, 0, 0, 0, None, valid=False, talker=p.talker)
        else:
            gm = self._gauss_markov(t_s, sigma)
            white = self.rng.standard_normal(3) * sigma * math.sqrt(1 - p.gm_fraction**2)
            err = gm + white
            if under is not None:  # the canopy's error, and the sigma the receiver states
                err = np.array([*under.error_enu_m, err[2] * under.true_sigma_m / max(sigma, 1e-9)])
                sigma = under.reported_sigma_m
            e = e_true + off[0] + err[0]
            n = n_true + off[1] + err[1]
            u = err[2] * p.sigma_alt_factor
            lat, lon, h = pymap3d.enu2geodetic(e, n, u, *p.datum)
            alt_msl = float(h) - p.geoid_sep_m
            bad = mode == "implausible"
            out += render_gst(
                tod, sigma, sigma, sigma * p.sigma_alt_factor, rms=sigma, talker=p.talker
            )
            out += render_gga(
                tod,
                float(lat),
                float(lon),
                q,
                num_sats=-5 if bad else p.num_sats,
                hdop=-3.0 if bad else 0.7,
                alt_msl_m=IMPLAUSIBLE_ALT_MSL_M if bad else alt_msl,
                geoid_sep_m=p.geoid_sep_m,
                age_s=-1.0 if bad else (1.0 if q in (4, 5, 2) else None),
                station_id="0001" if q in (4, 5, 2) else "",
                talker=p.talker,
            )
            course = (90.0 - math.degrees(st.yaw_rad)) % 360.0 if st.speed_mps > 0.05 else None
            vel_noise = 0.02 * self.rng.standard_normal()
            out += render_rmc(
                tod,
                p.date_ddmmyy,
                float(lat),
                float(lon),
                math.nan if bad else max(0.0, st.speed_mps + vel_noise),
                course,
                mode={4: "R", 5: "F", 2: "D"}.get(q, "A"),
                talker=p.talker,
            )
            if bad:
                out += frame(f"{p.talker}VTG,{IMPLAUSIBLE_COURSE_DEG},T,,M,inf,N,inf,K,A")
        heading = None
        hq = 0
        if q in (4, 5) and p.heading != "none":
            true_heading = 90.0 - math.degrees(st.yaw_rad) + p.heading_offset_deg
            heading = true_heading + p.heading_sigma_deg * float(self.rng.standard_normal())
            hq = 3 if q == 4 else 2
        if p.heading == "HDT":
            out += render_hdt(heading if hq == 3 else None, talker=p.talker)
        elif p.heading == "THS":
            out += render_ths(heading if hq == 3 else None, talker=p.talker)
        elif p.heading == "KSXT":
            lat0, lon0, h0 = p.datum
            la, lo, hh = pymap3d.enu2geodetic(e_true, n_true, 0.0, lat0, lon0, h0)
            day_s = tod % 86400.0
            stamp = (
                f"20{p.date_ddmmyy[4:6]}{p.date_ddmmyy[2:4]}{p.date_ddmmyy[0:2]}"
                f"{int(day_s // 3600):02d}{int(day_s % 3600 // 60):02d}{day_s % 60:05.2f}"
            )
            out += render_ksxt(
                stamp,
                float(la),
                float(lo),
                float(hh),
                heading,
                speed_mps=st.speed_mps,
                track_deg=(90.0 - math.degrees(st.yaw_rad)),
                pos_quality=KSXT_POS_QUALITY[q],
                heading_quality=hq,
            )
        return bytes(out)
