"""Sections 7 and 8 on analysed data: R, s, εσ, kA and the validation, from the fits and the manifest.

Inputs (docs/architecture.md, "Scaling inputs"):

* σ1–σ3 of each material from the stimuli manifest (variances, L*²); the
  scaling uses them as standard deviations (``sigma_units = "sd"``, the
  default: √σ is in L* like ε, and the paper's printed σ3 of 3.6–17.5 with
  s = 0.48–0.77 only fit that reading) or as variances, by
  :func:`stimuli.scaling_file.sigma_metric`;
* R correlates σ with the ε̂ of the scaling object (the sphere) averaged over
  its illuminations: the fit to the pooled data (Table 3's AVG, level
  ``material``), or the mean over illuminations when there is no pooled fit;
* s per illumination from that illumination's ε̂ (Σσ3·s = Ê, least squares,
  :func:`analysis.scaling.fit_scaling`); "below" enters as 0 and extrapolated
  values as they are, ``drop_flagged`` leaves both out; a fit flagged
  ``too_thin`` or without a fit never enters R or s (it is still in the rows,
  marked); ``leave_out`` materials are left out of R and s, ``validation``
  materials too, and are validated against the fitted s (Figure 11);
* an s that rests on degenerate inputs (every input "below", or one
  extrapolated beyond twice its fit's largest tested ε;
  :func:`analysis.scaling.degenerate_reason`) is kept, said in the notes and
  marked ``degenerate`` in the scaling; the scaling records per sample and
  illumination the ε̂ that entered s (``eps_used``) and the fit's ``flags``;
* εσ = min(s·σ3, cap) per illumination (:func:`stimuli.scaling_file.eps_sigma`,
  the one εσ that ``stimuli`` uses too) and its mean (Figure 9's yellow
  bars); kA, the images preserved at that mean εσ, is interpolated linearly
  in ε between the manifest's k at the tested ε (k(0) = all images); the
  exact count needs the substitution at εσ itself (``stimuli quantize``).

With a saved scaling (``analyze --scaling FILE``) nothing is fitted: every
material is validated against the file's s (Section 8).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from stimuli.scaling_file import Scaling, sigma_metric

from analysis import scaling as S
from analysis.config import AnalysisConfig


class ScalingInputError(ValueError):
    """Inputs of the scaling that do not fit together (message names what and where)."""


@dataclass
class Section7:
    """Everything Sections 7–8 produce for one analysis."""

    object: str
    illuminations: tuple
    correlations: list = field(default_factory=list)     # rows: metric, units, samples, R, n, best
    rows: list = field(default_factory=list)             # per material × illumination (+ "average")
    validation: list = field(default_factory=list)       # rows of Figure 11
    scaling: Scaling | None = None                       # fitted (or loaded) s
    summary: S.ScalingSummary | None = None
    notes: list = field(default_factory=list)            # why something was skipped


def material_sigmas(manifest) -> dict:
    """σ1–σ3 (variances) per material; the manifest must give a material one set of σ."""
    out, where = {}, {}
    for i, r in enumerate(manifest, start=1):
        v = (r["sigma1"], r["sigma2"], r["sigma3"])
        m = r["material"]
        if m in out and out[m] != v:
            raise ScalingInputError(f"manifest row {i}: material {m!r} has sigma1-3 {v}, but row {where[m]} has "
                                    f"{out[m]}")
        out.setdefault(m, v)
        where.setdefault(m, i)
    return out


def k_table(manifest, material: str) -> tuple[np.ndarray, np.ndarray]:
    """(ε, k) of a material's reduction pairs, with (0, n_images), sorted by ε."""
    pts = {}
    n_img = None
    for r in manifest:
        if r["material"] != material:
            continue
        n_img = r["n_images"]
        if r["pair_kind"] == "reduction":
            pts.setdefault(float(r["eps"]), r["k"])
    if n_img is not None:
        pts.setdefault(0.0, n_img)
    e = np.array(sorted(pts), float)
    return e, np.array([pts[x] for x in e], float)


def k_at(eps: float, manifest, material: str) -> float:
    """kA: images preserved at ``eps``, linear in ε between tested levels; NaN beyond the largest."""
    e, k = k_table(manifest, material)
    if not len(e) or not math.isfinite(eps) or eps < 0 or eps > e[-1]:
        return float("nan")
    return float(np.interp(eps, e, k))


def _thr(rec):
    t = rec.threshold(0.25)
    return t["value"], t["status"], t["ci95"]


def _x_max(rec) -> float:
    """The largest ε the record's fit tested (NaN without levels)."""
    return float(np.max(rec.group.x)) if len(rec.group.x) else float("nan")


