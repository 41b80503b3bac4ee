"""Simulation studies of the fit: pooled counts of observers who differ, paired RMSE ratios, coverage.

What ``bench/fit.py``, ``bench/design_catch.py`` and the tests share, as small
pure functions (issue 15, items 1–3):

* :func:`pooled_counts` — the counts ``k`` of one condition pooled over
  ``observers`` Weibull observers (equations 3–4), each answering
  ``trials[j]`` times at level ``levels[j]``; with ``alpha_spread`` > 0 each
  observer's α is ``α · exp(N(0, alpha_spread²))`` (a log-normal spread: 0.3
  is "30 %"), so the pooled counts are overdispersed relative to binomial
  levels drawn independently;
  (:func:`observer_counts` keeps each observer's row, for the bootstrap's between-observer part);
* :func:`population_threshold` — ε at ψ̄ = p of the pooled (mixture)
  function ψ̄(ε) = E_α[ψ(ε; α, β, γ, λ)] under that spread, beside the median
  observer's threshold (equation 5 at α), the two targets a pooled fit can
  be held to;
* :func:`dispersion_ratio` — the variance of the counts over simulated sets
  against the binomial one, per level or of the set's total: ≈ 1 for
  identical observers, > 1 for the total when they differ (and per level when
  an observer answers several trials at a level; see its docstring);
* :func:`paired_rmse_ratio` — RMSE(a) / RMSE(b) of two estimators on the
  *same* sets, with a percentile bootstrap interval that resamples the sets
  (both errors of a set together, so the pairing is kept);
* :func:`coverage` — the fraction of intervals holding the truth and its Monte
  Carlo standard error √(p (1 − p) / n);
* :func:`paired_design_draws`, :func:`condition_counts` — one simulated study
  of many conditions under several designs with common random numbers: the
  same answers to the main trials in every design, ``c`` catch trials per
  condition added on top (``bench/design_catch.py``);
* :func:`observer_minutes` — the observer time of a design (its assumption
  stated there).

Nothing here fits: the fitter is :mod:`analysis.fit` / :mod:`analysis.bootstrap`.
"""
from __future__ import annotations

import math

import numpy as np

from experiment.psychometric import psi, threshold


def observer_alphas(alpha: float, observers: int, alpha_spread: float, rng) -> np.ndarray:
    """Each observer's α: ``alpha · exp(N(0, alpha_spread²))`` (all equal to ``alpha`` at spread 0)."""
    if alpha_spread <= 0:
        return np.full(observers, float(alpha))
    return float(alpha) * np.exp(rng.normal(0.0, alpha_spread, observers))


def pooled_counts(levels, alpha, beta, gamma, lam, observers: int = 11, trials=1, alpha_spread: float = 0.0,
                  rng=None):
    """One simulated condition: ``(k, n, alphas)`` pooled over the observers.

    Parameters
    ----------
    levels : the tested ε (an ε = 0 level is a catch level: identical pairs, ψ = γ).
    alpha, beta, gamma, lam : the Weibull ψ of equations 3–4 (α of the median observer).
    observers : how many observers answer.
    trials : trials per observer at each level (an int, or one per level: e.g. 2 catch trials at ε = 0 and
        1 at every other level).
    alpha_spread : log-sd of the observers' α (0 = identical observers, the binomial case).
    rng : a ``numpy.random.Generator`` or a seed.

    Returns
    -------
    k : yes counts per level (summed over observers); n : trials per level; alphas : the observers' α.
    """
    K, per, a = observer_counts(levels, alpha, beta, gamma, lam, observers, trials, alpha_spread, rng)
    return K.sum(axis=0), (per * observers).astype(int), a


