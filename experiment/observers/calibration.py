"""Calibrating the computational observer against the paper's Table 3 (its only human data here).

What is predicted
-----------------
For a condition c (material × object × illumination) the manifest holds one
pair per tested ε; the model gives each a pooled difference ``d_c(ε; p)``
(:mod:`stimuli.image_difference`, pooling exponent p) and the population a
mean answer curve in d,

    P̄(d) = E_z[ψ(d; α_median·e^{σz}, β, γ, λ)],   z ~ N(0, 1)

(:func:`population_p_yes`, Gauss–Hermite).  The predicted 25 % threshold is the
ε where the expected proportion of "yes" answers of condition c crosses 0.25:
the population's critical difference d* (P̄(d*) = 0.25,
:func:`critical_difference`) carried back through d_c(ε) by log–log
interpolation between the tested levels (:func:`invert_curve`; power-law
extrapolation beyond them, flagged "extrapolated" above the largest level as
the analysis flags it).  This is the exact inverse of the model's expected
curve; equation 5 is the same inverse of a Weibull fitted to that curve, and
``method="fit"`` computes exactly that (:func:`analysis.psychometric.fit` on the
expected counts of ``n_virtual`` trials per level, γ and λ fixed at the
model's, then ``Fit.threshold``) for the report.

Which constants can be calibrated
---------------------------------
Every threshold depends on (α_median, β, σ, γ, λ) only through the single
number d* (which is proportional to α_median), and on the pooling through
d_c(ε; p).  So Table 3 identifies two constants: the sensitivity scale
α_median (given β, σ, γ, λ) and the pooling exponent p (or the percentile q),
the latter through how the thresholds of differently distributed
degradations (whole sphere, large flat cloth, small curved bunny; strong vs weak
materials) relate to each other.  β, σ, γ and λ are not identified by 25 %
points and stay at their configured values (the slopes of the paper's Figure 7
would set β; :func:`calibrate` refuses to fit them).

The fit
-------
Least squares of predicted minus published ε̂ (L* units) over the conditions
present in both, as Table 3 prints them: "below" enters as 0.0 and
extrapolated values as they are (DESIGN.md, Clarifications: scaling inputs);
a prediction that never reaches 0.25 counts as 3 × the largest tested ε.
Coordinates log α_median and log p (p in [0.5, 64]; logit q/100 for a
percentile); the objective is multimodal in the pooling parameter, so it starts
on a grid of p (or q) with the best α_median for each by a 1-D search, then a joint
``scipy.optimize.least_squares`` from each; the best is kept.  Approximate
standard errors of the log constants come from the Jacobian
(s² (JᵀJ)⁻¹), with s² the residual variance.

Run on real stimuli (after ``make stimuli``)::

    .venv/bin/python -m experiment.calibration --manifest out/<config>/manifest.csv

It prints the fitted constants as a ``config/observer.toml`` snippet, the
residual per condition, the mean residual per object and per illumination, and
the object check of the paper (bunny thresholds above the sphere's under
grassplain): the model has no contrast masking and no explicit curvature
term, so whatever of that effect it reproduces comes from the images alone.
"""
from __future__ import annotations

import argparse
import csv
import io
import math
import sys
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from scipy import optimize

from analysis.psychometric import P_THRESHOLD, psi
from experiment.observers.difference import percentile_from_bins

TABLE3_PATH = Path(__file__).resolve().parents[1] / "data" / "filip2008_table3.csv"

#: Constants the 25 % thresholds cannot identify (see the module docstring).
NOT_IDENTIFIED = ("beta", "alpha_log_sd", "guess", "lapse")
FREE_CHOICES = ("alpha_median", "p", "percentile")

Condition = tuple  # (material, object, illumination)


# ----------------------------------------------------------------------------- published thresholds


def load_table3(path=TABLE3_PATH, include_average: bool = False) -> dict[Condition, tuple[float, str]]:
    """``{(material, object, illumination): (ε̂, status)}`` from a thresholds CSV (default: the paper's Table 3).

    Lines starting with ``#`` are comments.  The 'average' pseudo-illumination
    (the table's AVG column) is dropped unless ``include_average``.
    """
    text = Path(path).read_text(encoding="utf-8")
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    out = {}
    for r in csv.DictReader(io.StringIO("\n".join(lines))):
        if r["illumination"] == "average" and not include_average:
            continue
        out[(r["material"], r["object"], r["illumination"])] = (float(r["eps_hat"]), r.get("status") or "ok")
    return out


# ----------------------------------------------------------------------------- the model's constants


