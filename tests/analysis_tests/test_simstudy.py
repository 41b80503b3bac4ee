"""The simulation-study helpers of analysis.simstudy (issue 15): the overdispersed generator, the paired
RMSE ratio with its bootstrap interval, coverage with its Monte Carlo error."""
import math

import numpy as np
import pytest

from analysis.simstudy import (condition_counts, coverage, dispersion_ratio, observer_alphas, observer_minutes,
                               paired_design_draws, paired_rmse_ratio, pooled_counts, population_threshold)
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


def test_paired_designs_share_the_main_answers_and_add_catch_trials():
    truths = [(8.0, 2.5, 0.05, 0.03), (5.0, 3.0, 0.10, 0.02)]
    pm, pc, um, uc = paired_design_draws(truths, LEVELS, 11, 0.2, 2, 4)
    assert pm.shape == um.shape == (2, 11, 6) and pc.shape == (2, 11) and uc.shape == (2, 11, 2)
    assert np.all(pc[1] == 0.10)
    x0, k0, n0 = condition_counts(pm[1], pc[1], um[1], uc[1], LEVELS, 0)
    x2, k2, n2 = condition_counts(pm[1], pc[1], um[1], uc[1], LEVELS, 2)
    assert x0.tolist() == LEVELS.tolist() and n0.tolist() == [11] * 6
    assert x2.tolist() == [0.0] + LEVELS.tolist() and n2.tolist() == [22] + [11] * 6
    assert k2[1:].tolist() == k0.tolist() and 0 <= k2[0] <= 22        # the same main answers in both designs
    assert observer_minutes(240, 1.5, 0.5, 2.0) == pytest.approx(240 * (1.5 * math.exp(0.125) + 2.0) / 60)


@pytest.mark.parametrize("catch", [0, 2])
def test_recovery_on_a_small_set_with_and_without_catch_trials(catch):
    """The project's fitter (unchanged) recovers ε̂25 from a paired study of many observers, either design."""
    from analysis.config import AnalysisConfig
    from analysis.fitting import fit_group
    from analysis.groups import ALL, Group
    truth = (8.0, 2.5, 0.05, 0.03)
    pm, pc, um, uc = paired_design_draws([truth], LEVELS, 200, 0.0, 2, 5)
    x, k, n = condition_counts(pm[0], pc[0], um[0], uc[0], LEVELS, catch)
    rec = fit_group(Group("condition", "m", "o", "i", ALL, x, k, n), AnalysisConfig(n_boot=0, families=("weibull",)))
    assert rec.ok and rec.threshold(0.25)["value"] == pytest.approx(threshold(0.25, *truth).value, abs=1.0)
