"""Benchmark: the paper's constant design (240 trials per observer) against the adaptive one (QUEST+) at 60, 120, 240.

Issue 17 asks whether QUEST+ over a denser ε grid reaches the constant design's
precision of ε̂25 with at most half the observer's trials.  One condition at a
time is simulated (the conditions of the experiment are independent: each has its
own posterior per observer and its own pooled fit), with the project's parts
unchanged:

* the constant design: the paper's six ε (config/default.toml, 3 … 18) once per
  observer, i.e. 240 / 40 = 6 trials per observer and condition;
* the adaptive design: ``T / 40`` trials per observer and condition (``T`` = 60,
  120, 240; a remainder is one more trial for that share of the conditions, here a
  coin per observer), each ε chosen by QUEST+ over the adaptive grid
  (config/adaptive.toml, 14 levels from 1 to 22) from that observer's answers so far, with the
  posterior grid, target and prior of ``[adaptive]`` in config/experiment.toml
  (:class:`experiment.adaptive.BatchPosterior`, which tests hold equal to PyPI
  ``questplus`` and to a brute-force reference); the observers of a study run one after
  another, as a lab's participants do, so that with the ``"pooled"`` prior each starts from
  the answers of those before it (``--target``, ``--prior``, ``--prior-weight`` override the
  config: ``--target entropy --prior uniform`` is the first version's rule);
* both designs add ``catch_per_condition`` catch trials (ε = 0) per observer and
  condition, from config/experiment.toml, whatever its value; in the adaptive design
  they fall at random places among the condition's trials and update its posterior;
* the observers: 11 per study, Weibull ψ (equations 3–4) with β, γ, λ and the
  α spread of ``[simulate]``, α set so that the median observer's ε̂25 lies near
  the floor of the grid, mid-range and near its top (``--targets``, default 2, 10,
  18); and the image observer (config/observer.toml) on the adaptive config's
  stimuli (``out/adaptive/manifest.csv``, made by ``make stimuli
  CONFIG=config/adaptive.toml``; without them that population is skipped and said
  so), one condition drawn per study, its truth the population's predicted ε̂25;
* the fit: :func:`analysis.fitting.fit_group` on the condition's counts pooled over
  the 11 observers, with each observer's counts for the bootstrap's between-observer
  correlation (Weibull, ``--boot`` parametric-bootstrap refits), as ``analyze``.

Printed per population and design: trials per observer (over the 40 conditions,
catch trials included), fits, bias and RMSE of ε̂25 against the truth, the median
absolute error (``med|e|``: RMSE is ruled by the few fits extrapolated far beyond the
tested range), the median width of the 95 % interval and its coverage with the Monte Carlo SE √(p(1−p)/n),
for the Weibull populations also the coverage of the population's *average* ψ's ε̂25
(``cov95m``, :func:`mixture_eps25`, 4 % below the median observer's: what a pooled fit
estimates), the RMSE and med|e| relative to the constant design's (the baseline, same
studies, same observers), the time of simulating and fitting and the traced peak memory of the
simulation (the posteriors), also as ratios to the baseline's.  The last lines say, per population, the fewest adaptive
trials whose RMSE (and med|e|) is at most the constant design's.

    .venv/bin/python bench/design.py [--studies 500] [--boot 1000] [--workers 2] [--quick] [--seed 0]
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, ".."))

from analysis.config import AnalysisConfig  # noqa: E402
from analysis.fitting import fit_group  # noqa: E402
from analysis.groups import ALL, Group  # noqa: E402
from analysis.simstudy import coverage, observer_alphas  # noqa: E402
from benchlib import measure  # noqa: E402
from experiment.adaptive import PRIORS, TARGETS, BatchPosterior, ParamGrid  # noqa: E402
from experiment.config import load_experiment_config  # noqa: E402
from experiment.psychometric import psi, threshold  # noqa: E402
from stimuli.config import load_config  # noqa: E402

CONDITIONS = 40                  # 8 materials x 5 scenes, the paper's
ROOT = os.path.join(HERE, "..")


def weibull_tables(alpha, beta, gamma, lam, levels, observers, studies, spread, rng):
    """P(yes) per (study, observer) at ε = 0 (catch) and each level: shape (studies, observers, 1 + L)."""
    a = np.stack([observer_alphas(alpha, observers, spread, rng) for _ in range(studies)])
    x = np.concatenate([[0.0], levels])
    return psi(x[None, None, :], a[..., None], beta, gamma, lam)


def image_tables(levels, observers, studies, rng, manifest, experiment_config=None):
    """The image observer on the adaptive stimuli of ``manifest``: (tables, truths) or (None, why)."""
    from experiment.observers.image import ImageObserverModel, load_observer_config
    from stimuli.manifest import read_manifest
    ex = load_experiment_config(experiment_config)
    if not os.path.isfile(manifest):
        return None, f"no {os.path.relpath(manifest, ROOT)} (make stimuli CONFIG=config/adaptive.toml)"
    rows = read_manifest(manifest)
    ocfg = load_observer_config(ex.resolve(ex.simulate.observer_config), display=ex.display)
    model = ImageObserverModel(ocfg, manifest, rows, jobs=1)
    pred = model.predicted_thresholds()
    by_cond = {}
    for r in rows:
        by_cond.setdefault((r["material"], r["object"], r["illumination"]), {})[float(r["eps"])] = r
    conds = sorted(c for c in by_cond if all(e in by_cond[c] for e in levels) and pred.get(c, (None, ""))[1] == "ok")
    if not conds:
        return None, f"{manifest}: no condition holds every level {levels.tolist()} with a predicted eps25"
    tables, truths = np.empty((studies, observers, 1 + len(levels))), np.empty(studies)
    for s in range(studies):
        c = conds[int(rng.integers(len(conds)))]
        truths[s] = pred[c][0]
        ref = dict(by_cond[c][levels[0]], pair_kind="identical")
        for k, obs in enumerate(model.draw_observers(observers, rng)):
            tables[s, k] = [obs.p_yes(ref)] + [obs.p_yes(by_cond[c][e]) for e in levels]
    return tables, truths


def constant_counts(p, cols, catch, rng):
    """Each observer's (k, n) per study over ε = 0 and the grid, shape (studies, observers, 1 + L): each
    column of ``cols`` once per observer."""
    S, O, W = p.shape
    k, n = np.zeros((S, O, W)), np.zeros((S, O, W))
    k[:, :, cols] = rng.random((S, O, len(cols))) < p[:, :, cols]
    n[:, :, cols] = 1
    if catch:
        k[:, :, 0] = (rng.random((S, O, catch)) < p[:, :, :1]).sum(axis=2)
        n[:, :, 0] = catch
    return k, n


def trial_kinds(n_main, catch: int, rng) -> np.ndarray:
    """Each study's trials of one condition in a random order: ``(S, length)``, 1 a main trial, 0 a catch
    trial, -1 none (a study with fewer main trials than the longest)."""
    length = int(n_main.max()) + catch
    kinds = np.full((len(n_main), length), -1)
    for i in range(len(n_main)):
        seq = np.array([1] * int(n_main[i]) + [0] * catch)
        kinds[i, :len(seq)] = seq[rng.permutation(len(seq))]
    return kinds


def trial_steps(kinds):
    """``(kind, studies)`` per trial position of :func:`trial_kinds`' ``kinds``: its main trials (kind 1)
    first, then its catch trials (0), each the studies that have one there."""
    for step in range(kinds.shape[1]):
        for kind in (1, 0):
            who = np.flatnonzero(kinds[:, step] == kind)
            if who.size:
                yield kind, who


def adaptive_counts(p, levels, grid, trials, catch, rng, target="threshold", prior="pooled", weight=1.0):
    """Each observer's (k, n) per study, as :func:`constant_counts`: the trials of the condition placed by
    QUEST+ (one posterior each).

    The observers of a study run one after another, as the runner's participants do: with the
    ``"pooled"`` prior observer j's posterior starts at the likelihood of observers 1 … j−1's
    answers (raised to ``weight``), as :func:`experiment.run.pooled_prior` and
    :func:`experiment.adaptive.log_prior_from_counts` make it; ``target`` is
    :data:`experiment.adaptive.TARGETS`.  All studies at once (one posterior a study)."""
    S, O, W = p.shape
    base, extra = divmod(trials, CONDITIONS)
    post = BatchPosterior(S, levels, grid, target=target)
    logL = np.log(post.L)                               # (outcome, 1 + level, grid point)
    acc = np.zeros((S, grid.size))                      # log likelihood of the observers before
    everyone = np.arange(S)
    k, n = np.zeros((S, O, W)), np.zeros((S, O, W))
    for j in range(O):
        post.reset(everyone, weight * acc if prior == "pooled" else None)
        n_main = base + (rng.random(S) < extra / CONDITIONS)
        for kind, who in trial_steps(trial_kinds(n_main, catch, rng)):
            if kind == 1:
                eps = post.next_eps(who)
                col = 1 + np.searchsorted(levels, eps)
            else:
                eps, col = np.zeros(who.size), np.zeros(who.size, int)
            yes = rng.random(who.size) < p[who, j, col]
            post.update(who, eps, yes)
            acc[who] += logL[np.where(yes, 0, 1), col]
            np.add.at(k, (who, j, col), yes)
            np.add.at(n, (who, j, col), 1)
    return k, n


def _fit_one(job):
    x, k, n, n_boot, seed = job                          # k, n: each observer's counts (observers, 1 + L)
    cfg = AnalysisConfig(n_boot=n_boot, family="weibull", families=("weibull",), workers=1, seed=seed)
    keep = n.sum(axis=0) > 0
    # as analyze fits a condition: the pooled counts, and each observer's for the bootstrap's
    # between-observer correlation (analysis.groups.Group.obs_k)
    ok, on = k[:, keep], n[:, keep]
    rec = fit_group(Group("condition", "sim", "sim", "sim", ALL, x[keep], ok.sum(axis=0), on.sum(axis=0),
                          obs_k=ok, obs_n=on), cfg)
    if not rec.ok:
        return None
    t = rec.threshold(0.25)
    return t["value"], t["ci95"][0], t["ci95"][1]


def fit_all(x, K, N, n_boot, seed, workers):
    jobs = [(x, K[s], N[s], n_boot, seed + s) for s in range(len(K))]
    if workers > 1:
        with ProcessPoolExecutor(workers) as pool:
            return list(pool.map(_fit_one, jobs, chunksize=max(1, len(jobs) // (4 * workers))))
    return [_fit_one(j) for j in jobs]


def mixture_eps25(alpha, beta, gamma, lam, spread, n=200001):
    """ε̂25 of the population's average ψ (α log-normal with ``spread``), the threshold that the pooled
    fit of many observers tends to: below the median observer's, since the sensitive observers say
    "yes" first (4 % for β 3 and a 20 % spread).  Quadrature over α's quantiles."""
    from scipy.optimize import brentq
    from scipy.stats import norm
    a = alpha * np.exp(spread * norm.ppf((np.arange(n) + 0.5) / n))
    return brentq(lambda e: float(np.mean(psi(e, a, beta, gamma, lam))) - 0.25, 1e-3 * alpha, 1e3 * alpha)


