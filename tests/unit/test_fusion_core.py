"""The pose filter's own Kalman update (mower_ctl/fusion.py ``KalmanState``) against the one it
replaced, filterpy's ``ExtendedKalmanFilter.update``: the same filter driven by both, message by
message, over simulated runs (GNSS, heading, IMU, odometry, row fits with and without the map's
trunks, a jump the gate rejects, a lasting offset that resets the position, a float solution).
After every message the two agree on every decision (used or not, the counters) and on the
state and the covariance to the bit: the same operations in the same order."""

from __future__ import annotations

import numpy as np
import pytest
from filterpy.kalman import ExtendedKalmanFilter

from mower_ctl.fusion import KalmanState, N, PoseEkf
from sim_hw.gnss_emitter import Degradation
from tests.unit import test_fusion
from tests.unit.test_fusion_rows import FLOAT_2D, row_fits


class FilterpyState:
    """The update as mower_ctl/fusion.py made it before: filterpy's generic EKF update, given
    the innovation already wrapped (``z = y``, ``h(x) = 0``), Joseph form."""

    def __init__(self, x: np.ndarray, P: np.ndarray) -> None:
        self.x, self.P = x, P

    def correct(self, y: np.ndarray, H: np.ndarray, R: np.ndarray) -> None:
        f = ExtendedKalmanFilter(dim_x=N, dim_z=len(y))
        f.x, f.P = self.x, self.P
        f.update(y, HJacobian=lambda _x: H, Hx=lambda _x: np.zeros_like(y), R=R)
        self.x, self.P = f.x, f.P


class Twin(PoseEkf):
    """This filter and a copy on filterpy's update, fed the same messages, compared after each."""

    compared = 0  # messages after which the two were compared

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.ref = PoseEkf(*args, **kwargs)
        self.ref.ekf = FilterpyState(self.ref.ekf.x, self.ref.ekf.P)

    def handle(self, msg: object) -> bool:
        used = super().handle(msg)
        assert self.ref.handle(msg) == used
        self._compare()
        return used

    def pose(self, now_s=None):
        p = super().pose(now_s)
        assert p == self.ref.pose(now_s)
        return p

    def _compare(self) -> None:
        assert self.ref.counters == self.counters
        assert np.array_equal(self.x, self.ref.x) and np.array_equal(self.P, self.ref.P)
        Twin.compared += 1


CASES = {
    "rtk fixed": dict(),
    "float, rows with the map's trunks": dict(
        schedule=FLOAT_2D, extra=row_fits(along_sigma_m=0.05), duration_s=20.0
    ),
    "float, rows without trunks": dict(schedule=FLOAT_2D, extra=row_fits(), duration_s=20.0),
    "a jump, then a lasting offset (a reset)": dict(
        schedule=(
            Degradation(8.0, 9.0, offset_enu_m=(2.0, 0.0)),
            Degradation(14.0, 40.0, offset_enu_m=(0.6, -0.4)),
        ),
        duration_s=25.0,
    ),
    "float, then no fix": dict(
        schedule=(Degradation(5.0, 10.0, "rtk_float"), Degradation(10.0, 13.0, "no_fix")),
        duration_s=18.0,
        heading="KSXT",
    ),
}


@pytest.mark.parametrize("case", list(CASES))
def test_the_update_matches_filterpys(case, monkeypatch) -> None:
    monkeypatch.setattr(test_fusion, "PoseEkf", Twin)
    Twin.compared = 0
    run = test_fusion.simulate(**CASES[case])
    ekf = run.ekf
    assert isinstance(ekf, Twin)
    assert Twin.compared > 1000
    used = {k: v for k, v in ekf.counters.items() if k.endswith("_accepted")}
    assert used.get("gnss_accepted", 0) > 50 and used.get("odometry_speed_accepted", 0) > 500
    if "rows" in case:
        assert used["rows_accepted"] > 50
    if "trunks" in case and "without" not in case:
        assert used["rows_along_accepted"] > 50
    if "reset" in case:
        assert ekf.counters["gnss_reset"] == 1 and ekf.counters["gnss_rejected"] >= 10


def random_update(rng: np.random.Generator, m: int):
    """A covariance (scaled over 9 decades), a state, a sparse H of m rows, R, y."""
    A = rng.standard_normal((N, N))
    P = A @ A.T * rng.uniform(1e-6, 1e3)
    H = rng.standard_normal((m, N)) * (rng.random((m, N)) < 0.4)
    H[:, 0] += 1.0
    R = np.diag(rng.uniform(1e-3, 1.0, m))
    return rng.standard_normal((N, 1)), P, H, R, rng.standard_normal((m, 1))


def test_random_updates_are_filterpys_to_the_bit() -> None:
    rng = np.random.default_rng(1)
    for m in (1, 2):
        for _ in range(500):
            x, P, H, R, y = random_update(rng, m)
            ref = FilterpyState(x, P)
            ref.correct(y, H, R)
            new = KalmanState(x, P)
            new.correct(y, H, R)
            assert np.array_equal(new.x, ref.x) and np.array_equal(new.P, ref.P)
            assert new.P is not P and new.x is not x  # new arrays, as filterpy binds


def test_a_two_row_update_by_hand() -> None:
    """One 2-quantity update against the textbook formula written out here."""
    rng = np.random.default_rng(5)
    A = rng.standard_normal((N, N))
    P = A @ A.T + N * np.eye(N)
    x = rng.standard_normal((N, 1))
    H = rng.standard_normal((2, N))
    R = np.diag([0.3, 0.7])
    y = rng.standard_normal((2, 1))
    S = H @ P @ H.T + R
    s = KalmanState(x.copy(), P.copy())
    s.correct(y, H, R)
    K = P @ H.T @ np.linalg.inv(S)
    assert s.x == pytest.approx(x + K @ y, rel=1e-12)
    assert s.P == pytest.approx(P - K @ S @ K.T, rel=1e-9)
    assert np.allclose(s.P, s.P.T)
