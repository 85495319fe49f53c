"""What compiled code would buy: numba ports of two hot pieces, against ours, in one process.

    pip install -e '.[bench]'     # numba: this bench's own, mower-ctl does not use it
    python bench/bench_compiled.py [--repeat 300]

Issue 22 asks what a port of the hottest piece to compiled code would buy, measured. A
replay's profile (py-spy, docs/performance.md) is flat; its largest single kernels are the
VLP-16 decoder (about 9 % of a tick) and the planner's rollout (about 7 %). Each is ported
here, as directly as the language allows, and timed against ours on the same input:

1. The rollout (improved-plus, 5 m ahead, every tick of the controller): FieldPlanner's on
   the field of a lane with 6 obstacles, from 200 poses along it; the numba port walks the
   same flow grid and obstacle discs. The paths are compared point by point.
2. The decoder (single return, one revolution of the simulated VLP-16 in paper field 1):
   ``decode_packets`` against a numba kernel that writes the same structured points. The
   fields are compared; the float32 trigonometry of numpy and of libm may differ by an ulp.
3. Compilation: each port's first call in this process (the JIT; numba's cache is off), which
   a vehicle would pay at every start without a writable cache directory.

Printed, never asserted; the anchor (bench_controller's fixed workload) before and after.
"""

from __future__ import annotations

import argparse
import math
import sys
import time

import numpy as np

try:
    import numba
    from numba import njit
except ImportError:
    sys.stderr.write("bench_compiled needs numba: pip install -e '.[bench]' (make bench does)\n")
    sys.exit(2)

from bench_controller import cpu_anchor
from bench_lidar import paper_field_1, sensor_pose
from bench_planner import median_s

from drivers import vlp16
from mower_ctl.config.lidar import MountPose
from mower_ctl.config.planner import PAPER_FIELD
from mower_ctl.planning.apf import FieldPlanner
from sim_hw.lidar_emitter import LidarEmitter

# ---------------------------------------------------------------- the rollout


@njit(cache=False)
def _rollout_nb(s, d, theta, max_steps, step_m, half_m, gs, gd, tol, limit_rad,
                fs, fd, s_min, d_min, cell, i_max, j_max, cs, cd, radius, max_radius):  # fmt: skip
    """FieldPlanner.rollout for improved-plus (stop at the goal, no stall check); theta NaN
    for no heading. Returns the path (n, 2) and its end (0 max_steps, 1 collision, 2
    boundary, 3 success)."""
    path = np.empty((max_steps + 1, 2))
    path[0, 0], path[0, 1] = s, d
    n_obs = cs.shape[0]
    reason = 0
    n = 1
    for _ in range(max_steps):
        # the descent: bilinear blend of the four cells' flow, the nearest cell's on a ridge
        fi = min(max((s - s_min) / cell, 0.0), i_max)
        fj = min(max((d - d_min) / cell, 0.0), j_max)
        i, j = int(fi), int(fj)
        ti, tj = fi - i, fj - j
        w00, w10, w01, w11 = (1 - ti) * (1 - tj), ti * (1 - tj), (1 - ti) * tj, ti * tj
        vs = w00 * fs[i, j] + w10 * fs[i + 1, j] + w01 * fs[i, j + 1] + w11 * fs[i + 1, j + 1]
        vd = w00 * fd[i, j] + w10 * fd[i + 1, j] + w01 * fd[i, j + 1] + w11 * fd[i + 1, j + 1]
        if vs * vs + vd * vd < 0.25:
            ni, nj = i + (ti >= 0.5), j + (tj >= 0.5)
            vs, vd = fs[ni, nj], fd[ni, nj]
        want = math.atan2(vd, vs)
        if math.isnan(theta):
            theta = want
        else:
            delta = (want - theta + math.pi) % (2 * math.pi) - math.pi
            theta = theta + max(-limit_rad, min(limit_rad, delta))
        sn, dn = s + step_m * math.cos(theta), d + step_m * math.sin(theta)
        path[n, 0], path[n, 1] = sn, dn
        n += 1
        # the step against the discs near it (centres sorted by s)
        lo, hi = min(s, sn) - max_radius, max(s, sn) + max_radius
        ds, dd = sn - s, dn - d
        L2 = ds * ds + dd * dd
        if L2 == 0.0:
            L2 = 1e-18
        hit = False
        for k in range(n_obs):
            if cs[k] < lo:
                continue
            if cs[k] > hi:
                break
            t = min(1.0, max(0.0, ((cs[k] - s) * ds + (cd[k] - d) * dd) / L2))
            if math.hypot(cs[k] - s - t * ds, cd[k] - d - t * dd) < radius[k]:
                hit = True
                break
        if hit:
            reason = 1
            break
        if abs(dn) >= half_m:
            reason = 2
            break
        s, d = sn, dn
        if math.hypot(s - gs, d - gd) <= tol:
            reason = 3
            break
    return path[:n], reason


