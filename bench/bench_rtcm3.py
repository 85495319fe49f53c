"""RTCM 3 corrections on the loop's side (printed, not pass/fail).

The cost of checking one second of corrections (the simulated caster's epoch: 1005, 1077 with
9 GPS satellites on 2 signals, 1087 with 6 GLONASS satellites) in ``Rtcm3Stream.feed`` (the
CRC-24Q of every byte, in Python), against the anchor of decoding one second of the simulated
receiver's NMEA (10 epochs of GST, GGA, RMC, HDT) in ``NmeaStream.feed``, which the loop
already does each second; and the same stream with a tenth of its bytes flipped (resync).

Usage: python bench/bench_rtcm3.py [--repeat N]
"""

from __future__ import annotations

import argparse
import random
import time

from drivers.nmea import NmeaStream
from drivers.rtcm3 import Rtcm3Stream
from sim_hw.gnss_emitter import GnssEmitter
from sim_hw.ntrip_caster import SimCaster
from sim_hw.state import TrueState


def _best(fn, repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=200)
    args = ap.parse_args()
    caster = SimCaster()
    try:
        rtcm = b"".join(caster.epoch_frames(1.0))
    finally:
        caster.close()
    nmea = GnssEmitter().step(0.0, 1.0, TrueState(0.0, 0.0, 0.0, 0.5, 0.0))
    rng = random.Random(1)
    noisy = bytearray(rtcm)
    for i in rng.sample(range(len(noisy)), len(noisy) // 10):
        noisy[i] ^= 0xFF
    anchor = _best(lambda: NmeaStream().feed(nmea), args.repeat)
    good = _best(lambda: Rtcm3Stream().feed(rtcm), args.repeat)
    bad = _best(lambda: Rtcm3Stream().feed(bytes(noisy)), args.repeat)
    print(f"one second of NMEA ({len(nmea)} bytes) decoded: anchor {anchor * 1e3:.3f} ms")
    print(f"one second of RTCM ({len(rtcm)} bytes) checked: {good / anchor:.2f} x the anchor")
    print(f"the same with 10% of its bytes flipped (resync): {bad / anchor:.2f} x the anchor")


if __name__ == "__main__":
    main()
