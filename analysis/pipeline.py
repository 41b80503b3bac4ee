"""``analyze`` end to end: session files → fits → Sections 7–8 → tables, figures, report.

Everything is computed in memory first and written only when every step has
succeeded, each file atomically (:mod:`stimuli.files`), so a failed run
leaves the previous outputs as they were.  Files written into ``out_dir``:

=========================  ==================================================================
``thresholds.csv``         ε̂ at ψ = 0.25, 0.5, 0.75 of every fit, status, 68 %/95 % intervals
``fits.csv``               parameters, deviance, bootstrap p, AIC per family, best, flags, reason
``table3.csv``             ε̂ at 0.25 in the layout of Table 3 (materials × scenes, AVG)
``observers.csv``          per participant: trials, yes and false-alarm rates, timeouts, RT
``observer_spread.csv``    spread of per-observer ε̂ at 0.25 per scene / condition, beside the pooled ε̂
``correlations.csv``       R of σ1–σ3 (as sd and variance) with ε̂ (Section 7)
``scaling.csv``            σ3, ε̂, εσ, conservative?, kA per material and illumination (Fig. 9)
``scaling.json``           the fitted s, for ``stimuli`` (:mod:`stimuli.scaling_file`)
``validation.csv``         εσ against measured ε̂ for validation samples (Figure 11)
``compression.csv``        mean response ± 2 SE of compression pairs (Figure 13)
``predicted.csv``          simulated observers' predicted ε̂ beside the fitted (:mod:`analysis.predictions`)
``*.png``, ``report.html`` the figures and one self-contained report
``analysis.log``           what was read, skipped and why
=========================  ==================================================================
"""
from __future__ import annotations

import dataclasses
import datetime
import logging
from dataclasses import dataclass, field
from pathlib import Path

from experiment import predictions_file
from stimuli.errors import UserError
from stimuli.files import atomic_write_bytes, atomic_write_text, file_sha256
from stimuli.scaling_file import Scaling, ScalingFileError, dumps

from analysis import data as D
from analysis import figures as F
from analysis import predictions as P
from analysis import report as H
from analysis import tables as T
from analysis.compression import compression_summary
from analysis.config import AnalysisConfig
from analysis.fit import MIN_LEVELS, MIN_TRIALS, thin_data, warm_up
from analysis.fitting import fit_all
from analysis.groups import build_groups
from analysis.observers import observer_spread, observer_summary
from analysis.parallel import run_jobs
from analysis.section7 import run as run_section7

log = logging.getLogger("analysis")

#: Every file name an analysis may write (besides curves_OBJECT.png).
OUTPUTS = ("thresholds.csv", "fits.csv", "table3.csv", "observers.csv", "observer_fits.csv", "observer_spread.csv",
           "correlations.csv", "scaling.csv", "scaling.json", "validation.csv", "compression.csv", "predicted.csv", "pooled.png",
           "thresholds.png", "scaling.png", "validation.png", "compression.png", "observers.png", "report.html",
           "analysis.log")


#: The columns of ``observer_spread.csv`` that the report shows beside the pooled threshold.
SPREAD_COLUMNS = ["level", "material", "object", "illumination", "pooled_eps25", "pooled_status", "pooled_ci95_lo",
                  "pooled_ci95_hi", "observers", "n_values", "median", "q25", "q75", "iqr", "sd", "n_below",
                  "n_above", "n_undefined"]


class AnalysisError(UserError):
    """A user error of ``analyze`` (bad inputs); the message says what and where."""


@dataclass
class Result:
    out_dir: Path | None          # None until written (:func:`compute` alone)
    dataset: D.Dataset
    records: list
    section7: object
    compression: list
    observers: list
    spread: list
    written: list = field(default_factory=list)
    notes: list = field(default_factory=list)
    predicted: list = field(default_factory=list)

    @property
    def report(self) -> Path:
        return self.out_dir / "report.html"

    def record(self, level, material="*", object="*", illumination="*", participant="*"):
        for r in self.records:
            g = r.group
            if (g.level, g.material, g.object, g.illumination, g.participant) == (level, material, object,
                                                                                   illumination, participant):
                return r
        raise KeyError((level, material, object, illumination, participant))


