"""The area-method edge and the grouped robust line fits of vision/edges.py."""

import numpy as np
import pytest

from vdock.vision.edges import fit_lines_grouped, step_positions


def test_area_method_is_exact_for_any_symmetric_blur():
    fine = np.linspace(-0.5, 11.5, 12001)  # 1000 samples per pixel, pixel i covers [i - 0.5, i + 0.5]
    for edge in (4.3, 5.5, 6.85):
        for half in (0.0, 0.7, 1.5):
            # a step at ``edge`` blurred by a box of half-width ``half``, then area-sampled
            prof = (fine >= edge).astype(float)
            if half:
                k = int(half * 1000)
                prof = np.convolve(np.pad(prof, k, mode="edge"), np.ones(2 * k + 1) / (2 * k + 1), mode="valid")
            px = prof[:-1].reshape(12, 1000).mean(axis=1)
            assert step_positions(px[None, :] * 100 + 20, 0.0)[0] == pytest.approx(edge, abs=0.01)


def test_grouped_fits_reject_an_outlier_and_skip_nans():
    """One outlier among 10 points: the scale is taken without each group's worst point (with
    it, no point of 10 could ever be 3 sigma out)."""
    rng = np.random.default_rng(0)
    t = np.tile(np.arange(10.0), 3)
    g = np.repeat(np.arange(3), 10)
    truth = [(5.0, 0.5), (-2.0, 0.0), (100.0, -1.0)]
    e = np.array([truth[k][0] + truth[k][1] * ti for ti, k in zip(t, g)]) + rng.normal(0, 0.05, 30)
    e[3] += 8.0  # an outlier in group 0
    e[15] = np.nan  # a missing point in group 1
    c0, c1, n, rms = fit_lines_grouped(t, e, g, 4)
    for k, (a, b) in enumerate(truth):
        assert c0[k] == pytest.approx(a, abs=0.1) and c1[k] == pytest.approx(b, abs=0.02)
    assert n.tolist() == [9, 9, 10, 0] and rms[0] < 0.1  # the outlier and the NaN are out; group 3 is empty


def test_slope_prior_holds_a_noisy_short_line_to_its_mean():
    rng = np.random.default_rng(1)
    t = np.arange(6.0)
    g = np.zeros(6, int)
    e = 50.0 + rng.normal(0, 0.4, 6) + np.array([0, 0, 0, 0, 1.2, 1.2])  # a clutter edge tilts the last rows
    free = fit_lines_grouped(t, e, g, 1)
    held = fit_lines_grouped(t, e, g, 1, slope_prior=(np.zeros(1), np.full(1, (0.25 / 0.01) ** 2)))
    assert abs(held[1][0]) < 0.1 * abs(free[1][0]) and abs(free[1][0]) > 0.1
