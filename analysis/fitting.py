"""Fit every group: all families, the reported one bootstrapped, in parallel over groups.

One job per :class:`analysis.groups.Group`:

1. :func:`analysis.fit.compare_families` fits each configured family
   (the paper "tested several distributions (Weibull, Gumbel, sigmoid)") and
   names the best by AIC;
2. the reported family (``family`` of the config, or the best) gives ε̂ at
   ψ = 0.25 (equation 5), 0.5 and 0.75;
3. :func:`analysis.bootstrap.bootstrap` with ``n_boot`` refits gives their
   68 % and 95 % percentile intervals and the deviance p-value.  Observer
   groups get point estimates only (their spread across observers is the
   measure of interest, :mod:`analysis.observers`).

The flags of the reported fit travel with the record, ``too_thin``
(:func:`analysis.fit.thin_data`) among them: a thin group is fitted and
bootstrapped like any other, the tables and the report mark it, and
:mod:`analysis.section7` keeps it out of s.

Each job draws its bootstrap stream from ``SeedSequence([seed, crc32(key)])``,
so results do not depend on the number of workers or the order of jobs.
Jobs run in a process pool (one per core by default, :func:`analysis.parallel.run_jobs`,
the bootstraps first) when there are enough of them to pay for it; a tqdm bar shows
progress on a terminal.
"""
from __future__ import annotations

import time
import zlib
from dataclasses import dataclass, field

import numpy as np

from analysis.bootstrap import COVERAGES, LEVELS, bootstrap
from analysis.config import AnalysisConfig
from analysis.groups import Group
from analysis.fit import compare_families, warm_up
from analysis.parallel import run_jobs
from stimuli.progress import bar as progress_bar

_NAN = float("nan")
#: A process pool pays once the jobs hold this many bootstrap refits (or this many jobs, /100).
PARALLEL_MIN_REFITS = 20000


@dataclass
class FitRecord:
    """The outcome of one group's fits, as plain numbers (picklable, tabulable)."""

    group: Group
    family: str
    alpha: float = _NAN
    beta: float = _NAN
    gamma: float = _NAN
    lam: float = _NAN
    loglik: float = _NAN
    deviance: float = _NAN
    p_deviance: float = _NAN
    aic: dict = field(default_factory=dict)        # family → AIC (inf without a fit)
    best_family: str = ""
    flags: tuple = ()
    reason: str | None = None
    thresholds: dict = field(default_factory=dict)  # p → dict(value, status, ci68, ci95, frac_below, ...)
    n_boot: int = 0
    n_not_converged: int = 0
    seconds: float = 0.0

    @property
    def ok(self) -> bool:
        return self.reason is None

    @property
    def too_thin(self) -> bool:
        """Fitted on too little data (:func:`analysis.fit.thin_data`): reported with the flag, never used for s."""
        return "too_thin" in self.flags

    def threshold(self, p: float = 0.25) -> dict:
        return self.thresholds.get(p, {"value": _NAN, "status": "undefined", "ci68": (_NAN, _NAN),
                                       "ci95": (_NAN, _NAN), "frac_below": _NAN, "frac_above": _NAN,
                                       "frac_extrapolated": _NAN})

    @property
    def n_trials(self) -> int:
        return int(np.sum(self.group.n))

    @property
    def n_yes(self) -> int:
        return int(np.sum(self.group.k))


def _seed(cfg_seed: int, key: str) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([cfg_seed, zlib.crc32(key.encode())]))


def fit_group(group: Group, cfg: AnalysisConfig, n_boot: int | None = None) -> FitRecord:
    """Fit one group as the module docstring says; ``n_boot`` overrides the config (0: no bootstrap)."""
    t0 = time.perf_counter()
    fams = tuple(cfg.families)
    if cfg.family != "best" and cfg.family not in fams:
        fams = (cfg.family,) + fams
    cmp = compare_families(group.x, group.k, group.n, families=fams)
    fam = cmp.best if cfg.family == "best" and cmp.best else (cfg.family if cfg.family != "best" else fams[0])
    f = cmp.fits[fam]
    rec = FitRecord(group, fam, aic=dict(cmp.scores), best_family=cmp.best, flags=f.flags, reason=f.reason)
    if not f.ok:
        rec.seconds = time.perf_counter() - t0
        return rec
    rec.alpha, rec.beta, rec.gamma, rec.lam = f.alpha, f.beta, f.gamma, f.lam
    rec.loglik, rec.deviance = f.loglik, f.deviance
    nb = cfg.n_boot if n_boot is None else n_boot
    if nb > 0:
        obs = None if group.obs_k is None else (group.obs_k, group.obs_n)
        bs = bootstrap(f, nb, seed=_seed(cfg.seed, group.key), levels=LEVELS, coverages=COVERAGES, observers=obs)
        rec.p_deviance = bs.p_deviance
        rec.n_boot, rec.n_not_converged = nb, bs.n_not_converged
        for p, t in bs.thresholds.items():
            rec.thresholds[p] = {"value": t.value, "status": t.status, "ci68": t.ci68, "ci95": t.ci95,
                                 "frac_below": t.frac_below, "frac_above": t.frac_above,
                                 "frac_extrapolated": t.frac_extrapolated}
    else:
        for p in LEVELS:
            t = f.threshold(p)
            rec.thresholds[p] = {"value": t.value, "status": t.status, "ci68": (_NAN, _NAN), "ci95": (_NAN, _NAN),
                                 "frac_below": _NAN, "frac_above": _NAN, "frac_extrapolated": _NAN}
    rec.seconds = time.perf_counter() - t0
    return rec


def _job(args):
    group, cfg, n_boot = args
    return fit_group(group, cfg, n_boot)


def _cost(job) -> float:
    """A job's share of the work, for the order the pool starts them in: a bootstrap's refits, or one fit."""
    group, cfg, n_boot = job
    nb = cfg.n_boot if n_boot is None else n_boot
    return (max(nb, 0) + 1) * max(len(group.x), 1)


def fit_all(groups, cfg: AnalysisConfig, progress: bool = True, meanwhile=None) -> list[FitRecord]:
    """Fit every group (observer groups without bootstrap), in parallel when it pays; same order as ``groups``.

    ``meanwhile``: called in this process while the workers fit (:func:`analysis.parallel.run_jobs`)."""
    jobs = [(g, cfg, 0 if g.level.startswith("observer") else None) for g in groups]
    workers = cfg.n_workers
    heavy = sum(1 for _, _, nb in jobs if nb is None) * max(cfg.n_boot, 1)
    parallel = workers > 1 and len(jobs) >= 4 and (heavy >= PARALLEL_MIN_REFITS
                                                    or len(jobs) >= PARALLEL_MIN_REFITS // 100)
    if parallel:
        warm_up()                     # loaded once here, not once per forked worker
    bar = progress_bar(total=len(jobs), desc="fits + bootstrap", unit="fit", disable=not progress, leave=False)
    try:
        return run_jobs(_job, jobs, workers, parallel, bar, costs=[_cost(j) for j in jobs], meanwhile=meanwhile)
    finally:
        bar.close()


__all__ = ["FitRecord", "fit_group", "fit_all"]
