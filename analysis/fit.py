"""The binomial maximum-likelihood fit of the psychometric function (Sections 6–7).

The function itself, equation 3 ψ(x; α, β, γ, λ) = γ + (1 − γ − λ) F(x; α, β)
with the Weibull of equation 4 and the Gumbel and logistic alternatives
(:data:`~experiment.psychometric.FAMILIES`), and its 25 % threshold, equation 5,
are :mod:`experiment.psychometric`, shared with the simulated observers; this
module fits them to counts and reads the thresholds of the fit back through
:func:`experiment.psychometric.threshold`.

Fitting (:func:`fit`)
---------------------
Counts k "yes" of n trials per level are fitted by binomial likelihood.
γ and λ are free, each on a bounded interval through a scaled logit,
γ = γ_max·expit(u), λ = λ_max·expit(v) (γ_max = λ_max = 0.5 by default),
*and* under weak Beta priors on γ/γ_max and λ/λ_max, so the estimate is a
posterior mode (penalised likelihood) rather than a pure MLE:

* γ/0.5 ~ Beta(1.2, 8) and λ/0.5 ~ Beta(1.2, 8): mode 0.014, mean 0.065,
  95 % below 0.17 — false alarms, like lapses, are rare (psignifit 4's
  Beta(1, 10) on either has mean 0.09), but 11 observers at the bottom (top)
  level still move them;
* width: psignifit 4's default width prior (``FitOptions.width_prior``): the
  width of F from 0.05 to 0.95 (in log ε for the Weibull) is flat up to the
  tested range R and falls as (1 + cos(π/2 · (width − R)/R))/2 to 0 at 3R.
  On the paper's ε = 3…18 that is flat for β ≥ 2.27 and 0 at β = 0.76: a
  panel that says "yes" as often at ε = 3 as at ε = 9 is not read as a
  shallow function that reaches 0.25 far below the tested range;
* slope: log β ~ N(log 3, 1.2) for the Weibull shape (95 % in 0.29–32): it
  keeps steep "step" fits finite where the width prior is flat.

Why these (issue 15): without catch trials (the paper's ε = 3…18) γ rests
on its prior.  Under the flat Beta(1.2, 1.2) of the first version the mean γ̂
was 0.11 for a true 0.05 and ε̂25's RMSE 1.41× psignifit 4.3's on the same 300
sets (1.89× for a threshold below the tested range).  A lapse-like prior on γ
and a slope prior N(log 3, 0.85) brought it to 0.79–0.995× in every homogeneous
scenario, but with observers who differ and a threshold below the tested range
(true ε̂25 2.59 < 3) ours extrapolated further than psignifit on both sides,
1.118× its RMSE on 100 paired sets: a high "yes" rate at ε = 3 gave a shallow
β̂ ≈ 1 and ε̂ ≈ 1.1 where psignifit's width prior holds it near 1.8.  No
change to the slope, γ or λ priors alone (nor a prior on the location, nor the
posterior mean) closed that; psignifit's width prior does, with the slope prior
widened to sd 1.2 so that it no longer also pulls shallow fits, and γ, λ nearer
psignifit's (bench/fit.py, README "Parameter recovery").  The estimate stays
the posterior mode (like psignifit's MAP): the posterior mean of ε̂25 by
importance sampling did about as well on three scenarios (0.87–0.92× with
an earlier slope prior) but costs a seeded Monte Carlo draw per fit and no
longer lies on the fitted curve.  The price of the priors: a
panel with many false alarms is shrunk towards fewer (12 of 22 catch trials
"yes", 0.55, gives γ̂ = 0.28); fix γ or add catch trials where that matters.

Why bounds and priors:

* the bound keeps ψ a rising function from γ to 1 − λ (γ + λ < 1) and states
  that at no stimulus most observers say "no", at the largest most say "yes";
* a density that vanishes at the ends keeps the logit coordinates finite: a
  pure MLE at γ = 0 (routine with 11 observers and no false alarm) sits at
  u = −∞ where an optimiser drifts without end;
* with 11 observers the likelihood alone is multimodal and biased: steep
  "step" fits (β → ∞) explain noise, put the 25 % point at the step, and
  inflate ε̂ and its spread.  The weak priors put the RMSE of ε̂ at 0.25 at
  0.46–0.88× the bounded MLE's with identical observers and 0.42–1.01× with
  observers who differ (bench/fit.py, 500 sets per scenario, generating β
  from 2 to 6) and, in 150–200-set pilot runs of an earlier version, lifted
  the 95 % bootstrap coverage from 0.88–0.93 (flat γ/λ priors, no slope
  prior) into the 0.92–0.98 band.
  ``FitOptions(gamma_prior=(1, 1), lam_prior=(1, 1), slope_prior=None,
  width_prior=None)`` gives the bounded MLE instead.

Recovery (bench/fit.py, 11 observers, 500 simulated sets per scenario, the
README's "Parameter recovery" table): with identical observers the bias of ε̂
at 0.25 is between −0.11 and +0.54 (ε units; true ε̂ 2.6–7.9), its RMSE
0.88–1.23, and the 95 % percentile intervals of :mod:`analysis.bootstrap`
cover the true value 0.950–0.980 of the time; the RMSE is 0.84–0.97×
psignifit 4.3's on the same 300 sets, and 0.89–1.03× its (η free) on 100 sets
with observers who differ.

The slope and location live on wide boxes in a stable parameterisation:
log α and log β for the Weibull (positive, scale-free), α and log β for the
other two, all on levels divided by the largest tested ε so that huge or tiny
ε behave alike.  The likelihood is evaluated in log space (log ψ and
log(1 − ψ) by ``logaddexp`` of log γ, log λ and log F, log(1 − F)), so that no
term underflows to log 0 however far a level sits in either tail.  Several
starts (a grid over location, slope, γ and λ) are refined together by a
vectorised damped-Newton (Levenberg–Marquardt) iteration on the exact
Hessian, and the best is
polished by ``scipy.optimize`` L-BFGS-B with the analytic gradient; the same
vectorised iteration refits bootstrap samples (:mod:`analysis.bootstrap`).

Without ε = 0 trials ("catch trials") γ is only weakly identified: the fit
still runs (prior and bound keep it defined) and is flagged ``no_zero_level``,
which says what the design is, not that the fit is poor: with the priors above
the paper's design (no catch trials) is the default, since one or two catch
trials per condition cost more observer time than they return in precision
(bench/design_catch.py; README, "Catch trials or not").  Fix γ
(``gamma=0.0``) only if the design justifies it.

Data that cannot define a fit (fewer than two levels, all "no", all "yes")
return a :class:`Fit` full of NaN with the ``reason``; everything else is
fitted and annotated by ``flags`` (non-monotonic data, parameters at a bound,
extrapolated threshold, dropped missing levels, no catch trials, too little data).

Too little data (``too_thin``, :func:`thin_data`)
-------------------------------------------------
A fit is *too thin* when it has fewer than :data:`MIN_LEVELS` = 3 distinct
levels with trials (ε = 0 included) or fewer than :data:`MIN_TRIALS` = 6
trials in all.  With two levels the four parameters of equation 3 rest on two
proportions, and the priors, not the data, place the threshold:
``fit([0, 9], [0, 1], [1, 1])`` gives ε̂ = 0.63, and of 25 fitted simulated
sets at ε = 0 and 9 × 2 trials (bench truth α = 10, β = 2.5) 14 had a 95 %
bootstrap interval wider than the tested range (median width 566).
The rule looks at the design only (levels and trials), never at the answers,
so that leaving thin fits out of s (docs/architecture.md, "Scaling inputs")
cannot select on the outcome, and it holds for fits without a bootstrap
(the per-observer fits).  The thinnest fit of the paper's design, one
observer's answers to its six levels (6 levels × 1 trial, a catch trial or
not), is *not* thin: in 100 simulated sets for each of two bench truths its
95 % intervals covered the true ε̂ 0.98–1.00 of the time (RMSE 2.5–3.6 L* over
tested levels 3–18), so it is fitted, shown and unflagged.  An interval's
width is no test of thinness: the priors keep the median 95 % width near
6–11 L* at one trial per level, against 6.5 at eleven.
A too-thin fit is still reported, with its flag; it only stays out of the
scaling (:mod:`analysis.section7`).

References
----------
Wichmann and Hill (2001), "The psychometric function: I. Fitting, sampling
and goodness of fit", Perception & Psychophysics 63(8).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Mapping, Sequence

import numpy as np

from experiment.psychometric import FAMILIES, P_THRESHOLD, Threshold, expit, log_expit, psi, threshold

# Box bounds of the internal coordinates (levels divided by their maximum).
_LOGIT_BOUND = 25.0           # expit(−25) ≈ 1.4e−11: "at the bound" long before this
_LOG_BETA_WEIBULL = (math.log(0.1), math.log(50.0))
_AT_BOUND = 0.02              # fraction of an interval that counts as "at its bound"
_NONMONO_CRIT = 3.84          # χ²₁ 95 % point for the isotonic likelihood ratio
# Default slope priors (mean, sd) of the internal slope coordinate, see FitOptions.
_SLOPE_PRIOR = {"weibull": (math.log(3.0), 1.2), "gumbel": (math.log(0.1), 1.0), "logistic": (math.log(0.1), 1.0)}
#: Width of F from 0.05 to 0.95 in units of its argument w (w = β(log ε − log α) for the Weibull,
#: (ε − α)/β for the other two): the width prior's measure of the slope, psignifit 4's ``width``.
_WIDTH_SPAN = {"weibull": math.log(math.log(20.0)) - math.log(-math.log(0.95)),
               "gumbel": math.log(math.log(20.0)) - math.log(-math.log(0.95)),
               "logistic": 2.0 * math.log(19.0)}
#: How close to the end of the width prior's support the box on the slope stops (in the slope
#: coordinate): the log prior there is about −26, finite, so that no start or step meets −inf.
_WIDTH_MARGIN = 1e-6
#: The least data that is not ``too_thin`` (module docstring, "Too little data"): distinct levels with trials
#: (ε = 0 included) and trials in all.  The paper's single observer (6 levels × 1 trial) meets both.
MIN_LEVELS = 3
MIN_TRIALS = 6


# ----------------------------------------------------------------------------- options


@dataclass(frozen=True)
class FitOptions:
    """How a psychometric function is fitted.

    Parameters
    ----------
    family : {"weibull", "gumbel", "logistic"}
        F of equation 3; ``weibull`` is equation 4.
    gamma, lam : float or None
        Fixed guess / lapse rate, or ``None`` (default) to fit it.
    gamma_max, lam_max : float
        Upper bounds of γ and λ; γ_max + λ_max ≤ 1 keeps 1 − γ − λ > 0.
    gamma_prior, lam_prior : (a, b)
        Beta(a, b) prior on γ/γ_max and λ/λ_max; a, b ≥ 1.  (1, 1) is a pure
        bounded MLE, which may sit at γ = 0 exactly (then the logit diverges
        to the box edge and the estimate is flagged at its bound).
    log_beta_bounds : (lo, hi) or None
        Box for log β of the Weibull (shape).  For gumbel/logistic the
        scale β is bounded relative to the tested range instead.
    slope_prior : (mean, sd), "auto" or None
        Normal prior on log β (Weibull) or log(β / largest level)
        (gumbel/logistic).  "auto" is N(log 3, 1.2) for the Weibull shape
        (95 % of its mass on 0.29 ≤ β ≤ 32) and N(log 0.1, 1) for the scale of
        the other two; ``None`` turns it off (slopes then only have the box).
    width_prior : (a, b) or None
        The width prior of psignifit 4 (Schütt et al. 2016) on how shallow F
        may be: the width of F from 0.05 to 0.95 (in log ε for the Weibull, in ε
        for the other two) is flat up to a·R, R the tested range (of the
        positive levels, in log ε, for the Weibull), then falls as
        cos²(π/2 · (width − aR) / ((b − a)R)) to 0 at b·R; the box on the slope
        stops just short of b·R.  (1, 3) is psignifit's; ``None`` turns it off
        (and so does a design with fewer than two distinct positive levels).
    """

    family: str = "weibull"
    gamma: float | None = None
    lam: float | None = None
    gamma_max: float = 0.5
    lam_max: float = 0.5
    gamma_prior: tuple[float, float] = (1.2, 8.0)
    lam_prior: tuple[float, float] = (1.2, 8.0)
    log_beta_bounds: tuple[float, float] | None = None
    slope_prior: tuple[float, float] | str | None = "auto"
    width_prior: tuple[float, float] | None = (1.0, 3.0)

    def slope_prior_for_family(self) -> tuple[float, float] | None:
        """(mean, sd) of the normal prior on the internal slope coordinate, or None."""
        if self.slope_prior == "auto":
            return _SLOPE_PRIOR[self.family]
        return self.slope_prior

    def __post_init__(self):
        if self.family not in FAMILIES:
            raise ValueError(f"unknown family {self.family!r}; choose one of {FAMILIES}")
        if not (0 < self.gamma_max < 1 and 0 < self.lam_max < 1 and self.gamma_max + self.lam_max <= 1):
            raise ValueError("need 0 < gamma_max, lam_max and gamma_max + lam_max <= 1")
        for name, lim in (("gamma", self.gamma_max), ("lam", self.lam_max)):
            v = getattr(self, name)
            if v is not None and not (0 <= v <= lim):
                raise ValueError(f"fixed {name}={v} outside [0, {lim}]")
        for pr in (self.gamma_prior, self.lam_prior):
            if len(pr) != 2 or min(pr) < 1:
                raise ValueError("Beta prior parameters must be >= 1 (a density that does not diverge)")
        if self.width_prior is not None:
            if len(self.width_prior) != 2 or not 0 < self.width_prior[0] < self.width_prior[1]:
                raise ValueError(f"width_prior (a, b) needs 0 < a < b, not {self.width_prior!r}")


# ----------------------------------------------------------------------------- results


@dataclass(frozen=True)
class Fit:
    """A fitted psychometric function (equation 3) and how it was obtained.

    Attributes
    ----------
    family : str
    alpha, beta, gamma, lam : float
        Parameters of equation 3 in the units of the data (NaN without a fit).
    loglik : float
        Binomial log-likelihood at the estimate, binomial coefficients included.
    deviance : float
        2 (loglik of the saturated model − loglik); the goodness of fit that
        :mod:`analysis.bootstrap` calibrates.
    logpost : float
        loglik + log prior, the maximised objective.
    x, k, n : ndarray
        The levels actually fitted (sorted, merged, missing ones dropped).
    n_levels : int
    flags : tuple of str
        Annotations; see :func:`fit`.
    reason : str or None
        Why there is no fit (then every number is NaN).
    converged : bool
    options : FitOptions
    nonmonotonic_lr : float
        Likelihood-ratio statistic of the saturated model against the best
        non-decreasing one (0 for monotonic proportions).
    """

    family: str
    alpha: float
    beta: float
    gamma: float
    lam: float
    loglik: float
    deviance: float
    logpost: float
    x: np.ndarray
    k: np.ndarray
    n: np.ndarray
    n_levels: int
    flags: tuple[str, ...]
    reason: str | None
    converged: bool
    options: FitOptions
    nonmonotonic_lr: float = float("nan")
    theta: np.ndarray = field(default=None, repr=False)     # internal coordinates
    x_scale: float = field(default=1.0, repr=False)

    @property
    def ok(self) -> bool:
        """True when there is a fit (flags or not)."""
        return self.reason is None

    @property
    def n_free(self) -> int:
        return 2 + (self.options.gamma is None) + (self.options.lam is None)

    @property
    def aic(self) -> float:
        """Akaike's criterion, 2·(free parameters) − 2·loglik."""
        return 2 * self.n_free - 2 * self.loglik

    @property
    def params(self) -> dict:
        return {"alpha": self.alpha, "beta": self.beta, "gamma": self.gamma, "lambda": self.lam}

    def psi(self, x) -> np.ndarray:
        """ψ(x) of equation 3 at the estimate."""
        return psi(x, self.alpha, self.beta, self.gamma, self.lam, self.family)

    def threshold(self, p: float = P_THRESHOLD) -> Threshold:
        """ε at ψ = p (equation 5 for the Weibull), with its status."""
        if not self.ok:
            return Threshold(float("nan"), "undefined")
        return threshold(p, self.alpha, self.beta, self.gamma, self.lam, self.family,
                         x_max=float(self.x.max()))


