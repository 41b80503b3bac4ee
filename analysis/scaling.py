"""Psychophysical scaling: which variance predicts ε̂, the scale s and the safe threshold εσ (Section 7).

The paper correlates the three BTF variances of Section 4 (σ1, σ2, σ3,
Table 1) with the 25 % thresholds ε̂ of the sphere (Table 3's AVG column) by
Pearson's R_{X,Y} = E[(X − μ_X)(Y − μ_Y)] / (σ_X σ_Y), finds σ3 best
(R = 0.76, 0.90 without alu), and then, per illumination, solves the
overdetermined system Σ3 · s = Ê by least squares (one unknown, no
intercept: s = Σ σ3 ε̂ / Σ σ3²), so that a new sample's threshold is
εσ = s · σ3, capped at 6.0 "to preserve correct shadowing effects" of rough
samples.  Figure 9 compares εσ with the measured ε̂; εσ ≤ ε̂ is
*conservative* (the degradation stays invisible to 75 % of observers).

Inputs (docs/architecture.md, "Scaling inputs"): thresholds come with the statuses of
:func:`experiment.psychometric.threshold`.  "below" enters as 0 and
"extrapolated" as its value, as the paper did; "above" and "undefined" have
no finite value and are left out (NaN).  ``drop_flagged=True`` leaves every
threshold whose status is not "ok" out instead.  A threshold of a fit flagged
``too_thin`` (:func:`analysis.fit.thin_data`) never enters, whatever the
options: :func:`threshold_inputs` takes those fits as ``excluded``.
(``no_zero_level`` alone never excludes a fit: every fit of the paper's
design, which has no catch trials, carries it.)

Degenerate s (:func:`degenerate_reason`): an s that rests on inputs that
cannot carry it, namely every input "below" (so s = 0 and every εσ is 0), or
one extrapolated beyond :data:`EXTRAPOLATION_LIMIT` = 2 × the largest ε its
fit tested (one ε̂ of 358 at a largest tested ε of 9 made s(grace) = 4.43).
It is still fitted and written, marked ``degenerate`` in ``scaling.json``
(:mod:`stimuli.scaling_file`), which ``stimuli compress`` refuses unless told
to accept it.

Averaging over illuminations: Table 3's AVG column is *not* the mean of its
point/grace/grass columns (corduroy: 6.0, 9.8, 9.0 → 7.6, their mean is 8.3),
and lies below the mean for every sample, as the 25 % point of a fit to the
pooled data does; the paper's AVG is the fit of the data "averaged for all
environments" (Figure 8's black curves).  Both are available: pass the
threshold of a fit to :func:`analysis.fit.pool`-ed counts, or use
:func:`mean_over_illuminations` for the arithmetic mean.

Everything here is a pure function of arrays; samples are rows, named by an
optional ``names`` sequence that ``leave_out`` refers to.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from stimuli.scaling_file import DEFAULT_CAP, eps_sigma

SIGMAS = ("sigma1", "sigma2", "sigma3")
#: An extrapolated input beyond this multiple of its fit's largest tested ε makes s degenerate.
EXTRAPOLATION_LIMIT = 2.0


# ----------------------------------------------------------------------------- inputs


def threshold_inputs(values, statuses=None, drop_flagged: bool = False, excluded=None) -> np.ndarray:
    """Thresholds as numbers for R and s: below → 0, above/undefined/excluded → NaN.

    Parameters
    ----------
    values : array_like
        ε̂ values.
    statuses : array_like of str, optional
        Their statuses ("ok", "below", "above", "extrapolated", "undefined");
        without them values are taken as they are (inf → NaN).
    drop_flagged : bool
        Leave out (NaN) every value whose status is not "ok".
    excluded : array_like of bool, optional
        Values that never enter (NaN) whatever their status: the fits flagged
        ``too_thin`` (module docstring).
    """
    v = np.array(values, float)
    if excluded is not None:
        ex = np.asarray(excluded, bool)
        if ex.shape != v.shape:
            raise ValueError(f"values {v.shape} and excluded {ex.shape} differ in shape")
    if statuses is None:
        v = np.where(np.isfinite(v), v, np.nan)
    else:
        st = np.asarray(statuses, dtype=object)
        if st.shape != v.shape:
            raise ValueError(f"values {v.shape} and statuses {st.shape} differ in shape")
        v = np.where(st == "below", 0.0, v)
        v = np.where((st == "above") | (st == "undefined") | ~np.isfinite(v), np.nan, v)
        if drop_flagged:
            v = np.where(st == "ok", v, np.nan)
    if excluded is not None:
        v = np.where(ex, np.nan, v)
    return v


def mean_over_illuminations(values, statuses=None, drop_flagged: bool = False, excluded=None) -> np.ndarray:
    """Row means of an (S, I) table of thresholds (samples × illuminations).

    A row with an unknown entry ("above", "undefined", ``excluded``) has no
    mean (NaN), since leaving it out would bias the mean low; with
    ``drop_flagged`` the flagged and excluded entries are left out and the
    rest averaged.
    """
    v = threshold_inputs(values, statuses, drop_flagged, excluded)
    if v.ndim != 2:
        raise ValueError("expected a (samples, illuminations) table")
    if drop_flagged:
        with np.errstate(invalid="ignore"):
            cnt = np.sum(np.isfinite(v), axis=1)
            return np.where(cnt > 0, np.nansum(v, axis=1) / np.maximum(cnt, 1), np.nan)
    return v.mean(axis=1)


def _keep(n: int, names, leave_out) -> np.ndarray:
    keep = np.ones(n, bool)
    if leave_out:
        if names is None:
            raise ValueError("leave_out needs the sample names")
        names = list(names)
        if len(names) != n:
            raise ValueError(f"{len(names)} names for {n} samples")
        unknown = set(leave_out) - set(names)
        if unknown:
            raise ValueError(f"leave_out names unknown samples: {sorted(unknown)}")
        keep &= ~np.isin(np.array(names, dtype=object), list(leave_out))
    return keep


# ----------------------------------------------------------------------------- correlation


def pearson(x, y) -> float:
    """Pearson's R of the paper's Section 7 over the pairs where both are finite.

    NaN with fewer than three pairs or a constant vector (R is undefined).
    """
    x, y = np.asarray(x, float), np.asarray(y, float)
    m = np.isfinite(x) & np.isfinite(y)
    x, y = x[m], y[m]
    if len(x) < 3:
        return float("nan")
    dx, dy = x - x.mean(), y - y.mean()
    den = np.sqrt(np.sum(dx * dx) * np.sum(dy * dy))
    return float(np.sum(dx * dy) / den) if den > 0 else float("nan")


@dataclass(frozen=True)
class Correlations:
    """R of each variance metric with ε̂ and which samples entered."""

    R: Mapping[str, float]
    used: tuple
    best: str

    def __getitem__(self, k):
        return self.R[k]


def correlations(sigmas, eps, names: Sequence[str] | None = None, leave_out: Sequence[str] = ()) -> Correlations:
    """R of σ1, σ2, σ3 with ε̂ (the paper: 0.48, 0.67, 0.76; σ3 0.90 without alu).

    Parameters
    ----------
    sigmas : mapping name → (S,) or array (S, m)
        The variance metrics per sample (columns named sigma1, sigma2, ...
        when an array is given).
    eps : (S,) array
        ε̂ per sample (use :func:`threshold_inputs` or
        :func:`mean_over_illuminations` first); NaN samples are left out.
    names : sequence of str, optional
        Sample names, required for ``leave_out``.
    leave_out : sequence of str
        Samples to leave out (e.g. ``["alu"]``).
    """
    if isinstance(sigmas, Mapping):
        cols = {k: np.asarray(v, float) for k, v in sigmas.items()}
    else:
        a = np.asarray(sigmas, float)
        if a.ndim == 1:
            a = a[:, None]
        cols = {(SIGMAS[j] if j < 3 else f"sigma{j + 1}"): a[:, j] for j in range(a.shape[1])}
    eps = np.asarray(eps, float)
    keep = _keep(len(eps), names, leave_out) & np.isfinite(eps)
    for k, v in cols.items():
        if v.shape != eps.shape:
            raise ValueError(f"{k} has {v.shape}, eps {eps.shape}")
    R = {k: pearson(v[keep], eps[keep]) for k, v in cols.items()}
    fin = {k: r for k, r in R.items() if np.isfinite(r)}
    best = max(fin, key=fin.get) if fin else ""
    used = tuple(np.asarray(names, dtype=object)[keep]) if names is not None else tuple(np.flatnonzero(keep))
    return Correlations(R, used, best)


# ----------------------------------------------------------------------------- scaling


def fit_scaling(sigma3, eps, names: Sequence[str] | None = None, leave_out: Sequence[str] = ()):
    """Least-squares s of Σ3 · s = Ê (no intercept), per illumination.

    Parameters
    ----------
    sigma3 : (S,) array
    eps : (S,) array, (S, I) array, or mapping illumination → (S,)
        ε̂ of the sphere under each illumination; NaN entries are left out
        of their column only.
    names, leave_out : as in :func:`correlations`.

    Returns
    -------
    float, (I,) ndarray or dict
        s = Σ σ3 ε̂ / Σ σ3² for each column (NaN where no sample is left).
    """
    s3 = np.asarray(sigma3, float)
    keep = _keep(len(s3), names, leave_out) & np.isfinite(s3)

    def one(e):
        e = np.asarray(e, float)
        if e.shape != s3.shape:
            raise ValueError(f"eps column {e.shape} vs sigma3 {s3.shape}")
        m = keep & np.isfinite(e)
        den = np.sum(s3[m] ** 2)
        return float(np.sum(s3[m] * e[m]) / den) if den > 0 else float("nan")

    if isinstance(eps, Mapping):
        return {k: one(v) for k, v in eps.items()}
    e = np.asarray(eps, float)
    if e.ndim == 1:
        return one(e)
    return np.array([one(e[:, j]) for j in range(e.shape[1])])


def predict_threshold(sigma3, s, cap: float | None = DEFAULT_CAP):
    """εσ = min(s · σ3, cap) (Section 7) of :func:`stimuli.scaling_file.eps_sigma`; ``cap=None``: uncapped.

    ``sigma3`` is σ in the scaling's units (:func:`stimuli.scaling_file.sigma_metric`).
    Broadcasts as an outer product: σ3 (S,) with s (I,) gives (S, I).
    """
    s3 = np.asarray(sigma3, float)
    sv = np.asarray(s, float)
    if sv.ndim:
        s3 = s3.reshape(s3.shape + (1,) * sv.ndim)     # the outer product: one column per s
    return eps_sigma(sv, s3, cap)


def degenerate_reason(inputs, statuses=None, x_max=None, names: Sequence[str] | None = None) -> str:
    """Why an s fitted to these inputs is degenerate (module docstring), or "" if it is not.

    Parameters
    ----------
    inputs : (S,) array
        The ε̂ that entered s (:func:`threshold_inputs`; NaN: did not enter).
    statuses : (S,) of str, optional
        Their statuses; without them nothing is "below" or extrapolated.
    x_max : (S,) array, optional
        The largest ε each input's fit tested (NaN: unknown, no extrapolation test).
    names : (S,) sample names, for the message.

    Returns
    -------
    str
        "" when s is sound or there is no s (no input entered: s is null, not
        degenerate); else every reason, "; "-joined.
    """
    v = np.asarray(inputs, float)
    used = np.isfinite(v)
    if not used.any() or statuses is None:
        return ""
    st = np.asarray(statuses, dtype=object)
    names = list(names) if names is not None else [f"sample {j}" for j in range(len(v))]
    reasons = []
    if np.all(st[used] == "below"):
        reasons.append(f"every input ({int(used.sum())}) is 'below' and enters as 0, so s = 0")
    if x_max is not None:
        xm = np.asarray(x_max, float)
        with np.errstate(invalid="ignore"):
            far = used & (st == "extrapolated") & (v > EXTRAPOLATION_LIMIT * xm)
        for j in np.flatnonzero(far):
            reasons.append(f"{names[j]}: eps_hat {v[j]:.3g} extrapolated beyond {EXTRAPOLATION_LIMIT:g} x the "
                           f"largest tested eps ({xm[j]:g})")
    return "; ".join(reasons)


# ----------------------------------------------------------------------------- validation (Figure 11)


@dataclass(frozen=True)
class Validation:
    """Predicted εσ against measured ε̂ for a validation set, per sample.

    ``conservative`` is εσ ≤ ε̂ (True/False), meaningful only where
    ``valid`` (a finite prediction and a measured threshold that is not
    "undefined"; a measured "above" counts as +inf, so any εσ is conservative).
    """

    names: tuple
    predicted: np.ndarray
    measured: np.ndarray
    conservative: np.ndarray
    valid: np.ndarray
    difference: np.ndarray         # measured − predicted (positive: margin to spare)

    @property
    def n_conservative(self) -> int:
        return int(np.sum(self.conservative & self.valid))

    @property
    def fraction_conservative(self) -> float:
        n = int(np.sum(self.valid))
        return self.n_conservative / n if n else float("nan")

    def rows(self) -> list[dict]:
        return [{"sample": nm, "eps_sigma": float(p), "eps_hat": float(m), "conservative": bool(c) if v else None,
                 "margin": float(d)}
                for nm, p, m, c, v, d in zip(self.names, self.predicted.ravel(), self.measured.ravel(),
                                             self.conservative.ravel(), self.valid.ravel(), self.difference.ravel())]


def validate(sigma3, measured, s, cap: float | None = DEFAULT_CAP, statuses=None,
             names: Sequence[str] | None = None) -> Validation:
    """Compare εσ from a saved scaling s with measured ε̂ on new samples (Figure 11).

    Parameters
    ----------
    sigma3 : (S,) array
        σ3 of the validation samples.
    measured : (S,) array
        Their measured ε̂ (same illumination as ``s``).
    s : float
        The saved scale for that illumination.
    cap : float or None
    statuses : (S,) of str, optional
        Statuses of ``measured``: "below" counts as 0, "above" as +inf,
        "undefined" as unknown.
    names : sequence of str, optional
    """
    pred = predict_threshold(sigma3, s, cap)
    m = np.array(measured, float)
    if statuses is not None:
        st = np.asarray(statuses, dtype=object)
        m = np.where(st == "below", 0.0, m)
        m = np.where(st == "above", np.inf, m)
        m = np.where(st == "undefined", np.nan, m)
    valid = np.isfinite(pred) & ~np.isnan(m)
    with np.errstate(invalid="ignore"):
        cons = valid & (pred <= m)
        diff = m - pred
    nm = tuple(names) if names is not None else tuple(range(len(m)))
    return Validation(nm, pred, m, cons, valid, diff)


# ----------------------------------------------------------------------------- the whole of Section 7


@dataclass(frozen=True)
class ScalingSummary:
    """Section 7 for one data set: R, s per illumination, εσ per sample."""

    names: tuple
    illuminations: tuple
    eps_avg: np.ndarray            # (S,) ε̂ entering R
    correlations: Correlations
    s: np.ndarray                  # (I,)
    eps_sigma: np.ndarray          # (S, I) capped s·σ3
    eps_sigma_mean: np.ndarray     # (S,) the yellow bars of Figure 9: mean over illuminations
    cap: float | None
    conservative: np.ndarray       # (S, I) εσ ≤ ε̂ under that illumination
    inputs: np.ndarray = None      # (S, I) the ε̂ that entered s (NaN: left out, too thin, unknown)
    degenerate: tuple = ()         # (I,) why that s is degenerate, "" where it is not (degenerate_reason)


def scaling_summary(names: Sequence[str], sigmas, eps, statuses=None, illuminations: Sequence[str] | None = None,
                    eps_avg=None, eps_avg_statuses=None, leave_out: Sequence[str] = (),
                    drop_flagged: bool = False, cap: float | None = DEFAULT_CAP, too_thin=None,
                    eps_avg_too_thin=None, x_max=None) -> ScalingSummary:
    """Correlations, scaling and εσ of Section 7 in one call.

    Parameters
    ----------
    names : (S,) sample names.
    sigmas : (S, 3) array or mapping of σ1..σ3.
    eps, statuses : (S, I) ε̂ of the sphere per illumination and their statuses.
    illuminations : (I,) names.
    eps_avg, eps_avg_statuses : (S,), optional
        The ε̂ that enters R, e.g. from a fit to the data pooled over
        illuminations (the paper's AVG); default: :func:`mean_over_illuminations`.
    leave_out : names left out of R and s (they still get an εσ).
    drop_flagged : leave out thresholds whose status is not "ok".
    cap : the εσ cap (:data:`stimuli.scaling_file.DEFAULT_CAP`, 6.0).
    too_thin, eps_avg_too_thin : (S, I) and (S,) bool, optional
        Thresholds of fits flagged ``too_thin``: never entering R or s.
    x_max : (S, I), optional
        The largest tested ε of each fit, for :func:`degenerate_reason`.
    """
    names = tuple(names)
    e = threshold_inputs(eps, statuses, drop_flagged, too_thin)
    if e.ndim != 2 or e.shape[0] != len(names):
        raise ValueError("eps must be (samples, illuminations)")
    illum = tuple(illuminations) if illuminations is not None else tuple(f"illum{j}" for j in range(e.shape[1]))
    if eps_avg is None:
        avg = mean_over_illuminations(eps, statuses, drop_flagged, too_thin)
    else:
        avg = threshold_inputs(eps_avg, eps_avg_statuses, drop_flagged, eps_avg_too_thin)
    if isinstance(sigmas, Mapping):
        s3 = np.asarray(sigmas["sigma3"], float)
    else:
        s3 = np.asarray(sigmas, float)[:, 2]
    corr = correlations(sigmas, avg, names, leave_out)
    s = fit_scaling(s3, e, names, leave_out)
    es = predict_threshold(s3, s, cap)
    with np.errstate(invalid="ignore"):
        cons = es <= np.where(np.isnan(e), np.nan, e)
    # what fit_scaling used: kept samples with a finite σ3 and a finite input
    entered = np.where((_keep(len(s3), names, leave_out) & np.isfinite(s3))[:, None], e, np.nan)
    st = None if statuses is None else np.asarray(statuses, dtype=object)
    xm = None if x_max is None else np.asarray(x_max, float)
    degenerate = tuple(degenerate_reason(entered[:, j], None if st is None else st[:, j],
                                         None if xm is None else xm[:, j], names) for j in range(e.shape[1]))
    return ScalingSummary(names, illum, avg, corr, np.asarray(s), es, es.mean(axis=1), cap, cons, entered,
                          degenerate)


__all__ = ["SIGMAS", "EXTRAPOLATION_LIMIT", "degenerate_reason", "threshold_inputs", "mean_over_illuminations", "pearson", "Correlations",
           "correlations", "fit_scaling", "predict_threshold", "Validation", "validate", "ScalingSummary",
           "scaling_summary"]
