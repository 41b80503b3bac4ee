"""analysis.bootstrap: determinism, intervals, deviance p-value, recovery and coverage (loose band);
its speed is bench/fit.py's."""
import dataclasses
import math

import numpy as np
import pytest

from experiment.psychometric import psi, threshold

from analysis.bootstrap import bootstrap, extra_starts, percentile_interval, refit
from analysis.fit import Solver, fit, log_binom_coef

LEVELS0 = np.array([0, 3, 6, 9, 12, 15, 18], float)
TRUE = (10.0, 2.5, 0.05, 0.03)


def _data(seed, levels=LEVELS0, n_obs=11):
    rng = np.random.default_rng(seed)
    n = np.full(len(levels), n_obs)
    return levels, rng.binomial(n, psi(levels, *TRUE)), n


def test_deterministic_given_seed():
    f = fit(*_data(1))
    a = bootstrap(f, 200, seed=42)
    b = bootstrap(f, 200, seed=42)
    c = bootstrap(f, 200, seed=43)
    assert np.array_equal(a.samples, b.samples) and a.p_deviance == b.p_deviance
    assert not np.array_equal(a.samples, c.samples)
    g = bootstrap(f, 200, seed=np.random.default_rng(42))
    assert np.array_equal(a.samples, g.samples)


def test_intervals_nested_and_around_the_estimate():
    f = fit(*_data(2))
    r = bootstrap(f, 1000, seed=0)
    assert set(r.thresholds) == {0.25, 0.5, 0.75}
    for p, t in r.thresholds.items():
        assert t.value == pytest.approx(f.threshold(p).value)
        lo95, hi95 = t.ci95
        lo68, hi68 = t.ci68
        assert lo95 <= lo68 <= hi68 <= hi95
        assert lo95 <= t.value <= hi95
    # Thresholds rise with p, so do the medians of their bootstrap samples.
    med = np.median(r.samples, axis=0)
    assert med[0] <= med[1] <= med[2]
    assert r.samples.shape == (1000, 3) and r.params.shape == (1000, 4)
    assert r.n_not_converged == 0


def test_refits_reach_the_full_multistart_optimum():
    f = fit(*_data(3))
    rng = np.random.default_rng(9)
    K = rng.binomial(f.n.astype(int), f.psi(f.x), size=(25, len(f.x))).astype(float)
    m = Solver(f.x, f.options)
    th, obj, conv = refit(m, f.theta, K, f.n, extra_starts(m, f))
    for i in range(len(K)):
        if K[i].sum() in (0, f.n.sum()):
            continue
        full = fit(f.x, K[i], f.n)
        # Same objective up to the binomial constant, which fit() adds back.
        mine = -obj[i] + log_binom_coef(K[i], f.n)
        assert mine == pytest.approx(full.logpost, abs=1e-6)


def test_1000_refits_converge_and_each_sample_is_its_refits_thresholds():
    """The analysis default of 1000 refits: every refit converges and every sample row holds the thresholds
    (equation 5, below → 0, above → inf) of that refit's own parameters.  How long it takes is
    bench/fit.py's part C (beside one fit() per sample as the baseline), not a test's."""
    f = fit(*_data(4))
    r = bootstrap(f, 1000, seed=0)
    assert r.samples.shape == (1000, 3) and r.params.shape == (1000, 4) and r.n_not_converged == 0
    x_max = float(f.x.max())
    for i in range(0, 1000, 7):
        for j, p in enumerate((0.25, 0.5, 0.75)):
            t = threshold(p, *r.params[i], x_max=x_max)
            assert r.samples[i, j] == pytest.approx(t.value, rel=1e-9), (i, p)
    assert np.all(np.isfinite(r.deviances)) and r.seconds > 0


def test_deviance_p_value():
    good = fit(*_data(5, n_obs=50))
    r = bootstrap(good, 300, seed=1)
    assert 0.01 < r.p_deviance <= 1.0 and r.deviance == pytest.approx(good.deviance)
    n = np.full(7, 200)
    zigzag = np.array([10, 150, 40, 160, 60, 190, 80])        # no ψ of eq. 3 fits this
    bad = fit(LEVELS0, zigzag, n)
    assert "non_monotonic" in bad.flags
    rb = bootstrap(bad, 300, seed=1)
    assert rb.p_deviance <= 2 / 301