# ----------------------------------------------------------------------------- data handling


def tally(levels, responses):
    """Per-trial (ε, answer) → per-level counts, dropping missing answers.

    Parameters
    ----------
    levels : array_like
        ε of each trial.
    responses : array_like
        1/True for "yes", 0/False for "no", NaN (or None) for a missing answer.

    Returns
    -------
    x, k, n : ndarray
        Sorted distinct levels, "yes" counts and trial counts.
    n_missing : int
        Trials dropped for a missing answer or a non-finite level.
    """
    lv = np.asarray(levels, float).ravel()
    r = np.asarray([np.nan if v is None else v for v in np.asarray(responses, object).ravel()], float)
    if lv.shape != r.shape:
        raise ValueError("levels and responses differ in length")
    good = np.isfinite(lv) & np.isfinite(r)
    if np.any((r[good] != 0) & (r[good] != 1)):
        raise ValueError("responses must be 0/1 (or NaN for missing)")
    x, inv = np.unique(lv[good], return_inverse=True)
    k = np.bincount(inv, weights=r[good], minlength=len(x)).astype(np.int64)
    n = np.bincount(inv, minlength=len(x)).astype(np.int64)
    return x, k, n, int((~good).sum())


def pool(*tallies):
    """Add several (x, k, n) tallies level by level (e.g. over illuminations or observers)."""
    xs = np.concatenate([np.asarray(t[0], float) for t in tallies])
    ks = np.concatenate([np.asarray(t[1], float) for t in tallies])
    ns = np.concatenate([np.asarray(t[2], float) for t in tallies])
    x, inv = np.unique(xs, return_inverse=True)
    return x, np.bincount(inv, ks, len(x)).astype(np.int64), np.bincount(inv, ns, len(x)).astype(np.int64)


