"""Canopy over the lanes: tree crowns above the trunks, and a receiver that sees the sky
through them (issue 20).

Crowns are spheroids over the trunks: a horizontal radius, the height of the lowest leaves and
of the top, per row. :func:`obstructed_share` is the share of the sky above the receiver's
elevation mask that the crowns hide from the antenna, on a fixed grid of directions weighted
by solid angle (a satellite is as likely anywhere in the sky above the mask).

:class:`CanopyReceiver` turns that share into what a receiver reports, epoch by epoch, seeded:

- open sky (share below ``fixed_below``): RTK fixed, but after any time under the crowns the
  ambiguities are solved again first: float for ``refix_s`` (the headland);
- under the crowns: RTK float with a slowly wandering error (a first-order Gauss-Markov
  process, time constant ``float_tau_s``, its sigma growing with the share up to
  ``float_sigma_m``), occasional multipath jumps (``jump_m`` for ``jump_s``, at a rate growing
  with the share), and a GST sigma that understates the error (``reported_sigma_factor``);
- dense canopy (share above ``outage_above``): besides the above, outages of
  ``outage_s`` at ``outage_rate_hz``: no fix or a single solution.

The figures: under canopy RTK degrades to "the decimeter or even meter range" (Remote Sensing
16(16):2907, 2024, orchard and forest GNSS under canopy); float errors of a few decimetres
correlated over seconds to tens of seconds, multipath excursions of 0.2-1 m over a few epochs,
and receivers' own sigma estimates that are optimistic by a factor of 2-3 in such conditions
are the pattern reported for low-cost RTK receivers under foliage. docs/canopy.md says more.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mower_base.params import build, param

SKY_AZIMUTHS = 36  # the direction grid: every 10 degrees of azimuth
SKY_ELEVATIONS = 15  # rings between the mask and the zenith
NEAR_CROWNS_M = 30.0  # crowns farther than this hide no sky above the mask worth counting


@dataclass(frozen=True, slots=True)
class CanopyParams:
    """The scenario's ``canopy`` section (absent: open sky everywhere)."""

    crown_radius_m: float = param(1.2, gt=0, le=10, doc="horizontal radius of a tree's crown")
    crown_base_m: float = param(1.0, ge=0, le=20, doc="height of a crown's lowest leaves")
    crown_top_m: float = param(3.5, gt=0, le=40, doc="height of a crown's top")
    lidar_sees_crowns: bool = param(
        False,
        doc="the crowns in the LiDAR's scene too (opaque spheroids); off: the sky's only "
        "(the perception cannot yet tell a crown over the lane from an obstacle: docs/canopy.md)",
    )
    elevation_mask_deg: float = param(15.0, ge=0, le=60, doc="the receiver tracks nothing lower")
    antenna_height_m: float = param(1.0, gt=0, le=10, doc="the simulated robot's antenna")
    fixed_below: float = param(
        0.10, ge=0, le=1, doc="RTK fixed while the crowns hide less than this share of the sky"
    )
    outage_above: float = param(
        0.70, ge=0, le=1, doc="dense canopy: outages while the crowns hide more than this share"
    )
    refix_s: float = param(4.0, ge=0, le=600, doc="float after the sky opens, before fixed")
    float_sigma_m: float = param(
        0.30, ge=0, le=10, doc="sigma of the float error where the crowns hide outage_above"
    )
    float_tau_s: float = param(8.0, gt=0, le=600, doc="time constant of the float error")
    reported_sigma_factor: float = param(
        0.4, gt=0, le=2, doc="the GST sigma over the true sigma (receivers understate)"
    )
    jump_rate_hz: float = param(
        0.03, ge=0, le=10, doc="multipath jumps per second where the crowns hide outage_above"
    )
    jump_m: tuple[float, float] = param((0.2, 1.0), ge=0, le=20, doc="size of a jump: [min, max]")
    jump_s: tuple[float, float] = param((0.2, 0.8), gt=0, le=60, doc="length of a jump: [min, max]")
    outage_rate_hz: float = param(0.02, ge=0, le=10, doc="outages per second in dense canopy")
    outage_s: tuple[float, float] = param(
        (10.0, 40.0), gt=0, le=3600, doc="length of an outage: [min, max]"
    )
    seed: int = param(0, ge=0, le=2**32 - 1, doc="the canopy receiver's random stream")

    def __post_init__(self) -> None:
        problems = []
        if not self.crown_base_m < self.crown_top_m:
            problems.append("crown_base_m: must be below crown_top_m")
        if not self.fixed_below <= self.outage_above:
            problems.append("fixed_below: must not exceed outage_above")
        for key in ("jump_m", "jump_s", "outage_s"):
            lo, hi = getattr(self, key)
            if lo > hi:
                problems.append(f"{key}: [min, max] with min <= max (got {[lo, hi]})")
        if problems:
            raise ValueError("\n".join(problems))