def observer_kinds(participants: dict) -> dict[str, list[str]]:
    """Participants by kind: ``"human"`` or the simulated model (``simulated:weibull``, ...).

    The kind is the ``observer`` column of their session files; a simulated observer
    is one whose column starts with ``simulated``.
    """
    kinds: dict[str, list[str]] = {}
    for p, info in sorted(participants.items()):
        obs = str(info.get("observer", "") or "")
        kinds.setdefault(obs if obs.startswith("simulated") else "human", []).append(p)
    return kinds


def _version():
    try:
        from importlib.metadata import version
        return version("btf-reduction-lab")
    except Exception:  # noqa: BLE001
        return ""


def analyze(paths, out_dir, cfg: AnalysisConfig | None = None, manifest=None, skip_bad: bool = False,
            saved_scaling: Scaling | None = None, progress: bool = False, figures: bool = True) -> Result:
    """Run the whole analysis and write its outputs into ``out_dir``; see the module docstring.

    Raises :class:`analysis.data.DataError` or :class:`AnalysisError` (nothing written) on bad inputs.
    """
    cfg = cfg or AnalysisConfig()
    # matplotlib is imported while the fits run, so that the figures' workers find it loaded
    res = compute(paths, cfg, manifest, skip_bad, saved_scaling, progress, meanwhile=F.load if figures else None)
    res.out_dir = Path(out_dir)
    return _write(res, cfg, paths, saved_scaling, figures)


def _read(job):
    """What the session files give before any fit: (dataset, groups, compression pairs, model predictions,
    the predictions files read) by :func:`analysis.data.load`, :func:`analysis.groups.build_groups`,
    :func:`analysis.compression.compression_summary` and :mod:`experiment.predictions_file`; ``job`` is
    (paths, manifest, skip_bad, cfg)."""
    paths, manifest, skip_bad, cfg = job
    ds = D.load(paths, manifest, skip_bad, cfg.timeouts)
    pred, files = {}, predictions_file.find([rep.path for rep in ds.files])
    for f in files:
        try:
            pred.update(predictions_file.read(f))
        except predictions_file.PredictionsFileError as e:
            raise AnalysisError(str(e)) from None
    return (ds, build_groups(ds.trials, cfg.scaling_object, cfg.observer_fits), compression_summary(ds.trials),
            pred, files)


def compute(paths, cfg: AnalysisConfig | None = None, manifest=None, skip_bad: bool = False,
            saved_scaling: Scaling | None = None, progress: bool = False, meanwhile=None) -> Result:
    """Everything ``analyze`` computes, in memory: validated trials, fits, Sections 7–8, summaries.

    Nothing is written; :func:`table_rows` gives the tables ``analyze`` writes as CSV.
    ``meanwhile``: called while worker processes fit, if they do (:func:`analysis.fitting.fit_all`).
    Raises :class:`analysis.data.DataError` or :class:`AnalysisError` on bad inputs.
    """
    cfg = cfg or AnalysisConfig()
    notes: list[str] = []

    def note(msg, level=logging.INFO):
        notes.append(msg)
        log.log(level, msg)

    # With workers, the files are read and grouped in a forked process while this one loads the fitter (the
    # compiled kernels, SciPy's optimiser), which the fits' workers then inherit, instead of one after the other.
    workers = cfg.n_workers
    ds, groups, comp, pred, pred_files = run_jobs(_read, [(paths, manifest, skip_bad, cfg)], 1, workers > 1,
                                                  meanwhile=warm_up)[0]
    for rep in ds.skipped:
        note(f"skipped bad file {rep.path}:\n  " + rep.message().replace("\n", "\n  "), logging.WARNING)
    for path, why in ds.empty:
        note(f"left out {path}: no trials ({why}: a session stopped before its first answer)", logging.WARNING)
    t = ds.trials
    note(f"read {len(ds.files)} session file(s): {len(t)} trials of {len(ds.participants)} participant(s); "
         f"manifest {ds.manifest_path}")
    kinds = observer_kinds(ds.participants)
    if len(kinds) > 1:
        note("these sessions mix real and simulated observers; every fit pools them: "
             + "; ".join(f"{k}: {', '.join(ps)}" for k, ps in kinds.items()), logging.WARNING)
    n_prac = int((t.trial_type == "practice").sum())
    if n_prac:
        note(f"left out {n_prac} practice trial(s)")
    n_to = int(t.timed_out.sum())
    if n_to:
        note(f"{n_to} timed-out trial(s) counted as " + ("'no'" if cfg.timeouts == "no" else "missing"))

    if not groups and not comp:
        raise AnalysisError("no reduction, catch or compression trials in the session files")
    n_main = sum(1 for g in groups if not g.level.startswith("observer"))
    note(f"fitting {n_main} psychometric function(s) with {cfg.n_boot} bootstrap refits each"
         + (f", and {len(groups) - n_main} per-observer fit(s)" if len(groups) > n_main else ""))
    records = fit_all(groups, cfg, progress=progress, meanwhile=meanwhile)
    for r in records:
        if r.group.level.startswith("observer"):
            continue
        if not r.ok:
            note(f"no fit for {r.group.label}: {r.reason}", logging.WARNING)
        elif r.too_thin:
            note(f"fit of {r.group.label} is too thin ({thin_data(r.group.x, r.group.n)}): reported with the flag, "
                 f"not used for s; flagged: {' '.join(r.flags)}", logging.WARNING)
        elif r.flags:
            note(f"fit of {r.group.label} flagged: {' '.join(r.flags)}")
    n_obs_nofit = sum(1 for r in records if r.group.level.startswith("observer") and not r.ok)
    if n_obs_nofit:
        note(f"{n_obs_nofit} per-observer fit(s) without a fit (all 'no', all 'yes' or too few levels)")
    n_obs_thin = sum(1 for r in records if r.group.level.startswith("observer") and r.ok and r.too_thin)
    if n_obs_thin:
        note(f"{n_obs_thin} per-observer fit(s) too thin (fewer than {MIN_LEVELS} levels or {MIN_TRIALS} trials): "
             "in observer_fits.csv with the flag")

    sha = file_sha256(ds.manifest_path)
    try:
        sec = run_section7(records, ds.manifest, cfg, saved_scaling, sha, _version())
    except ValueError as e:
        raise AnalysisError(str(e)) from None
    for n_ in sec.notes:
        note(n_, logging.WARNING)
    obs = observer_summary(t, ds.participants)
    spread = observer_spread(records)
    for f in pred_files:
        note(f"model predictions read from {f}")
    pred_rows = P.compare(records, pred, ds.manifest, sec.scaling) if pred else []

    return Result(None, ds, records, sec, comp, obs, spread, notes=notes, predicted=pred_rows)