def _clean(x, k, n):
    """Validate, drop missing levels, merge duplicates, sort.  Returns x, k, n, dropped."""
    x, k, n = (np.asarray(a, float).ravel() for a in (x, k, n))
    if not (x.shape == k.shape == n.shape):
        raise ValueError(f"x, k, n differ in length: {x.shape}, {k.shape}, {n.shape}")
    good = np.isfinite(x) & np.isfinite(k) & np.isfinite(n) & (n > 0)
    dropped = int((~good).sum())
    x, k, n = x[good], k[good], n[good]
    if np.any(k < 0) or np.any(k > n):
        raise ValueError("need 0 <= k <= n at every level")
    if np.any(k != np.round(k)) or np.any(n != np.round(n)):
        raise ValueError("k and n must be whole counts")
    if len(x):
        x, k, n = pool((x, k, n))
    return x.astype(float), k.astype(float), n.astype(float), dropped


def thin_data(x, n) -> str | None:
    """Why levels ``x`` with trial counts ``n`` are too little data for a threshold, or None.

    Too thin: fewer than :data:`MIN_LEVELS` distinct levels with trials, or fewer than
    :data:`MIN_TRIALS` trials in all (module docstring, "Too little data"); levels without
    trials or with a NaN do not count.  The reason names what is missing, for messages.
    """
    x, n = np.asarray(x, float).ravel(), np.asarray(n, float).ravel()
    good = np.isfinite(x) & np.isfinite(n) & (n > 0)
    levels, trials = len(np.unique(x[good])), int(np.sum(n[good]))
    missing = []
    if levels < MIN_LEVELS:
        missing.append(f"{levels} level(s), need >= {MIN_LEVELS}")
    if trials < MIN_TRIALS:
        missing.append(f"{trials} trial(s), need >= {MIN_TRIALS}")
    return "; ".join(missing) or None


def isotonic_lr(x, k, n) -> float:
    """2·(loglik saturated − loglik of the best non-decreasing proportions).

    Pool-adjacent-violators on k/n with weights n (levels sorted by x).
    0 when the observed proportions already rise; large when they fall by
    more than binomial noise explains.  Used for the ``non_monotonic`` flag.
    """
    order = np.argsort(x, kind="stable")
    k, n = np.asarray(k, float)[order], np.asarray(n, float)[order]
    blocks = []                                 # [k, n, count]
    for ki, ni in zip(k, n):
        blocks.append([ki, ni, 1])
        while len(blocks) > 1 and blocks[-2][0] / blocks[-2][1] > blocks[-1][0] / blocks[-1][1]:
            b = blocks.pop()
            blocks[-1][0] += b[0]; blocks[-1][1] += b[1]; blocks[-1][2] += b[2]
    p_iso = np.concatenate([np.full(c, bk / bn) for bk, bn, c in blocks])
    return float(2 * (_sat_loglik(k, n) - _binom_ll(k, n, p_iso)))


def _xlogy(a, b):
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(a > 0, a * np.log(np.where(a > 0, b, 1.0)), 0.0)


def _binom_ll(k, n, p):
    return float(np.sum(_xlogy(k, p) + _xlogy(n - k, 1 - p)))


def _sat_loglik(k, n):
    return _binom_ll(k, n, np.divide(k, n))