@dataclass(frozen=True)
class Constants:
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
        from experiment.observers.image import observer_config
        c = observer_config(cfg)
        pop, m = c.population, c.metric
        return cls(pop.alpha_median, m.p, pop.beta, pop.alpha_log_sd, pop.guess, pop.lapse, m.pooling, m.percentile)


def population_p_yes(d, alpha_median, alpha_log_sd, beta, guess, lapse, nodes: int = 48) -> np.ndarray:
    """Mean P(yes) over log-normal observers at pooled difference(s) d (Gauss–Hermite, ``nodes`` points)."""
    z, w = np.polynomial.hermite_e.hermegauss(nodes)
    w = w / math.sqrt(2.0 * math.pi)
    a = alpha_median * np.exp(alpha_log_sd * z)
    d = np.asarray(d, float)[..., None]
    return np.sum(psi(d, a, beta, guess, lapse) * w, axis=-1)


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


def predict_thresholds(curves: dict[Condition, Curve], c: Constants, method: str = "inverse",
                       n_virtual: int = 1100) -> dict[Condition, tuple[float, str]]:
    """Predicted ε̂ at 0.25 per condition (see the module docstring for the two methods)."""
    d_star = critical_difference(c)
    out = {}
    for cond, curve in curves.items():
        d = curve.pooled(c.pooling, c.p, c.percentile)
        if method == "inverse":
            out[cond] = invert_curve(curve.levels, d, d_star)
        elif method == "fit":
            from analysis.psychometric import fit
            x = np.concatenate([[0.0], curve.levels])
            pbar = np.concatenate([[c.guess], population_p_yes(d, c.alpha_median, c.alpha_log_sd, c.beta,
                                                                 c.guess, c.lapse)])
            n = np.full(len(x), float(n_virtual))
            f = fit(x, np.round(pbar * n_virtual), n, gamma=c.guess, lam=c.lapse)
            t = f.threshold()
            out[cond] = (t.value, t.status)
        else:
            raise ValueError(f"method must be 'inverse' or 'fit', got {method!r}")
    return out


# ----------------------------------------------------------------------------- calibration


@dataclass
class Calibration:
    constants: Constants
    free: tuple[str, ...]
    conditions: list
    target: np.ndarray
    target_status: list
    predicted: np.ndarray
    predicted_status: list
    se_log: dict
    cost: float
    unmatched_targets: list
    unmatched_conditions: list

    @property
    def residual(self) -> np.ndarray:
        return self.predicted - self.target

    @property
    def rmse(self) -> float:
        return float(np.sqrt(np.mean(self.residual ** 2)))

    @property
    def correlation(self) -> float:
        p, t = self.predicted, self.target
        ok = np.isfinite(p)
        return float(np.corrcoef(p[ok], t[ok])[0, 1]) if ok.sum() > 2 else math.nan

    def by(self, position: int) -> dict[str, tuple[float, float, int]]:
        """Mean target, mean prediction and count per object (position 1) or illumination (2)."""
        out = {}
        for name in sorted({c[position] for c in self.conditions}):
            idx = [i for i, c in enumerate(self.conditions) if c[position] == name]
            out[name] = (float(np.mean(self.target[idx])), float(np.mean(self.predicted[idx])), len(idx))
        return out

    def object_check(self, illumination: str = "grassplain") -> dict[str, tuple[float, float]]:
        """Per object under one illumination: (mean published ε̂, mean predicted) over the materials shared by all."""
        objs = sorted({c[1] for c in self.conditions if c[2] == illumination})
        mats = set.intersection(*[{c[0] for c in self.conditions if c[1] == o and c[2] == illumination}
                                  for o in objs]) if objs else set()
        out = {}
        for o in objs:
            idx = [i for i, c in enumerate(self.conditions) if c[1] == o and c[2] == illumination and c[0] in mats]
            out[o] = (float(np.mean(self.target[idx])), float(np.mean(self.predicted[idx])))
        return out

    def toml(self) -> str:
        c = self.constants
        head = "# calibrated by experiment.calibration against Filip et al. 2008, Table 3\n"
        met = f"[metric]\npooling = \"{c.pooling}\"\n" + (f"p = {c.p:.4g}\n" if c.pooling == "minkowski"
                                                           else f"percentile = {c.percentile:.4g}\n")
        pop = f"[population]\nalpha_median = {c.alpha_median:.6g}\n"
        return head + met + "\n" + pop

    def report(self) -> str:
        c = self.constants
        lines = [f"calibrated {', '.join(self.free)} on {len(self.conditions)} conditions "
                 f"(RMSE {self.rmse:.2f} L*, r = {self.correlation:.2f})"]
        for k in self.free:
            v = getattr(c, k)
            se = self.se_log.get(k, math.nan)
            lines.append(f"  {k} = {v:.4g}  (SE of ln: {se:.3f}, i.e. ×/÷ {math.exp(se) if math.isfinite(se) else math.nan:.3f})")
        lines.append(f"  fixed: beta = {c.beta}, alpha_log_sd = {c.alpha_log_sd}, guess = {c.guess}, "
                     f"lapse = {c.lapse}, pooling = {c.pooling}")
        lines.append("")
        lines.append(f"{'material':14s} {'object':11s} {'illumination':12s} {'Table 3':>8s} {'model':>8s} {'resid':>7s}")
        for i, cond in enumerate(self.conditions):
            pst = "" if self.predicted_status[i] == "ok" else f" ({self.predicted_status[i]})"
            lines.append(f"{cond[0]:14s} {cond[1]:11s} {cond[2]:12s} {self.target[i]:8.2f} "
                         f"{self.predicted[i]:8.2f} {self.residual[i]:+7.2f}{pst}")
        for pos, name in ((1, "object"), (2, "illumination")):
            lines.append("")
            lines.append(f"mean per {name}: Table 3 / model")
            for k, (t, p, n) in self.by(pos).items():
                lines.append(f"  {k:12s} {t:6.2f} / {p:6.2f}  (n = {n})")
        oc = self.object_check()
        if len(oc) > 1:
            lines.append("")
            lines.append("object check (grassplain; the paper: the bunny hides degradation more than the sphere):")
            for o, (t, p) in oc.items():
                lines.append(f"  {o:12s} Table 3 {t:6.2f}   model {p:6.2f}")
        if self.unmatched_targets:
            lines.append(f"\n{len(self.unmatched_targets)} published conditions have no stimuli here "
                         f"(e.g. {self.unmatched_targets[0]})")
        if self.unmatched_conditions:
            lines.append(f"{len(self.unmatched_conditions)} stimulus conditions have no published threshold "
                         f"(e.g. {self.unmatched_conditions[0]})")
        return "\n".join(lines)