def table_rows(res: Result, cfg: AnalysisConfig) -> dict[str, tuple[list, list | None]]:
    """The tables of an analysis as ``{file name: (rows, columns)}``, rows as dicts.

    What ``analyze`` writes as CSV (columns None: those of the rows, in order), and
    what :func:`analysis.notebook.analysis_frames` returns as DataFrames.
    """
    sec, records = res.section7, res.records
    fams = tuple(dict.fromkeys(((cfg.family,) if cfg.family != "best" else ()) + tuple(cfg.families)))
    main_recs = [r for r in records if not r.group.level.startswith("observer")]
    obs_recs = [r for r in records if r.group.level.startswith("observer")]
    out = {"thresholds.csv": (T.threshold_rows(main_recs), None),
           "fits.csv": (T.fit_rows(main_recs, fams), None),
           "table3.csv": (T.table3_rows(main_recs, cfg.scaling_object), None),
           "observers.csv": (res.observers, None)}
    if obs_recs:
        out["observer_fits.csv"] = (T.fit_rows(obs_recs, fams), None)
        out["observer_spread.csv"] = (res.spread, None)
    if sec.scaling is not None or sec.rows:
        out["correlations.csv"] = (sec.correlations, ["metric", "units", "samples", "R", "n", "best", "used_for_s"])
        out["scaling.csv"] = (sec.rows, None)
    if sec.validation:
        out["validation.csv"] = (sec.validation, None)
    if res.compression:
        out["compression.csv"] = (res.compression, None)
    if res.predicted:
        out["predicted.csv"] = (res.predicted, None)
    return out