REASONS = ("max_steps", "collision", "boundary_collision", "success")


def rollout_args(fp: FieldPlanner) -> tuple:
    nav, p = fp.nav, fp.p
    g = nav.grid
    obs = fp.obstacles
    return (
        p.step_m, fp.width_m / 2.0, fp._gs, fp._gd, p.goal_tolerance_m, fp._turn_limit_rad,
        np.ascontiguousarray(nav._flow_s, dtype=float),
        np.ascontiguousarray(nav._flow_d, dtype=float),
        g.s_min_m, g.d_min_m, g.cell_m, g.ns - 1.000001, g.nd - 1.000001,
        np.ascontiguousarray(obs[:, 0]), np.ascontiguousarray(obs[:, 1]),
        np.ascontiguousarray(fp.radii, dtype=float), fp._max_radius,
    )  # fmt: skip


def median_us(fn, repeat: int) -> float:
    return 1e6 * median_s(fn, repeat)


def bench_rollout(repeat: int) -> None:
    p = PAPER_FIELD
    rng = np.random.default_rng(1)
    obs = np.stack([rng.uniform(8.0, 30.0, 6), rng.uniform(-1.2, 1.2, 6)], axis=1)
    fp = FieldPlanner("improved-plus", p, 3.0, (100.0, 0.0), obs, np.full(6, 0.3), (5.0, 30.0))
    steps = int(math.ceil(5.0 / p.step_m))
    args = rollout_args(fp)
    poses = [(float(s), float(d), float(h)) for s, d, h in
             zip(np.linspace(5.5, 24.0, 200), rng.uniform(-0.6, 0.6, 200),
                 rng.uniform(-0.3, 0.3, 200), strict=True)]  # fmt: skip
    t0 = time.perf_counter()
    _rollout_nb(*poses[0], steps, *args)
    jit_s = time.perf_counter() - t0
    same = steps_total = 0
    worst = 0.0
    reasons_differ = 0
    for s, d, h in poses:
        ours = fp.rollout(np.array([s, d]), steps, h, stop_at_goal=True, check_stall=False)
        path, why = _rollout_nb(s, d, h, steps, *args)
        reasons_differ += REASONS[why] != ours.reason
        if path.shape == ours.path.shape:
            worst = max(worst, float(np.abs(path - ours.path).max()))
            same += bool(np.array_equal(path, ours.path))
        else:
            worst = math.inf
        steps_total += len(ours.path) - 1
    rounds = max(3, repeat // 50)  # each round rolls out from all the poses
    py = median_us(
        lambda: [fp.rollout(np.array([s, d]), steps, h, True, False) for s, d, h in poses], rounds
    ) / len(poses)
    nb = median_us(lambda: [_rollout_nb(s, d, h, steps, *args) for s, d, h in poses], rounds) / len(
        poses
    )
    print(
        f"rollout (improved-plus, {steps} steps of {p.step_m} m, 6 obstacles, {len(poses)} poses, "
        f"{steps_total / len(poses):.0f} steps each on average):\n"
        f"  ours {py:7.1f} us a rollout, numba {nb:6.1f} us: {py / nb:5.1f} x; "
        f"paths bit for bit the same in {same}/{len(poses)} (largest difference {worst:.1e} m), "
        f"ends differ in {reasons_differ}; first call (JIT) {jit_s:.2f} s"
    )


# ---------------------------------------------------------------- the decoder


@njit(cache=False)
def _decode_nb(dist, refl, az_cd, step, stamp_s, frac, time_tab, cos_w, sin_w, offset, packed,
               out, out_u32):  # fmt: skip
    """Single-return decode into ``out`` (POINT_DTYPE rows) and its uint32 view; the count."""
    k = 0
    full = np.float32(36000.0)
    centi = np.float32(0.01)
    to_rad = np.float32(np.pi / 180.0)
    unit = np.float32(vlp16.DISTANCE_UNIT_M)
    for p in range(dist.shape[0]):
        for b in range(12):
            a0 = np.float32(az_cd[p, b])
            for c in range(32):
                raw = dist[p, b, c]
                if raw == 0:
                    continue
                slot = b * 32 + c
                d_m = np.float32(raw) * unit
                az = step[p] * frac[c] + a0
                if az >= full:
                    az -= full
                az *= centi
                rad = az * to_rad
                xy = d_m * cos_w[slot]
                out[k].x = xy * np.float32(math.cos(rad))
                out[k].y = xy * -np.float32(math.sin(rad))
                out[k].z = d_m * sin_w[slot] + offset[slot]
                out[k].distance_m = d_m
                out[k].azimuth_deg = az
                out[k].time_s = stamp_s[p] + time_tab[slot]
                out_u32[k, 5] = packed[slot] | np.uint32(refl[p, b, c])
                k += 1
    return k


def decode_nb(payload: bytes) -> np.ndarray:
    rec = vlp16.packet_view(vlp16.as_packet_array(payload))
    t = vlp16._tables("VLP16")
    blocks = rec["blocks"]
    dist = np.ascontiguousarray(blocks["returns"]["distance"])
    refl = np.ascontiguousarray(blocks["returns"]["reflectivity"])
    az_cd = np.ascontiguousarray(blocks["azimuth"])
    step = vlp16.block_azimuth_steps(az_cd, False).astype(np.float32).ravel()
    ref = int(rec["stamp_us"][0])
    stamps = rec["stamp_us"].astype(np.int64) - ref
    stamps = np.mod(stamps + vlp16.HOUR_US // 2, vlp16.HOUR_US) - vlp16.HOUR_US // 2
    out = np.empty(dist.size, dtype=vlp16.POINT_DTYPE)
    m = _decode_nb(dist, refl, az_cd, step, stamps.astype(np.float64) * 1e-6,
                   t.fraction_grid.ravel(), t.time[False], t.cos_w, t.sin_w, t.offset,
                   t.packed[int(vlp16.ReturnMode.STRONGEST)], out,
                   out.view(np.uint32).reshape(-1, 8))  # fmt: skip
    return out[:m]


def one_scan_of_packets() -> bytes:
    """One revolution (0.1 s) of the simulated VLP-16 in paper field 1 (bench_lidar's)."""
    _, world = paper_field_1()
    pose, _ = sensor_pose(world, 2.0, MountPose())
    return LidarEmitter(world, send=False).render(0.0, 0.1 - 1e-9, pose)


def bench_decoder(repeat: int) -> None:
    payload = one_scan_of_packets()
    t0 = time.perf_counter()
    got = decode_nb(payload)
    jit_s = time.perf_counter() - t0
    ours = vlp16.decode_packets(payload, vlp16.ReturnMode.STRONGEST)
    same_len = len(got) == len(ours)
    diffs = {}
    if same_len:
        for name in vlp16.POINT_DTYPE.names:
            a, b = got[name], ours[name]
            diffs[name] = int(np.count_nonzero(a != b))
    py = median_us(lambda: vlp16.decode_packets(payload, vlp16.ReturnMode.STRONGEST), repeat)
    nb = median_us(lambda: decode_nb(payload), repeat)
    worst_xyz = math.inf
    if same_len:
        worst_xyz = max(float(np.abs(got[f] - ours[f]).max()) for f in ("x", "y", "z"))
    print(
        f"decoder ({len(payload) // vlp16.PACKET_SIZE} single-return packets, "
        f"{len(ours)} points):\n"
        f"  ours {py:7.1f} us a scan, numba {nb:6.1f} us: {py / nb:5.1f} x; points differing "
        f"per field {diffs if same_len else 'counts differ'} (x, y, z at most {worst_xyz:.1e} m); "
        f"first call (JIT) {jit_s:.2f} s"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=300)
    a = ap.parse_args()
    print(f"numba {numba.__version__}, numpy {np.__version__}; {cpu_anchor()}")
    bench_rollout(a.repeat)
    bench_decoder(a.repeat)
    print(cpu_anchor())


if __name__ == "__main__":
    main()
