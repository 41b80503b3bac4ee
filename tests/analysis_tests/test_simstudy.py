"""The simulation-study helpers of analysis.simstudy (issue 15): the overdispersed generator, the paired
RMSE ratio with its bootstrap interval, coverage with its Monte Carlo error."""
import math

import numpy as np
import pytest

from analysis.simstudy import (coverage, dispersion_ratio, observer_alphas, paired_rmse_ratio, pooled_counts,
                               population_threshold)
from experiment.psychometric import psi, threshold

LEVELS = np.array([3, 6, 9, 12, 15, 18], float)
TRUTH = (8.0, 2.5, 0.05, 0.03)


def test_observers_alpha_has_the_intended_log_normal_spread():
    a = observer_alphas(8.0, 20000, 0.3, np.random.default_rng(0))
    assert np.std(np.log(a / 8.0), ddof=1) == pytest.approx(0.3, abs=0.01)
    assert np.median(a) == pytest.approx(8.0, rel=0.02)
    assert np.all(observer_alphas(8.0, 11, 0.0, None) == 8.0)


def test_pooled_counts_are_overdispersed_only_when_observers_differ():
    rng = np.random.default_rng(1)

    def sets(spread, trials):
        return np.array([pooled_counts(LEVELS, *TRUTH, observers=11, trials=trials, alpha_spread=spread,
                                       rng=rng)[0] for _ in range(2000)])
    K0, K3, K3x8 = sets(0.0, 1), sets(0.3, 1), sets(0.3, 8)
    # identical observers: binomial levels, per level and in total, with mean counts n ψ
    assert np.all(np.abs(dispersion_ratio(K0, 11) - 1) < 0.15) and abs(dispersion_ratio(K0, 11, total=True) - 1) < 0.15
    assert K0.mean(axis=0) == pytest.approx(11 * psi(LEVELS, *TRUTH), abs=0.2)
    # 30 % spread, one trial per observer and level: each level still binomial, the set's total is not
    assert np.all(np.abs(dispersion_ratio(K3, 11) - 1) < 0.15)
    assert dispersion_ratio(K3, 11, total=True) > 1.25
    # several trials per observer and level (a scene pooled over materials): each level overdispersed
    mid = (LEVELS >= 6) & (LEVELS <= 12)                     # where ψ changes fastest with α
    assert np.all(dispersion_ratio(K3x8, 88)[mid] > 1.5)


def test_pooled_counts_with_catch_trials_per_level():
    x = np.array([0, 3, 6, 9, 12, 15, 18], float)
    k, n, a = pooled_counts(x, *TRUTH, observers=11, trials=[2, 1, 1, 1, 1, 1, 1], rng=0)
    assert n.tolist() == [22] + [11] * 6 and len(a) == 11 and np.all((0 <= k) & (k <= n))


def test_population_threshold_is_equation_5_without_spread_and_the_mixture_with_it():
    assert population_threshold(0.25, *TRUTH) == pytest.approx(threshold(0.25, *TRUTH).value)
    e = population_threshold(0.25, *TRUTH, alpha_spread=0.3)
    z = np.random.default_rng(2).normal(0, 0.3, 400000)
    assert np.mean(psi(e, 8.0 * np.exp(z), *TRUTH[1:])) == pytest.approx(0.25, abs=0.002)
    assert population_threshold(0.25, 8.0, 2.5, 0.3, 0.03, alpha_spread=0.3) == 0.0


def test_paired_rmse_ratio_on_known_inputs():
    a = np.array([1.0, -1.0, 1.0, -1.0])
    r, lo, hi = paired_rmse_ratio(a, 2 * a, n_boot=200)
    assert r == pytest.approx(0.5) and lo == pytest.approx(0.5) and hi == pytest.approx(0.5)
    rng = np.random.default_rng(3)
    b = rng.normal(0, 1, 400)
    a = 0.8 * b + rng.normal(0, 0.1, 400)
    r, lo, hi = paired_rmse_ratio(a, b, n_boot=2000, seed=1)
    assert r == pytest.approx(math.sqrt(np.mean(a ** 2) / np.mean(b ** 2)))
    assert lo < r < hi and 0.75 < lo and hi < 0.86              # paired: narrow around 0.8
    with pytest.raises(ValueError):
        paired_rmse_ratio(a, b[:10])


def test_coverage_and_its_monte_carlo_error():
    p, se = coverage([0, 0, 2, 0], [1, 1, 3, 1], 0.5)
    assert p == 0.75 and se == pytest.approx(math.sqrt(0.75 * 0.25 / 4))
