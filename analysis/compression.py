"""The compression experiment (Section 9.1, Figure 13): mean response ± 2 SE per condition.

Pairs of ``pair_kind`` "compression" (LPCA against LPCA+ renders) are shown
once per observer; there is no psychometric function, only the proportion of
"yes, I see a difference" per material and illumination.  The paper plots
"average responses with twice the standard error" and reads them against the
25 % criterion of Section 7: a difference counts as not detected when the mean
lies below 0.25.

SE is the standard error of the mean of the 0/1 answers, √(p̂(1 − p̂)/n)
(the binomial one; equal to sd/√n with the population sd); ``detected`` is
mean ≥ 0.25 and ``clearly_below`` is mean + 2 SE < 0.25.
"""
from __future__ import annotations

import numpy as np

from analysis.data import Trials

CRITERION = 0.25


def compression_summary(trials: Trials, criterion: float = CRITERION) -> list[dict]:
    """One row per (material, object, illumination, ε) of the compression pairs."""
    t = trials.select((trials.pair_kind == "compression") & (trials.trial_type != "practice"))
    rows = []
    for combo in sorted(set(zip(t.material, t.object, t.illumination, t.eps))):
        m = (t.material == combo[0]) & (t.object == combo[1]) & (t.illumination == combo[2]) & (t.eps == combo[3])
        y = t.yes[m]
        y = y[np.isfinite(y)]
        n = len(y)
        p = float(np.mean(y)) if n else np.nan
        se = float(np.sqrt(p * (1 - p) / n)) if n else np.nan
        rows.append({"material": combo[0], "object": combo[1], "illumination": combo[2], "eps": float(combo[3]),
                     "n": n, "yes": int(np.sum(y)), "mean": p, "se": se, "lo_2se": p - 2 * se, "hi_2se": p + 2 * se,
                     "detected": bool(p >= criterion) if n else None,
                     "clearly_below": bool(p + 2 * se < criterion) if n else None})
    return rows


__all__ = ["CRITERION", "compression_summary"]