def _with(c: Constants, free, theta) -> Constants:
    kw = {}
    for name, t in zip(free, theta):
        kw[name] = 100.0 / (1.0 + math.exp(-t)) if name == "percentile" else math.exp(t)
    return replace(c, **kw)


def _theta(c: Constants, free) -> np.ndarray:
    out = []
    for name in free:
        v = getattr(c, name)
        out.append(math.log(v / (100.0 - v)) if name == "percentile" else math.log(v))
    return np.asarray(out, float)


def calibrate(curves: dict[Condition, Curve], targets: dict[Condition, tuple[float, str]], start: Constants,
              free=("alpha_median", "p"), drop=(), cap_factor: float = 3.0,
              p_starts=(1.5, 2.0, 3.0, 4.0, 6.0, 10.0),
              q_starts=(50.0, 80.0, 90.0, 95.0, 98.0, 99.5)) -> Calibration:
    """Fit the ``free`` constants so that predicted ε̂ match ``targets`` in least squares.

    ``drop`` lists target statuses to leave out (e.g. ``("below", "extrapolated")``).
    """
    free = tuple(free)
    bad = [f for f in free if f in NOT_IDENTIFIED]
    if bad:
        raise ValueError(f"{', '.join(bad)}: not identified by 25 % thresholds (they enter only through "
                         "the critical difference, like alpha_median); fix them in config/observer.toml")
    unknown = [f for f in free if f not in FREE_CHOICES]
    if unknown:
        raise ValueError(f"cannot calibrate {unknown}; choose from {FREE_CHOICES}")
    conds = sorted(c for c in curves if c in targets and targets[c][1] not in drop)
    if len(conds) <= len(free):
        raise ValueError(f"{len(conds)} conditions with both stimuli and a published threshold; "
                         f"need more than the {len(free)} constants to fit")
    y = np.asarray([targets[c][0] for c in conds], float)
    cap = {c: cap_factor * float(curves[c].levels.max()) for c in conds}
    p_free = "p" in free
    q_free = "percentile" in free

    def pooled_for(cst):
        return {c: curves[c].pooled(cst.pooling, cst.p, cst.percentile) for c in conds}

    def residuals(theta):
        cst = _with(start, free, theta)
        d_star = critical_difference(cst)
        pooled = pooled_for(cst)
        out = np.empty(len(conds))
        for i, c in enumerate(conds):
            e, _ = invert_curve(curves[c].levels, pooled[c], d_star, cap_factor)
            out[i] = min(e, cap[c]) - y[i]
        return out

    lo, hi = [], []
    for name in free:
        if name == "alpha_median":
            lo.append(math.log(1e-6)), hi.append(math.log(1e6))
        elif name == "p":
            lo.append(math.log(0.5)), hi.append(math.log(64.0))
        else:
            lo.append(-8.0), hi.append(8.0)
    lo, hi = np.asarray(lo), np.asarray(hi)

    # The objective is multimodal in the pooling parameter: start from a grid of it, each with
    # the best alpha_median for that start by a 1-D search.
    starts = []
    if p_free:
        grid = [replace(start, p=v) for v in p_starts]
    elif q_free:
        grid = [replace(start, percentile=v) for v in q_starts]
    else:
        grid = [start]
    for s in grid:
        th = _theta(s, free)
        if "alpha_median" in free:
            ia = free.index("alpha_median")

            def cost_alpha(t, th=th):
                th2 = th.copy()
                th2[ia] = t
                return float(np.sum(residuals(th2) ** 2))
            r = optimize.minimize_scalar(cost_alpha, bounds=(lo[ia], hi[ia]), method="bounded",
                                         options={"xatol": 1e-4})
            th[ia] = r.x
        starts.append(np.clip(th, lo + 1e-9, hi - 1e-9))
    best = None
    for th in starts:
        r = optimize.least_squares(residuals, th, bounds=(lo, hi), x_scale=1.0, diff_step=1e-4,
                                   xtol=1e-10, ftol=1e-10)
        if best is None or r.cost < best.cost:
            best = r
    cst = _with(start, free, best.x)
    se = {}
    J = best.jac
    dof = len(conds) - len(free)
    s2 = 2.0 * best.cost / dof if dof > 0 else math.nan
    try:
        cov = s2 * np.linalg.inv(J.T @ J)
        se = {name: float(math.sqrt(max(cov[i, i], 0.0))) for i, name in enumerate(free)}
    except np.linalg.LinAlgError:
        se = {name: math.inf for name in free}
    pred = predict_thresholds({c: curves[c] for c in conds}, cst)
    predicted = np.asarray([min(pred[c][0], cap[c]) for c in conds])
    return Calibration(cst, free, conds, y, [targets[c][1] for c in conds], predicted,
                       [pred[c][1] for c in conds], se, float(best.cost),
                       sorted(set(targets) - set(curves)), sorted(set(curves) - set(targets)))