def test_degenerate_fit_gives_nan_intervals():
    f = fit(LEVELS0, np.zeros(7), np.full(7, 11))
    r = bootstrap(f, 100, seed=0)
    assert r.reason and math.isnan(r.p_deviance)
    assert all(math.isnan(t.ci95[0]) and t.status == "undefined" for t in r.thresholds.values())


def test_below_and_above_fractions():
    n = np.array([22] + [11] * 6)                                # two catch trials per observer
    f = fit(LEVELS0, np.array([12, 5, 5, 7, 9, 10, 10]), n)     # high false-alarm rate (12 of 22)
    r = bootstrap(f, 400, seed=0)
    t = r[0.25]
    assert t.frac_below > 0.2                                   # γ* ≥ 0.25 often
    assert t.ci95[0] == 0.0                                      # "below" enters as 0
    assert 0 <= t.frac_above <= 1 and 0 <= t.frac_extrapolated <= 1


def test_percentile_interval_with_infinities():
    v = np.r_[np.linspace(1, 2, 90), np.full(10, np.inf)]
    lo, hi = percentile_interval(v, 0.95)
    assert lo == pytest.approx(np.quantile(np.linspace(1, 2, 90), 0.025 * 100 / 90), abs=0.05)
    assert hi == math.inf
    lo, hi = percentile_interval(v, 0.68)
    assert math.isfinite(hi)
    assert all(math.isnan(x) for x in percentile_interval([np.nan], 0.95))


def test_one_and_thousands_of_observers():
    x, k, n = _data(6, n_obs=1)
    f = fit(x, k, n)
    if f.ok:                                                     # one observer may see all or nothing
        r = bootstrap(f, 200, seed=0)
        assert r.samples.shape == (200, 3)
    x, k, n = _data(6, n_obs=5000)
    r = bootstrap(fit(x, k, n), 200, seed=0)
    lo, hi = r[0.25].ci95
    true = threshold(0.25, *TRUE).value
    assert lo <= true <= hi and hi - lo < 1.0


def test_recovery_and_coverage_loose_band():
    """60 simulated 11-observer sets with catch trials, 200 refits each.

    The study itself (>= 500 sets, 1000 refits, target 0.92–0.98) is
    bench/fit.py; this only guards against gross errors.
    """
    # 60 sets (was 100; a set's fit, not its refits, is the cost).  Four seeds of 100 sets gave
    # coverage 0.95–0.98, bias 0.29–0.43, RMSE 1.0–1.1.  At a true coverage of 0.95 the band's
    # 0.85 fails with 60 sets with probability 7e-4 (binomial, >= 10 misses), at 0.96 1.3e-4;
    # the bias bound 1.0 is 3.9 standard errors (sd 1.1 / sqrt 60) above 0.45: 5e-5.
    rng = np.random.default_rng(2024)
    true = threshold(0.25, *TRUE).value
    n = np.full(7, 11)
    est, hit = [], []
    for _ in range(60):
        k = rng.binomial(n, psi(LEVELS0, *TRUE))
        f = fit(LEVELS0, k, n)
        assert f.ok
        r = bootstrap(f, 200, seed=rng)
        lo, hi = r[0.25].ci95
        est.append(f.threshold().value)
        hit.append(lo <= true <= hi)
    est = np.asarray(est)
    assert abs(np.mean(est) - true) < 1.0
    assert np.sqrt(np.mean((est - true) ** 2)) < 2.5
    assert 0.85 <= np.mean(hit) <= 1.0


