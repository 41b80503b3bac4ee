"""Parametric bootstrap of a psychometric fit: threshold intervals and goodness of fit (Sections 6–7).

The paper shows "confidence intervals for individual functions at response
levels (0.25, 0.5, and 0.75)" (Figure 7) and at 0.25 (Figures 8 and 9),
computed, as psignifit 2 does (Wichmann and Hill 2001, parts I and II), by a
parametric bootstrap: new counts k* ~ Binomial(n, ψ(x)) are drawn from the
fitted function (or its posterior mean, below) at the tested levels, each set is refitted with the same
options and priors, and the thresholds of the refits give percentile
intervals.  The deviance of each refit against its own data gives the
reference distribution for the observed deviance (its bootstrap p-value).

Conventions for thresholds of refits (:func:`experiment.psychometric.threshold`):
"below" enters the percentiles as 0.0, "above" as +inf, "extrapolated" as
its value; the fractions of each are reported beside the interval, so that an
interval that reaches "below" or "above" is visible as such.

Which ψ the samples come from (``generator``): the classic parametric
bootstrap draws them from the fit ψ̂; the default draws them from the
posterior mean ψ̄ of :func:`predictive_psi`, which equals ψ̂ where the data
determine ψ and keeps the guess rates that 11 observers cannot exclude where
γ̂ sits near 0 (why the classic intervals miss low, see there).  ψ̄ is taken
under the fit's priors except γ's, which is the weak Beta(1.2, 1.2) of
:data:`GENERATOR_GAMMA_PRIOR` (:func:`generator_options`): the estimate is
shrunk towards few false alarms, which lowers its error, but a generator so
shrunk cannot simulate the guess rates a panel may have, and the intervals
missed low where the true γ is high (coverage 0.906 for a threshold below the
tested range with γ = 0.10, 0.958 with the weak generator prior; bench/fit.py, 500 sets).

Observers who differ (``observers``): the pooled counts of a panel whose
members differ in sensitivity are not independent binomials.  With one
answer per observer and level each level's count still is, but one
observer's answers at different levels agree (a sensitive observer says
"yes" more often at every level), so the set as a whole varies more than
binomial draws do, and intervals from independent draws come out too narrow.
Given each observer's counts (:attr:`analysis.groups.Group.obs_k`), the
samples keep the pooled margins ψ̄ but draw every simulated observer with a
latent sensitivity z ~ N(0, 1): P(yes) = Φ((Φ⁻¹(ψ̄) − √ρ z) / √(1 − ρ))
(:func:`observer_rates`, a probit random intercept whose average over z is
ψ̄ exactly), with ρ̂ ≥ 0 the method-of-moments fit to the spread of the
observers' total "yes" counts (:func:`observer_correlation`); ρ̂ = 0 (the
totals vary no more than independent answers give) is the plain
bootstrap, sample for sample.  Why not resample the observers themselves:
with 11 of them, and γ̂ near 0 where no false alarm was seen, their
resamples cannot reach the guess rates the data allow, and the intervals
miss (coverage 0.89 at 150 sets of identical observers, against 0.96 from
ψ̄, in the simulations that chose this model; bench/fit.py has the study).

Speed: every refit of a bootstrap runs in one vectorised Levenberg–Marquardt
iteration (:meth:`analysis.fit.Solver.lm`) started from the
estimate and from three other starts (:func:`extra_starts`), keeping the best;
1000 refits of a 7-level data set take about 0.2 s on one core, ψ̄ about
25 ms (bench/fit.py, part C, beside one fit() per sample).  Results are deterministic for a given seed
(``numpy.random.default_rng``).

Recovery and coverage: bench/fit.py (500 simulated 11-observer sets per
scenario, 1000 refits each, default options), its table in the README
("Parameter recovery") has the 95 % coverage of every scenario; the classic bootstrap from ψ̂ fell to
0.91 for the mid-range threshold under the first version's priors, which is
why the default draws from ψ̄.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from typing import Mapping, Sequence

import numpy as np

from experiment.psychometric import STATUSES, psi, thresholds_array

from analysis.fit import Fit, Solver

#: Response levels of the reported thresholds (the paper's Figure 7).
LEVELS = (0.25, 0.5, 0.75)
#: Coverage of the reported intervals: ±1 SD-like (Figure 7's text) and 95 %.
COVERAGES = (0.68, 0.95)

_BELOW, _ABOVE, _EXTRAP = STATUSES.index("below"), STATUSES.index("above"), STATUSES.index("extrapolated")


@dataclass(frozen=True)
class ThresholdCI:
    """A threshold of the fit and its bootstrap percentile intervals.

    Attributes
    ----------
    p : float
        Response level ψ = p.
    value, status : float, str
        The estimate from the fit itself (see :class:`experiment.psychometric.Threshold`).
    intervals : mapping coverage → (lo, hi)
        Percentile intervals, e.g. ``intervals[0.95]``; an end may be 0.0
        ("below") or inf ("above").
    frac_below, frac_above, frac_extrapolated : float
        Fractions of refits whose threshold had that status.
    """

    p: float
    value: float
    status: str
    intervals: Mapping[float, tuple[float, float]]
    frac_below: float
    frac_above: float
    frac_extrapolated: float

    @property
    def ci68(self) -> tuple[float, float]:
        return self.intervals[0.68]

    @property
    def ci95(self) -> tuple[float, float]:
        return self.intervals[0.95]


@dataclass(frozen=True)
class BootstrapResult:
    """Outcome of :func:`bootstrap`.

    Attributes
    ----------
    fit : Fit
    thresholds : mapping p → ThresholdCI
    deviance : float
        Deviance of the fit to the observed data.
    p_deviance : float
        (1 + #{D* ≥ D}) / (B + 1): small values mean the model fits worse
        than binomial noise explains.
    samples : ndarray (B, len(levels))
        Thresholds of the refits (below → 0, above → inf).
    codes : ndarray (B, len(levels))
        Their status codes (indices into ``STATUSES``).
    deviances : ndarray (B,)
    params : ndarray (B, 4)
        α, β, γ, λ of the refits.
    n_not_converged : int
    seconds : float
        Wall time of simulation and refits.
    reason : str or None
        Set when the fit had no estimate to bootstrap.
    generator : str
        The ψ the samples were drawn from ("predictive" or "fit").
    ess : float
        Effective sample size of the predictive importance sampling (NaN for "fit").
    rho : float
        The between-observer correlation the samples were drawn with (0 without ``observers``).
    """

    fit: Fit
    n_boot: int
    seed: object
    thresholds: Mapping[float, ThresholdCI]
    deviance: float
    p_deviance: float
    samples: np.ndarray = field(repr=False)
    codes: np.ndarray = field(repr=False)
    deviances: np.ndarray = field(repr=False)
    params: np.ndarray = field(repr=False)
    n_not_converged: int = 0
    seconds: float = 0.0
    reason: str | None = None
    generator: str = "fit"
    ess: float = float("nan")
    rho: float = 0.0

    def __getitem__(self, p: float) -> ThresholdCI:
        return self.thresholds[p]


def percentile_interval(values, coverage: float) -> tuple[float, float]:
    """Equal-tailed percentile interval of ``values``; +inf entries are kept as inf.

    ``numpy.quantile`` interpolates inf − inf to NaN, so infinities are
    replaced by a sentinel above every finite value and mapped back.
    """
    v = np.asarray(values, float)
    v = v[~np.isnan(v)]
    if not len(v):
        return (float("nan"), float("nan"))
    big = 1e300
    w = np.where(v > big, big, v)
    a = (1 - coverage) / 2
    lo, hi = np.quantile(w, [a, 1 - a], method="linear")
    # A quantile that interpolates towards the sentinel lies beyond every
    # finite sample: it is "above", as an interval end that is open.
    fix = lambda q: float("inf") if q > 1e299 else float(q)
    return fix(lo), fix(hi)


def refit(model: Solver, theta_hat: np.ndarray, K: np.ndarray, N: np.ndarray, extra_starts=None,
          polish: bool = True):
    """Refit many data sets sharing the levels of ``model``; vectorised.

    Each row of K (B, L) is fitted from ``theta_hat`` and from each of
    ``extra_starts`` (S, 4); the best start per row wins; rows the vectorised
    iteration leaves unconverged are polished by L-BFGS-B when ``polish``.

    Returns
    -------
    theta (B, 4), objective (B,), converged (B,)
    """
    # A data set drawn twice is refitted once: every row's iteration is its own (a singular system
    # anywhere sends the whole batch to the diagonal step, and the distinct rows meet the same ones).
    Nb = np.broadcast_to(N, np.shape(K))
    rows, inverse = np.unique(np.concatenate([K, Nb], axis=1), axis=0, return_inverse=True)
    L = np.shape(K)[1]
    K, Nb = rows[:, :L], rows[:, L:]
    B = len(K)
    starts = [np.broadcast_to(theta_hat, (B, 4))]
    if extra_starts is not None:
        starts += [np.broadcast_to(s, (B, 4)) for s in np.atleast_2d(extra_starts)]
    S = len(starts)
    th0 = np.concatenate(starts)
    KK = np.tile(K, (S, 1))
    NN = np.tile(Nb, (S, 1))
    th, obj, conv = model.lm(th0, KK, NN)
    obj = obj.reshape(S, B)
    best = np.argmin(obj, axis=0)
    pick = best * B + np.arange(B)
    th, obj, conv = th[pick], obj[best, np.arange(B)], conv[pick].copy()
    # The few rows that still crawl (a slope creeping to its bound along a flat
    # ridge) are finished by L-BFGS-B, one by one; typically 1–3 % of rows.
    if polish:
        for i in np.flatnonzero(~conv):
            tp, op, okp = model.polish(th[i], K[i], Nb[i])
            if op <= obj[i]:
                th[i], obj[i] = tp, op
            conv[i] = okp
    inverse = inverse.ravel()
    return th[inverse], obj[inverse], conv[inverse]


def extra_starts(model: Solver, fit: Fit) -> np.ndarray:
    """Starts besides the estimate: one from the data grid, one 4× steeper, one 4× shallower.

    With 11 observers a resampled data set often has two modes, a smooth ψ
    and a near-step one; a warm start alone finds whichever is nearer.
    """
    grid = model.starts(fit.k, fit.n)
    steeper = np.log(4.0) if fit.family == "weibull" else -np.log(4.0)   # t1 = log shape, or log scale
    out = [grid[len(grid) // 2]]
    for d in (steeper, -steeper):
        t = np.array(fit.theta, float)
        t[1] += d
        out.append(t)
    return np.clip(np.array(out), model.lo, model.hi)


def predictive_psi(model: Solver, fit: Fit, rng, n_draws: int = 16000, dof: float = 3.0,
                   natural_scale: Sequence[str] = ("gamma",)):
    """ψ̄ at the tested levels: the posterior mean of ψ(x; θ) given the data, and its effective sample size.

    Why: with 11 observers the guess rate's estimate γ̂ sits near 0 in most
    data sets (no false alarm in 11 catch trials happens 57 % of the time at
    γ = 0.05), and a bootstrap from ψ̂ then simulates observers who never
    guess: its refits cannot reach the lower thresholds a true γ of a few %
    gives, and the 95 % interval misses low (coverage 0.90–0.91 at 500 sets,
    bench/fit.py).  Drawing the bootstrap data from the posterior mean of ψ
    keeps the rates the data cannot exclude; where the data pin ψ down it is
    ψ̂ itself.

    The posterior is ``model``'s objective (likelihood × the priors of its
    :class:`~analysis.fit.FitOptions`; :func:`bootstrap` passes those of
    :func:`generator_options`) in its internal coordinates,
    except that the parameters named in ``natural_scale`` take their prior
    on their own scale (Beta on γ/γ_max, i.e. with the Jacobian of the
    logit): the logit-scale prior piles γ's mass at 0 exactly where the
    data say nothing, the stated Beta does not.  λ keeps the
    logit-scale prior by default: taking it on its own scale too lifts the
    lapse rate of ψ̄ and over-covers (0.94–0.99, against 0.947–0.98 for
    γ alone; 300-set runs; the target band is 0.92–0.98).

    Computed by importance sampling from a multivariate t (``dof`` degrees
    of freedom) centred on the estimate in θ, scaled by the inverse of the
    exact Hessian of the objective (eigenvalues floored at 0.01, so a flat
    direction gets a wide but finite proposal); draws outside the box get
    weight 0.

    Returns
    -------
    pbar : (L,) ndarray
    ess : float
        Kish effective sample size of the weights (small: the proposal fits badly).
    """
    th = np.asarray(fit.theta, float)
    free = model.free
    d = int(free.sum())
    K, N = fit.k[None, :], fit.n[None, :]
    _, _, H = model.evaluate(th[None, :], K, N)
    Hf = H[0][np.ix_(free, free)]
    ev, V = np.linalg.eigh(0.5 * (Hf + Hf.T))
    C = (V / np.sqrt(np.maximum(ev, 1e-2))) @ V.T           # proposal scale: H^(-1/2)
    z = rng.standard_normal((n_draws, d))
    chi = rng.chisquare(dof, n_draws) / dof
    zt = z / np.sqrt(chi)[:, None]                          # standard multivariate t
    draws = np.broadcast_to(th, (n_draws, 4)).copy()
    draws[:, free] += zt @ C.T
    inside = np.all((draws >= model.lo) & (draws <= model.hi), axis=1)
    logq = -0.5 * (dof + d) * np.log1p(np.sum(zt * zt, axis=1) / dof)
    draws = np.where(inside[:, None], draws, th)             # outside the box: weight 0, no overflow
    obj = model.objective(draws, np.broadcast_to(K, (n_draws, K.shape[1])),
                          np.broadcast_to(N, (n_draws, N.shape[1])))
    # the priors named in natural_scale hold on γ/γ_max (λ/λ_max): their logit carries expit(t)·expit(−t)
    logjac = np.zeros(n_draws)
    for j in [{"gamma": 2, "lambda": 3}[name] for name in natural_scale]:
        if free[j]:
            t = draws[:, j]
            logjac += -np.logaddexp(0.0, -t) - np.logaddexp(0.0, t)
    logw = np.where(inside & np.isfinite(obj), -obj + logjac - logq, -np.inf)
    if not np.any(np.isfinite(logw)):
        return np.clip(fit.psi(fit.x), 0.0, 1.0), 0.0
    w = np.exp(logw - np.max(logw))
    w /= w.sum()
    a, b, g, l = model.natural(draws)
    P = np.empty((n_draws, len(fit.x)))
    keep = w > 0
    P[keep] = _psi_rows(fit.x, a[keep], b[keep], g[keep], l[keep], fit.family)
    P[~keep] = 0.0
    pbar = np.clip(np.sum(w[:, None] * P, axis=0), 0.0, 1.0)
    return pbar, float(1.0 / np.sum(w * w))


def _psi_rows(x, a, b, g, l, family):
    return psi(x[None, :], a[:, None], b[:, None], g[:, None], l[:, None], family)


#: Below this effective sample size the predictive generator falls back to ψ̂.
MIN_ESS = 50.0
GENERATORS = ("predictive", "fit")
#: The prior of γ/γ_max under which the generator's ψ̄ is taken (module docstring, "Which ψ").
GENERATOR_GAMMA_PRIOR = (1.2, 1.2)


def generator_options(options):
    """The fit options whose posterior :func:`predictive_psi` averages for the bootstrap's generator ψ̄: the
    fit's own, with γ's prior replaced by the weak :data:`GENERATOR_GAMMA_PRIOR` (where γ is fitted)."""
    if options.gamma is not None:
        return options
    return replace(options, gamma_prior=GENERATOR_GAMMA_PRIOR)


#: Gauss–Hermite nodes (probabilists') and weights over an observer's latent z ~ N(0, 1).
_GH_Z, _GH_W = np.polynomial.hermite_e.hermegauss(48)
_GH_W = _GH_W / _GH_W.sum()


def _probit(p):
    from scipy.special import ndtri      # lazy: `analyze --help` and the import of analysis stay light
    return ndtri(np.clip(p, 1e-12, 1 - 1e-12))


def observer_rates(pbar, rho, z):
    """P(yes) of an observer with latent ``z`` at each level: Φ((Φ⁻¹(ψ̄) − √ρ z) / √(1 − ρ)).

    The probit random-intercept model of :func:`observer_correlation`: averaged over z ~ N(0, 1) it is ψ̄
    exactly, whatever ρ, so the simulated population keeps the pooled function; ρ only makes one observer's
    answers at different levels agree more (a low z says "yes" more often at every level)."""
    pbar = np.asarray(pbar, float)
    if rho <= 0:
        return np.broadcast_to(pbar, np.shape(z) + pbar.shape[-1:]).copy()
    from scipy.special import ndtr       # lazy, as in _probit
    q = _probit(pbar)
    return ndtr((q - math.sqrt(rho) * np.asarray(z, float)[..., None]) / math.sqrt(1 - rho))


def _total_variance(pbar, n, rho):
    """Var of one observer's total yes count Σ_l k_l (n[l] trials at level l) under :func:`observer_rates`."""
    pz = observer_rates(pbar, rho, _GH_Z)                                  # (nodes, L)
    within = np.sum(_GH_W[:, None] * n * pz * (1 - pz))
    mean = pz @ n
    return float(within + np.sum(_GH_W * (mean - np.sum(_GH_W * mean)) ** 2))