def log_binom_coef(k, n) -> float:
    """Σ log C(n, k) over the levels: what turns the core log-likelihood of :class:`Solver` into
    :attr:`Fit.loglik` (and its objective into :attr:`Fit.logpost`)."""
    return float(sum(math.lgamma(a + 1) - math.lgamma(b + 1) - math.lgamma(a - b + 1) for a, b in zip(n, k)))


# ----------------------------------------------------------------------------- the vectorised core


def _writable(a, shape=None):
    """``a`` (broadcast to ``shape``) as a C-contiguous, writable float64 array, copied only when it is
    not one already: the one array type the compiled kernels are built for."""
    a = np.asarray(a)
    if shape is not None and a.shape != shape:
        a = np.broadcast_to(a, shape)
    if a.dtype == np.float64 and a.flags.c_contiguous and a.flags.writeable:
        return a
    return np.array(a, np.float64, order="C")


class Solver:
    """The fitting solver: log posterior of equation 3, its derivatives and its optimisers, for a batch.

    :func:`fit` builds one for the levels of a data set and runs
    :meth:`starts`, :meth:`lm` and :meth:`polish`; :mod:`analysis.bootstrap`
    builds one for a fit's levels and refits all its samples in one
    :meth:`lm` call.  All data sets of a batch share the levels ``x``; counts
    come as arrays K, N of shape (B, L), one row per data set.

    Internal coordinates θ = (t0, t1, u, v): t0 = log α' (Weibull) or α'
    (gumbel/logistic), t1 = log β (Weibull) or log β', u, v the logits of
    γ/γ_max and λ/λ_max; primes are in units of the largest level.  Every
    coordinate has a box ``[lo, hi]`` (see the module docstring); a fixed γ
    or λ (``FitOptions.gamma``/``lam``) is not ``free``.

    Parameters
    ----------
    x : array_like
        The tested levels ε (sorted, as :func:`fit` passes them).
    opts : FitOptions
        Family, fixed rates, bounds and priors.
    hessian : {"exact", "fisher"}
        Curvature used by :meth:`evaluate`: the observed Hessian (default,
        quadratic convergence) or the expected information.

    Attributes
    ----------
    scale : float
        The largest |level|, the unit of the internal coordinates.
    lo, hi : ndarray (4,)
        The box of θ.
    free : ndarray of bool (4,)
        Which coordinates are fitted.

    Methods
    -------
    natural(theta), to_theta(alpha, beta, gamma, lam)
        θ ↔ the parameters of equation 3 in data units.
    evaluate(theta, K, N)
        Objective (−log posterior), gradient and Hessian per row.
    loglik(theta, K, N), log_prior(theta)
        The two parts of the log posterior (constants left out).
    starts(k, n), lm(theta0, K, N), polish(theta, K, N)
        Starting grid, vectorised damped Newton, L-BFGS-B polish.
    """

    def __init__(self, x, opts: FitOptions, hessian: str = "exact"):
        self.opts = opts
        self.hessian = hessian
        self.family = opts.family
        x = np.asarray(x, float)
        self.scale = float(np.max(np.abs(x))) or 1.0
        self.xs = x / self.scale
        with np.errstate(divide="ignore"):
            self.lx = np.log(self.xs) if self.family == "weibull" else None
        self.xpos = self.xs > 0
        self._lx = self.lx if self.lx is not None else self.xs     # what the kernels take for log levels
        self.free = np.array([True, True, opts.gamma is None, opts.lam is None])
        self._kc = None
        self.width_range = self._width_range()
        lo, hi = self._box()
        self.lo, self.hi = np.array(lo), np.array(hi)

    def _width_range(self):
        """R of the width prior in internal units (0: no prior): the tested range of the positive
        levels in log ε (Weibull) or of all levels (the other two)."""
        if self.opts.width_prior is None:
            return 0.0
        xs = self.xs
        if self.family != "weibull":
            return float(xs.max() - xs.min())
        pos = xs[xs > 0]
        R = float(np.log(pos.max()) - np.log(pos.min())) if len(pos) > 1 else 0.0
        # levels so close that even the steepest β of the box is wider than b·R: no prior (it would be 0)
        beta_max = math.exp((self.opts.log_beta_bounds or _LOG_BETA_WEIBULL)[1])
        return R if _WIDTH_SPAN["weibull"] / beta_max < self.opts.width_prior[1] * R * (1 - 1e-3) else 0.0

    def _width_constants(self):
        """(s, span, a·R, κ) of the width prior: width = span·exp(s·t1), φ = κ·(width − a·R)."""
        a, b = self.opts.width_prior
        R = self.width_range
        return (-1.0 if self.family == "weibull" else 1.0, _WIDTH_SPAN[self.family], a * R,
                0.5 * math.pi / ((b - a) * R))

    def _box(self):
        xs = self.xs
        if self.family == "weibull":
            pos = xs[xs > 0]
            xmin = pos.min() if len(pos) else 1.0
            # α from 1/100 of the smallest positive level to 100× the largest:
            # wide enough for any threshold the data can speak about, finite for
            # samples (all "no") whose MLE runs away.
            b0 = (math.log(xmin / 100.0), math.log(100.0))
            b1 = self.opts.log_beta_bounds or _LOG_BETA_WEIBULL
        else:
            rng = float(xs.max() - xs.min()) or 1.0
            b0 = (float(xs.min()) - 10 * rng, float(xs.max()) + 10 * rng)
            b1 = (math.log(rng / 1000.0), math.log(rng * 10.0))
        if self.width_range > 0:
            # where the width prior's density reaches 0 (width = b·R): the slope stops just short of it
            edge = math.log(self.opts.width_prior[1] * self.width_range / _WIDTH_SPAN[self.family])
            if self.family == "weibull":
                b1 = (max(b1[0], -edge + _WIDTH_MARGIN), b1[1])
            else:
                b1 = (b1[0], min(b1[1], edge - _WIDTH_MARGIN))
        return ([b0[0], b1[0], -_LOGIT_BOUND, -_LOGIT_BOUND],
                [b0[1], b1[1], _LOGIT_BOUND, _LOGIT_BOUND])

    # -- parameters in data units ------------------------------------------------
    def natural(self, theta):
        theta = np.atleast_2d(theta)
        o = self.opts
        if self.family == "weibull":
            alpha = np.exp(theta[:, 0]) * self.scale
            beta = np.exp(theta[:, 1])
        else:
            alpha = theta[:, 0] * self.scale
            beta = np.exp(theta[:, 1]) * self.scale
        gamma = o.gamma_max * expit(theta[:, 2]) if o.gamma is None else np.full(len(theta), float(o.gamma))
        lam = o.lam_max * expit(theta[:, 3]) if o.lam is None else np.full(len(theta), float(o.lam))
        return alpha, beta, gamma, lam

    def to_theta(self, alpha, beta, gamma, lam):
        """Inverse of :meth:`natural` (clipped into the box)."""
        o = self.opts
        if self.family == "weibull":
            t0, t1 = np.log(alpha / self.scale), np.log(beta)
        else:
            t0, t1 = alpha / self.scale, np.log(beta / self.scale)
        g = np.clip(np.asarray(gamma, float) / o.gamma_max, 1e-9, 1 - 1e-9)
        l = np.clip(np.asarray(lam, float) / o.lam_max, 1e-9, 1 - 1e-9)
        th = np.stack(np.broadcast_arrays(t0, t1, np.log(g / (1 - g)), np.log(l / (1 - l))), axis=-1).astype(float)
        return np.clip(th, self.lo, self.hi)

    # -- log posterior ------------------------------------------------------------
    def evaluate(self, theta, K, N, need_fisher=True):
        """Objective (−log posterior, binomial constants left out), its gradient and Hessian.

        theta (B, 4); K, N (B, L).  The Hessian is the exact observed one
        (``hessian="exact"``, default) or the expected (Fisher) information,
        positive semi-definite but only linearly convergent; either plus the
        priors' exact curvature.  Fixed coordinates get a zero gradient.
        Without ``need_fisher`` the Hessian is None (and a non-finite objective
        is returned as it is, not as +inf).

        The exact Hessian comes from the compiled kernel
        (:func:`analysis.fit_kernels.evaluate`), equal to
        :meth:`evaluate_reference`, the plain NumPy version.
        """
        if self.hessian != "exact":
            return self.evaluate_reference(theta, K, N, need_fisher)
        from analysis import fit_kernels as FK    # lazy: numba stays out of ``import analysis``
        theta = _writable(theta)
        B, L = np.shape(K)
        K, N = _writable(K, (B, L)), _writable(N, (B, L))
        obj, g, H = np.empty(B), np.empty((B, 4)), np.empty((B, 4, 4))
        ci, c = self.kernel_constants()
        FK.evaluate(ci, c, self.xs, self._lx, self.xpos, theta, K, N, FK.tanh_arguments(theta), need_fisher,
                    obj, g, H)
        return obj, g, (H if need_fisher else None)

    def objective(self, theta, K, N):
        """The objective alone, ``evaluate(theta, K, N, need_fisher=False)[0]`` without the gradient:
        (B,), a non-finite value as it is (the compiled kernel :func:`analysis.fit_kernels.objective`)."""
        if self.hessian != "exact":
            return self.evaluate_reference(theta, K, N, need_fisher=False)[0]
        from analysis import fit_kernels as FK
        theta = _writable(theta)
        B, L = np.shape(K)
        K, N = _writable(K, (B, L)), _writable(N, (B, L))
        obj = np.empty(B)
        ci, c = self.kernel_constants()
        FK.objective(ci, c, self.xs, self._lx, theta, K, N, FK.tanh_arguments(theta), obj)
        return obj

    def kernel_constants(self):
        """(ci, c): what :mod:`analysis.fit_kernels` needs of the options, computed as the reference does.

        ci = (family code, γ free, λ free, slope prior or not, width prior or not); c = (log γ_max,
        log γ fixed, log λ_max, log λ fixed, a − 1, b − 1, a + b − 2 of γ's Beta prior, the same of
        λ's, mean, sd and 1/sd² of the slope prior, s, span, a·R and κ of the width prior).
        """
        if self._kc is None:
            from analysis.fit_kernels import FAMILY_CODES
            o = self.opts
            sp = o.slope_prior_for_family()
            fixed = lambda v: (math.log(v) if v > 0 else -np.inf) if v is not None else 0.0
            (ga, gb), (la, lb) = o.gamma_prior, o.lam_prior
            mu, sd = sp if sp is not None else (0.0, 1.0)
            wp = self.width_range > 0
            ws = self._width_constants() if wp else (0.0, 0.0, 0.0, 0.0)
            ci = np.array([FAMILY_CODES[self.family], o.gamma is None, o.lam is None, sp is not None, wp], np.int64)
            c = np.array([math.log(o.gamma_max), fixed(o.gamma), math.log(o.lam_max), fixed(o.lam),
                          ga - 1, gb - 1, ga + gb - 2, la - 1, lb - 1, la + lb - 2, mu, sd, 1.0 / sd ** 2, *ws],
                         float)
            self._kc = (ci, c)
        return self._kc

    def evaluate_reference(self, theta, K, N, need_fisher=True):
        """:meth:`evaluate` in plain NumPy (the reference of the compiled kernel; also the Fisher option)."""
        o = self.opts
        t0, t1 = theta[:, :1], theta[:, 1:2]
        B, L = K.shape
        with np.errstate(divide="ignore", invalid="ignore", over="ignore", under="ignore"):
            if self.family == "weibull":
                b = np.exp(t1)
                w = b * (self.lx - t0)                         # −inf at ε = 0
                dw0 = np.broadcast_to(-b, (B, L))
                dw1 = np.where(self.xpos, w, 0.0)              # ψ(0) does not depend on β
            else:
                b = np.exp(t1)
                w = (self.xs - t0) / b
                dw0 = np.broadcast_to(-1.0 / b, (B, L))
                dw1 = -w
            if self.family == "logistic":
                logF = -np.logaddexp(0.0, -w)
                logS = -np.logaddexp(0.0, w)
                logf = logF + logS                             # log dF/dw
            else:                                              # complementary log-log
                z = np.exp(np.minimum(w, 700.0))
                logS = -z
                # log(1 − e^{−z}) loses everything to log 0 for z < 1e-308; its
                # series w − z/2 + z²/24 is exact to 1e-13 below z = 1e-3.
                logF = np.where(z < 1e-3, w - 0.5 * z + z * z / 24.0, np.log(-np.expm1(-z)))
                logf = w - z

            if o.gamma is None:
                u = theta[:, 2:3]
                lg = math.log(o.gamma_max) + log_expit(u)
                dg = np.exp(lg) * expit(-u)                   # dγ/du
            else:
                lg = np.full((B, 1), math.log(o.gamma) if o.gamma > 0 else -np.inf)
                dg = np.zeros((B, 1))
            if o.lam is None:
                v = theta[:, 3:4]
                ll = math.log(o.lam_max) + log_expit(v)
                dl = np.exp(ll) * expit(-v)
            else:
                ll = np.full((B, 1), math.log(o.lam) if o.lam > 0 else -np.inf)
                dl = np.zeros((B, 1))
            lc = np.log1p(-(np.exp(lg) + np.exp(ll)))         # log(1 − γ − λ)

            logpsi = np.logaddexp(lg, lc + logF)               # log ψ
            logq = np.logaddexp(ll, lc + logS)                 # log(1 − ψ)
            M = N - K
            kp, mp = K > 0, M > 0
            loglik = np.sum(np.where(kp, K * logpsi, 0.0) + np.where(mp, M * logq, 0.0), axis=1)

            # d log ψ and d log(1 − ψ) by the ratios of their terms, all ≤ 1 in size.
            aw = np.where(kp, K * np.exp(lc + logf - logpsi), 0.0) - np.where(mp, M * np.exp(lc + logf - logq), 0.0)
            ag = np.where(kp, K * np.exp(logS - logpsi), 0.0) - np.where(mp, M * np.exp(logS - logq), 0.0)
            al = -np.where(kp, K * np.exp(logF - logpsi), 0.0) + np.where(mp, M * np.exp(logF - logq), 0.0)
            grad = np.stack([np.sum(aw * dw0, 1), np.sum(aw * dw1, 1),
                             np.sum(ag * dg, 1), np.sum(al * dl, 1)], axis=1)

            lp, gp, hp = self._prior(theta)

            obj = -(loglik + lp)
            g = -(grad + gp)
            g[:, ~self.free] = 0.0
            if not need_fisher:
                return obj, g, None
            if self.hessian == "fisher":
                jw = np.exp(lc + logf)
                J = np.stack([jw * dw0, jw * dw1, np.exp(logS) * dg, -np.exp(logF) * dl], axis=2)  # dψ/dθ
                W = N * np.exp(-logpsi - logq)
                H = np.einsum("bl,bli,blj->bij", W, J, J) + hp[:, :, None] * np.eye(4)
            else:
                H = self._observed_hessian(K, M, kp, mp, w, dw0, dw1, b, logF, logS, logf, lc, logpsi, logq,
                                           dg, dl, theta) + hp[:, :, None] * np.eye(4)
        bad = ~np.isfinite(obj)
        obj[bad] = np.inf
        g[~np.isfinite(g)] = 0.0
        H[~np.isfinite(H)] = 0.0
        return obj, g, H

    def _observed_hessian(self, K, M, kp, mp, w, dw0, dw1, b, logF, logS, logf, lc, logpsi, logq, dg, dl, theta):
        """−∂²loglik/∂θ² exactly (Newton converges quadratically where Fisher scoring crawls).

        With ψ' and ψ'' the derivatives of ψ in θ and Q = 1 − ψ,
        ∂²ℓ = Σ K (ψ''/ψ − (ψ'/ψ)(ψ'/ψ)ᵀ) − M (ψ''/Q + (ψ'/Q)(ψ'/Q)ᵀ);
        every ratio is formed in log space as for the gradient.
        """
        o = self.opts
        if self.family == "weibull":
            w01 = np.where(self.xpos, -b, 0.0)
            w11 = np.where(self.xpos, w, 0.0)
        else:
            w01 = np.broadcast_to(1.0 / b, w.shape)
            w11 = w
        if self.family == "logistic":
            h = np.exp(logS) - np.exp(logF)                   # f'/f
        else:
            h = 1.0 - np.exp(np.minimum(w, 700.0))
        if o.gamma is None:
            u = theta[:, 2:3]
            guu = dg * (expit(-u) - expit(u))
        else:
            guu = np.zeros_like(dg)
        if o.lam is None:
            v = theta[:, 3:4]
            lvv = dl * (expit(-v) - expit(v))
        else:
            lvv = np.zeros_like(dl)
        H = np.zeros(w.shape[:1] + (4, 4))
        for logd, wt, sign in ((logpsi, np.where(kp, K, 0.0), 1.0), (logq, np.where(mp, M, 0.0), -1.0)):
            A = np.exp(lc + logf - logd)                      # c f / d
            Ah = A * h                                        # first, so 0·(huge) stays 0
            f0 = np.exp(logf - logd)                          # f / d
            Sd, Fd = np.exp(logS - logd), np.exp(logF - logd)
            g = [A * dw0, A * dw1, Sd * dg, -Fd * dl]        # ψ'/d
            P = {(0, 0): Ah * dw0 * dw0, (0, 1): Ah * dw0 * dw1 + A * w01, (1, 1): Ah * dw1 * dw1 + A * w11,
                 (0, 2): -dg * f0 * dw0, (1, 2): -dg * f0 * dw1, (0, 3): -dl * f0 * dw0,
                 (1, 3): -dl * f0 * dw1, (2, 2): Sd * guu, (3, 3): -Fd * lvv}
            for i in range(4):
                for j in range(i, 4):
                    pij = P.get((i, j), 0.0)
                    term = np.sum(np.where(wt > 0, wt * (sign * pij - g[i] * g[j]), 0.0), axis=1)
                    H[:, i, j] -= term
                    if j != i:
                        H[:, j, i] -= term
        return H

    def _prior(self, theta):
        """log prior (constants left out), its gradient and its negative curvature in θ."""
        o = self.opts
        B = len(theta)
        lp, gp, hp = np.zeros(B), np.zeros((B, 4)), np.zeros((B, 4))
        for j, fixed, (a, b) in ((2, o.gamma, o.gamma_prior), (3, o.lam, o.lam_prior)):
            if fixed is None:
                t = theta[:, j]
                lp += (a - 1) * log_expit(t) + (b - 1) * log_expit(-t)
                gp[:, j] = (a - 1) * expit(-t) - (b - 1) * expit(t)
                hp[:, j] = (a + b - 2) * expit(t) * expit(-t)
        sp = o.slope_prior_for_family()
        if sp is not None:
            mu, sd = sp
            d = (theta[:, 1] - mu) / sd
            lp += -0.5 * d * d
            gp[:, 1] = -d / sd
            hp[:, 1] = 1.0 / sd ** 2
        if self.width_range > 0:
            wl, wg, wh = self._width_prior(theta[:, 1])
            lp += wl
            gp[:, 1] += wg
            hp[:, 1] += wh
        return lp, gp, hp

    def _width_prior(self, t1):
        """log density of the width prior (:class:`FitOptions` ``width_prior``), its derivative and
        its negative curvature in the slope coordinate t1, row by row with the C library's exp, log,
        cos and sin (those of the compiled kernel).  With φ = κ·(width − aR) ∈ [0, π/2): log cos²φ."""
        s, span, aR, kap = self._width_constants()
        lp, gp, hp = np.zeros(len(t1)), np.zeros(len(t1)), np.zeros(len(t1))
        for r, t in enumerate(t1):
            w = span * math.exp(s * t)
            if w > aR:
                phi = kap * (w - aR)
                c = math.cos(phi)
                if c <= 0.0:                     # beyond b·R (only outside the box): no prior mass
                    lp[r] = -math.inf
                    continue
                tn = math.sin(phi) / c
                d1 = kap * s * w                 # dφ/dt1
                d2 = kap * w                     # d²φ/dt1²
                lp[r] = 2.0 * math.log(c)
                gp[r] = -2.0 * tn * d1
                hp[r] = 2.0 * d1 * d1 / (c * c) + 2.0 * tn * d2
        return lp, gp, hp

    def log_prior(self, theta):
        """log of the priors on γ, λ (and the slope and width, if any), normalising constants left out."""
        return self._prior(np.atleast_2d(theta))[0]

    def loglik(self, theta, K, N):
        """Binomial log-likelihood in log space, binomial constants left out; (B,)."""
        theta = np.atleast_2d(theta)
        K = np.broadcast_to(K, (len(theta), np.shape(K)[-1]))
        N = np.broadcast_to(N, K.shape)
        return -self.objective(theta, K, N) - self.log_prior(theta)

    # -- vectorised optimiser -------------------------------------------------------
    def lm(self, theta0, K, N, max_iter=200, tol=1e-10):
        """Projected, damped Newton (Levenberg–Marquardt) iteration, one problem per row.

        The step solves (H + μ·max(|diag H|, 1)) δ = −g on the coordinates
        not held at a bound; μ shrinks ×5 after a step that lowers the
        objective and grows ×8 after one that does not.

        Each row keeps its own damping and stops on its own; rows that stall
        with a large projected gradient are reported as not converged.

        Each iteration is two compiled kernels (:func:`analysis.fit_kernels.lm_prepare`,
        :func:`~analysis.fit_kernels.lm_accept`) and NumPy's tanh between them; the
        result equals :meth:`lm_reference`, the plain NumPy iteration.
        """
        if self.hessian != "exact":
            return self.lm_reference(theta0, K, N, max_iter, tol)
        from analysis import fit_kernels as FK
        theta = _writable(np.clip(np.array(theta0, float), self.lo, self.hi))
        B = len(theta)
        K, N = _writable(K, (B, K.shape[-1])), _writable(N, (B, N.shape[-1]))
        ci, c = self.kernel_constants()
        obj, g, H = np.empty(B), np.empty((B, 4)), np.empty((B, 4, 4))
        FK.evaluate(ci, c, self.xs, self._lx, self.xpos, theta, K, N, FK.tanh_arguments(theta), True, obj, g, H)
        mu = np.full(B, 1e-3)
        done = np.zeros(B, bool)
        conv = np.zeros(B, bool)
        idx = np.empty(B, np.int64)
        gg, step, new = (np.empty((B, 4)) for _ in range(3))
        T = np.empty((B, 2))
        for _ in range(max_iter):
            n = FK.lm_prepare(theta, g, H, mu, done, self.lo, self.hi, self.free, idx, gg, step, new, T)
            if not n:
                break
            np.tanh(T[:n], out=T[:n])
            FK.lm_accept(ci, c, self.xs, self._lx, self.xpos, K, N, n, idx, gg, step, new, T, theta, obj, g, H,
                         mu, done, conv, tol)
        return theta, obj, conv

    def lm_reference(self, theta0, K, N, max_iter=200, tol=1e-10):
        """:meth:`lm` in plain NumPy (the reference of the compiled kernels)."""
        theta = np.clip(np.array(theta0, float), self.lo, self.hi)
        B = len(theta)
        K = np.broadcast_to(K, (B, K.shape[-1]))
        N = np.broadcast_to(N, (B, N.shape[-1]))
        obj, g, H = self.evaluate_reference(theta, K, N)
        mu = np.full(B, 1e-3)
        done = np.zeros(B, bool)
        conv = np.zeros(B, bool)
        eye = np.eye(4)
        for _ in range(max_iter):
            idx = np.flatnonzero(~done)
            if not len(idx):
                break
            th, gg, HH, m = theta[idx], g[idx].copy(), H[idx].copy(), mu[idx]
            blocked = (~self.free) | ((th <= self.lo) & (gg > 0)) | ((th >= self.hi) & (gg < 0))
            gg[blocked] = 0.0
            keep = (~blocked).astype(float)
            HH = HH * keep[:, :, None] * keep[:, None, :] + eye * (1 - keep)[:, :, None]
            # Marquardt's scaling by diag(H), floored at 1 (internal coordinates
            # are O(1)): when the levels sit far in the tails of a steep ψ the
            # curvature along the location is ~0 up to a cliff (a level
            # crossed) and unfloored damping would let Newton leap over it.
            d = np.maximum(np.abs(np.einsum("bii->bi", HH)), 1.0)
            A = HH + (m[:, None] * d)[:, :, None] * eye
            try:
                step = -np.linalg.solve(A, gg[:, :, None])[:, :, 0]
            except np.linalg.LinAlgError:
                step = -gg / np.maximum(np.einsum("bii->bi", A), 1e-12)
            new = np.clip(th + step, self.lo, self.hi)
            nobj, ng, nH = self.evaluate_reference(new, K[idx], N[idx])
            better = np.isfinite(nobj) & (nobj <= obj[idx])
            gain = obj[idx] - nobj
            acc = idx[better]
            theta[acc], obj[acc], g[acc], H[acc] = new[better], nobj[better], ng[better], nH[better]
            mu[idx] = np.where(better, np.maximum(m / 5.0, 1e-9), m * 8.0)
            # Converged: an accepted step that changed almost nothing and a small
            # Newton decrement; or a projected gradient that is already zero.
            dec = -np.sum(gg * step, axis=1)
            small = better & (gain < tol * (1 + np.abs(nobj))) & (dec < 1e-8)
            flat = np.max(np.abs(gg), axis=1) < 1e-9
            stuck = m > 1e10
            fin = small | flat | stuck
            conv[idx[fin]] = (small | flat)[fin]
            done[idx[fin]] = True
        return theta, obj, conv

    def polish(self, theta, K, N):
        """scipy L-BFGS-B on the free coordinates with the analytic gradient."""
        from scipy.optimize import minimize      # lazy: keeps ``import analysis`` fast
        free = self.free
        K2, N2 = _writable(np.reshape(K, (1, -1))), _writable(np.reshape(N, (1, -1)))
        base = np.array(theta, float)

        def f(z):
            th = base.copy()
            th[free] = z
            o, g, _ = self.evaluate(th[None, :], K2, N2, need_fisher=False)
            return float(o[0]), g[0, free]

        res = minimize(f, base[free], jac=True, method="L-BFGS-B",
                       bounds=list(zip(self.lo[free], self.hi[free])),
                       options={"ftol": 1e-13, "gtol": 1e-9, "maxiter": 500})
        th = base.copy()
        th[free] = res.x
        return th, float(res.fun), bool(res.success)

    def starts(self, k, n):
        """A grid of starting points from the data: location, slope, γ and λ."""
        xs = self.xs
        p = k / n
        o = self.opts
        lo_p = float(np.clip(p[0] if xs[0] == 0 else 0.5 * p[0], 0.02, 0.9 * o.gamma_max))
        hi_q = float(np.clip(1 - p[-1], 0.02, 0.9 * o.lam_max))
        gs = sorted({0.02, lo_p}) if o.gamma is None else [o.gamma]
        ls = sorted({0.02, hi_q}) if o.lam is None else [o.lam]
        span = xs[-1] - xs[0]
        locs = xs[0] + span * np.array([0.2, 0.45, 0.7, 1.0])
        if self.family == "weibull":
            locs = np.maximum(locs, xs[xs > 0].min() * 0.5)
            t0s, t1s = np.log(locs), np.log([1.2, 3.5])
        else:
            t0s, t1s = locs, np.log(span * np.array([0.08, 0.3]))
        grid = np.array([(a, b, g, l) for a in t0s for b in t1s for g in gs for l in ls])
        gm = np.clip(grid[:, 2] / o.gamma_max, 1e-9, 1 - 1e-9)
        lm_ = np.clip(grid[:, 3] / o.lam_max, 1e-9, 1 - 1e-9)
        grid[:, 2] = np.log(gm / (1 - gm))
        grid[:, 3] = np.log(lm_ / (1 - lm_))
        return np.clip(grid, self.lo, self.hi)