def canopy_of(scenario: object) -> CanopyParams | None:
    """The scenario's ``canopy`` section, typed (ConfigError naming the key), or None."""
    raw = getattr(scenario, "canopy", None)
    if raw is None:
        return None
    return build(CanopyParams, raw, getattr(scenario, "source", "<scenario>"), "canopy")


@dataclass(frozen=True, slots=True)
class Crowns:
    """Crown centres (x, y) in ENU metres, one per tree, with their shared shape."""

    xy_m: np.ndarray  # (N, 2)
    radius_m: float
    base_m: float
    top_m: float

    @classmethod
    def over(cls, trunks_xy_m: np.ndarray, p: CanopyParams) -> Crowns:
        xy = np.asarray(trunks_xy_m, dtype=float).reshape(-1, 2)
        return cls(xy, p.crown_radius_m, p.crown_base_m, p.crown_top_m)


def sky_directions(mask_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """Unit vectors (K, 3) of the sky above the mask and their solid-angle weights (sum 1)."""
    mask = math.radians(mask_deg)
    edges = np.linspace(mask, math.pi / 2, SKY_ELEVATIONS + 1)
    el = 0.5 * (edges[:-1] + edges[1:])
    band = np.sin(edges[1:]) - np.sin(edges[:-1])  # solid angle of each ring (per azimuth)
    az = (np.arange(SKY_AZIMUTHS) + 0.5) * (2 * math.pi / SKY_AZIMUTHS)
    e, a = np.meshgrid(el, az, indexing="ij")
    w = np.repeat(band[:, None], SKY_AZIMUTHS, axis=1)
    d = np.stack([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)], axis=-1)
    return d.reshape(-1, 3), (w / w.sum()).reshape(-1)


def obstructed_share(
    crowns: Crowns, antenna_xy_m: tuple[float, float], antenna_h_m: float, mask_deg: float
) -> float:
    """The share of the sky above ``mask_deg`` the crowns hide from the antenna (0 open, 1 none
    seen): each direction that meets a crown's spheroid (ahead of the antenna) is hidden."""
    dirs, w = sky_directions(mask_deg)
    rel = crowns.xy_m - np.asarray(antenna_xy_m, dtype=float)
    near = np.einsum("ij,ij->i", rel, rel) <= NEAR_CROWNS_M**2
    if not near.any():
        return 0.0
    rel = rel[near]
    # the spheroid as a unit sphere: scale heights by radius / half-height
    half_h = 0.5 * (crowns.top_m - crowns.base_m)
    k = crowns.radius_m / half_h
    centre = np.column_stack(
        [rel, np.full(len(rel), (0.5 * (crowns.base_m + crowns.top_m) - antenna_h_m) * k)]
    )  # (N, 3), the antenna at the origin
    d = dirs * np.array([1.0, 1.0, k])
    dd = np.einsum("kj,kj->k", d, d)  # (K,)
    b = d @ centre.T  # (K, N): d . c
    cc = np.einsum("nj,nj->n", centre, centre)  # (N,)
    disc = b * b - dd[:, None] * (cc[None, :] - crowns.radius_m**2)
    # a hit ahead of the antenna: the far root positive (an antenna inside a crown sees none)
    hit = (disc >= 0) & (b + np.sqrt(np.maximum(disc, 0.0)) > 0)
    return float(w[hit.any(axis=1)].sum())


