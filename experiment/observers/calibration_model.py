"""The population model of the computational observer: its constants, expected curve and thresholds.

What the image observer (:mod:`experiment.observers.image`) predicts for the
conditions of a manifest, and what its calibration against the paper's Table 3
(:mod:`analysis.calibration`) fits.

For a condition c (material × object × illumination) the manifest holds one
pair per tested ε; the model gives each a pooled difference ``d_c(ε; p)``
(:mod:`experiment.observers.difference`, pooling exponent p) and the population a
mean answer curve in d,

    P̄(d) = E_z[ψ(d; α_median·e^{σz}, β, γ, λ)],   z ~ N(0, 1)

(:func:`population_p_yes`, Gauss–Hermite; ψ of equations 3–4,
:mod:`experiment.psychometric`).  The predicted 25 % threshold is the
ε where the expected proportion of "yes" answers of condition c crosses 0.25:
the population's critical difference d* (P̄(d*) = 0.25,
:func:`critical_difference`) carried back through d_c(ε) by log–log
interpolation between the tested levels (:func:`invert_curve`; power-law
extrapolation beyond them, flagged "extrapolated" above the largest level as
the analysis flags it): :func:`predict_thresholds`.  This is the exact inverse
of the model's expected curve; equation 5 is the same inverse of a Weibull
fitted to that curve (:func:`analysis.calibration.fit_thresholds`).

Every threshold depends on (α_median, β, σ, γ, λ) only through the single
number d* (which is proportional to α_median), and on the pooling through
d_c(ε; p); which constants 25 % thresholds can therefore identify is
discussed in :mod:`analysis.calibration`.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np
from scipy import optimize

from experiment.observers.difference import percentile_from_bins
from experiment.psychometric import P_THRESHOLD, psi

#: A condition of the experiment: (material, object, illumination).
Condition = tuple


# ----------------------------------------------------------------------------- the model's constants


@dataclass(frozen=True)
class Constants:
    """The constants of the observer population and of its pooling, as one value.

    Attributes
    ----------
    alpha_median : float
        Median over observers of the Weibull scale α_obs, pooled-d units.
    p : float
        Minkowski pooling exponent.
    beta : float
        Weibull shape of every observer (equation 4).
    alpha_log_sd : float
        Standard deviation σ of ln α_obs across observers.
    guess, lapse : float
        γ and λ of equation 3.
    pooling : {"minkowski", "percentile"}
    percentile : float
        q of the percentile pooling.
    """

    alpha_median: float
    p: float
    beta: float
    alpha_log_sd: float
    guess: float
    lapse: float
    pooling: str = "minkowski"
    percentile: float = 99.0

    @classmethod
    def from_config(cls, cfg) -> "Constants":
        """The constants of an observer config (:class:`experiment.observers.image.ObserverConfig`,
        or anything with its ``population`` and ``metric`` sections)."""
        pop, m = cfg.population, cfg.metric
        return cls(pop.alpha_median, m.p, pop.beta, pop.alpha_log_sd, pop.guess, pop.lapse, m.pooling, m.percentile)


def population_p_yes(d, alpha_median, alpha_log_sd, beta, guess, lapse, nodes: int = 48) -> np.ndarray:
    """P̄(d) = E_z[ψ(d; α_median·e^{σz}, β, γ, λ)]: mean P(yes) over log-normal observers at pooled
    difference(s) d, with ψ of equations 3–4 (Gauss–Hermite, ``nodes`` points)."""
    z, w = _gauss_hermite(nodes)
    a = alpha_median * np.exp(alpha_log_sd * z)
    d = np.asarray(d, float)[..., None]
    return np.sum(psi(d, a, beta, guess, lapse) * w, axis=-1)


@functools.lru_cache(maxsize=8)
def _gauss_hermite(nodes: int) -> tuple[np.ndarray, np.ndarray]:
    """Nodes z and weights of E_z[f(z)] for z ~ N(0, 1) (``hermegauss`` scaled by 1/√(2π)), made once
    per ``nodes``: the eigenvalue problem behind them cost more than the rest of a P̄ evaluation."""
    z, w = np.polynomial.hermite_e.hermegauss(nodes)
    w = w / math.sqrt(2.0 * math.pi)
    z.flags.writeable = w.flags.writeable = False
    return z, w


def critical_difference(c: Constants, p_crit: float = P_THRESHOLD) -> float:
    """d* with P̄(d*) = p_crit: 0 when γ ≥ p_crit, inf when 1 − λ ≤ p_crit; proportional to α_median."""
    if c.guess >= p_crit:
        return 0.0
    if 1.0 - c.lapse <= p_crit:
        return math.inf
    f = lambda t: float(population_p_yes(math.exp(t), 1.0, c.alpha_log_sd, c.beta, c.guess, c.lapse)) - p_crit
    return c.alpha_median * math.exp(optimize.brentq(f, -60.0, 60.0, xtol=1e-12))


# ----------------------------------------------------------------------------- condition curves


@dataclass
class Curve:
    """The pairs of one condition: tested levels (ascending) and, per level, the log-histograms of its pairs."""

    levels: np.ndarray
    logv: list = field(default_factory=list)     # per level: list of (log values, log counts, log ppd²)

    def pooled(self, pooling: str = "minkowski", p: float = 4.0, q: float = 99.0) -> np.ndarray:
        """Pooled d per level (mean over the pairs at a level)."""
        out = np.empty(len(self.levels))
        for i, pairs in enumerate(self.logv):
            out[i] = np.mean([_pool_log(lv, lc, la, nb, pooling, p, q) for lv, lc, la, nb in pairs])
        return out


def _pool_log(lv, lc, log_area, n_below, pooling, p, q) -> float:
    if lv.size == 0:
        return 0.0
    if pooling == "minkowski":
        a = lc + p * lv
        m = a.max()
        return float(math.exp((m + math.log(np.exp(a - m).sum()) + log_area) / p))
    return percentile_from_bins(lv, np.exp(lc), n_below, q)


def condition_curves(rows, summaries) -> dict[Condition, Curve]:
    """Group manifest rows of kind "reduction" with ε > 0 by condition; ``summaries``: stimulus_id → summary."""
    groups: dict[Condition, dict[float, list]] = {}
    for r in rows:
        if r["pair_kind"] != "reduction" or not r["eps"] > 0:
            continue
        s = summaries[r["stimulus_id"]]
        v, w = s.values()
        entry = (np.log(v) if v.size else v, np.log(w) if w.size else w, -2.0 * math.log(s.ppd), s.n_below)
        groups.setdefault((r["material"], r["object"], r["illumination"]), {}).setdefault(float(r["eps"]), []).append(entry)
    out = {}
    for cond, by_level in groups.items():
        lv = sorted(by_level)
        out[cond] = Curve(np.asarray(lv, float), [by_level[e] for e in lv])
    return out


def invert_curve(levels, d, d_star: float, cap_factor: float = 3.0) -> tuple[float, str]:
    """The ε where the (interpolated) pooled difference first reaches d*, with a status.

    Log–log linear between tested levels; below the first level and above the
    last, the power law of the nearest segment ("ok" below, as a positive value
    under the smallest tested ε is for the analysis; "extrapolated" above).
    "below" (0.0) when d* = 0; "above" (inf) when d never grows towards d*
    or the extrapolation exceeds ``cap_factor`` × the largest level.
    """
    x = np.asarray(levels, float)
    d = np.asarray(d, float)
    if d_star <= 0.0:
        return 0.0, "below"
    if not math.isfinite(d_star) or not np.any(d > 0):
        return math.inf, "above"
    hit = np.flatnonzero(d >= d_star)

    def power(i, j, target):
        if d[i] > 0 and d[j] > 0 and d[j] != d[i]:
            s = math.log(d[j] / d[i]) / math.log(x[j] / x[i])
            if s > 0:
                return x[i] * (target / d[i]) ** (1.0 / s)
        return math.nan

    if hit.size and hit[0] == 0:
        if len(x) == 1 or d[0] == d_star:
            return float(x[0]), "ok"
        e = power(0, 1, d_star)
        if not math.isfinite(e):                  # flat or falling first segment: proportional through 0
            e = x[0] * d_star / d[0]
        return float(min(e, x[0])), "ok"
    if hit.size:
        k = int(hit[0])
        if d[k - 1] <= 0:
            return float(x[k - 1] + (x[k] - x[k - 1]) * d_star / d[k]), "ok"
        return float(power(k - 1, k, d_star)), "ok"
    pos = np.flatnonzero(d > 0)
    e = power(pos[-2], pos[-1], d_star) if pos.size >= 2 else x[pos[-1]] * d_star / d[pos[-1]]
    if not math.isfinite(e) or e > cap_factor * x[-1]:
        return math.inf, "above"
    return float(e), "extrapolated"


def predict_thresholds(curves: dict[Condition, Curve], c: Constants) -> dict[Condition, tuple[float, str]]:
    """Predicted ε̂ at 0.25 per condition: where the population's expected proportion of "yes" crosses 0.25.

    The exact inverse of the model's expected curve: the critical difference
    d* (:func:`critical_difference`) carried back through each condition's
    pooled d(ε) by :func:`invert_curve`.  (Equation 5 on a Weibull fitted to
    the same curve is :func:`analysis.calibration.fit_thresholds`.)
    """
    d_star = critical_difference(c)
    out = {}
    for cond, curve in curves.items():
        d = curve.pooled(c.pooling, c.p, c.percentile)
        out[cond] = invert_curve(curve.levels, d, d_star)
    return out


__all__ = ["Condition", "Constants", "population_p_yes", "critical_difference", "Curve", "condition_curves",
           "invert_curve", "predict_thresholds"]
