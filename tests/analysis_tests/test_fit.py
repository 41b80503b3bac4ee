"""analysis.fit: the fit of equation 3 in the three families, its solver, its flags."""
import math
import subprocess
import sys

import numpy as np
import pytest

from experiment.psychometric import FAMILIES, psi, threshold

from analysis import fit as P
from analysis.fit import FitOptions, Solver, fit

LEVELS0 = np.array([0, 3, 6, 9, 12, 15, 18], float)
TRUE = dict(alpha=10.0, beta=2.5, gamma=0.05, lam=0.03)
# True functions of the other families with similar thresholds (location, scale).
TRUE_FAM = {"weibull": (10.0, 2.5), "gumbel": (10.0, 3.0), "logistic": (9.0, 2.0)}


def expected_counts(x, n, a, b, g, l, family="weibull"):
    """Noise-free data: k = n·ψ rounded, so a large n recovers ψ to ~1/n."""
    return np.round(n * psi(x, a, b, g, l, family))


# ----------------------------------------------------------------------------- the objective


@pytest.mark.parametrize("family", FAMILIES)
@pytest.mark.parametrize("fixed", [{}, {"gamma": 0.0}, {"lam": 0.02}])
def test_analytic_gradient(family, fixed):
    x = LEVELS0 if family == "weibull" else LEVELS0 - 2.0
    k = np.array([1, 2, 4, 6, 9, 10, 11], float)
    n = np.full(7, 11.0)
    if fixed.get("gamma") == 0.0:
        k[0] = 0
    m = Solver(x, FitOptions(family=family, slope_prior=(1.0, 1.0), **fixed))
    rng = np.random.default_rng(3)
    # inside the box, whose slope bound is where the width prior's density ends
    th = np.clip(m.starts(k, n)[:5] + rng.normal(0, 0.3, (5, 4)), m.lo + 0.05, m.hi - 0.05)
    K, N = np.broadcast_to(k, (5, 7)), np.broadcast_to(n, (5, 7))
    _, g, _ = m.evaluate(th, K, N)
    num = np.zeros_like(g)
    for j in range(4):
        e = np.zeros(4)
        e[j] = 1e-6
        num[:, j] = (m.evaluate(th + e, K, N)[0] - m.evaluate(th - e, K, N)[0]) / 2e-6
    num[:, ~m.free] = 0
    assert np.allclose(g, num, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("family", FAMILIES)
@pytest.mark.parametrize("fixed", [{}, {"gamma": 0.0}, {"lam": 0.02}])
def test_exact_hessian(family, fixed):
    x = LEVELS0 if family == "weibull" else LEVELS0 - 2.0
    k = np.array([0, 2, 4, 6, 9, 10, 11], float)
    n = np.full(7, 11.0)
    m = Solver(x, FitOptions(family=family, **fixed))
    th = np.clip(m.starts(k, n)[:5] + np.random.default_rng(4).normal(0, 0.3, (5, 4)), m.lo + 0.05, m.hi - 0.05)
    K, N = np.broadcast_to(k, (5, 7)), np.broadcast_to(n, (5, 7))
    _, _, H = m.evaluate(th, K, N)
    num = np.zeros_like(H)
    for j in range(4):
        e = np.zeros(4)
        e[j] = 1e-5
        num[:, :, j] = (m.evaluate(th + e, K, N)[1] - m.evaluate(th - e, K, N)[1]) / 2e-5
    fr = m.free
    scale = 1 + np.abs(H[:, fr][:, :, fr])
    assert np.all(np.abs((num - H)[:, fr][:, :, fr]) / scale < 1e-5)
    # Newton on the exact Hessian does at least as well as Fisher scoring, which stalls.
    mf = Solver(x, FitOptions(family=family, **fixed), hessian="fisher")
    a, conv = m.lm(th, K, N, max_iter=500)[1:]
    b = mf.lm(th, K, N, max_iter=500)[1]
    assert np.all(a <= b + 1e-6) and conv.all()


@pytest.mark.parametrize("family", FAMILIES)
def test_width_prior_is_psignifits_with_exact_derivatives(family):
    """The width prior: flat while F's 0.05–0.95 width is within the tested range R, then psignifit 4's
    (1 + cos(π/2 · (width − R)/R)) / 2 to 0 at 3R; its gradient and curvature in the slope coordinate
    are exact, and the box on the slope stops just short of 3R."""
    x = LEVELS0 if family == "weibull" else LEVELS0 - 2.0
    m = Solver(x, FitOptions(family=family, slope_prior=None, gamma_prior=(1, 1), lam_prior=(1, 1)))
    R = math.log(18 / 3) if family == "weibull" else 18.0
    R_int = R if family == "weibull" else R / m.scale
    assert m.width_range == pytest.approx(R_int)
    span = P._WIDTH_SPAN[family]
    sign = -1.0 if family == "weibull" else 1.0
    width = np.array([0.3, 0.9, 1.2, 1.7, 2.2, 2.9]) * R_int      # flat, then well inside the fall-off
    t1 = np.log(width / span) / sign
    th = np.zeros((len(t1), 4))
    th[:, 1] = t1
    lp = m.log_prior(th)
    y = np.maximum(width - R_int, 0) / R_int
    assert np.allclose(lp, np.log((1 + np.cos(np.pi / 2 * y)) / 2), atol=1e-12)
    assert np.all(lp[:2] == 0.0)
    _, gp, hp = m._prior(th)
    h = 1e-6
    up, dn = th.copy(), th.copy()
    up[:, 1] += h
    dn[:, 1] -= h
    assert np.allclose(gp[:, 1], (m.log_prior(up) - m.log_prior(dn)) / (2 * h), rtol=1e-5, atol=1e-7)
    assert np.allclose(hp[:, 1], -(m._prior(up)[1][:, 1] - m._prior(dn)[1][:, 1]) / (2 * h), rtol=1e-5, atol=1e-6)
    edge = m.lo[1] if family == "weibull" else m.hi[1]            # width just short of 3R
    assert span * math.exp(sign * edge) == pytest.approx(3 * R_int, rel=1e-5)
    assert span * math.exp(sign * edge) < 3 * R_int
    at_edge = np.zeros((1, 4))
    at_edge[0, 1] = edge
    assert -30 < m.log_prior(at_edge)[0] < -20                    # finite where the box stops
    beyond = at_edge.copy()
    beyond[0, 1] += sign * 0.1                                    # wider than 3R
    assert m.log_prior(beyond)[0] == -np.inf
    assert Solver(x, FitOptions(family=family, width_prior=None)).width_range == 0.0
    assert Solver(np.array([0.0, 5.0]), FitOptions()).width_range == 0.0    # one positive level: no range
    close = np.array([0.0, 10.0, 10.2])               # 3R narrower than F at the steepest β of the box
    assert Solver(close, FitOptions()).width_range == 0.0
    assert fit(close, [0, 5, 9], [11, 11, 11]).ok


def test_width_prior_options_are_checked():
    for bad in [(0.0, 3.0), (2.0, 1.0), (1.0,)]:
        with pytest.raises(ValueError, match="width_prior"):
            FitOptions(width_prior=bad)


def test_log_space_likelihood_far_tails():
    """Levels 10⁶ and 10⁻⁶ times the scale: no −inf, the same optimum as a direct sum."""
    m = Solver(np.array([1e-6, 1.0, 1e6]), FitOptions())
    th = m.to_theta(1.0, 3.0, 0.1, 0.05)[None, :]
    ll = m.loglik(th, np.array([[1.0, 5, 9]]), np.array([[10.0, 10, 10]]))
    p = psi(np.array([1e-6, 1.0, 1e6]), 1.0, 3.0, 0.1, 0.05)
    direct = np.sum([1 * np.log(p[0]) + 9 * np.log(1 - p[0]), 5 * np.log(p[1]) + 5 * np.log(1 - p[1]),
                     9 * np.log(p[2]) + 1 * np.log(1 - p[2])])
    assert np.isfinite(ll[0]) and ll[0] == pytest.approx(direct, rel=1e-12)


# ----------------------------------------------------------------------------- fitting


@pytest.mark.parametrize("family", FAMILIES)
def test_recovery_thousands_of_observers(family):
    a, b = TRUE_FAM[family]
    x = LEVELS0 if family == "weibull" else np.linspace(2, 20, 10)
    n = np.full(len(x), 5000)
    k = expected_counts(x, n, a, b, 0.05, 0.03, family)
    f = fit(x, k, n, family=family)
    assert f.ok and f.converged and f.family == family
    true = threshold(0.25, a, b, 0.05, 0.03, family).value
    assert f.threshold(0.25).value == pytest.approx(true, rel=0.01)
    assert f.alpha == pytest.approx(a, rel=0.02) and f.beta == pytest.approx(b, rel=0.05)
    assert f.gamma == pytest.approx(0.05, abs=0.005) and f.lam == pytest.approx(0.03, abs=0.005)
    assert f.deviance < 1.0                                  # rounding noise only


def test_fit_is_a_local_optimum_and_matches_scipy_from_truth():
    rng = np.random.default_rng(11)
    n = np.full(7, 11)
    k = rng.binomial(n, psi(LEVELS0, **TRUE))
    f = fit(LEVELS0, k, n)
    m = Solver(f.x, f.options)
    base = m.loglik(f.theta, f.k[None], f.n[None]) + m.log_prior(f.theta)
    pert = f.theta + rng.normal(0, 1e-3, (200, 4))
    pert = np.clip(pert, m.lo, m.hi)
    other = m.loglik(pert, np.broadcast_to(f.k, (200, 7)), np.broadcast_to(f.n, (200, 7))) + m.log_prior(pert)
    assert np.all(other <= base + 1e-9)
    th, obj, _ = m.polish(m.to_theta(10.0, 2.5, 0.05, 0.03), f.k, f.n)
    assert -obj <= base[0] + 1e-7


def test_fit_with_and_without_catch_trials():
    rng = np.random.default_rng(5)
    n7, n6 = np.full(7, 11), np.full(6, 11)
    k = rng.binomial(n7, psi(LEVELS0, **TRUE))
    with0 = fit(LEVELS0, k, n7)
    without = fit(LEVELS0[1:], k[1:], n6)
    assert with0.ok and without.ok
    assert "no_zero_level" not in with0.flags and "no_zero_level" in without.flags
    fixed = fit(LEVELS0[1:], k[1:], n6, gamma=0.0)
    assert fixed.gamma == 0.0 and fixed.n_free == 3 and np.isfinite(fixed.threshold().value)


def test_the_guess_rate_is_not_inflated_where_the_paper_design_leaves_it_weakly_identified():
    """Without catch trials (ε = 3…18, 11 observers) γ rests on the prior: under the flat Beta(1.2, 1.2) of γ/0.5
    the mean γ̂ was about 0.11 for a true 0.05 and ε̂25's RMSE 1.4× psignifit's; the lapse-like Beta(1.2, 8) keeps
    it near the truth (bench/fit.py holds the full comparison)."""
    rng = np.random.default_rng(21)
    x, n = LEVELS0[1:], np.full(6, 11)
    true = threshold(0.25, **TRUE).value
    g, e = [], []
    for _ in range(40):
        f = fit(x, rng.binomial(n, psi(x, **TRUE)), n)
        g.append(f.gamma)
        e.append(f.threshold().value)
    assert np.mean(g) < 0.07
    assert np.sqrt(np.mean((np.array(e) - true) ** 2)) < 1.8


def test_degenerate_data_give_nan_with_reason():
    n = np.full(7, 11)
    for k, word in ((np.zeros(7), "'no'"), (n.copy(), "'yes'")):
        f = fit(LEVELS0, k, n)
        assert not f.ok and word in f.reason and math.isnan(f.alpha)
        assert f.threshold().status == "undefined"
    f = fit([6.0], [3], [11])
    assert not f.ok and "fewer than two" in f.reason
    f = fit([6.0, 6.0], [3, 4], [11, 11])                  # one level twice is one level
    assert not f.ok and "fewer than two" in f.reason
    f = fit([0, 6, 12], [1, 4, 9], [11, 11, 11], gamma=0.0)
    assert not f.ok and "gamma fixed at 0" in f.reason


def test_invalid_input_raises():
    with pytest.raises(ValueError):
        fit([0, 3], [5, 3], [4, 11])                       # k > n
    with pytest.raises(ValueError):
        fit([0, 3], [1.5, 3], [4, 11])                     # not whole counts
    with pytest.raises(ValueError):
        fit([-1, 3], [1, 3], [4, 11])                      # negative ε for the Weibull
    with pytest.raises(ValueError):
        fit([0, 3], [1, 3], [4, 11], family="probit")
    with pytest.raises(ValueError):
        FitOptions(gamma_max=0.7, lam_max=0.5)


def test_missing_responses_dropped_and_flagged():
    x = np.array([0, 3, 6, 9, 12, np.nan, 18])
    k = np.array([0, 1, np.nan, 6, 9, 3, 11])
    n = np.array([11, 11, 11, 11, 11, 11, 0])
    f = fit(x, k, n)
    assert f.ok and "dropped_levels" in f.flags and f.n_levels == 4
    # Per-trial answers with NaN for a missing one.
    xs, ks, ns, miss = P.tally([3, 3, 3, 6, 6, np.nan], [1, 0, np.nan, 1, 1, 1])
    assert list(xs) == [3, 6] and list(ks) == [1, 2] and list(ns) == [2, 2] and miss == 2
    with pytest.raises(ValueError):
        P.tally([3, 6], [1, 2])


def test_pool_adds_levels():
    x, k, n = P.pool(([3, 6], [1, 2], [11, 11]), ([6, 9], [5, 7], [11, 11]))
    assert list(x) == [3, 6, 9] and list(k) == [1, 7, 7] and list(n) == [11, 22, 11]


def test_non_monotonic_is_flagged_not_suppressed():
    n = np.full(7, 11)
    k = np.array([0, 9, 1, 10, 1, 11, 2])
    f = fit(LEVELS0, k, n)
    assert f.ok and "non_monotonic" in f.flags and f.nonmonotonic_lr > 3.84
    mono = fit(LEVELS0, np.array([0, 1, 3, 5, 8, 10, 11]), n)
    assert "non_monotonic" not in mono.flags and mono.nonmonotonic_lr == 0.0


def test_gamma_near_and_above_criterion_many_observers():
    n = np.full(7, 4000)
    near = fit(LEVELS0, expected_counts(LEVELS0, n, 10, 2.5, 0.24, 0.03), n)
    t = near.threshold()
    assert t.status == "ok" and 0 < t.value < 3.0
    above = fit(LEVELS0, expected_counts(LEVELS0, n, 10, 2.5, 0.30, 0.03), n)
    assert above.threshold().status == "below" and above.threshold().value == 0.0
    assert "threshold_below" in above.flags
    assert above.threshold(0.5).status == "ok"


def test_lambda_at_its_bound():
    n = np.full(7, 11)
    top = fit(LEVELS0, np.array([0, 0, 2, 8, 11, 11, 11]), n)      # no lapse at all
    assert top.ok and "lambda_at_bound" in top.flags and top.lam < 0.01
    fixed = fit(LEVELS0, np.array([0, 0, 2, 8, 11, 11, 11]), n, lam=0.0)
    assert fixed.lam == 0.0 and np.isfinite(fixed.loglik) and fixed.threshold().ok
    plateau = fit(LEVELS0, np.array([0, 12000, 20000, 20000, 20000, 20000, 20000]),
                  np.full(7, 40000))                              # ψ stops at 0.5, against the λ prior
    assert "lambda_at_bound" in plateau.flags
    assert plateau.threshold(0.75).status == "above"


def test_step_data_slope_prior_or_beta_at_bound():
    n = np.full(7, 11)
    k = np.array([0, 0, 0, 0, 11, 11, 11])
    f = fit(LEVELS0, k, n)                                  # the slope prior keeps β finite
    assert f.ok and "beta_at_bound" not in f.flags and 5 < f.beta < 50
    assert 9.0 < f.threshold().value < 12.0
    g = fit(LEVELS0, k, n, slope_prior=None)                # without it, the box stops β
    assert g.ok and "beta_at_bound" in g.flags and g.beta == pytest.approx(50.0)
    assert 9.0 < g.threshold().value < 12.0


def test_extrapolated_threshold_flag():
    n = np.full(7, 11)
    f = fit(LEVELS0, np.array([0, 0, 0, 0, 0, 1, 1]), n)           # alu-like: hardly seen
    assert f.ok and f.threshold().status == "extrapolated" and "extrapolated" in f.flags
    assert f.threshold().value > 18


@pytest.mark.parametrize("scale", [1e-6, 1e6])
def test_huge_and_tiny_epsilon_are_equivariant(scale):
    rng = np.random.default_rng(2)
    n = np.full(7, 11)
    k = rng.binomial(n, psi(LEVELS0, **TRUE))
    base = fit(LEVELS0, k, n)
    for fam in FAMILIES:
        ref = fit(LEVELS0, k, n, family=fam)
        f = fit(LEVELS0 * scale, k, n, family=fam)
        assert f.ok and f.loglik == pytest.approx(ref.loglik, abs=1e-6)
        assert f.threshold().value == pytest.approx(ref.threshold().value * scale, rel=1e-4)
    assert base.ok


def test_one_observer():
    f = fit(LEVELS0, np.array([0, 0, 1, 0, 1, 1, 1]), np.ones(7))
    assert f.ok and np.isfinite(f.threshold().value)
    f = fit(LEVELS0, np.zeros(7), np.ones(7))
    assert not f.ok


def test_compare_families_picks_the_generator():
    n = np.full(10, 20000)
    x = np.linspace(1, 19, 10)
    for fam in ("weibull", "logistic"):
        a, b = TRUE_FAM[fam]
        k = expected_counts(x, n, a, b, 0.05, 0.03, fam)
        c = P.compare_families(x, k, n)
        assert c.best == fam, c.scores
        assert {r["family"] for r in c.table()} == set(FAMILIES)
    c = P.compare_families(x, np.zeros(10), n)
    assert c.best == "" and all(s == math.inf for s in c.scores.values())


def test_import_is_light():
    code = ("import sys, analysis.fit, analysis.bootstrap, analysis.scaling; "
            "bad = [m for m in ('mitsuba', 'drjit', 'psychopy', 'scipy.optimize') if m in sys.modules]; "
            "print(','.join(bad))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""


@pytest.mark.parametrize("k", [
    [1, 0, 0, 0, 0, 0, 0],          # one false alarm, nothing else
    [0, 0, 0, 0, 0, 0, 1],          # one hit at the top
    [11, 11, 11, 11, 11, 11, 10],   # everything seen but one
    [11, 0, 0, 0, 0, 0, 0],         # only the catch trials seen: falling
    [0, 11, 11, 11, 11, 11, 11],    # a step below the first positive level
    [5, 6, 5, 6, 5, 6, 5],          # flat at one half
])
@pytest.mark.parametrize("family", FAMILIES)
def test_extreme_data_are_fitted_finitely(k, family):
    x = LEVELS0 if family == "weibull" else LEVELS0 + 1.0
    f = fit(x, np.array(k), np.full(7, 11), family=family)
    assert f.ok and f.converged
    assert np.isfinite([f.alpha, f.beta, f.gamma, f.lam, f.loglik, f.deviance]).all()
    for p in (0.25, 0.5, 0.75):
        t = f.threshold(p)
        assert t.status in ("ok", "below", "above", "extrapolated")
        assert not math.isnan(t.value)
    if k[0] == 11:
        assert "non_monotonic" in f.flags


# ----------------------------------------------------------------------------- too little data


def test_too_little_data_is_fitted_but_flagged_too_thin():
    """The issue's case, fit([0, 9], [0, 1], [1, 1]), gave ε̂ = 0.63 with no flag; it is still fitted and
    reported, now flagged ``too_thin``, and so is any fit on fewer than 3 levels or 6 trials."""
    f = fit([0, 9], [0, 1], [1, 1])
    assert f.ok and math.isfinite(f.threshold().value) and "too_thin" in f.flags
    assert P.thin_data(f.x, f.n) == "2 level(s), need >= 3; 2 trial(s), need >= 6"
    f = fit([0, 6, 12, 18], [0, 0, 1, 1], [1, 1, 1, 1])                         # 4 levels, 4 trials
    assert f.ok and "too_thin" in f.flags and P.thin_data(f.x, f.n) == "4 trial(s), need >= 6"
    f = fit([0, 9, 18], [0, 5, 11], [11, 11, 11])                               # 3 levels, 33 trials
    assert f.ok and "too_thin" not in f.flags
    assert "too_thin" in fit([9, 18], [2, 9], [11, 11]).flags                  # many trials, 2 levels


def test_the_paper_designs_thinnest_fit_is_not_too_thin():
    """One observer's answers to the paper's six levels (6 × 1 trial, no catch trial) is the per-observer
    fit of the design: fitted, shown and not thin; missing levels and NaN trials do not count."""
    x = np.array([3, 6, 9, 12, 15, 18], float)
    f = fit(x, [0, 0, 1, 0, 1, 1], np.ones(6))
    assert f.ok and "too_thin" not in f.flags and "no_zero_level" in f.flags
    assert P.thin_data(x, np.ones(6)) is None
    assert P.thin_data(np.r_[x[:2], np.nan], [3, 3, 3]) == "2 level(s), need >= 3"
    assert P.thin_data(x, [0, 0, 0, 0, 3, 3]) == "2 level(s), need >= 3"
    assert (P.MIN_LEVELS, P.MIN_TRIALS) == (3, 6)