@dataclass(frozen=True, slots=True)
class CanopyFix:
    """What the receiver reports at one epoch: its mode, the error of the position it gives
    (ENU metres, on top of the truth) and the sigma its GST states."""

    mode: str  # rtk_fixed, rtk_float, single, no_fix (gnss_emitter.MODES)
    error_enu_m: tuple[float, float]
    reported_sigma_m: float
    true_sigma_m: float
    jumping: bool


class CanopyReceiver:
    """The error process of a receiver under crowns; call :meth:`epoch` in time order."""

    def __init__(self, p: CanopyParams, fixed_sigma_m: float = 0.015, single_sigma_m: float = 1.5):
        self.p = p
        self.fixed_sigma_m = fixed_sigma_m
        self.single_sigma_m = single_sigma_m
        self.rng = np.random.default_rng(p.seed)
        self._t: float | None = None
        self._gm = np.zeros(2)  # unit Gauss-Markov state
        self._open_since_s: float | None = 0.0  # converged before the run, under open sky
        self._jump_until_s = -math.inf
        self._jump_enu_m = np.zeros(2)
        self._outage_until_s = -math.inf
        self._outage_mode = "no_fix"
        self.jumps = 0
        self.outages = 0

    def _chance(self, rate_hz: float, dt: float) -> bool:
        return rate_hz > 0 and self.rng.random() < -math.expm1(-rate_hz * dt)

    def _span(self, bounds: tuple[float, float]) -> float:
        return float(self.rng.uniform(bounds[0], bounds[1]))

    def epoch(self, t_s: float, share: float) -> CanopyFix:
        p = self.p
        dt = 0.0 if self._t is None else max(0.0, t_s - self._t)
        self._t = t_s
        a = math.exp(-dt / p.float_tau_s)
        self._gm = a * self._gm + math.sqrt(max(0.0, 1.0 - a * a)) * self.rng.standard_normal(2)
        if share < p.fixed_below:
            if self._open_since_s is None:
                self._open_since_s = t_s
            if t_s - self._open_since_s >= p.refix_s:
                e = self.rng.standard_normal(2) * self.fixed_sigma_m
                return CanopyFix("rtk_fixed", (float(e[0]), float(e[1])), self.fixed_sigma_m,
                                 self.fixed_sigma_m, False)  # fmt: skip
            level = p.fixed_below / max(p.outage_above, 1e-9)  # converging: a light float
        else:
            self._open_since_s = None
            level = min(1.0, share / max(p.outage_above, 1e-9))
        if (
            share >= p.outage_above
            and t_s >= self._outage_until_s
            and self._chance(p.outage_rate_hz, dt)
        ):
            self._outage_until_s = t_s + self._span(p.outage_s)
            self._outage_mode = "no_fix" if self.rng.random() < 0.5 else "single"
            self.outages += 1
        if t_s < self._outage_until_s:
            if self._outage_mode == "no_fix":
                return CanopyFix("no_fix", (0.0, 0.0), 0.0, 0.0, False)
            e = self.rng.standard_normal(2) * self.single_sigma_m
            return CanopyFix("single", (float(e[0]), float(e[1])), self.single_sigma_m,
                             self.single_sigma_m, False)  # fmt: skip
        if t_s >= self._jump_until_s and self._chance(p.jump_rate_hz * level, dt):
            self._jump_until_s = t_s + self._span(p.jump_s)
            ang = self.rng.uniform(0.0, 2 * math.pi)
            self._jump_enu_m = self._span(p.jump_m) * np.array([math.cos(ang), math.sin(ang)])
            self.jumps += 1
        jumping = t_s < self._jump_until_s
        sigma = max(self.fixed_sigma_m, p.float_sigma_m * level)
        e = self._gm * sigma + (self._jump_enu_m if jumping else 0.0)
        return CanopyFix("rtk_float", (float(e[0]), float(e[1])), sigma * p.reported_sigma_factor,
                         sigma, jumping)  # fmt: skip