def observer_correlation(pbar, obs_k, obs_n, rho_max: float = 0.95) -> float:
    """ρ̂: how much more alike one observer's answers are across levels than independent answers, ≥ 0.

    Observers who differ in sensitivity (issue: α spread over a panel) give counts whose per-level
    proportions are binomial-like but whose *totals* per observer vary more than binomial: the pooled
    counts are overdispersed as a set.  The model: observer j answers a trial at level l "yes" when
    √ρ z_j + √(1 − ρ) e < Φ⁻¹(ψ̄_l), z_j, e ~ N(0, 1) (a probit random intercept with the pooled margins
    ψ̄ held fixed).  ρ̂ is the method-of-moments solution of Var(T) = sample variance of the observers'
    totals T_j = Σ_l k_jl (one ddof), by bisection (Var(T) rises with ρ); 0 when the totals vary no more
    than independent answers give, or with fewer than 3 observers.  Observers' trial counts enter as
    their mean per level.
    """
    obs_k, obs_n = np.asarray(obs_k, float), np.asarray(obs_n, float)
    if obs_k.ndim != 2 or len(obs_k) < 3:
        return 0.0
    pbar = np.asarray(pbar, float)
    n = obs_n.mean(axis=0)
    target = float(np.var(obs_k.sum(axis=1), ddof=1))
    if target <= _total_variance(pbar, n, 0.0):
        return 0.0
    if target >= _total_variance(pbar, n, rho_max):
        return rho_max
    lo, hi = 0.0, rho_max
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _total_variance(pbar, n, mid) < target else (lo, mid)
    return 0.5 * (lo + hi)


