"""Row-relative localization: the lane's two trunk rows fitted in one scan (issue 20).

In the vehicle frame a trunk at (x, y) lies on the lane's left row (lateral +L/2) or its right
row (-L/2). With the vehicle's lateral offset d in the lane (left positive) and its heading psi
relative to the lane's +s direction, a trunk's lateral in the lane is

    d + x sin(psi) + y cos(psi) = side * L / 2,       side = +1 left, -1 right,

two unknowns (d, psi) for any number of trunks on either row, the lane's width L known from the
map. Which row a trunk is on follows from its lateral relative to the vehicle (x sin + y cos
under the prior heading): the vehicle is inside the lane, so the left row is to its left
whatever the error of the position, and both its rows are nearer than the lane's width (the
neighbouring lanes' rows are farther; on an outer pass they may outnumber the near row, and
they are left out before the start is taken). The fit is Gauss-Newton, robust in two passes:
a median start, then only the clusters within ``gate_m`` of a row line, then within three of the
residuals' sigmas. Its covariance is sigma^2 (J^T J)^-1, sigma the residuals' RMS with
``trunk_sigma_m`` as its floor: few trunks, large residuals or a short spread along the row
(a lane's end) show as a large covariance, not as a confident wrong answer.

What is not a trunk never enters: clusters wider than ``max_trunk_radius_m``, clusters that
could be a person (the perception's bounds), clusters beyond ``max_range_m`` along the row, and
clusters off both row lines (obstacles in the lane). An obstacle standing in a trunk line is on
the line: it pulls nothing.

Along the row the fit says nothing; the map does. Where the lane's trunks are known (a map's
rows with their spacing and missing trees, or a site's regular rows), each fitted trunk's
position along the row under the prior pose, s_prior + a, is matched to the nearest mapped
trunk on its side; the median of the differences, refined by the mean of those within
``along_gate_m`` of it, moves the prior to the vehicle's along-row position (``AlongFix``).
A match is only unique while the prior's error is below half the gap between trees: the pose
filter takes it only when its own along-row uncertainty is well inside that (``alias_m``).
A trunk the map does not have (a post in the trunk line) or a tree the map has but the world
does not (a missing tree) costs one difference that the median and the gate ignore.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from mower_ctl.config.lidar import RowFitConfig
from mower_ctl.geo import RowFrame

_ITERATIONS = 6


def _empty() -> np.ndarray:
    return np.zeros(0)


@dataclass(frozen=True, slots=True)
class RowFit:
    """The vehicle in the lane from one scan: lateral offset (m, left positive) and heading
    relative to the lane (rad), their 2x2 covariance, and what the fit rests on."""

    lateral_m: float
    heading_rad: float
    cov: np.ndarray  # [[var d, cov], [cov, var psi]]
    trunks_left: int
    trunks_right: int
    rms_m: float
    spread_m: float
    along_m: np.ndarray = field(default_factory=_empty)  # trunks used: along row from vehicle
    side: np.ndarray = field(default_factory=_empty)  # +1 left row, -1 right row, per trunk used

    @property
    def lateral_sigma_m(self) -> float:
        return math.sqrt(float(self.cov[0, 0]))

    @property
    def heading_sigma_rad(self) -> float:
        return math.sqrt(float(self.cov[1, 1]))


@dataclass(frozen=True, slots=True)
class AlongFix:
    """The vehicle's position along the lane (its frame's s, m) from trunks matched to the map,
    its sigma, how many trunks agreed, and ``alias_m``: half the smallest gap between mapped
    trunks, the prior error at which a match would pick the neighbouring tree."""

    s_m: float
    sigma_m: float
    trunks: int
    alias_m: float


@dataclass(frozen=True, slots=True)
class LaneTrunks:
    """The mapped trunks of a lane's two rows: their positions along the lane frame (sorted)."""

    left_s_m: np.ndarray
    right_s_m: np.ndarray

    @classmethod
    def from_enu(cls, frame: RowFrame, trunks_enu_m: np.ndarray) -> LaneTrunks:
        """Trunks in ENU (both rows) split by their side of the frame's centre line."""
        sd = frame.to_row_array(np.asarray(trunks_enu_m, dtype=float).reshape(-1, 2))
        s, d = sd[:, 0], sd[:, 1]
        return cls(np.sort(s[d > 0.0]), np.sort(s[d <= 0.0]))

    @classmethod
    def regular(
        cls, spacing_m: float, length_m: float, missing_left=(), missing_right=()
    ) -> LaneTrunks:
        """A tree every ``spacing_m`` over s in [0, length_m] on both rows, less the missing
        ones (indices from the tree at s = 0)."""
        s = np.arange(int(math.floor(length_m / spacing_m + 1e-9)) + 1) * spacing_m

        def row(missing) -> np.ndarray:
            return np.delete(s, [i for i in set(missing) if i < len(s)])

        return cls(row(missing_left), row(missing_right))

    @classmethod
    def of_site(cls, world) -> LaneTrunks:
        """The trees of a site's (or a scenario's) single lane (``mower_base.scenario.World``)."""
        return cls.regular(
            float(world.tree_spacing_m),
            float(world.row_length_m),
            world.missing_left,
            world.missing_right,
        )

    @property
    def alias_m(self) -> float:
        gaps = [np.diff(r) for r in (self.left_s_m, self.right_s_m) if len(r) > 1]
        return 0.5 * float(min(g.min() for g in gaps)) if gaps else 0.0


