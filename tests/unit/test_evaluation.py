"""The paper's evaluation model, eq. (9)-(13)."""

import numpy as np
import pytest

from mower_ctl.planning import evaluation as ev

# (S_total, omega_max, VF) of Tables 1-3, successes only
PAPER_ROWS = [
    (21.72, 72.8, 0.0428),
    (20.34, 15.9, 0.0505),
    (20.24, 10.1, 0.0543),
    (20.17, 6.97, 0.0589),
]


def test_straight_path():
    s = np.linspace(0.0, 20.0, 401)
    path = np.stack([s, np.full_like(s, 0.1)], axis=1)
    assert ev.path_length_m(path) == pytest.approx(20.0, abs=1e-9)
    assert ev.omega_max_deg_per_step(path) == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize("s_total, omega, vf", PAPER_ROWS)
def test_vf_reproduces_the_papers_tables(s_total, omega, vf):
    # The paper truncates VF to four decimals (0.05437 is printed 0.0543).
    assert np.floor(ev.value_function(True, s_total, omega) * 1e4) / 1e4 == pytest.approx(vf)


def test_failures_score_zero_and_headline_ratio():
    assert ev.value_function(False, 16.92, 68.4) == 0.0
    assert ev.value_function(False, 13.69, 51.95) == 0.0
    assert (21.72 - 20.34) / 20.34 == pytest.approx(0.0678, abs=1e-4)  # "6.78% shorter"


def test_omega_is_max_heading_change_per_step_and_wraps():
    # a square corner: one 90 deg turn
    path = np.array([[0, 0], [1, 0], [2, 0], [2, 1], [2, 2]], float)
    assert ev.omega_max_deg_per_step(path) == pytest.approx(90.0)
    # crossing +-180 deg is a small turn, not 359 deg
    path = np.array([[0, 0], [-1, 0.01], [-2, -0.01]], float)
    assert ev.omega_max_deg_per_step(path) < 2.0
    assert ev.omega_max_deg_per_step(path, step_time_s=2.0) < 1.0


def test_clearance_uses_segments():
    path = np.array([[0.0, 0.0], [2.0, 0.0]])
    obs = np.array([[1.0, 0.25], [5.0, 0.0]])
    assert ev.min_clearance_m(path, obs) == pytest.approx(0.25)


@pytest.mark.parametrize("shape", ["walk", "wave", "u-turn"])
def test_polyline_distances_are_the_brute_force_numbers(shape):
    """Every point against every segment gives the same numbers, for any k and block size:
    random walks, a wavy row, and a row driven back 0.5 m beside itself (the nearest
    midpoints of a U-turn belong to the other leg)."""
    rng = np.random.default_rng(["walk", "wave", "u-turn"].index(shape))
    for _ in range(6):
        n = int(rng.integers(2, 300))
        if shape == "walk":
            line = np.cumsum(rng.normal(0.0, 1.0, (n, 2)), axis=0)
        else:
            s = np.linspace(0.0, 50.0, n)
            line = np.column_stack([s, np.sin(s / 3.0)])
            if shape == "u-turn":
                line = np.vstack([line, line[::-1] + [0.0, 0.5]])
        pts = rng.uniform(line.min(axis=0) - 2.0, line.max(axis=0) + 2.0, (500, 2))
        want = ev.segment_point_distances(line[:-1], line[1:], pts).min(axis=0)
        k, block = int(rng.integers(1, 20)), int(rng.integers(50, 5000))
        assert np.array_equal(ev.polyline_distances_m(pts, line, k=k, max_block=block), want)
