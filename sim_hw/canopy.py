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

from mower_base.params import build
from mower_base.scenario import CanopyParams

__all__ = ["CanopyParams", "CanopyReceiver", "Crowns", "canopy_of", "obstructed_share"]

SKY_AZIMUTHS = 36  # the direction grid: every 10 degrees of azimuth
SKY_ELEVATIONS = 15  # rings between the mask and the zenith
NEAR_CROWNS_M = 30.0  # crowns farther than this hide no sky above the mask worth counting


def canopy_of(scenario: object) -> CanopyParams | None:
    """The scenario's ``canopy`` section (the loader typed it; a mapping put in by
    ``dataclasses.replace`` is typed here, ConfigError naming the key), or None."""
    raw = getattr(scenario, "canopy", None)
    if raw is None or isinstance(raw, CanopyParams):
        return raw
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