@dataclass(frozen=True, slots=True)
class RowMeasurement:
    """A fit as the pose filter takes it: of the lane ``rows`` (its row frame; the lateral is
    that frame's d), for the vehicle as it was at ``stamp_s`` (the pose perception used);
    ``along``: the position along the lane from the map's trunks, where there was a match."""

    fit: RowFit
    rows: RowFrame
    stamp_s: float
    along: AlongFix | None = None


def trunk_candidates(
    xy_m: np.ndarray, radius_m: np.ndarray, person: np.ndarray, cfg: RowFitConfig
) -> np.ndarray:
    """The clusters (vehicle frame) that may be trunks: narrow enough, not a person, near."""
    xy = np.asarray(xy_m, dtype=float).reshape(-1, 2)
    keep = (np.asarray(radius_m) <= cfg.max_trunk_radius_m) & ~np.asarray(person, dtype=bool)
    keep &= np.abs(xy[:, 0]) <= cfg.max_range_m
    return xy[keep]


def _solve(x, y, side, half_w, d, psi):
    """Gauss-Newton steps for (d, psi) over the trunks given; returns d, psi, J^T J (2x2,
    solved in closed form: a few sums per step)."""
    jtj = np.eye(2)
    for _ in range(_ITERATIONS):
        s, c = math.sin(psi), math.cos(psi)
        r = d + x * s + y * c - side * half_w
        j = x * c - y * s  # d r / d psi (d r / d d = 1)
        n, sj, sjj = float(len(x)), float(j.sum()), float(j @ j)
        g0, g1 = float(r.sum()), float(j @ r)
        jtj = np.array([[n, sj], [sj, sjj]])
        det = n * sjj - sj * sj
        if det <= 1e-12 * max(n * sjj, 1e-300):
            break  # no spread along the row: the heading is not observable
        d -= (sjj * g0 - sj * g1) / det
        step = (n * g1 - sj * g0) / det
        psi -= step
        if abs(step) < 1e-9:
            break
    return d, psi, jtj