def summarise(fits, truths, mixture=None):
    got = [(f, t) for f, t in zip(fits, truths) if f is not None]
    est = np.array([f[0] for f, _ in got])
    lo = np.array([f[1] for f, _ in got])
    hi = np.array([f[2] for f, _ in got])
    tr = np.array([t for _, t in got])
    err = est - tr
    cov, mc = coverage(lo, hi, tr)
    covm = coverage(lo, hi, mixture)[0] if mixture is not None else float("nan")
    return {"fits": len(got), "no_fit": len(fits) - len(got), "bias": float(np.mean(err)),
            "rmse": float(np.sqrt(np.mean(err ** 2))), "mae50": float(np.median(np.abs(err))),
            "w95": float(np.median(hi - lo)), "cov95": cov, "mc95": mc, "cov95m": covm}


def run(args):
    ex = load_experiment_config(args.experiment_config)
    sim, catch = ex.simulate, ex.experiment.catch_per_condition
    grid = ParamGrid.from_config(ex.adaptive)
    aim = args.target or ex.adaptive.target
    prior = args.prior or ex.adaptive.prior
    weight = ex.adaptive.prior_weight if args.prior_weight is None else args.prior_weight
    levels = np.asarray(load_config(args.adaptive_config).quantize.eps, float)
    paper = np.asarray(load_config(args.stimuli_config).quantize.eps, float)
    missing = [e for e in paper if e not in levels]
    if missing:
        raise SystemExit(f"the paper's levels {missing} are not in the adaptive grid: the designs would "
                         f"need different stimuli")
    cols = 1 + np.searchsorted(levels, paper)
    x = np.concatenate([[0.0], levels])
    rng = np.random.default_rng(args.seed)
    unit = threshold(0.25, 1.0, sim.beta, sim.gamma, sim.lam).value       # eps25 of alpha = 1
    populations = []
    for target in args.targets:
        alpha = target / unit
        tab = weibull_tables(alpha, sim.beta, sim.gamma, sim.lam, levels, sim.participants, args.studies,
                             sim.alpha_spread, rng)
        mix = mixture_eps25(alpha, sim.beta, sim.gamma, sim.lam, sim.alpha_spread)
        populations.append((f"weibull eps25={target:g}", tab, np.full(args.studies, float(target)), mix))
    if not args.no_image:
        tab, truths = image_tables(levels, sim.participants, args.studies, rng, args.image_manifest,
                                   args.experiment_config)
        if tab is None:
            print(f"image observer: skipped ({truths})")
        else:
            populations.append(("image observer", tab, truths, None))
    rows = []
    for name, tab, truths, mix in populations:
        designs = [("constant", 240, lambda: constant_counts(tab, cols, catch, rng))]
        designs += [("adaptive", T, (lambda T=T: adaptive_counts(tab, levels, grid, T, catch, rng, aim,
                                                                 prior, weight)))
                    for T in args.trials]
        for design, T, simulate in designs:
            (K, N), t_sim, peak = measure(simulate)
            t0 = time.perf_counter()                 # (tracemalloc would slow the fitter's Python severalfold)
            fits = fit_all(x, K, N, args.boot, args.seed, args.workers)
            r = summarise(fits, truths, mix)
            r.update(population=name, mixture=mix, design=design, trials=T + CONDITIONS * catch, main=T,
                     seconds=t_sim + time.perf_counter() - t0, sim_s=t_sim, peak=peak)
            rows.append(r)
    return rows, {"levels": levels, "paper": paper, "grid": grid, "catch": catch, "observers": sim.participants,
                  "beta": sim.beta, "gamma": sim.gamma, "lam": sim.lam, "spread": sim.alpha_spread,
                  "target": aim, "prior": prior, "weight": weight}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--studies", type=int, default=500, help="simulated studies per population (11 observers each)")
    ap.add_argument("--boot", type=int, default=1000, help="bootstrap refits per fit")
    ap.add_argument("--trials", type=int, nargs="+", default=[60, 120, 240],
                    help="adaptive main trials per observer over the 40 conditions")
    ap.add_argument("--targets", type=float, nargs="*", default=[2.0, 10.0, 18.0],
                    help="the Weibull populations' median eps25: near the floor, mid, near the top of the grid")
    ap.add_argument("--workers", type=int, default=2, help="processes for the fits")
    ap.add_argument("--no-image", action="store_true", help="leave the image observer out")
    ap.add_argument("--image-manifest", default=os.path.join(ROOT, "out", "adaptive", "manifest.csv"),
                    help="the image observer's stimuli, every level of the adaptive grid in each condition "
                         "(default: out/adaptive/manifest.csv)")
    ap.add_argument("--experiment-config", default=None, help="default: config/experiment.toml")
    ap.add_argument("--stimuli-config", default=os.path.join(ROOT, "config", "default.toml"),
                    help="the constant design's levels (default: config/default.toml)")
    ap.add_argument("--adaptive-config", default=os.path.join(ROOT, "config", "adaptive.toml"),
                    help="the adaptive design's grid (default: config/adaptive.toml)")
    ap.add_argument("--target", choices=TARGETS, default=None,
                    help="QUEST+'s target (default: [adaptive] target; 'entropy' is QUEST+'s own rule)")
    ap.add_argument("--prior", choices=PRIORS, default=None,
                    help="the posteriors' prior (default: [adaptive] prior; 'uniform': every observer from scratch)")
    ap.add_argument("--prior-weight", type=float, default=None, help="default: [adaptive] prior_weight")
    ap.add_argument("--quick", action="store_true", help="40 studies, 100 refits, 1 worker: a smoke run")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    if args.quick:
        args.studies, args.boot, args.workers = 40, 100, 1
    t0 = time.perf_counter()
    rows, info = run(args)
    g = info["grid"]
    print(f"{args.studies} studies per population, {info['observers']} observers, {args.boot} bootstrap refits, "
          f"seed {args.seed}; catch trials per condition {info['catch']} (config/experiment.toml)")
    print(f"constant: eps {', '.join(f'{e:g}' for e in info['paper'])} once per observer; adaptive: QUEST+ over eps "
          f"{info['levels'][0]:g}..{info['levels'][-1]:g} ({len(info['levels'])} levels), posterior grid "
          f"{len(g.alpha)} alpha x {len(g.beta)} beta x {len(g.gamma)} gamma x {len(g.lam)} lambda, target "
          f"{info['target']}, prior {info['prior']}" + (f" (weight {info['weight']:g})" if info["prior"] == "pooled"
                                                       else "") + "; Weibull "
          f"observers beta {info['beta']:g}, gamma {info['gamma']:g}, lambda {info['lam']:g}, alpha spread "
          f"{info['spread']:g}")
    print(f"{'population':22s} {'design':9s} {'trials':>6s} {'fits':>5s} {'bias':>7s} {'RMSE':>6s} {'RMSE/c':>6s} "
          f"{'med|e|':>6s} {'med/c':>5s} {'w95':>6s} {'cov95':>6s} {'±MC':>5s} {'cov95m':>6s} {'s':>7s} {'s/c':>5s} {'sim s':>6s} {'sim MB':>7s} {'mem/c':>6s}")
    verdicts = []
    for name in dict.fromkeys(r["population"] for r in rows):
        group = [r for r in rows if r["population"] == name]
        base = group[0]
        for r in group:
            print(f"{name:22s} {r['design']:9s} {r['trials']:6d} {r['fits']:5d} {r['bias']:+7.3f} {r['rmse']:6.3f} "
                  f"{r['rmse'] / base['rmse']:6.2f} {r['mae50']:6.3f} {r['mae50'] / base['mae50']:5.2f} {r['w95']:6.2f} {r['cov95']:6.3f} {r['mc95']:5.3f} {r['cov95m']:6.3f} "
                  f"{r['seconds']:7.1f} {r['seconds'] / base['seconds']:5.2f} {r['sim_s']:6.2f} {r['peak'] / 2**20:7.1f} "
                  f"{r['peak'] / base['peak']:6.2f}" + (f"  ({r['no_fit']} without a fit)" if r["no_fit"] else ""))
        verdict = []
        for key, what in (("rmse", "RMSE"), ("mae50", "med|e|")):
            ok = [r for r in group[1:] if r[key] <= base[key]]
            best = min(ok, key=lambda r: r["main"]) if ok else None
            verdict.append(f"reaches the constant design's {what} {base[key]:.3f} at {best['main']} main trials per "
                           f"observer ({best['main'] / 240:.0%} of 240)" if best else
                           f"reaches the constant design's {what} {base[key]:.3f} at no budget")
        mix = group[0].get("mixture")
        verdicts.append(f"{name}" + (f" (average psi's eps25 {mix:.3f})" if mix is not None else "")
                        + ": adaptive " + "; ".join(verdict))
    print("\n".join(verdicts))
    print(f"total {time.perf_counter() - t0:.1f} s")


if __name__ == "__main__":
    main()