def observer_counts(levels, alpha, beta, gamma, lam, observers: int = 11, trials=1, alpha_spread: float = 0.0,
                    rng=None):
    """:func:`pooled_counts` before pooling: ``(K, trials, alphas)``, ``K`` the yes counts of each observer
    (rows) at each level (columns), ``trials`` the trials per observer at each level.  The same draws as
    :func:`pooled_counts` for the same ``rng``: ``K.sum(axis=0)`` is its ``k``."""
    rng = np.random.default_rng(rng)
    x = np.asarray(levels, float)
    per = np.broadcast_to(np.asarray(trials, int), x.shape)
    a = observer_alphas(alpha, observers, alpha_spread, rng)
    p = psi(x[None, :], a[:, None], beta, gamma, lam)            # observers × levels
    K = rng.binomial(np.broadcast_to(per, p.shape), p)
    return K.astype(int), per.astype(int), a


def population_threshold(p, alpha, beta, gamma, lam, alpha_spread: float = 0.0, nodes: int = 64) -> float:
    """ε at which the mixture ψ̄(ε) = E[ψ(ε; α e^Z, β, γ, λ)], Z ~ N(0, alpha_spread²), reaches ``p``.

    Gauss–Hermite quadrature over Z and bisection in ε; at spread 0 it is equation 5's threshold.
    0.0 when γ ≥ p, inf when 1 − λ ≤ p (as :func:`experiment.psychometric.threshold`).
    """
    if alpha_spread <= 0:
        return threshold(p, alpha, beta, gamma, lam).value
    if gamma >= p:
        return 0.0
    if 1 - lam <= p:
        return math.inf
    z, w = np.polynomial.hermite_e.hermegauss(nodes)
    w = w / w.sum()
    a = alpha * np.exp(alpha_spread * z)

    def mix(e):
        return float(np.sum(w * psi(e, a, beta, gamma, lam)))

    lo, hi = 0.0, alpha
    while mix(hi) < p:
        hi *= 2.0
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if mix(mid) < p else (lo, mid)
    return 0.5 * (lo + hi)


def dispersion_ratio(K, n, total: bool = False):
    """Observed over binomial variance of simulated counts (rows of ``K``: sets; columns: levels).

    Per level: var(k_j) / (n_j p̄_j (1 − p̄_j)), p̄_j = mean k_j / n_j (NaN where p̄_j is 0 or 1).
    With ``total``: var(Σ_j k_j) / Σ_j n_j p̄_j (1 − p̄_j), one number, the variance of the whole set's
    yes count against independent binomial levels.

    Why both: with one trial per observer and level (the paper's design) each level's count is, over
    the draws of the observers, exactly Binomial(n, p̄_j), so the per-level ratio stays ≈ 1 even when
    observers differ; what their spread adds is a positive correlation *between* levels (the same
    panel answers at every level), which the total shows (> 1) and which makes binomial intervals of
    the pooled threshold too narrow.  With several trials per observer and level (catch trials, or a
    scene pooled over materials) the per-level counts are overdispersed too.
    """
    K = np.asarray(K, float)
    n = np.broadcast_to(np.asarray(n, float), K.shape[1:])
    pbar = K.mean(axis=0) / n
    binom = n * pbar * (1 - pbar)
    if total:
        return float(K.sum(axis=1).var(ddof=1) / binom.sum())
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(binom > 0, K.var(axis=0, ddof=1) / binom, np.nan)


def paired_rmse_ratio(err_a, err_b, n_boot: int = 2000, level: float = 0.95, seed=0):
    """``(ratio, lo, hi)``: RMSE(err_a) / RMSE(err_b) on the same sets and its bootstrap interval.

    ``err_a[i]`` and ``err_b[i]`` are the two estimators' errors (estimate − truth) on set i; the
    percentile interval resamples sets with replacement, both errors of a set together.
    """
    a = np.asarray(err_a, float)
    b = np.asarray(err_b, float)
    if a.shape != b.shape or a.ndim != 1 or not len(a):
        raise ValueError("paired_rmse_ratio: err_a and err_b must be 1-D, non-empty and of the same length")
    ratio = math.sqrt(np.mean(a ** 2) / np.mean(b ** 2))
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, len(a), size=(n_boot, len(a)))
    with np.errstate(divide="ignore", invalid="ignore"):
        boot = np.sqrt(np.mean(a[idx] ** 2, axis=1) / np.mean(b[idx] ** 2, axis=1))
    lo, hi = np.nanquantile(boot, [(1 - level) / 2, (1 + level) / 2])
    return ratio, float(lo), float(hi)