# ----------------------------------------------------------------------------- fit


def _nan_fit(x, k, n, opts, reason, flags=()):
    nan = float("nan")
    return Fit(opts.family, nan, nan, nan, nan, nan, nan, nan, x, k, n, len(x), tuple(flags), reason,
               False, opts)


def fit(x, k, n, family: str | None = None, *, options: FitOptions | None = None, **overrides) -> Fit:
    """Fit equation 3 to k "yes" of n trials per level by (penalised) binomial ML.

    The estimate maximises the binomial log-likelihood plus the weak priors of
    :class:`FitOptions` (see the module docstring); 32 starts run through the
    vectorised Newton–LM iteration, the best is polished by L-BFGS-B.

    Parameters
    ----------
    x, k, n : array_like
        Levels ε, "yes" counts, trial counts.  Levels with a NaN anywhere or
        n = 0 are dropped (flag ``dropped_levels``); repeated levels are merged.
    family : str, optional
        One of :data:`~experiment.psychometric.FAMILIES` (default ``"weibull"``, equation 4).
    options : FitOptions, optional
    **overrides
        Fields of :class:`FitOptions` (e.g. ``gamma=0.0`` to fix γ).

    Returns
    -------
    Fit
        ``reason`` is set (and every number NaN) only for data that cannot
        define a fit: fewer than two levels, all "no", all "yes", or yes
        answers at ε = 0 with γ fixed at 0.  ``flags`` may hold
        ``non_monotonic`` (isotonic LR > 3.84), ``no_zero_level`` (no ε = 0
        trials: γ weakly identified), ``gamma_at_bound``, ``lambda_at_bound``
        (within 2 % of either end of its interval), ``alpha_at_bound``,
        ``beta_at_bound`` (box of the optimiser), ``extrapolated`` (ε̂ at 0.25
        beyond the largest level), ``threshold_below`` (γ ≥ 0.25),
        ``threshold_above`` (ψ never reaches 0.25), ``dropped_levels``,
        ``not_converged``, ``too_thin`` (fewer than :data:`MIN_LEVELS` levels or
        :data:`MIN_TRIALS` trials, :func:`thin_data`: fitted and reported all the same).
    """
    opts = options or FitOptions()
    if family is not None:
        overrides["family"] = family
    if overrides:
        opts = replace(opts, **overrides)
    x, k, n, dropped = _clean(x, k, n)
    flags = ["dropped_levels"] if dropped else []
    if opts.family == "weibull" and np.any(x < 0):
        raise ValueError("the Weibull needs levels >= 0")
    if len(x) < 2:
        return _nan_fit(x, k, n, opts, f"fewer than two levels with trials ({len(x)})", flags)
    if k.sum() == 0:
        return _nan_fit(x, k, n, opts, "no variation: every answer is 'no'", flags)
    if k.sum() == n.sum():
        return _nan_fit(x, k, n, opts, "no variation: every answer is 'yes'", flags)
    if opts.family == "weibull" and opts.gamma == 0 and x[0] == 0 and k[0] > 0:
        return _nan_fit(x, k, n, opts, "gamma fixed at 0 but 'yes' answers at epsilon = 0", flags)
    if thin_data(x, n):
        flags.append("too_thin")

    model = Solver(x, opts)
    starts = model.starts(k, n)
    th, obj, conv = model.lm(starts, k[None, :], n[None, :])
    best = int(np.argmin(obj))
    th_b, obj_b, conv_b = th[best], obj[best], bool(conv[best])
    th_p, obj_p, ok_p = model.polish(th_b, k, n)
    if obj_p < obj_b:
        th_b, obj_b, conv_b = th_p, obj_p, conv_b or ok_p
    return _finish(model, th_b, obj_b, conv_b, x, k, n, opts, flags)