def _write(res: Result, cfg: AnalysisConfig, paths, saved_scaling, figures: bool) -> Result:
    """Tables, scaling.json, figures, report and log of ``res`` into ``res.out_dir``, each atomically."""
    out_dir, sec, comp = res.out_dir, res.section7, res.compression
    main_recs = [r for r in res.records if not r.group.level.startswith("observer")]
    obs_recs = [r for r in res.records if r.group.level.startswith("observer")]
    files: dict[str, bytes | str] = {name: T.to_csv(rows, cols) for name, (rows, cols) in table_rows(res, cfg).items()}
    if sec.scaling is not None and saved_scaling is None:
        try:
            files["scaling.json"] = dumps(dataclasses.replace(sec.scaling, extra={
                **sec.scaling.extra, "created": datetime.datetime.now().isoformat(timespec="seconds")}))
        except ScalingFileError as e:             # e.g. no illumination has an s: nothing for stimuli to use
            msg = f"scaling.json not written: {e}"
            res.notes.append(msg)
            log.warning(msg)
    figs: list[tuple[str, str, bytes]] = []
    if figures:
        figs = _figures(main_recs, obs_recs, sec, comp, cfg)
        for name, _, png in figs:
            files[name] = png
    files["report.html"] = _report(res, cfg, figs, main_recs)
    files["analysis.log"] = _logtext(res, cfg, paths)

    out_dir.mkdir(parents=True, exist_ok=True)
    for name, content in files.items():
        p = out_dir / name
        if isinstance(content, bytes):
            atomic_write_bytes(p, content)
        else:
            atomic_write_text(p, content)
        res.written.append(p)
    # outputs of an earlier run that this one does not produce would contradict it
    for p in sorted(out_dir.iterdir()):
        if p.name not in files and (p.name in OUTPUTS or (p.name.startswith("curves_") and p.suffix == ".png")):
            p.unlink()
            log.info(f"removed {p} of an earlier run (not produced by this one)")
    return res


def _figures(main_recs, obs_recs, sec, comp, cfg):
    """``[(file name, caption, PNG bytes)]`` of every figure; drawn in worker processes where there are
    several figures and workers (:func:`analysis.parallel.run_jobs`), each figure alone, heaviest first."""
    jobs = []        # (name, caption, cost: its drawing time as timed, in 0.1 s, figure function, arguments)
    objects = sorted({r.group.object for r in main_recs if r.group.level == "condition"},
                     key=lambda o: (o != cfg.scaling_object, o))
    pooled = {r.group.material: r for r in main_recs if r.group.level == "material"}
    for o in objects:
        on = pooled if o == cfg.scaling_object else None
        n = sum(1 for r in main_recs if r.group.level == "condition" and r.group.object == o) + len(on or ())
        jobs.append((f"curves_{_safe(o)}.png", f"Psychometric functions on the {o} per material (Figure 8)",
                     5 + n / 4, F.fig_conditions, (main_recs, o, on)))
    if any(r.group.level == "scene" for r in main_recs):
        jobs.append(("pooled.png", "Psychometric functions pooled over materials (Figure 7)", 3.5,
                     F.fig_pooled, (main_recs, cfg.scaling_object)))
    if objects:
        jobs.append(("thresholds.png", "Thresholds ε̂ at ψ = 0.25 per material and scene (Table 3)", 3.5,
                     F.fig_thresholds, (main_recs, T.scene_order(main_recs, cfg.scaling_object))))
    if sec.rows:
        s = sec.scaling.s if sec.scaling is not None else {}
        fit_rows = [r for r in sec.rows if r["role"] != "validation"]
        val_rows = [r for r in sec.rows if r["role"] == "validation"]
        eps_max = F.tested_max(r for r in main_recs if r.group.level == "condition")
        if fit_rows:
            jobs.append(("scaling.png", "Measured ε̂ beside εσ = s·σ3 for the scaling samples (Figure 9)", 8,
                         F.fig_scaling, (fit_rows, s, "Scaling samples: measured ε̂ and εσ", eps_max)))
        if val_rows:
            jobs.append(("validation.png", "Measured ε̂ beside predicted εσ for the validation samples (Figure 11)",
                         8, F.fig_scaling, (val_rows, s, "Validation samples: measured ε̂ and predicted εσ",
                                            eps_max)))
    if comp:
        jobs.append(("compression.png", "Compression pairs: mean response ± 2 SE (Figure 13)", 3,
                     F.fig_compression, (comp,)))
    if any(r.group.level == "observer-scene" for r in obs_recs):
        jobs.append(("observers.png", "Per-observer thresholds pooled over materials", 2, F.fig_observers,
                     (obs_recs,)))
    workers = cfg.n_workers
    pngs = run_jobs(_draw, [(fn, args) for *_, fn, args in jobs], workers, workers > 1 and len(jobs) > 1,
                    costs=[c for _, _, c, _, _ in jobs])
    return [(name, cap, png) for (name, cap, *_), png in zip(jobs, pngs)]