# ----------------------------------------------------------------------------- command line


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m experiment.calibration",
                                 description="Calibrate the image observer's constants against Table 3.")
    ap.add_argument("--manifest", required=True, help="stimuli manifest.csv (from make stimuli)")
    ap.add_argument("--config", default=None, help="observer config (default config/observer.toml)")
    ap.add_argument("--targets", default=str(TABLE3_PATH), help="thresholds CSV (default: the paper's Table 3)")
    ap.add_argument("--free", nargs="+", default=["alpha_median", "p"], choices=FREE_CHOICES)
    ap.add_argument("--drop", nargs="*", default=[], choices=["below", "extrapolated"],
                    help="leave out published thresholds with these statuses")
    ap.add_argument("--jobs", type=int, default=1, help="processes for the image comparisons")
    ap.add_argument("--out", default=None, help="also write the report and TOML snippet to this file")
    a = ap.parse_args(argv)

    from experiment.observers.image import observer_config
    from stimuli.files import atomic_write_text
    from experiment.observers.difference_cache import DifferenceCache
    from stimuli.manifest import read_manifest

    cfg = observer_config(a.config)
    rows = read_manifest(a.manifest)
    cache = DifferenceCache(cfg.resolve(cfg.cache_dir))
    summaries = cache.summaries(a.manifest, rows, cfg.metric_params(), jobs=a.jobs,
                                progress=lambda i, n: print(f"\rcompared {i}/{n} pairs", end="", file=sys.stderr))
    print(file=sys.stderr)
    curves = condition_curves(rows, summaries)
    cal = calibrate(curves, load_table3(a.targets), Constants.from_config(cfg), free=a.free, drop=tuple(a.drop))
    fit_pred = predict_thresholds({c: curves[c] for c in cal.conditions}, cal.constants, method="fit")
    text = cal.report() + "\n\nequation 5 on the expected curves (Weibull fit, γ and λ fixed):\n" + "\n".join(
        f"  {'/'.join(c)}: {fit_pred[c][0]:.2f} ({fit_pred[c][1]})" for c in cal.conditions) + \
        "\n\n# paste into config/observer.toml:\n" + cal.toml()
    print(text)
    if a.out:
        atomic_write_text(a.out, text + "\n")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
