"""The paper's path evaluation model, eq. (9)-(13)."""

from __future__ import annotations

import math

import numpy as np

R1, R2 = 0.9, 0.1  # eq. (13) weights; they reproduce every VF of Tables 1-3


def path_length_m(path: np.ndarray) -> float:
    """S_total: the sum of the step lengths, eq. (10)."""
    if len(path) < 2:
        return 0.0
    return float(np.hypot(*np.diff(path, axis=0).T).sum())


def step_headings_rad(path: np.ndarray) -> np.ndarray:
    """Heading theta_i of each step i (atan2 of the step vector)."""
    dv = np.diff(path, axis=0)
    return np.arctan2(dv[:, 1], dv[:, 0])


def wrap_rad(a: np.ndarray | float) -> np.ndarray | float:
    return (np.asarray(a) + math.pi) % (2 * math.pi) - math.pi


def omega_max_deg_per_step(path: np.ndarray, step_time_s: float = 1.0) -> float:
    """eq. (11)-(12): max |theta_{i+1} - theta_i| / step_time, degrees (per planning step).

    The paper's values only make sense with one second per planning step."""
    th = step_headings_rad(path)
    if len(th) < 2:
        return 0.0
    return float(np.degrees(np.abs(wrap_rad(np.diff(th))).max()) / step_time_s)


def value_function(success: bool, s_total_m: float, omega_max: float) -> float:
    """VF = f (r1 / S_total + r2 / omega_max), eq. (13). A straight path (omega 0) scores
    only its length term (the limit of r2/omega is taken as 0 there, not infinity)."""
    if not success or s_total_m <= 0:
        return 0.0
    turn = R2 / omega_max if omega_max > 0 else 0.0
    return R1 / s_total_m + turn


def min_clearance_m(path: np.ndarray, obstacles: np.ndarray) -> float:
    """Smallest distance from the path's segments to any obstacle centre."""
    if len(obstacles) == 0:
        return math.inf
    if len(path) < 2:
        return float(np.hypot(*(obstacles - path[0]).T).min())
    return float(segment_point_distances(path[:-1], path[1:], obstacles).min())


def segment_point_distances(a: np.ndarray, b: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """(S, M) distances from segments a[i]-b[i] to points pts[m]."""
    ab = b - a
    L2 = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-18)
    ap = pts[None, :, :] - a[:, None, :]
    t = np.clip(np.einsum("smk,sk->sm", ap, ab) / L2[:, None], 0.0, 1.0)
    closest = a[:, None, :] + t[..., None] * ab[:, None, :]
    return np.hypot(*(pts[None, :, :] - closest).transpose(2, 0, 1))


def polyline_distances_m(
    pts: np.ndarray, line: np.ndarray, k: int = 16, max_block: int = 1 << 16
) -> np.ndarray:
    """(M,) distance from each point to the polyline ``line`` (N >= 2 vertices), exact, in
    memory bounded by ``max_block`` pairs: a KD-tree of the segments' midpoints proposes the
    ``k`` nearest segments of each point; a segment not proposed lies at least (its
    midpoint's distance - half the longest segment) away, so where the best proposal is
    nearer than that the answer is certain, and the rest are checked against every segment
    in blocks."""
    from scipy.spatial import cKDTree

    pts = np.asarray(pts, float).reshape(-1, 2)
    a, b = line[:-1], line[1:]
    ab = b - a
    half = 0.5 * np.hypot(ab[:, 0], ab[:, 1])
    k = min(k, len(a))
    out = np.empty(len(pts))
    tree = cKDTree(a + 0.5 * ab)
    step = max(1, max_block // k)
    for lo in range(0, len(pts), step):
        p = pts[lo : lo + step]
        mid_d, idx = tree.query(p, k)
        mid_d, idx = mid_d.reshape(len(p), k), idx.reshape(len(p), k)
        ca, cab = a[idx], ab[idx]  # (m, k, 2) candidate segments
        # the arithmetic of segment_point_distances, pair by pair (the same numbers)
        L2 = np.maximum(np.einsum("mkj,mkj->mk", cab, cab), 1e-18)
        t = np.clip(np.einsum("mkj,mkj->mk", p[:, None, :] - ca, cab) / L2, 0.0, 1.0)
        off = p[:, None, :] - (ca + t[..., None] * cab)
        best = np.hypot(off[..., 0], off[..., 1]).min(axis=1)
        if k < len(a):
            unsure = np.flatnonzero(best > mid_d[:, -1] - half.max())
            per = max(1, max_block // len(a))
            for u in range(0, len(unsure), per):
                sel = unsure[u : u + per]
                best[sel] = segment_point_distances(a, b, p[sel]).min(axis=0)
        out[lo : lo + len(p)] = best
    return out