def test_predictive_generator_is_psi_hat_when_determined_and_leaves_the_bound_when_not():
    from analysis.bootstrap import GENERATOR_GAMMA_PRIOR, generator_options, predictive_psi
    rng = np.random.default_rng(3)
    # 1100 observers: the posterior is narrow, ψ̄ = ψ̂ to well under 1 %
    x = LEVELS0
    n = np.full(len(x), 1100)
    k = np.round(n * psi(x, *TRUE))
    f = fit(x, k, n)
    pbar, ess = predictive_psi(Solver(f.x, f.options), f, rng)
    assert ess > 500 and np.max(np.abs(pbar - f.psi(x))) < 0.005
    # 11 observers, no false alarm at ε = 0: γ̂ sits near 0, ψ̄(0) keeps the rates the data allow
    n = np.full(len(x), 11)
    k = np.array([0, 1, 3, 6, 8, 10, 11])
    f = fit(x, k, n)
    pbar, ess = predictive_psi(Solver(f.x, f.options), f, rng)
    assert ess >= 50 and f.gamma < 0.03 and pbar[0] > f.gamma + 0.005
    assert np.all(np.diff(pbar) > 0) and 0 < pbar[0] < pbar[-1] < 1
    # the generator's weaker γ prior keeps more of the guess rates 11 observers cannot exclude
    gen = generator_options(f.options)
    assert gen.gamma_prior == GENERATOR_GAMMA_PRIOR and dataclasses.replace(gen, gamma_prior=f.options.gamma_prior) == f.options
    pgen, ess = predictive_psi(Solver(f.x, gen), f, np.random.default_rng(3))
    assert ess >= 50 and pgen[0] > pbar[0] and np.max(np.abs(pgen[3:] - pbar[3:])) < 0.05
    fixed = dataclasses.replace(f.options, gamma=0.05)
    assert generator_options(fixed) is fixed
    r = bootstrap(f, 300, seed=1)
    assert r.generator in ("predictive", "fit") and bootstrap(f, 300, seed=1, generator="fit").generator == "fit"
    with pytest.raises(ValueError, match="generator"):
        bootstrap(f, 10, generator="other")


def test_observer_correlation_is_zero_for_independent_answers_and_grows_with_the_spread():
    """ρ̂ of the probit random intercept (the between-observer part of the bootstrap): about 0 when the
    observers are alike, larger the more their α differ; it never moves the pooled margins ψ̄."""
    from analysis.bootstrap import _GH_W, _GH_Z, observer_correlation, observer_rates
    from analysis.simstudy import observer_counts
    levels = LEVELS0[1:]
    rng = np.random.default_rng(11)
    mean_rho = {}
    for spread in (0.0, 0.6):
        r = []
        for _ in range(60):
            K = observer_counts(levels, *TRUE, observers=11, alpha_spread=spread, rng=rng)[0]
            r.append(observer_correlation(np.clip(K.mean(0), 0.01, 0.99), K, np.ones_like(K)))
        mean_rho[spread] = np.mean(r)
    assert mean_rho[0.0] < 0.2 and mean_rho[0.6] > 0.4
    p = psi(levels, *TRUE)
    for rho in (0.0, 0.3, 0.9):                 # exact in theory; to the quadrature's error here
        assert np.sum(_GH_W[:, None] * observer_rates(p, rho, _GH_Z), axis=0) == pytest.approx(p, abs=2e-3)
    # fewer than 3 observers, or totals that agree exactly, give no correlation
    assert observer_correlation(p, np.ones((2, 6)), np.ones((2, 6))) == 0.0
    assert observer_correlation(p, np.ones((11, 6)), np.ones((11, 6))) == 0.0


def test_bootstrap_with_observers_widens_intervals_only_when_their_totals_vary():
    from analysis.bootstrap import correlated_counts
    levels = LEVELS0[1:]
    # every observer's total the same (3 "yes" each): no correlation, the very samples of the plain bootstrap
    same = np.zeros((11, 6), int)
    same[:, 3:] = 1
    f = fit(levels, same.sum(0), np.full(6, 11))
    plain = bootstrap(f, 300, seed=5)
    with_obs = bootstrap(f, 300, seed=5, observers=(same, np.ones_like(same)))
    assert np.array_equal(plain.samples, with_obs.samples)
    # observers who split into "sees everything" and "sees nothing": the totals vary, the intervals widen
    split = np.zeros((11, 6), int)
    split[:7, 1:] = 1
    split[7:, :] = 0
    f2 = fit(levels, split.sum(0), np.full(6, 11))
    w = [np.diff(bootstrap(f2, 400, seed=6, observers=o)[0.25].ci95)[0] for o in (None, (split, np.ones_like(split)))]
    assert w[1] > w[0]
    with pytest.raises(ValueError, match="observers"):
        bootstrap(f, 10, observers=(np.ones((11, 5)), np.ones((11, 5))))
    Kc, Nc = correlated_counts(psi(levels, *TRUE), np.ones((11, 6), int), 0.5, 4000, np.random.default_rng(0))
    assert Nc.shape == Kc.shape == (4000, 6) and np.all(Nc == 11)
    assert Kc.mean(0) == pytest.approx(11 * psi(levels, *TRUE), abs=0.15)
    assert np.var(Kc.sum(1)) > 1.5 * np.sum(11 * psi(levels, *TRUE) * (1 - psi(levels, *TRUE)))