def warm_up() -> None:
    """Load what every fit needs, once: the compiled kernels (:mod:`analysis.fit_kernels`, from numba's
    cache) and SciPy's optimiser, by fitting a tiny data set.  Called before a fork pool starts, so that
    its workers inherit them instead of each loading them again."""
    fit([1.0, 2.0, 3.0], [0, 1, 2], [2, 2, 2])


def _finish(model, theta, obj, converged, x, k, n, opts, flags):
    alpha, beta, gamma, lam = (float(v[0]) for v in model.natural(theta))
    ll_core = float(model.loglik(theta, k[None, :], n[None, :])[0])
    dev = 2 * (_sat_loglik(k, n) - ll_core)
    loglik = ll_core + log_binom_coef(k, n)
    logpost = -obj + log_binom_coef(k, n)
    lr = isotonic_lr(x, k, n)
    flags = list(flags)
    if lr > _NONMONO_CRIT:
        flags.append("non_monotonic")
    if x[0] > 0:
        flags.append("no_zero_level")
    for name, fixed, val, lim in (("gamma", opts.gamma, gamma, opts.gamma_max), ("lambda", opts.lam, lam, opts.lam_max)):
        if fixed is None and (val < _AT_BOUND * lim or val > (1 - _AT_BOUND) * lim):
            flags.append(f"{name}_at_bound")
    at = (np.abs(theta - model.lo) < 1e-6) | (np.abs(theta - model.hi) < 1e-6)
    if at[0]:
        flags.append("alpha_at_bound")
    if at[1]:
        flags.append("beta_at_bound")
    t = threshold(P_THRESHOLD, alpha, beta, gamma, lam, opts.family, x_max=float(x.max()))
    if t.status == "extrapolated":
        flags.append("extrapolated")
    elif t.status == "below":
        flags.append("threshold_below")
    elif t.status == "above":
        flags.append("threshold_above")
    if not converged:
        flags.append("not_converged")
    return Fit(opts.family, alpha, beta, gamma, lam, loglik, float(dev), logpost, x, k, n, len(x),
               tuple(flags), None, converged, opts, lr, np.asarray(theta, float), model.scale)