def _draw(job) -> bytes:
    """One figure's PNG: ``job`` is (figure function, its arguments)."""
    fn, args = job
    return fn(*args)


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in name)


def _report(res: Result, cfg, figs, main_recs) -> str:
    ds, sec = res.dataset, res.section7
    t = ds.trials
    fig = {name: (cap, png) for name, cap, png in figs}
    S = []
    kinds = observer_kinds(ds.participants)
    S.append(("Inputs", [
        H.para(f"{len(ds.files)} session file(s), {len(ds.participants)} participant(s), {len(t)} trials; "
               f"manifest {ds.manifest_path} (SHA-256 {file_sha256(ds.manifest_path)[:16]}…)."),
        H.para("Observers: " + "; ".join(f"{k} ({len(ps)}): {', '.join(ps)}" for k, ps in kinds.items())
               + (". WARNING: real and simulated observers are mixed, and every fit pools them."
                  if len(kinds) > 1 else ".")),
        H.para(f"Fits: family {cfg.family} (families compared by AIC: {', '.join(cfg.families)}), "
               f"{cfg.n_boot} parametric-bootstrap refits, seed {cfg.seed}; timeouts count as "
               f"{'no' if cfg.timeouts == 'no' else 'missing'}."),
        H.table([{"file": str(r.path), "problems": r.message()} for r in ds.skipped]) if ds.skipped else
        H.para("No file was skipped."),
        H.para("Sessions and their design (constant: every stimulus once, the paper's; adaptive: QUEST+ chose "
               "each main trial's ε from the observer's answers so far, see the README, 'Adaptive design'):"),
        H.table(T.session_rows(ds.files), ["participant", "session", "design", "trials", "file"]),
        H.pre("\n".join(res.notes))]))
    seqs = T.eps_sequence_rows(t)
    if seqs:
        S.append(("Adaptive sessions: the ε chosen per condition", [
            H.para("Per condition and observer, the ε of the main trials in the order shown (over sessions); "
                   "the fits above pool them like any other trials."),
            H.table(seqs, ["material", "object", "illumination", "participant", "n", "levels", "eps_sequence"])]))
    t3 = T.table3_rows(main_recs, cfg.scaling_object)
    cols = ["material"] + [c for c in (t3[0] if t3 else {}) if c != "material" and not c.endswith((" status",
                                                                                                   " too_thin"))]
    t3f = [{c: _thr_cell(r, c) for c in cols} for r in t3]
    S.append(("Thresholds ε̂ at ψ = 0.25 (Table 3)", [
        H.para("b: below the tested range (γ ≥ 0.25, printed 0 as in the paper); e: extrapolated beyond the largest "
               f"tested ε; a: above (ψ never reaches 0.25); –: no fit; t: too thin (fewer than {MIN_LEVELS} levels "
               f"or {MIN_TRIALS} trials): shown, but not used for s."),
        H.table(t3f, cols)] + ([H.image(fig["thresholds.png"][1], fig["thresholds.png"][0])]
                              if "thresholds.png" in fig else [])))
    if res.spread:
        # how far observers differ, beside the threshold their trials are pooled into (issue 15 item 4)
        S[-1][1].append(H.para("Pooled ε̂ at ψ = 0.25 beside the between-observer spread of the per-observer fits "
                               "of the same trials (median, quartiles, IQR and sd of the observers' ε̂; 'below' "
                               "counts as 0, 'above' and undefined are left out and counted)."))
        S[-1][1].append(H.table(res.spread, SPREAD_COLUMNS))
    thr = [r for r in T.threshold_rows(main_recs) if r["level"] in ("scene", "material") or r["p"] == 0.25]
    S.append(("Thresholds with 68 % and 95 % bootstrap intervals", [H.table(thr, [
        "level", "material", "object", "illumination", "family", "p", "eps", "status", "ci68_lo", "ci68_hi",
        "ci95_lo", "ci95_hi", "frac_below", "frac_extrapolated", "too_thin", "reason"])]))
    figs_curves = [H.image(png, cap) for name, (cap, png) in fig.items() if name.startswith("curves_")
                   or name == "pooled.png"]
    fams = tuple(cfg.families)
    S.append(("Psychometric functions", figs_curves + [H.table(T.fit_rows(main_recs, fams), [
        "level", "material", "object", "illumination", "family", "alpha", "beta", "gamma", "lambda", "deviance",
        "p_deviance", "best_family"] + [f"aic_{f}" for f in fams] + ["n_trials", "too_thin", "flags", "reason"])]))
    if sec is not None and sec.rows:
        frag = [H.para(f"Scaling object {sec.object}; σ used as {'standard deviation √σ (L*)' if (sec.scaling and sec.scaling.metric_units == 'sd') else 'variance (L*²)'}; "
                       f"cap {cfg.cap}; leave out: {', '.join(cfg.leave_out) or 'none'}; "
                       f"validation samples: {', '.join(cfg.validation) or 'none'}. kA is interpolated in ε between "
                       "the manifest's k at the tested levels.")]
        if sec.scaling is not None:
            deg = sec.scaling.degenerate
            if deg:
                frag.append(H.para("Degenerate s (marked in scaling.json; `stimuli compress` refuses it unless "
                                   "--accept-degenerate): " + "; ".join(f"{k}: {v}" for k, v in deg.items())))
            frag.append(H.table([{"illumination": k, "s": v, "degenerate": deg.get(k, "")}
                                 for k, v in sec.scaling.s.items()]))
        frag.append(H.table(sec.correlations, ["metric", "units", "samples", "R", "n", "best", "used_for_s"]))
        frag.append(H.table(sec.rows, ["material", "role", "illumination", "sigma3", "sigma3_sd", "s", "eps_hat",
                                       "status", "too_thin", "eps_hat_input", "ci95_lo", "ci95_hi", "eps_sigma",
                                       "conservative", "kA"]))
        for name in ("scaling.png", "validation.png"):
            if name in fig:
                frag.append(H.image(fig[name][1], fig[name][0]))
        if sec.validation:
            frag.append(H.table(sec.validation, ["sample", "illumination", "s", "eps_sigma", "eps_hat", "status",
                                                 "conservative", "margin"]))
        S.append(("Scaling (Section 7) and validation (Section 8)", frag))
    if res.predicted:
        n_in = sum(1 for r in res.predicted if r["inside_ci95"])
        S.append(("Model predictions beside the fits", [
            H.para(f"The simulated observers' model predicts ε̂ at ψ = 0.25 per condition; {n_in} of "
                   f"{len(res.predicted)} predictions lie inside the fitted 95 % interval. εσ = min(s·σ3, cap) "
                   f"is what the variance metric predicts with this run's scaling. Pearson r over the "
                   f"conditions: fitted vs model {H.fmt(P.correlation(res.predicted, 'fitted', 'predicted'))}, "
                   f"fitted vs εσ {H.fmt(P.correlation(res.predicted, 'fitted', 'eps_sigma'))}, model vs εσ "
                   f"{H.fmt(P.correlation(res.predicted, 'predicted', 'eps_sigma'))}."),
            H.table(res.predicted, ["material", "object", "illumination", "model", "predicted", "fitted",
                                    "fitted_status", "difference", "ci95_lo", "ci95_hi", "inside_ci95",
                                    "eps_sigma"])]))
    if res.compression:
        frag = [H.table(res.compression)]
        if "compression.png" in fig:
            frag.append(H.image(fig["compression.png"][1], fig["compression.png"][0]))
        S.append(("Compression pairs (Figure 13)", frag))
    frag = [H.table(res.observers)]
    if res.spread:
        frag.append(H.table(res.spread))
    if "observers.png" in fig:
        frag.append(H.image(fig["observers.png"][1], fig["observers.png"][0]))
    S.append(("Observers: response times, timeouts, spread", frag))
    return H.render("BTF data reduction: analysis of the psychophysical experiment", S)


def _thr_cell(row, col):
    v = row.get(col)
    st = row.get(f"{col} status")
    if st is None or col == "material":
        return v
    mark = {"below": " b", "extrapolated": " e", "above": " a", "undefined": " –"}.get(st, "")
    thin = " t" if row.get(f"{col} too_thin") else ""
    if st in ("above", "undefined"):
        return (mark + thin).strip()
    return f"{H.fmt(v, 3)}{mark}{thin}"


def _logtext(res: Result, cfg, paths) -> str:
    lines = [f"analyze {datetime.datetime.now().isoformat(timespec='seconds')}",
             f"files given: {len(paths)}", f"config: {cfg}", ""]
    lines += res.notes
    return "\n".join(lines) + "\n"


__all__ = ["AnalysisError", "Result", "analyze", "SPREAD_COLUMNS"]
