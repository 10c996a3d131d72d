"""The identification's stated 1-sigma (tricopter_gcs.analysis.identify): the delete-one-block jackknife
against least squares' own standard error, on data whose true scatter is known by construction.

- independent noise: the jackknife agrees with the textbook standard error of the slope;
- residuals correlated over seconds (an AR(1) process with a 1 s time constant at 250 Hz, as a model error
  that drifts along a flight): the white-noise formula states a sigma several times too small (its scatter
  over repeated flights shows it), the jackknife states one that covers the truth in about 95 % of them.
"""
from __future__ import annotations

import numpy as np
import pytest

from tricopter_gcs.analysis.flight_data import first_order_lag
from tricopter_gcs.analysis.identify import BlockLS, jackknife_sigma


def _slope_and_sigmas(x: np.ndarray, y: np.ndarray) -> tuple[float, float, float]:
    bl = BlockLS(np.column_stack([x, np.ones(len(x))]), y)
    b, rss = bl.fit()
    n = len(y)
    se_white = float(np.sqrt(rss / (n - 2) / np.sum((x - x.mean()) ** 2)))
    jk = float(jackknife_sigma(bl.fit_all()[0][1:, 0]))
    return float(b[0]), se_white, jk


def _ar1(rng: np.random.Generator, n: int, tau_samples: float) -> np.ndarray:
    """Unit-variance AR(1) noise with a correlation time of ``tau_samples`` samples (white noise through
    the first-order lag the identification itself uses), started in its stationary state."""
    e = rng.standard_normal(n)
    a = 1.0 - np.exp(-1.0 / tau_samples)
    e[0] *= np.sqrt((2 - a) / a)
    return first_order_lag(e, np.arange(n, dtype=float), tau_samples) * np.sqrt((2 - a) / a)


def test_block_sums_give_the_full_least_squares_fit():
    rng = np.random.default_rng(1)
    x = np.column_stack([rng.standard_normal(997), np.ones(997)])
    y = x @ np.array([2.5, -0.3]) + 0.1 * rng.standard_normal(997)
    b, rss = BlockLS(x, y).fit()
    ref, res, *_ = np.linalg.lstsq(x, y, rcond=None)
    assert b == pytest.approx(ref, rel=1e-10)
    assert rss == pytest.approx(float(res[0]), rel=1e-8)
    # leaving out stretch 3 is the fit on the other rows
    keep = np.ones(10, dtype=bool)
    keep[3] = False
    rows = np.concatenate([blk for i, blk in enumerate(np.array_split(np.arange(997), 10)) if i != 3])
    ref3 = np.linalg.lstsq(x[rows], y[rows], rcond=None)[0]
    assert BlockLS(x, y).fit(keep)[0] == pytest.approx(ref3, rel=1e-10)
    assert BlockLS(x, y).fit_all()[0][1 + 3] == pytest.approx(ref3, rel=1e-10)
    assert BlockLS(x, y).fit_all()[0][0] == pytest.approx(ref, rel=1e-10)


def test_jackknife_matches_the_textbook_sigma_for_independent_noise():
    rng = np.random.default_rng(2)
    ratios = []
    for _ in range(40):
        x = rng.standard_normal(5000)
        y = 1.7 * x + 0.5 * rng.standard_normal(5000)
        _, se, jk = _slope_and_sigmas(x, y)
        ratios.append(jk / se)
    # 10 blocks: the jackknife's own sigma scatters by about 1/sqrt(2 * 9) = 24 % from fit to fit
    assert np.median(ratios) == pytest.approx(1.0, abs=0.15)


def test_jackknife_covers_the_truth_where_the_white_noise_formula_does_not():
    rng = np.random.default_rng(3)
    n, corr, truth = 20000, 250.0, 1.7  # 80 s at 250 Hz, residuals correlated over 1 s
    inside_white = inside_jk = 0
    errors, stated_white = [], []
    flights = 60
    for _ in range(flights):
        x = _ar1(rng, n, 50.0)  # an excitation correlated over 0.2 s (manoeuvres)
        y = truth * x + 0.5 * _ar1(rng, n, corr)
        b, se, jk = _slope_and_sigmas(x, y)
        errors.append(b - truth)
        stated_white.append(se)
        inside_white += abs(b - truth) <= 2 * se
        inside_jk += abs(b - truth) <= 2 * jk
    # the white-noise formula: its stated sigma is several times below the real scatter over the flights
    assert np.std(errors) > 3 * np.median(stated_white)
    assert inside_white < 0.6 * flights
    # the jackknife: about 95 % (10 blocks: a t distribution with 9 degrees of freedom, 2 sigma covers 92 %)
    assert inside_jk >= 0.85 * flights