def fit_rows(
    trunks_xy_m: np.ndarray, lane_width_m: float, prior_heading_rad: float, cfg: RowFitConfig
) -> RowFit | None:
    """The lane's rows fitted to trunk candidates in the vehicle frame (see the module text);
    None when fewer than ``min_trunks`` lie on the rows or they span less than
    ``min_spread_m`` along them."""
    xy = np.asarray(trunks_xy_m, dtype=float).reshape(-1, 2)
    if len(xy) < cfg.min_trunks:
        return None
    half_w = 0.5 * lane_width_m
    x, y = xy[:, 0], xy[:, 1]
    s0, c0 = math.sin(prior_heading_rad), math.cos(prior_heading_rad)
    v = x * s0 + y * c0  # lateral relative to the vehicle, under the prior heading
    side = np.where(v >= 0.0, 1.0, -1.0)
    # the vehicle is inside the lane: its own rows are nearer than a lane's width, the
    # neighbouring lanes' rows farther (on an outer pass they outnumber the near row)
    own = np.abs(v) < lane_width_m
    if np.count_nonzero(own) < cfg.min_trunks:
        return None
    d = float(np.median((side * half_w - v)[own]))
    psi = prior_heading_rad
    use = own & (np.abs(d + v - side * half_w) <= cfg.gate_m)
    for _ in range(2):  # fit, then keep what lies within three sigmas of the fitted lines
        if np.count_nonzero(use) < cfg.min_trunks:
            return None
        d, psi, _ = _solve(x[use], y[use], side[use], half_w, d, psi)
        r = d + x * math.sin(psi) + y * math.cos(psi) - side * half_w
        rms = math.sqrt(float(np.mean(r[use] ** 2)))
        use = own & (np.abs(r) <= min(cfg.gate_m, 3.0 * max(rms, cfg.trunk_sigma_m)))
    n = int(np.count_nonzero(use))
    if n < cfg.min_trunks:
        return None
    along = x * math.cos(psi) - y * math.sin(psi)
    spread = float(np.ptp(along[use]))
    if spread < cfg.min_spread_m:
        return None
    d, psi, jtj = _solve(x[use], y[use], side[use], half_w, d, psi)
    r = (d + x * math.sin(psi) + y * math.cos(psi) - side * half_w)[use]
    rms = math.sqrt(float(np.sum(r**2)) / max(1, n - 2))
    sigma = max(cfg.trunk_sigma_m, rms)
    cov = sigma**2 * np.linalg.inv(jtj)
    return RowFit(
        lateral_m=d,
        heading_rad=psi,
        cov=cov,
        trunks_left=int(np.count_nonzero(use & (side > 0))),
        trunks_right=int(np.count_nonzero(use & (side < 0))),
        rms_m=rms,
        spread_m=spread,
        along_m=along[use],
        side=side[use],
    )


def _nearest(sorted_s: np.ndarray, s: np.ndarray) -> np.ndarray:
    """For each of ``s`` the nearest of ``sorted_s`` (not empty)."""
    i = np.clip(np.searchsorted(sorted_s, s), 1, max(1, len(sorted_s) - 1))
    lo = sorted_s[np.maximum(i - 1, 0)]
    hi = sorted_s[np.minimum(i, len(sorted_s) - 1)]
    return np.where(np.abs(s - lo) <= np.abs(hi - s), lo, hi)


def match_along(
    fit: RowFit, s_prior_m: float, trunks: LaneTrunks, cfg: RowFitConfig
) -> AlongFix | None:
    """The vehicle's along-row position from the fitted trunks matched to the mapped ones (see
    the module text); None when fewer than ``along_min_trunks`` agree within ``along_gate_m``."""
    alias = trunks.alias_m
    if alias <= 0.0 or len(fit.along_m) < cfg.along_min_trunks:
        return None
    s_obs = s_prior_m + fit.along_m
    diff = np.empty_like(s_obs)
    for side, mapped in ((1.0, trunks.left_s_m), (-1.0, trunks.right_s_m)):
        on = fit.side == side
        if not np.any(on):
            continue
        if len(mapped) == 0:
            diff[on] = np.inf  # a row the map has no tree on: nothing to match
            continue
        diff[on] = _nearest(mapped, s_obs[on]) - s_obs[on]
    finite = np.isfinite(diff)
    if np.count_nonzero(finite) < cfg.along_min_trunks:
        return None
    med = float(np.median(diff[finite]))
    agree = finite & (np.abs(diff - med) <= min(cfg.along_gate_m, 0.5 * alias))
    n = int(np.count_nonzero(agree))
    if n < cfg.along_min_trunks:
        return None
    r = diff[agree]
    shift = float(r.mean())
    rms = math.sqrt(float(np.mean((r - shift) ** 2)))
    sigma = max(cfg.along_sigma_m, rms) / math.sqrt(n)
    return AlongFix(s_m=s_prior_m + shift, sigma_m=max(sigma, cfg.along_sigma_floor_m),
                    trunks=n, alias_m=alias)  # fmt: skip
