"""The CSV tables of ``analyze``: rows from the fits, Table 3's layout, atomic CSV output.

* :func:`threshold_rows` — one row per fitted group and response level
  (ψ = 0.25, 0.5, 0.75): value, status, 68 % and 95 % bootstrap intervals,
  the fractions of refits "below"/"above"/extrapolated and ``too_thin``;
* :func:`fit_rows` — one row per group: the reported family's α, β, γ, λ,
  log-likelihood, deviance and its bootstrap p-value, the AIC of every family
  and the best, flags, ``too_thin``, or the reason there is no fit;
* :func:`table3_rows` — ε̂ at 0.25 as the paper's Table 3: materials as rows,
  scenes as columns (scaling object first) and AVG (the pooled fit), each
  cell with its status and ``too_thin`` beside it;
* :func:`session_rows` — one row per session file: participant, session, its
  design (constant or adaptive) and its trials;
* :func:`eps_sequence_rows` — per condition and participant, the ε of the main
  trials in the order they were shown (what QUEST+ chose in an adaptive session).

``too_thin`` (:func:`analysis.fit.thin_data`) is its own column, 1 or 0,
so that a thin fit is seen without parsing the flags: it is reported all the
same and kept out of s (docs/architecture.md, "Fits").

Numbers are written with ``repr`` precision; NaN as empty; inf as ``inf``.
"""
from __future__ import annotations

import csv
import io
import math

from stimuli.files import atomic_write_text

from analysis.groups import ALL


def _cell(v):
    if v is None:
        return ""
    if isinstance(v, bool):
        return "1" if v else "0"
    if isinstance(v, float):
        if math.isnan(v):
            return ""
        return repr(v) if math.isfinite(v) else ("inf" if v > 0 else "-inf")
    if isinstance(v, (list, tuple)):
        return ";".join(_cell(x) for x in v)
    if hasattr(v, "item"):
        return _cell(v.item())
    return str(v)


def to_csv(rows, columns=None) -> str:
    rows = list(rows)
    if columns is None:
        columns = []
        for r in rows:
            columns += [k for k in r if k not in columns]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for r in rows:
        w.writerow([_cell(r.get(c)) for c in columns])
    return buf.getvalue()


def write_csv(path, rows, columns=None):
    """Write rows (dicts) to ``path`` atomically; columns in first-seen order unless given."""
    return atomic_write_text(path, to_csv(rows, columns))


def _key(g):
    return {"level": g.level, "participant": g.participant, "material": g.material, "object": g.object,
            "illumination": g.illumination}


def threshold_rows(records, levels=(0.25, 0.5, 0.75)) -> list[dict]:
    rows = []
    for r in records:
        for p in levels:
            t = r.threshold(p)
            rows.append({**_key(r.group), "family": r.family, "p": p, "eps": t["value"], "status": t["status"],
                         "ci68_lo": t["ci68"][0], "ci68_hi": t["ci68"][1], "ci95_lo": t["ci95"][0],
                         "ci95_hi": t["ci95"][1], "frac_below": t["frac_below"], "frac_above": t["frac_above"],
                         "frac_extrapolated": t["frac_extrapolated"], "n_boot": r.n_boot, "too_thin": r.too_thin,
                         "reason": r.reason})
    return rows


def fit_rows(records, families) -> list[dict]:
    rows = []
    for r in records:
        g = r.group
        row = {**_key(g), "family": r.family, "alpha": r.alpha, "beta": r.beta, "gamma": r.gamma, "lambda": r.lam,
               "loglik": r.loglik, "deviance": r.deviance, "p_deviance": r.p_deviance,
               "eps25": r.threshold(0.25)["value"], "status25": r.threshold(0.25)["status"],
               "best_family": r.best_family, "flags": " ".join(r.flags), "too_thin": r.too_thin, "reason": r.reason,
               "n_levels": len(g.x), "n_trials": r.n_trials, "n_yes": r.n_yes, "n_missing": g.n_missing,
               "levels": [float(v) for v in g.x], "k": [int(v) for v in g.k], "n": [int(v) for v in g.n],
               "n_boot": r.n_boot, "n_not_converged": r.n_not_converged, "seconds": r.seconds}
        for f in families:
            row[f"aic_{f}"] = r.aic.get(f, float("nan"))
        rows.append(row)
    return rows


def scene_order(records, scaling_object="sphere"):
    """Scenes (object, illumination) with the scaling object first, as in Table 3."""
    scenes = sorted({(r.group.object, r.group.illumination) for r in records if r.group.level == "condition"})
    return sorted(scenes, key=lambda s: (s[0] != scaling_object, s))


def table3_rows(records, scaling_object="sphere") -> list[dict]:
    """ε̂ at 0.25 per material (rows) and scene (columns), with the pooled AVG of the scaling object."""
    cond = {(r.group.material, r.group.object, r.group.illumination): r for r in records if r.group.level == "condition"}
    avg = {r.group.material: r for r in records if r.group.level == "material"}
    scenes = scene_order(records, scaling_object)
    mats = sorted({m for m, _, _ in cond})
    rows = []
    for m in mats:
        row = {"material": m}
        for o, i in scenes:
            r = cond.get((m, o, i))
            t = r.threshold(0.25) if r else {"value": float("nan"), "status": "undefined"}
            row[f"{o}/{i}"] = t["value"]
            row[f"{o}/{i} status"] = t["status"]
            row[f"{o}/{i} too_thin"] = bool(r and r.too_thin)
        if m in avg:
            t = avg[m].threshold(0.25)
            row[f"{scaling_object} AVG"] = t["value"]
            row[f"{scaling_object} AVG status"] = t["status"]
            row[f"{scaling_object} AVG too_thin"] = avg[m].too_thin
        rows.append(row)
    return rows


__all__ = ["to_csv", "write_csv", "threshold_rows", "fit_rows", "table3_rows", "scene_order", "ALL"]


def session_rows(files) -> list[dict]:
    """One row per session file analysed (:class:`analysis.data.FileReport`): who, which
    session, its design and how many trials."""
    return [{"participant": r.session["participant"], "session": r.session["session"],
             "design": r.session["design"], "trials": r.n_rows, "file": r.path.name}
            for r in sorted(files, key=lambda r: (r.session["participant"], r.session["session"]))]


def eps_sequence_rows(trials, adaptive_only: bool = True) -> list[dict]:
    """Per condition (material, object, illumination) and participant, the ε of the main trials in
    the order shown (session, then trial): ``eps_sequence`` as text, ``n`` and the distinct levels.
    ``trials`` is :class:`analysis.data.Trials`; with ``adaptive_only`` only adaptive sessions count."""
    keep = trials.trial_type == "main"
    if adaptive_only:
        keep &= trials.design == "adaptive"
    t = trials.select(keep)
    order = sorted(range(len(t)), key=lambda i: (t.material[i], t.object[i], t.illumination[i], t.participant[i],
                                                 t.session[i], t.trial[i]))
    rows: dict[tuple, list] = {}
    for i in order:
        rows.setdefault((t.material[i], t.object[i], t.illumination[i], t.participant[i]), []).append(float(t.eps[i]))
    return [{"material": m, "object": o, "illumination": il, "participant": p, "n": len(e),
             "levels": len(set(e)), "eps_sequence": " ".join(f"{v:g}" for v in e)}
            for (m, o, il, p), e in rows.items()]