def coverage(lo, hi, true) -> tuple[float, float]:
    """``(fraction of [lo, hi] holding true, its Monte Carlo SE √(p (1 − p) / n))``; ``true`` a number or one per interval."""
    lo = np.asarray(lo, float)
    hi = np.asarray(hi, float)
    hit = (lo <= true) & (true <= hi)
    p = float(np.mean(hit))
    return p, math.sqrt(p * (1 - p) / len(hit))


def observer_minutes(trials: int, rt_median: float, rt_sigma: float, pause_s: float) -> float:
    """Minutes one observer spends on ``trials`` trials.

    ASSUMPTION: a trial lasts the mean of the log-normal response time, rt_median · exp(rt_sigma² / 2),
    plus the pause between stimuli; instructions, breaks and timeouts are not counted.
    """
    return trials * (rt_median * math.exp(rt_sigma ** 2 / 2) + pause_s) / 60.0


def paired_design_draws(truths, eps, observers, alpha_spread, max_catch, rng):
    """One simulated study of several designs at once: ψ and uniform draws of every observer's answers.

    ``truths``: (α, β, γ, λ) per condition; ``eps``: the tested levels; each observer's α is the condition's
    times one ``exp(N(0, alpha_spread²))`` per observer, shared by all conditions (as ``experiment simulate``).

    Returns ``(p_main, p_catch, U_main, U_catch)``: ψ per condition × observer × level, ψ(0) = γ per
    condition × observer, and uniforms of the same shapes (catch: ``max_catch`` per observer); an answer is
    "yes" when U < ψ, so every design sees the same main-trial answers.
    """
    rng = np.random.default_rng(rng)
    eps = np.asarray(eps, float)
    mult = observer_alphas(1.0, observers, alpha_spread, rng)
    a = np.array([t[0] for t in truths])[:, None] * mult[None, :]
    b, g, lam = (np.array([t[j] for t in truths])[:, None] for j in (1, 2, 3))
    p_main = psi(eps[None, None, :], a[:, :, None], b[:, :, None], g[:, :, None], lam[:, :, None])
    p_catch = np.broadcast_to(g, a.shape)
    return answer_draws(p_main, p_catch, max_catch, rng)


def answer_draws(p_main, p_catch, max_catch, rng):
    """``(p_main, p_catch, U_main, U_catch)`` of :func:`paired_design_draws` for given probabilities of "yes"
    (condition × observer × level, condition × observer): any observer model, e.g. the image observer."""
    return p_main, p_catch, rng.random(np.shape(p_main)), rng.random(np.shape(p_catch) + (max_catch,))


def condition_counts(p_main, p_catch, U_main, U_catch, eps, c):
    """``(x, k, n)`` of one condition (one row of :func:`paired_design_draws`) with ``c`` catch trials per
    observer (an ε = 0 level first when ``c`` > 0)."""
    k_main = (U_main < p_main).sum(axis=0)
    n_obs = p_main.shape[0]
    if c == 0:
        return eps, k_main, np.full(len(eps), n_obs)
    k0 = (U_catch[:, :c] < p_catch[:, None]).sum()
    return np.r_[0.0, eps], np.r_[k0, k_main], np.r_[c * n_obs, np.full(len(eps), n_obs)]


__all__ = ["observer_alphas", "pooled_counts", "observer_counts", "population_threshold", "dispersion_ratio", "paired_rmse_ratio",
           "coverage", "observer_minutes", "paired_design_draws", "answer_draws", "condition_counts"]