def correlated_counts(pbar, obs_n, rho, n_boot, rng):
    """``(K, N)``: ``n_boot`` data sets of the observers' design (``obs_n``: trials of each observer at each
    level), each observer drawn from :func:`observer_rates` with a new latent z, pooled over observers."""
    obs_n = np.asarray(obs_n, np.int64)
    z = rng.standard_normal((n_boot, len(obs_n)))
    p = observer_rates(pbar, rho, z)                                     # (B, observers, L)
    K = rng.binomial(np.broadcast_to(obs_n, p.shape), p).sum(axis=1).astype(float)
    return K, np.broadcast_to(obs_n.sum(axis=0), K.shape).astype(float)


def bootstrap(fit: Fit, n_boot: int = 1000, seed=0, levels: Sequence[float] = LEVELS,
              coverages: Sequence[float] = COVERAGES, generic_start: bool = True,
              generator: str = "predictive", observers=None) -> BootstrapResult:
    """Parametric bootstrap of ``fit``: threshold intervals and the deviance p-value.

    Parameters
    ----------
    fit : Fit
        From :func:`analysis.fit.fit`.
    n_boot : int
        Number of simulated data sets (≥ 1000 recommended for 95 % intervals).
    seed : int or numpy.random.Generator
        Same seed, same result.
    levels : sequence of float
        Response levels p of the thresholds (default 0.25, 0.5, 0.75; the
        0.25 one is equation 5).
    coverages : sequence of float
        Interval coverages (default 0.68 and 0.95).
    generic_start : bool
        Also refit every sample from the :func:`extra_starts` (4× the cost of
        a warm start alone; protects against the warm start converging to the
        poorer of two modes, which it does for a few % of samples).
    generator : {"predictive", "fit"}
        The ψ the samples are drawn from: ``"fit"`` is ψ̂ itself (Wichmann
        and Hill's parametric bootstrap); ``"predictive"`` (default) is the
        posterior mean ψ̄ of :func:`predictive_psi` (under
        :func:`generator_options`' priors), equal to ψ̂ where the
        data determine ψ and kept away from the bounds where they do not
        (ψ̂ again if the importance sampling is poor, ESS < 50).  The
        refits and the reported estimate are the same in both.
    observers : (obs_k, obs_n) or None
        Each observer's yes and trial counts (rows) at ``fit.x`` (columns):
        the samples then keep the observers' design and the correlation of
        one observer's answers across levels that the data show
        (:func:`observer_correlation`; module docstring, "Observers who
        differ").  None: independent binomial counts per level.

    Returns
    -------
    BootstrapResult
    """
    levels = tuple(float(p) for p in levels)
    coverages = tuple(float(c) for c in coverages)
    if not fit.ok:
        nan = float("nan")
        ths = {p: ThresholdCI(p, nan, "undefined", {c: (nan, nan) for c in coverages}, nan, nan, nan)
               for p in levels}
        e = np.empty((0, len(levels)))
        return BootstrapResult(fit, n_boot, seed, ths, nan, nan, e, e.astype(int), np.empty(0),
                               np.empty((0, 4)), 0, 0.0, fit.reason)
    if generator not in GENERATORS:
        raise ValueError(f"generator must be one of {GENERATORS}")
    t0 = time.perf_counter()
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    model = Solver(fit.x, fit.options)
    p_hat = np.clip(fit.psi(fit.x), 0.0, 1.0)
    ess, used = float("nan"), "fit"
    if generator == "predictive":
        p_bar, ess = predictive_psi(Solver(fit.x, generator_options(fit.options)), fit, rng)
        if ess >= MIN_ESS:
            p_hat, used = p_bar, "predictive"
    rho = 0.0
    if observers is not None:
        obs_k, obs_n = (np.asarray(a, float) for a in observers)
        if obs_k.shape != obs_n.shape or obs_k.ndim != 2 or obs_k.shape[1] != len(fit.x):
            raise ValueError(f"observers: two (observers, {len(fit.x)}) arrays expected, "
                             f"got {obs_k.shape} and {obs_n.shape}")
        rho = observer_correlation(p_hat, obs_k, obs_n)
    if rho > 0:
        K, Nf = correlated_counts(p_hat, obs_n, rho, n_boot, rng)
    else:
        N = fit.n.astype(np.int64)
        K = rng.binomial(N, p_hat, size=(n_boot, len(N))).astype(float)
        Nf = np.broadcast_to(fit.n, K.shape).astype(float)
    extra = extra_starts(model, fit) if generic_start else None
    th, _, conv = refit(model, fit.theta, K, Nf, extra)
    alpha, beta, gamma, lam = model.natural(th)
    x_max = float(fit.x.max())
    samples = np.empty((n_boot, len(levels)))
    codes = np.empty((n_boot, len(levels)), int)
    for j, p in enumerate(levels):
        samples[:, j], codes[:, j] = thresholds_array(p, alpha, beta, gamma, lam, fit.family, x_max)
    # Deviance of each refit against its own sample: the reference distribution
    # of the observed deviance under the fitted model.
    ll = model.loglik(th, K, Nf)
    with np.errstate(divide="ignore", invalid="ignore"):
        ph = K / Nf
        sat = np.sum(np.where(K > 0, K * np.log(np.where(K > 0, ph, 1)), 0)
                     + np.where(Nf - K > 0, (Nf - K) * np.log(np.where(Nf - K > 0, 1 - ph, 1)), 0), axis=1)
    devs = 2 * (sat - ll)
    p_dev = float((1 + np.sum(devs >= fit.deviance - 1e-9)) / (n_boot + 1))
    ths = {}
    for j, p in enumerate(levels):
        est = fit.threshold(p)
        c = codes[:, j]
        ths[p] = ThresholdCI(p, est.value, est.status,
                             {cv: percentile_interval(samples[:, j], cv) for cv in coverages},
                             float(np.mean(c == _BELOW)), float(np.mean(c == _ABOVE)),
                             float(np.mean(c == _EXTRAP)))
    secs = time.perf_counter() - t0
    return BootstrapResult(fit, n_boot, seed, ths, fit.deviance, p_dev, samples, codes, devs,
                           np.stack([alpha, beta, gamma, lam], axis=1), int(np.sum(~conv)), secs, None, used, ess, rho)


__all__ = ["LEVELS", "COVERAGES", "GENERATORS", "ThresholdCI", "BootstrapResult", "bootstrap", "refit",
           "observer_rates", "observer_correlation", "correlated_counts",
           "extra_starts", "percentile_interval", "predictive_psi", "generator_options",
           "GENERATOR_GAMMA_PRIOR"]
