"""Pose benchmarks (printed, not pass/fail).

1. NMEA sentences per second through drivers.nmea.NmeaStream (framing, checksum, decode into
   messages) against pynmea2's bare ``parse`` of the same lines (the anchor), as a ratio.
2. Microseconds per EKF predict (one 20 ms sub-step) + update (GNSS position, heading, gyro).
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import pynmea2

from drivers.nmea import NmeaStream, render_gga, render_gst, render_hdt, render_rmc
from mower_base.messages import GnssFix, GnssHeading, ImuSample, Odometry
from mower_ctl.fusion import PoseEkf

LOGS = Path(__file__).resolve().parents[1] / "tests" / "data" / "nmea"  # gpsd's, BSD-2-Clause


def corpus() -> bytes:
    """Real logs (comment lines removed) plus a simulated 10 Hz RTK stream."""
    parts = []
    for p in sorted(LOGS.glob("*.log")):
        parts += [ln for ln in p.read_bytes().splitlines(keepends=True) if not ln.startswith(b"#")]
    for k in range(2000):
        t = 0.1 * k
        lat, lon = 36.2 + 1e-7 * k, 117.1 + 1e-7 * k
        parts += [
            render_gst(t, 0.015, 0.015, 0.03),
            render_gga(t, lat, lon, 4, age_s=1.0),
            render_rmc(t, "131226", lat, lon, 0.5, 45.0),
            render_hdt(45.0),
        ]
    return b"".join(parts)


def best_of(fn, repeat: int = 5) -> float:
    best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def bench_nmea() -> None:
    data = corpus()
    lines = [ln.decode("ascii", "replace").strip() for ln in data.splitlines()]
    lines = [ln for ln in lines if ln.startswith("$")]

    def ours() -> None:
        NmeaStream().feed(data)

    def bare() -> None:
        for ln in lines:
            try:
                pynmea2.parse(ln)
            except (pynmea2.ParseError, ValueError, AttributeError, TypeError):
                pass

    s = NmeaStream()
    s.feed(data)
    n = sum(s.stats.sentences.values()) + sum(s.stats.rejects.values())
    t_ours, t_bare = best_of(ours), best_of(bare)
    print(f"NMEA corpus: {len(data)} bytes, {len(lines)} '$' lines, {n} sentences framed")
    print(f"  NmeaStream.feed      : {n / t_ours:10.0f} sentences/s")
    print(f"  pynmea2.parse (bare) : {len(lines) / t_bare:10.0f} sentences/s")
    print(f"  ratio stream / bare  : {(n / t_ours) / (len(lines) / t_bare):.2f}")


def bench_ekf(n: int = 3000) -> None:
    fix = [
        GnssFix(
            0.02 * (i + 1), 36.2, 117.1 + 1e-9 * i, 150.0, 4, sigma_lat_m=0.015, sigma_lon_m=0.015
        )
        for i in range(n)
    ]

    def run(kind: str) -> float:
        e = PoseEkf((36.2, 117.1, 150.0))
        e.handle(GnssHeading(0.0, 90.0))
        e.handle(GnssFix(0.0, 36.2, 117.1, 150.0, 4, sigma_lat_m=0.015, sigma_lon_m=0.015))
        t0 = time.perf_counter()
        for i in range(n):
            t = 0.02 * (i + 1)
            if kind == "gnss":
                e.handle(fix[i])  # predict 20 ms + 2-D gated update
            elif kind == "heading":
                e.handle(GnssHeading(t, 90.0))
            elif kind == "gyro":
                e.handle(ImuSample(t, gyro_radps=(0.0, 0.0, 0.0)))
            elif kind == "odometry":
                e.handle(Odometry(t, 0.02, 0.01, 0.0, 0.5, 0.0))
            else:
                e.predict_to(t)
        return (time.perf_counter() - t0) / n * 1e6

    print(f"EKF (7 states, fusion.KalmanState), {n} iterations, best of 3:")
    pred = min(run("predict") for _ in range(3))
    print(f"  predict only (20 ms)          : {pred:7.1f} us")
    for kind in ("gnss", "heading", "gyro", "odometry"):
        us = min(run(kind) for _ in range(3))
        print(f"  predict + {kind:9s} update    : {us:7.1f} us")


if __name__ == "__main__":
    bench_nmea()
    bench_ekf()