def run(records, manifest, cfg: AnalysisConfig, saved: Scaling | None = None, manifest_sha256: str = "",
        app_version: str = "") -> Section7:
    """R, s, εσ, kA (Section 7) and the validation (Section 8); see the module docstring."""
    obj = saved.object if saved is not None else cfg.scaling_object
    cond = {(r.group.material, r.group.illumination): r for r in records
            if r.group.level == "condition" and r.group.object == obj}
    avg = {r.group.material: r for r in records if r.group.level == "material" and r.group.object == obj}
    sec = Section7(obj, ())
    if not cond:
        sec.notes.append(f"no conditions on the scaling object {obj!r}: Sections 7-8 skipped")
        return sec
    sig = material_sigmas(manifest)
    mats = sorted({m for m, _ in cond})
    missing = [m for m in mats if m not in sig]
    if missing:
        raise ScalingInputError(f"the manifest gives no sigma for material(s) {', '.join(missing)}")
    illums = tuple(sorted({i for _, i in cond}))
    sec.illuminations = illums
    units = saved.metric_units if saved is not None else cfg.sigma_units
    unknown = sorted(set(cfg.leave_out) - set(mats))
    if unknown and saved is None:
        raise ScalingInputError(f"leave_out names material(s) not in the data: {', '.join(unknown)}")
    unknown = sorted(set(cfg.validation) - set(mats))
    if unknown and saved is None:
        raise ScalingInputError(f"validation names material(s) not in the data: {', '.join(unknown)}")

    eps = np.full((len(mats), len(illums)), np.nan)
    st = np.full(eps.shape, "undefined", dtype=object)
    ci = np.full(eps.shape + (2,), np.nan)
    thin = np.zeros(eps.shape, bool)                    # fits flagged too_thin: never in R or s
    x_max = np.full(eps.shape, np.nan)
    flags = {}                                          # (a, b) -> the fit's flags
    for a, m in enumerate(mats):
        for b, ill in enumerate(illums):
            if (m, ill) in cond:
                rec = cond[(m, ill)]
                v, s_, c = _thr(rec)
                eps[a, b], st[a, b], ci[a, b] = v, s_, c
                thin[a, b], x_max[a, b], flags[a, b] = rec.too_thin, _x_max(rec), list(rec.flags)
                if rec.ok and rec.too_thin:
                    sec.notes.append(f"{rec.group.label}: too thin, its eps_hat is left out of R and s")
    if all(m in avg for m in mats):
        av = [_thr(avg[m]) for m in mats]
        eps_avg = np.array([v for v, _, _ in av], float)
        st_avg = np.array([s_ for _, s_, _ in av], dtype=object)
        ci_avg = np.array([c for _, _, c in av], float)
        thin_avg = np.array([avg[m].too_thin for m in mats], bool)
        avg_kind = "pooled fit"
    else:
        eps_avg = S.mean_over_illuminations(eps, st, cfg.drop_flagged, thin)
        st_avg = np.where(np.isfinite(eps_avg), "ok", "undefined").astype(object)
        ci_avg = np.full((len(mats), 2), np.nan)
        thin_avg = np.zeros(len(mats), bool)            # the mean already left the thin cells out
        avg_kind = "mean over illuminations"
    sig3 = np.array([sig[m][2] for m in mats], float)
    sig_all = np.array([sig[m] for m in mats], float)

    if saved is None:
        held = set(cfg.validation)
        fit_idx = [a for a, m in enumerate(mats) if m not in held]
        names = tuple(mats[a] for a in fit_idx)
        if len(fit_idx) < 1:
            sec.notes.append("no material left to fit the scaling")
            return sec
        summ = S.scaling_summary(names, sigma_metric(sig_all[fit_idx], units), eps[fit_idx], st[fit_idx], illums,
                                 eps_avg[fit_idx], st_avg[fit_idx], tuple(cfg.leave_out), cfg.drop_flagged, cfg.cap,
                                 too_thin=thin[fit_idx], eps_avg_too_thin=thin_avg[fit_idx], x_max=x_max[fit_idx])
        sec.summary = summ
        s_vec = {ill: float(v) for ill, v in zip(illums, summ.s)}
        degenerate = {ill: why for ill, why in zip(illums, summ.degenerate) if why}
        for ill, why in degenerate.items():
            sec.notes.append(f"s({ill}) = {s_vec[ill]:.3g} is degenerate: {why}; marked so in scaling.json, "
                             "which `stimuli compress` refuses without --accept-degenerate")
        # correlations: both units, all samples and (if any) without leave_out
        e_in = S.threshold_inputs(eps_avg[fit_idx], st_avg[fit_idx], cfg.drop_flagged, thin_avg[fit_idx])
        sets = [("all", ())] + ([("without " + ", ".join(cfg.leave_out), tuple(cfg.leave_out))] if cfg.leave_out else [])
        for label, lo in sets:
            for u in ("sd", "variance"):
                c = S.correlations(sigma_metric(sig_all[fit_idx], u), e_in, names, lo)
                for k_, r_ in c.R.items():
                    sec.correlations.append({"metric": k_, "units": u, "samples": label, "R": r_,
                                             "n": len(c.used), "best": k_ == c.best, "used_for_s": u == units})
        samples = []
        for j, a in enumerate(fit_idx):
            m = mats[a]
            samples.append({"material": m, "sigma3": float(sig3[a]),
                            "eps_hat": {ill: _finite(eps[a, b]) for b, ill in enumerate(illums)},
                            "status": {ill: st[a, b] for b, ill in enumerate(illums)},
                            "eps_used": {ill: _finite(summ.inputs[j, b]) for b, ill in enumerate(illums)},
                            "flags": {ill: flags.get((a, b), []) for b, ill in enumerate(illums)},
                            "left_out": m in cfg.leave_out})
        corr = {k_: _finite(v) for k_, v in summ.correlations.R.items()}
        sec.scaling = Scaling(s_vec, units, cfg.cap, "sigma3", 0.25, obj,
                              {"family": cfg.family, "leave_out": list(cfg.leave_out),
                               "drop_flagged": cfg.drop_flagged, "average": avg_kind, "samples": samples,
                               "correlations": corr, "manifest_sha256": manifest_sha256,
                               "app_version": app_version}, degenerate=degenerate)
    else:
        sec.scaling = saved
        s_vec = dict(saved.s)
        lost = [ill for ill in illums if ill not in s_vec]
        if lost:
            sec.notes.append(f"the saved scaling has no s for illumination(s) {', '.join(lost)}: not validated")
        for ill, why in saved.degenerate.items():
            sec.notes.append(f"the saved scaling's s({ill}) is marked degenerate ({why}): its validation says "
                             "little")

    # per material × illumination rows (Figure 9 / 11) and kA
    cap = cfg.cap if saved is None else saved.cap
    roles = {}
    for m in mats:
        roles[m] = ("validation" if (saved is not None or m in cfg.validation) else
                    "left_out" if m in cfg.leave_out else "fit")
    for a, m in enumerate(mats):
        metric = float(sigma_metric(sig3[a], units))
        es_all = []
        for b, ill in enumerate(illums):
            s_ = s_vec.get(ill, float("nan"))
            es = float(S.predict_threshold(metric, s_, cap)) if math.isfinite(s_) else float("nan")
            es_all.append(es)
            sec.rows.append(_row(m, roles[m], ill, sig3[a], metric, s_, eps[a, b], st[a, b], ci[a, b], es,
                                 float("nan"), thin[a, b]))
        es_mean = float(np.mean(es_all)) if all(math.isfinite(x) for x in es_all) else float("nan")
        sec.rows.append(_row(m, roles[m], "average", sig3[a], metric, float("nan"), eps_avg[a], st_avg[a],
                             ci_avg[a], es_mean, k_at(es_mean, manifest, m), thin_avg[a]))
    for r in sec.rows:
        if r["role"] != "validation" or r["illumination"] == "average" or not math.isfinite(r["s"]):
            continue
        # validate() scales its first argument: pass σ in the scaling's units (√σ3 for "sd")
        v = S.validate([r["metric"]], [r["eps_hat"]], r["s"], cap, statuses=[r["status"]], names=[r["material"]])
        row = v.rows()[0]
        row.update({"illumination": r["illumination"], "status": r["status"], "s": r["s"], "sigma3": r["sigma3"],
                    "ci95_lo": r["ci95_lo"], "ci95_hi": r["ci95_hi"]})
        sec.validation.append(row)
    return sec


def _finite(v):
    v = float(v)
    return v if math.isfinite(v) else None


def _row(m, role, ill, s3, metric, s_, e, st, ci, es, ka, too_thin=False):
    e_in = float(S.threshold_inputs([e], [st], excluded=[too_thin])[0])
    cons = (es <= e_in) if (math.isfinite(es) and math.isfinite(e_in)) else (True if st == "above" and math.isfinite(es) else None)
    return {"material": m, "role": role, "illumination": ill, "sigma3": float(s3), "sigma3_sd": math.sqrt(s3),
            "metric": metric, "s": float(s_), "eps_hat": float(e), "status": st, "eps_hat_input": e_in,
            "ci95_lo": float(ci[0]), "ci95_hi": float(ci[1]), "eps_sigma": float(es), "conservative": cons,
            "kA": ka, "too_thin": bool(too_thin)}


__all__ = ["Section7", "ScalingInputError", "material_sigmas", "k_table", "k_at", "run"]
