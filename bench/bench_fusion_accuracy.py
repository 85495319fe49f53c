"""Fusion accuracy along a simulated 20 m row at 0.5 m/s (tests/unit/test_fusion.py's run):
RTK fixed, 10 s of GNSS silence, a 2 m RTK jump. Printed, never asserted.

    python bench/bench_fusion_accuracy.py
"""

import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "unit"))
from test_fusion import Degradation, simulate  # noqa: E402


def main() -> None:
    r = simulate()
    e = r.arr("err_xy", 2.0)
    print(
        f"RTK fixed: position RMS {np.sqrt(np.mean(e**2)) * 1e3:.1f} mm, "
        f"max {e.max() * 1e3:.1f} mm, "
        f"heading error max {math.degrees(r.arr('err_yaw', 2.0).max()):.3f} deg, "
        f"gyro bias {r.ekf.gyro_bias_radps:.5f} rad/s, odometry scale {r.ekf.odo_scale:.4f}"
    )
    r = simulate((Degradation(20.0, 30.0, "silent"),))
    i1 = int(np.searchsorted(np.array(r.t), 30.0)) - 1
    print(
        f"GNSS silent 10 s: drift {r.err_xy[i1] * 1e3:.1f} mm, reported sigma "
        f"{r.sigma_xy[i1] * 1e3:.1f} mm, GNSS age {r.gnss_age[i1]:.2f} s"
    )
    r = simulate((Degradation(20.0, 21.0, offset_enu_m=(2.0, 0.0)),), duration_s=30.0)
    print(
        f"2 m jump for 1 s: {r.ekf.counters.get('gnss_rejected')} fixes rejected, "
        f"error max {max(r.arr('err_xy', 19, 23)) * 1e3:.1f} mm during it"
    )


if __name__ == "__main__":
    main()
