"""The psychometric function of the yes/no task: equations 3–5 (Section 6), shared by simulators and fitter.

The paper models the proportion of "yes, I see a difference" answers at
degradation ε (the luminance threshold of Section 5) by its equation 3,

    ψ(x; α, β, γ, λ) = γ + (1 − γ − λ) F(x; α, β),

with γ the guess (false-alarm) rate, λ the miss (lapse) rate and, in its
equation 4, the Weibull ``F(x) = 1 − exp(−(x/α)^β)``.  The 25 % threshold of
equation 5 is the inverse at ψ = 0.25,

    ε̂_{p=0.25} = α · [ ln((1 − γ − λ) / (1 − 0.25 − λ)) ]^{1/β},

which is 0 at γ = 0.25 and undefined for γ > 0.25.  The paper "tested several
distributions (Weibull, Gumbel, sigmoid)" and kept the Weibull; all three are
offered here (:data:`FAMILIES`) in the same γ + (1 − γ − λ)F form:

* ``weibull``  (default): F = 1 − exp(−(x/α)^β), α > 0 scale, β > 0 shape, x ≥ 0;
* ``gumbel``   (linear-x Gumbel, i.e. the Weibull of exp x):
  F = 1 − exp(−exp((x − α)/β)), α location, β > 0 scale;
* ``logistic`` (the paper's "sigmoid"): F = 1 / (1 + exp(−(x − α)/β)).

This module is the one ψ of the project: the simulated observers
(:mod:`experiment.observers.weibull`, :mod:`experiment.observers.image`,
:mod:`experiment.observers.calibration_model`) answer through it, the adaptive
design's QUEST+ posteriors (:mod:`experiment.adaptive`) place trials with it, and the fitter
(:mod:`analysis.fit`) fits it and reads its thresholds back through
:func:`threshold`.  It sits in ``experiment`` because that is the lowest layer
that needs it (docs/architecture.md, Layers).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: The offered families of F; the first is the default (the paper's choice).
FAMILIES = ("weibull", "gumbel", "logistic")

#: Threshold statuses (see :func:`threshold`); :func:`thresholds_array` returns indices into this tuple.
STATUSES = ("ok", "below", "above", "extrapolated", "undefined")
_OK, _BELOW, _ABOVE, _EXTRAP, _UNDEF = range(5)

#: The paper's criterion: the ε that only 25 % of observers detect (Section 7).
P_THRESHOLD = 0.25


@dataclass(frozen=True)
class Threshold:
    """A threshold of a ψ (equation 5 and its generalisations): the value and how to read it.

    ``status`` is ``"ok"``; ``"below"`` when ψ already reaches p at ε = 0
    (γ ≥ p for the Weibull; value 0.0 as the paper prints it);
    ``"above"`` when ψ never reaches p (p ≥ 1 − λ; value inf);
    ``"extrapolated"`` when the value lies beyond the largest tested ε;
    ``"undefined"`` (value NaN) when there is no fit.  A positive value below
    the smallest tested ε is "ok" (the paper prints 1.7 with ε ≥ 3 tested):
    ψ(0) = γ anchors the Weibull there, more firmly with ε = 0 trials.
    """

    value: float
    status: str

    @property
    def ok(self) -> bool:
        return self.status == "ok"


# ----------------------------------------------------------------------------- ψ and its inverse


def expit(u):
    """The logistic function 1 / (1 + e^−u), written through tanh so that no |u| overflows.

    The logistic F of equation 3 is ``expit((x − α)/β)``; the fitter
    (:class:`analysis.fit.Solver`) maps its bounded γ and λ through it.
    """
    return 0.5 * (1.0 + np.tanh(0.5 * u))      # no overflow warning for large |u|


def log_expit(u):
    """log :func:`expit` (u) = −log(1 + e^−u), finite for every finite u."""
    return -np.logaddexp(0.0, -u)


def F(x, alpha, beta, family: str = "weibull") -> np.ndarray:
    """F(x; α, β) of equation 3 for one of :data:`FAMILIES` (the Weibull is equation 4).

    Parameters
    ----------
    x : array_like
        Stimulus levels ε; the Weibull treats x < 0 as 0.
    alpha, beta : float or array_like
        Weibull scale and shape, or location and scale of gumbel/logistic.
    family : str
        One of :data:`FAMILIES`.
    """
    x = np.asarray(x, float)
    with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
        if family == "weibull":
            return -np.expm1(-np.power(np.maximum(x, 0.0) / alpha, beta))
        w = (x - alpha) / beta
        if family == "gumbel":
            return -np.expm1(-np.exp(np.minimum(w, 700.0)))
        if family == "logistic":
            return expit(w)
    raise ValueError(f"unknown family {family!r}")


def psi(x, alpha, beta, gamma, lam, family: str = "weibull") -> np.ndarray:
    """Equation 3, ψ = γ + (1 − γ − λ) F(x; α, β), for any of :data:`FAMILIES`.

    Parameters
    ----------
    x : array_like
        Stimulus levels ε (≥ 0 for the Weibull).
    alpha, beta : float
        Weibull scale and shape (eq. 4), or location and scale of gumbel/logistic.
    gamma, lam : float
        Guess and lapse rates.
    """
    return gamma + (1.0 - gamma - lam) * F(x, alpha, beta, family)


def psi_inverse(p, alpha, beta, gamma, lam, family: str = "weibull") -> np.ndarray:
    """The raw inverse of equation 3: x with ψ(x) = p, NaN where no real x exists.

    For the Weibull this is equation 5 generalised to any p,
    x = α [ln((1 − γ − λ)/(1 − p − λ))]^{1/β}; it may be negative for
    gumbel/logistic.  :func:`threshold` adds the statuses.
    """
    val, _ = _inverse(np.asarray(p, float), alpha, beta, gamma, lam, family)
    return val


def _inverse(p, alpha, beta, gamma, lam, family):
    """(x, code) with code _BELOW where f ≤ 0, _ABOVE where f ≥ 1, NaN x there."""
    p, alpha, beta, gamma, lam = np.broadcast_arrays(*(np.asarray(a, float) for a in (p, alpha, beta, gamma, lam)))
    c = 1.0 - gamma - lam
    rest = 1.0 - p - lam                       # 1 − F at the threshold, times c
    code = np.zeros(p.shape, int)
    code[p <= gamma] = _BELOW
    code[rest <= 0] = _ABOVE
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        # −ln(1 − f) with f = (p − γ)/c, written as log1p so that γ → p keeps its digits.
        r = np.log1p((p - gamma) / rest)
        if family == "weibull":
            x = alpha * np.exp(np.log(r) / beta)                     # equation 5
        elif family == "gumbel":
            x = alpha + beta * np.log(r)
        elif family == "logistic":
            f = (p - gamma) / c
            x = alpha + beta * (np.log(f) - np.log1p(-f))
        else:
            raise ValueError(f"unknown family {family!r}")
    x = np.where(code == _OK, x, np.nan)
    bad = (code == _OK) & ~np.isfinite(x)
    code = np.where(bad & (x > 0), _ABOVE, code)
    return x, code


def _classify(x, code, x_max):
    """Apply the reporting conventions to raw inverses: below → 0, above → inf."""
    code = np.array(code)
    x = np.array(x, float)
    code[(code == _OK) & np.isnan(x)] = _UNDEF
    code[(code == _OK) & (x <= 0)] = _BELOW      # ε cannot be negative (gumbel/logistic)
    code[(code == _OK) & ~np.isfinite(x)] = _ABOVE
    if x_max is not None:
        code[(code == _OK) & (x > x_max)] = _EXTRAP
    x[code == _BELOW] = 0.0
    x[code == _ABOVE] = np.inf
    return x, code


def threshold(p, alpha, beta, gamma, lam, family: str = "weibull", x_max: float | None = None) -> Threshold:
    """ε at which ψ = p, equation 5 of the paper for the Weibull and p = 0.25.

    ``ε̂ = α [ln((1 − γ − λ)/(1 − p − λ))]^{1/β}``: 0 at γ = p; for γ > p
    it is undefined and reported as ``"below"`` the tested range with value 0.0
    (as the paper's Table 3 prints it; γ = p exactly also gives 0.0 "below").
    ``"above"`` (value inf) when ψ never reaches p, i.e. p ≥ 1 − λ.
    ``"extrapolated"`` when the value exceeds ``x_max``, the largest tested ε
    (the paper prints such values, e.g. 25.4).  For gumbel/logistic a
    negative root is "below" too.

    Returns
    -------
    Threshold
    """
    if any(not np.isfinite(v) for v in (alpha, beta, gamma, lam)):
        return Threshold(float("nan"), "undefined")
    x, code = _inverse(p, alpha, beta, gamma, lam, family)
    x, code = _classify(x, code, x_max)
    return Threshold(float(x), STATUSES[int(code)])


def thresholds_array(p, alpha, beta, gamma, lam, family: str = "weibull", x_max=None):
    """Vectorised :func:`threshold` (equation 5): (values, status codes) arrays; codes index :data:`STATUSES`."""
    x, code = _inverse(p, alpha, beta, gamma, lam, family)
    finite = np.isfinite(np.asarray(alpha, float)) & np.isfinite(np.asarray(gamma, float))
    x, code = _classify(x, code, x_max)
    code = np.where(np.broadcast_to(finite, code.shape), code, _UNDEF)
    x = np.where(code == _UNDEF, np.nan, x)
    return x, code


__all__ = ["FAMILIES", "STATUSES", "P_THRESHOLD", "Threshold", "F", "psi", "psi_inverse", "threshold",
           "thresholds_array", "expit", "log_expit"]
