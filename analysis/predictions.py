"""Thresholds a simulated run's model predicts, beside the fitted ones and εσ = s·σ3.

``experiment simulate`` writes ``model/predicted_thresholds.csv`` beside its
session files (the 25 % threshold of each condition implied by the observer
model: the median Weibull observer, or the image observer's population, issue 8).
For such a run the report shows, per condition, the measured ε̂ (the fit), the
model's ε̂ and what the variance metric predicts, εσ = min(s·σ3, cap) with the
scaling s of this run (Section 7) for the condition's illumination: how far the
simple statistic and the image model agree on which materials need which ε.
"""
from __future__ import annotations

import csv
import math
from pathlib import Path

#: Where ``experiment simulate`` puts the file, relative to its output folder.
PREDICTIONS_FILE = Path("model") / "predicted_thresholds.csv"


def find_predictions(paths) -> dict:
    """``{(material, object, illumination): (ε̂, status, model)}`` from the
    predictions file(s) next to the session files ``paths`` (empty if none)."""
    out = {}
    for folder in sorted({Path(p).resolve().parent for p in paths}):
        f = folder / PREDICTIONS_FILE
        if not f.is_file():
            continue
        with open(f, newline="", encoding="utf-8") as fh:
            for row in csv.DictReader(fh):
                try:
                    value = float(row["eps_hat"])
                except (KeyError, ValueError):
                    continue
                out[(row["material"], row["object"], row["illumination"])] = (value, row.get("status", ""),
                                                                              row.get("model", ""))
    return out


def prediction_rows(threshold_rows, predictions: dict, manifest_rows, scaling=None) -> list[dict]:
    """One row per condition: measured ε̂ (ψ = 0.25), the model's ε̂, εσ from the scaling."""
    sigma3 = {}
    for r in manifest_rows:
        sigma3.setdefault(r["material"], r["sigma3"])
    rows = []
    for t in threshold_rows:
        if t["level"] != "condition" or t["p"] != 0.25:
            continue
        key = (t["material"], t["object"], t["illumination"])
        if key not in predictions:
            continue
        value, status, model = predictions[key]
        eps_sigma = math.nan
        if scaling is not None and t["illumination"] in scaling.s and t["material"] in sigma3:
            eps_sigma = scaling.eps_sigma(sigma3[t["material"]], t["illumination"])
        rows.append({"material": key[0], "object": key[1], "illumination": key[2],
                     "eps_hat": t["eps"], "status": t["status"], "model": model, "model_eps_hat": value,
                     "model_status": status, "eps_sigma": eps_sigma})
    return rows


def correlation(rows, a: str, b: str) -> float:
    """Pearson r of two columns over the rows where both are finite (NaN below 3 rows)."""
    pairs = [(r[a], r[b]) for r in rows if all(isinstance(r[k], float) and math.isfinite(r[k]) for k in (a, b))]
    if len(pairs) < 3:
        return math.nan
    xs, ys = zip(*pairs)
    mx, my = sum(xs) / len(xs), sum(ys) / len(ys)
    sxy = sum((x - mx) * (y - my) for x, y in pairs)
    sxx = sum((x - mx) ** 2 for x in xs)
    syy = sum((y - my) ** 2 for y in ys)
    return sxy / math.sqrt(sxx * syy) if sxx > 0 and syy > 0 else math.nan
