"""The LiDAR emitter's rendering and ray casting as they were before the fast path (0497c07).

A test oracle and a benchmark anchor: per-slot trigonometry, one rotation per packet by
einsum, and a cast that sorts every ray's bearing and tests each solid on the rays inside its
angular extent. ``brute=True`` tests every solid against every ray (no culling at all).
"""

from __future__ import annotations

import math

import numpy as np

from drivers import vlp16
from sim_hw.lidar_emitter import LidarEmitter, SensorPose, _rot
from sim_hw.world import KIND_GROUND, KIND_NONE, OrchardWorld


def reference_rays(
    em: LidarEmitter, idx: np.ndarray, t_from: float, t_to: float, pose, pose_to=None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Block azimuths (n, 12, 0.01 deg), ray origins and unit directions (n * 384, 3)."""
    n = idx.size
    t_pkt = idx * em.packet_time_s
    t_blk = t_pkt[:, None] + em._block_t[None, :]
    az_deg = np.mod(em.start_azimuth_deg + em.rpm * 6.0 * t_blk, 360.0)
    az_cd = np.mod(np.rint(az_deg * 100.0), 36000).astype(np.int64)
    slot_az = np.radians(vlp16.slot_azimuths_deg(az_cd, em.dual))
    bt = vlp16.beam_table(em.model)
    w = np.radians(bt.elevation_deg)
    cw = np.tile(np.cos(w), 2)[None, None, :]
    sw = np.tile(np.sin(w), 2)[None, None, :]
    d_sensor = np.stack(
        [cw * np.cos(slot_az), -cw * np.sin(slot_az), np.broadcast_to(sw, slot_az.shape)],
        axis=-1,
    ).reshape(-1, 3)
    off = np.broadcast_to(np.tile(bt.vertical_offset_m, 2), slot_az.shape).reshape(-1)
    if pose_to is None or t_to <= t_from:
        rot = pose.rotation()
        dirs = d_sensor @ rot.T
        origins = np.array([pose.x_m, pose.y_m, pose.z_m])[None, :] + off[:, None] * rot[:, 2]
        return az_cd, origins, dirs
    f = np.clip((t_pkt - t_from) / (t_to - t_from), 0.0, 1.0)
    a, b = pose, pose_to
    dyaw = math.remainder(b.yaw_rad - a.yaw_rad, 2 * math.pi)
    rots = np.stack(
        [
            _rot(
                a.roll_rad + fi * (b.roll_rad - a.roll_rad),
                a.pitch_rad + fi * (b.pitch_rad - a.pitch_rad),
                a.yaw_rad + fi * dyaw,
            )
            for fi in f
        ]
    )
    pos = np.array([a.x_m, a.y_m, a.z_m]) + f[:, None] * np.array(
        [b.x_m - a.x_m, b.y_m - a.y_m, b.z_m - a.z_m]
    )
    per = vlp16.SLOTS_PER_PACKET
    dirs = np.einsum("nij,nkj->nki", rots, d_sensor.reshape(n, per, 3)).reshape(-1, 3)
    origins = (pos[:, None, :] + off.reshape(n, per)[:, :, None] * rots[:, None, :, 2]).reshape(
        -1, 3
    )
    return az_cd, origins, dirs


def reference_render(
    em: LidarEmitter,
    t_from: float,
    t_to: float,
    pose: SensorPose,
    pose_to: SensorPose | None = None,
    *,
    brute: bool = False,
) -> bytes:
    """``em.render`` as it was (same schedule, same noise draws from ``em``'s generator)."""
    idx = em.packet_times(t_from, t_to)
    if idx.size == 0:
        return b""
    em.next_packet = int(idx[-1]) + 1
    n = idx.size
    az_cd, origins, dirs = reference_rays(em, idx, t_from, t_to, pose, pose_to)
    rng_m, kind = reference_cast(em.world, origins, dirs, em.max_range_m, brute=brute)
    if em.range_noise_m > 0:
        rng_m = rng_m + em._rng.normal(0.0, em.range_noise_m, size=rng_m.shape)
    rng_m = np.where((kind == KIND_NONE) | ~np.isfinite(rng_m) | (rng_m <= 0), 0.0, rng_m)
    inten = np.zeros(kind.shape, dtype=np.uint8)
    for k, v in em.world.INTENSITY.items():
        inten[kind == k] = v
    stamp_us = np.rint((idx * em.packet_time_s + em.device_clock_offset_s) * 1e6).astype(np.int64)
    return vlp16.encode_packets(
        az_cd / 100.0,
        rng_m.reshape(n, 12, 32),
        inten.reshape(n, 12, 32),
        stamp_us,
        em.return_mode,
        model=em.model,
    )


def reference_cast(
    world: OrchardWorld, o: np.ndarray, u: np.ndarray, max_range_m: float, brute: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """Ranges (inf = none) and kinds: the ground, then every solid in turn."""
    o = np.ascontiguousarray(o, dtype=np.float64)
    u = np.ascontiguousarray(u, dtype=np.float64)
    n = u.shape[0]
    best = np.full(n, np.inf)
    kind = np.zeros(n, dtype=np.uint8)
    den = u @ world._gn
    num = world._gc - o @ world._gn
    with np.errstate(divide="ignore", invalid="ignore"):
        tg = num / den
    hit = (den < -1e-9) & (tg > 0)
    best[hit] = tg[hit]
    kind[hit] = KIND_GROUND
    arr = world._solid_arr
    for j, cand in _candidates(arr, o, u, brute):
        hit_fn = (_hit_cyl, _hit_box, _hit_spheroid)[int(arr[j, 6])]
        t = hit_fn(world, arr[j], o[cand], u[cand])
        closer = t < best[cand]
        best[cand[closer]] = t[closer]
        kind[cand[closer]] = int(arr[j, 5])
    far = best > max_range_m
    best[far] = np.inf
    kind[far] = KIND_NONE
    return best, kind


def _candidates(arr: np.ndarray, o: np.ndarray, u: np.ndarray, brute: bool):
    """(solid index, indices of the rays to test against it) for every solid."""
    every = np.arange(u.shape[0])
    if brute:
        yield from ((j, every) for j in range(arr.shape[0]))
        return
    cx0, cy0 = float(o[:, 0].mean()), float(o[:, 1].mean())
    spread = float(np.max(np.hypot(o[:, 0] - cx0, o[:, 1] - cy0))) if len(o) else 0.0
    phi = np.arctan2(u[:, 1], u[:, 0])
    order = np.argsort(phi, kind="stable")
    phi_sorted = phi[order]
    dx, dy = arr[:, 0] - cx0, arr[:, 1] - cy0
    dist = np.hypot(dx, dy)
    bound = arr[:, 2] * np.where(arr[:, 6] > 0, math.sqrt(2.0), 1.0) + spread + 0.02
    theta = np.arctan2(dy, dx)
    with np.errstate(invalid="ignore"):
        half = np.where(dist > bound, np.arcsin(np.clip(bound / dist, 0, 1)), np.pi)
    for j in range(arr.shape[0]):
        if half[j] >= np.pi:
            yield j, order
            continue
        parts = []
        for a, b in _wrapped_intervals(theta[j] - half[j], theta[j] + half[j]):
            i0 = int(np.searchsorted(phi_sorted, a, side="left"))
            i1 = int(np.searchsorted(phi_sorted, b, side="right"))
            if i1 > i0:
                parts.append(order[i0:i1])
        if parts:
            yield j, np.concatenate(parts)


def _hit_cyl(world: OrchardWorld, s: np.ndarray, o: np.ndarray, u: np.ndarray) -> np.ndarray:
    cx, cy, r, z0, z1 = s[:5]
    ox, oy = o[:, 0] - cx, o[:, 1] - cy
    a = u[:, 0] ** 2 + u[:, 1] ** 2
    b = ox * u[:, 0] + oy * u[:, 1]
    c = ox**2 + oy**2 - r * r
    disc = b * b - a * c
    t = np.full(len(u), np.inf)
    with np.errstate(invalid="ignore", divide="ignore"):
        ts = (-b - np.sqrt(disc)) / a
        z = o[:, 2] + ts * u[:, 2]
        side = (disc >= 0) & (a > 1e-12) & (ts > 0) & (z >= z0) & (z <= z1) & (c > 0)
        t[side] = ts[side]
        tc = (z1 - o[:, 2]) / u[:, 2]
        px, py = ox + tc * u[:, 0], oy + tc * u[:, 1]
        cap = (u[:, 2] < 0) & (tc > 0) & (px * px + py * py <= r * r) & (tc < t)
    t[cap] = tc[cap]
    return t


def _hit_spheroid(world: OrchardWorld, s: np.ndarray, o: np.ndarray, u: np.ndarray) -> np.ndarray:
    """x^2/R^2 + y^2/R^2 + (z - zc)^2/H^2 = 1 solved as it stands (no rescaling)."""
    cx, cy, r, z0, z1 = s[:5]
    zc, hh = 0.5 * (z0 + z1), 0.5 * (z1 - z0)
    q = np.array([1.0 / r**2, 1.0 / r**2, 1.0 / hh**2])
    p = o - np.array([cx, cy, zc])
    a = (u * u) @ q
    b = 2.0 * ((p * u) @ q)
    c = (p * p) @ q - 1.0
    disc = b * b - 4.0 * a * c
    t = np.full(len(u), np.inf)
    with np.errstate(invalid="ignore"):
        near = (-b - np.sqrt(disc)) / (2.0 * a)
    ok = (disc >= 0) & (c > 0) & (near > 0)
    t[ok] = near[ok]
    return t


def _hit_box(world: OrchardWorld, s: np.ndarray, o: np.ndarray, u: np.ndarray) -> np.ndarray:
    cx, cy, h, z0, z1 = s[:5]
    (sx, sy), (dx, dy) = world.frame.us, world.frame.ud
    px, py = o[:, 0] - cx, o[:, 1] - cy
    lo = np.stack([px * sx + py * sy, px * dx + py * dy, o[:, 2]], axis=1)
    lu = np.stack([u[:, 0] * sx + u[:, 1] * sy, u[:, 0] * dx + u[:, 1] * dy, u[:, 2]], axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (np.array([-h, -h, z0]) - lo) / lu
        t2 = (np.array([h, h, z1]) - lo) / lu
    tmin = np.nanmax(np.minimum(t1, t2), axis=1)
    tmax = np.nanmin(np.maximum(t1, t2), axis=1)
    return np.where((tmin <= tmax) & (tmin > 0), tmin, np.inf)


def _wrapped_intervals(lo: float, hi: float) -> list[tuple[float, float]]:
    """[lo, hi] on the circle as intervals inside [-pi, pi]."""
    out = []
    if lo < -math.pi:
        out.append((lo + 2 * math.pi, math.pi))
        lo = -math.pi
    if hi > math.pi:
        out.append((-math.pi, hi - 2 * math.pi))
        hi = math.pi
    out.append((lo, hi))
    return out


def random_obstacles(
    world: OrchardWorld,
    n: int,
    rng: np.random.Generator,
    s_range_m: tuple[float, float],
    d_range_m: tuple[float, float],
) -> list:
    """``n`` random solids standing on ``world``'s ground, uniform in the row frame: a quarter
    people (r 0.25 m, 1.7 m tall), the rest cylinders and (a third of them) boxes of radius
    0.05-0.4 m and height 0.2-1.5 m (a test scene, and bench/bench_sim_cost.py's)."""
    from sim_hw.world import KIND_OBSTACLE, KIND_PERSON, Solid

    out = []
    for _ in range(n):
        s, d = float(rng.uniform(*s_range_m)), float(rng.uniform(*d_range_m))
        x, y = world.frame.to_enu(s, d)
        z0 = float(world.ground_height(x, y))
        person = rng.random() < 0.25
        r = 0.25 if person else float(rng.uniform(0.05, 0.4))
        h = 1.7 if person else float(rng.uniform(0.2, 1.5))
        box = not person and rng.random() < 1 / 3
        kind = KIND_PERSON if person else KIND_OBSTACLE
        out.append(Solid(float(x), float(y), r, z0, z0 + h, kind, box, s, d))
    return out