# ----------------------------------------------------------------------------- model comparison


@dataclass(frozen=True)
class Comparison:
    """Fits of several families to one data set and the best by the criterion."""

    best: str
    criterion: str
    fits: Mapping[str, Fit]
    scores: Mapping[str, float]

    def table(self) -> list[dict]:
        return [{"family": f, self.criterion: self.scores[f], "deviance": self.fits[f].deviance,
                 "loglik": self.fits[f].loglik, "best": f == self.best} for f in self.fits]


def compare_families(x, k, n, families: Sequence[str] = FAMILIES, criterion: str = "aic",
                     options: FitOptions | None = None, **overrides) -> Comparison:
    """Fit each family and report which fits best (the paper tried several, Section 6).

    ``criterion`` is ``"aic"`` (2·free parameters − 2·loglik) or
    ``"deviance"``; with the same free parameters in every family both rank
    alike.  Families without a fit score +inf; ``best`` is ``""`` if none fits.
    """
    if criterion not in ("aic", "deviance"):
        raise ValueError("criterion must be 'aic' or 'deviance'")
    fits = {f: fit(x, k, n, family=f, options=options, **overrides) for f in families}
    scores = {f: (getattr(ft, criterion) if ft.ok else float("inf")) for f, ft in fits.items()}
    finite = {f: s for f, s in scores.items() if np.isfinite(s)}
    best = min(finite, key=finite.get) if finite else ""
    return Comparison(best, criterion, fits, scores)


__all__ = ["FitOptions", "Fit", "Solver", "Comparison", "fit", "compare_families", "warm_up", "tally", "pool",
           "isotonic_lr", "log_binom_coef", "thin_data", "MIN_LEVELS", "MIN_TRIALS"]
