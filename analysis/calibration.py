"""Calibrating the computational observer against the paper's Table 3 (its only human data here).

The model and its predicted thresholds are
:mod:`experiment.observers.calibration_model`: the population's critical
difference d* carried back through each condition's pooled difference d_c(ε)
(:func:`~experiment.observers.calibration_model.predict_thresholds`).  This
module holds what needs the published data or the fitter: Table 3
(:func:`load_table3`), the least-squares fit of the free constants
(:func:`calibrate`), equation 5 on a Weibull fitted to the model's expected
curve (:func:`fit_thresholds`) and the command line.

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
extrapolated values as they are (as :mod:`analysis.scaling` takes its
thresholds; docs/architecture.md, Conventions);
a prediction that never reaches 0.25 counts as 3 × the largest tested ε.
Coordinates log α_median and log p (p in [0.5, 64]; logit q/100 for a
percentile); the objective is multimodal in the pooling parameter, so it starts
on a grid of p (or q) with the best α_median for each by a 1-D search, then a joint
``scipy.optimize.least_squares`` from each; the best is kept.  Approximate
standard errors of the log constants come from the Jacobian
(s² (JᵀJ)⁻¹), with s² the residual variance.

Run on real stimuli (after ``make stimuli``)::

    .venv/bin/python -m analysis.calibration --manifest out/<config>/manifest.csv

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
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from scipy import optimize

from stimuli.cliutil import add_verbosity, run_command, setup_logging_from
from stimuli.files import atomic_write_text
from stimuli.progress import bar as progress_bar, follow
from stimuli.manifest import read_manifest
from experiment.observers.calibration_model import (Condition, Constants, Curve, condition_curves,
                                                    critical_difference, invert_curve, population_p_yes,
                                                    predict_thresholds)
from experiment.observers.difference_cache import DifferenceCache
from experiment.observers.image import observer_config

from analysis.fit import fit

#: The paper's Table 3 (package data of ``analysis``).
TABLE3_PATH = Path(__file__).resolve().parent / "paper_data" / "filip2008_table3.csv"

#: Constants the 25 % thresholds cannot identify (see the module docstring).
NOT_IDENTIFIED = ("beta", "alpha_log_sd", "guess", "lapse")
FREE_CHOICES = ("alpha_median", "p", "percentile")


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


# ----------------------------------------------------------------------------- equation 5 on the expected curve


def fit_thresholds(curves: dict[Condition, Curve], c: Constants,
                   n_virtual: int = 1100) -> dict[Condition, tuple[float, str]]:
    """Equation 5 on the model's expected curves: ε̂ at 0.25 of a Weibull fitted to each condition.

    :func:`analysis.fit.fit` on the expected counts of ``n_virtual`` trials per
    level (ε = 0 at the guess rate, then P̄(d_c(ε)) at each tested ε), γ and λ
    fixed at the model's, then ``Fit.threshold``: what the analysis would report
    for a population this large, beside the exact inverse of
    :func:`~experiment.observers.calibration_model.predict_thresholds`.
    """
    out = {}
    for cond, curve in curves.items():
        d = curve.pooled(c.pooling, c.p, c.percentile)
        x = np.concatenate([[0.0], curve.levels])
        pbar = np.concatenate([[c.guess], population_p_yes(d, c.alpha_median, c.alpha_log_sd, c.beta,
                                                             c.guess, c.lapse)])
        n = np.full(len(x), float(n_virtual))
        f = fit(x, np.round(pbar * n_virtual), n, gamma=c.guess, lam=c.lapse)
        t = f.threshold()
        out[cond] = (t.value, t.status)
    return out


# ----------------------------------------------------------------------------- calibration


@dataclass
class Calibration:
    """The outcome of :func:`calibrate`: fitted constants, targets and predictions per condition, report."""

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
        head = "# calibrated by analysis.calibration against Filip et al. 2008, Table 3\n"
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
    """``calibrate``: fit the image observer's free constants to Table 3 (or another thresholds CSV)."""
    ap = argparse.ArgumentParser(prog="calibrate",
                                 description="Calibrate the image observer's constants (config/observer.toml) "
                                             "against the paper's Table 3: the observer compares every pair "
                                             "of the manifest, then its free constants are fitted so that "
                                             "its thresholds match the published ones.")
    ap.add_argument("--manifest", required=True, help="stimuli manifest.csv (from make stimuli)")
    ap.add_argument("--config", default=None, help="observer config (default config/observer.toml)")
    ap.add_argument("--targets", default=str(TABLE3_PATH), help="thresholds CSV (default: the paper's Table 3)")
    ap.add_argument("--free", nargs="+", default=["alpha_median", "p"], choices=FREE_CHOICES)
    ap.add_argument("--drop", nargs="*", default=[], choices=["below", "extrapolated"],
                    help="leave out published thresholds with these statuses")
    ap.add_argument("--jobs", type=int, default=1, help="processes for the image comparisons")
    ap.add_argument("--out", default=None, help="also write the report and TOML snippet to this file")
    add_verbosity(ap)
    a = ap.parse_args(argv)
    setup_logging_from(a, "calibrate: %(message)s")
    return run_command("calibrate", lambda: _calibrate(a))


def _calibrate(a) -> int:
    cfg = observer_config(a.config)
    rows = read_manifest(a.manifest)
    cache = DifferenceCache(cfg.resolve(cfg.cache_dir))
    bar = progress_bar(total=len(rows), desc="calibrate: pair differences", unit="pair")
    try:
        summaries = cache.summaries(a.manifest, rows, cfg.metric_params(), jobs=a.jobs, progress=follow(bar))
    finally:
        bar.close()
    curves = condition_curves(rows, summaries)
    cal = calibrate(curves, load_table3(a.targets), Constants.from_config(cfg), free=a.free, drop=tuple(a.drop))
    fit_pred = fit_thresholds({c: curves[c] for c in cal.conditions}, cal.constants)
    text = cal.report() + "\n\nequation 5 on the expected curves (Weibull fit, γ and λ fixed):\n" + "\n".join(
        f"  {'/'.join(c)}: {fit_pred[c][0]:.2f} ({fit_pred[c][1]})" for c in cal.conditions) + \
        "\n\n# paste into config/observer.toml:\n" + cal.toml()
    print(text)
    if a.out:
        atomic_write_text(a.out, text + "\n")
    return 0


__all__ = ["TABLE3_PATH", "NOT_IDENTIFIED", "FREE_CHOICES", "load_table3", "fit_thresholds", "Calibration",
           "calibrate", "main"]


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
