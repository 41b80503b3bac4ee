"""Per observer: response times, timeouts, false alarms, and the spread of their own thresholds.

The paper reports that "more than 90 % of the responses were made in less
than 10 seconds" (Section 6); :func:`observer_summary` gives, per
participant and for all together, the trials, sessions, "yes" rate, the
false-alarm rate on catch trials (identical pairs), the timeout rate and the
median, mean and 90th percentile of the response time of answered trials.

:func:`observer_spread` summarises the per-observer fits of
:mod:`analysis.fitting` (levels ``observer-scene`` / ``observer-condition``):
per scene (or condition) the median, interquartile range and standard
deviation of the observers' ε̂ at ψ = 0.25 ("below" entering as 0,
"above"/undefined left out and counted), beside the pooled fit of the same
trials (level ``scene`` / ``condition``: its ε̂25, status and 95 % interval), so
that the report shows how far observers differ next to the threshold they are
pooled into (issue 15 item 4; docs/architecture.md, "Fits").
"""
from __future__ import annotations

import numpy as np

from analysis.data import Trials
from analysis.groups import ALL


def _rt_stats(rt):
    rt = rt[np.isfinite(rt)]
    if not len(rt):
        return {"rt_median": np.nan, "rt_mean": np.nan, "rt_p90": np.nan}
    return {"rt_median": float(np.median(rt)), "rt_mean": float(np.mean(rt)), "rt_p90": float(np.quantile(rt, 0.9))}


def observer_summary(trials: Trials, participants: dict | None = None) -> list[dict]:
    """One row per participant (and a last row ``*`` for all): counts, rates and response times."""
    rows = []
    participants = participants or {}
    names = sorted(set(trials.participant))
    for name in names + [ALL]:
        t = trials if name == ALL else trials.select(trials.participant == name)
        main = t.trial_type == "main"
        catch = t.trial_type == "catch"
        answered = np.isfinite(t.yes)
        info = participants.get(name, {})
        row = {"participant": name,
               "observer": info.get("observer", "") if name != ALL else "",
               "sessions": len(set(zip(t.participant, t.session))),
               "trials": len(t),
               "practice": int(np.sum(t.trial_type == "practice")),
               "yes_rate": float(np.nanmean(t.yes[main])) if np.any(main & answered) else np.nan,
               "catch_trials": int(np.sum(catch)),
               "false_alarm_rate": float(np.nanmean(t.yes[catch])) if np.any(catch & answered) else np.nan,
               "timeouts": int(np.sum(t.timed_out)),
               "timeout_rate": float(np.mean(t.timed_out)) if len(t) else np.nan,
               **_rt_stats(t.rt),
               "age": info.get("age"), "sex": info.get("sex"), "vision": info.get("vision")}
        rows.append(row)
    return rows


_NAN = float("nan")


def observer_spread(records) -> list[dict]:
    """Spread of per-observer ε̂25 for each scene / condition that has observer fits.

    ``records`` may hold every record of an analysis: the pooled ones (level
    ``scene`` for ``observer-scene``, ``condition`` for ``observer-condition``)
    give ``pooled_eps25``, ``pooled_status``, ``pooled_ci95_lo`` / ``_hi``
    (NaN / "undefined" when the pooled fit is not among them).
    """
    pooled = {(r.group.level, r.group.material, r.group.object, r.group.illumination): r
              for r in records if not r.group.level.startswith("observer")}
    by = {}
    for r in records:
        g = r.group
        if not g.level.startswith("observer"):
            continue
        by.setdefault((g.level, g.material, g.object, g.illumination), []).append(r)
    rows = []
    for (level, mat, obj, ill), recs in sorted(by.items()):
        vals, n_below, n_above, n_undef, n_extrap = [], 0, 0, 0, 0
        for r in recs:
            t = r.threshold(0.25)
            st = t["status"]
            if st == "below":
                n_below += 1
                vals.append(0.0)
            elif st in ("ok", "extrapolated"):
                n_extrap += st == "extrapolated"
                vals.append(t["value"])
            elif st == "above":
                n_above += 1
            else:
                n_undef += 1
        v = np.asarray(vals, float)
        pr = pooled.get((level.replace("observer-", ""), mat, obj, ill))
        pt = pr.threshold(0.25) if pr is not None else {"value": _NAN, "status": "undefined", "ci95": (_NAN, _NAN)}
        q = np.quantile(v, [0.25, 0.5, 0.75]) if len(v) else (np.nan,) * 3
        rows.append({"level": level.replace("observer-", ""), "material": mat, "object": obj, "illumination": ill,
                     "observers": len(recs),
                     "pooled_eps25": float(pt["value"]), "pooled_status": pt["status"],
                     "pooled_ci95_lo": float(pt["ci95"][0]), "pooled_ci95_hi": float(pt["ci95"][1]),
                     "n_values": len(v), "median": float(q[1]), "q25": float(q[0]),
                     "q75": float(q[2]), "iqr": float(q[2] - q[0]), "sd": float(np.std(v, ddof=1)) if len(v) > 1 else np.nan,
                     "min": float(v.min()) if len(v) else np.nan, "max": float(v.max()) if len(v) else np.nan,
                     "n_below": n_below, "n_extrapolated": n_extrap, "n_above": n_above, "n_undefined": n_undef})
    return rows


__all__ = ["observer_summary", "observer_spread"]
