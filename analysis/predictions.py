"""Model predictions beside the fits: the recovery check of simulated observers.

The predictions file (``model/predicted_thresholds.csv``, the contract of
:mod:`experiment.predictions_file`) holds the 25 % threshold that each
condition's observer model predicts.  When the analysed files have one,
:func:`compare` puts each prediction beside the fitted ε̂ at ψ = 0.25 and its
95 % interval: a recovery check of the whole chain on simulated data.
"""
from __future__ import annotations

import math

from analysis.scaling import pearson


def compare(records, predictions: dict, manifest_rows=(), scaling=None) -> list[dict]:
    """One row per condition with a prediction: predicted and fitted ε̂25, difference, inside the
    95 % CI, and ``eps_sigma`` = min(s·σ3, cap) of ``scaling`` for the condition's illumination
    (NaN without one): what the variance metric predicts beside what the image model does."""
    sigma3 = {}
    for m in manifest_rows:
        sigma3.setdefault(m["material"], m["sigma3"])
    rows = []
    for r in records:
        g = r.group
        if g.level != "condition":
            continue
        key = (g.material, g.object, g.illumination)
        if key not in predictions:
            continue
        pv, ps, model = predictions[key]
        t = r.threshold(0.25)
        fv = 0.0 if t["status"] == "below" else t["value"]
        lo, hi = t["ci95"]
        inside = (lo <= pv <= hi) if (math.isfinite(pv) and not math.isnan(lo)) else None
        rows.append({"material": g.material, "object": g.object, "illumination": g.illumination, "model": model,
                     "predicted": pv, "predicted_status": ps, "fitted": fv, "fitted_status": t["status"],
                     "difference": fv - pv if math.isfinite(fv) and math.isfinite(pv) else float("nan"),
                     "ci95_lo": lo, "ci95_hi": hi, "inside_ci95": inside,
                     "eps_sigma": (scaling.eps_sigma(sigma3[g.material], g.illumination)
                                   if scaling is not None and g.illumination in scaling.s
                                   and g.material in sigma3 else float("nan"))})
    return rows


def correlation(rows, a: str, b: str) -> float:
    """Pearson r of columns ``a`` and ``b`` over the rows where both are finite numbers
    (:func:`analysis.scaling.pearson`: NaN below 3 pairs or for a constant column)."""
    pairs = [(float(r[a]), float(r[b])) for r in rows
             if all(isinstance(r[k], (int, float)) and math.isfinite(r[k]) for k in (a, b))]
    return pearson([x for x, _ in pairs], [y for _, y in pairs])


__all__ = ["compare", "correlation"]
