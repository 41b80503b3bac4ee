"""Benchmark: the paper's design (240 trials, no catch trials) against one or two catch trials per condition.

Issue 15 item 1 asks whether catch trials (identical pairs, ε = 0) pay for the
observer's time.  This simulates the experiment of Section 6 as the project's
configs set it up and fits it with the project's fitter, unchanged:

* the design: the materials of ``config/default.toml`` × its scenes (8 × 5 =
  40 conditions) × its ε (3, 6, …, 18): 240 trials per observer, plus
  ``c`` = 0, 1 or 2 catch trials per condition (240, 280, 320 trials);
* the observers: ``[simulate]`` of ``config/experiment.toml`` — Weibull ψ
  (equations 3–4) per condition (:meth:`experiment.config.SimulateSection.params_for`),
  11 observers, each with α times exp(N(0, alpha_spread²)) shared by all
  conditions, as ``experiment simulate`` draws them;
* the fit: :func:`analysis.fitting.fit_group` on each condition's pooled counts
  (Weibull, ``--boot`` parametric-bootstrap refits; the analysis defaults otherwise);
* paired designs (:func:`analysis.simstudy.paired_design_draws`): in each
  simulated study the same panel gives the same answers to the 240 main trials
  in every design (common random numbers), the catch trials are added on top,
  so the designs differ by the catch trials alone.

Printed per design: the trials per observer, the minutes of observer time
(:func:`analysis.simstudy.observer_minutes`; ASSUMPTION: a trial takes the mean response time of the configured log-normal,
rt_median · exp(rt_sigma² / 2) ≈ 1.70 s, plus the configured pause of 2 s;
instructions, breaks and timeouts left out), RMSE and bias of ε̂25 against the
median observer's ε̂25 (equation 5 at the configured α; "below" entering as 0),
the share of ε̂25 "below" (printed "0 b"), the median width of the 95 %
interval, its coverage with the Monte Carlo SE √(p(1−p)/n) (``cov95 mix``: against
the threshold of the pooled mixture ψ̄ instead, :func:`analysis.simstudy.population_threshold`), and precision per
minute of observer time, 1 / (RMSE² · minutes), also relative to the paper's
design (> 1: the catch trials pay for their time; the same for 1 / (w95² · minutes)).

With ``--model image`` the observers are the image observer of
``config/observer.toml`` (:mod:`experiment.observers.image`) looking at the
rendered stimuli of the experiment config's manifest (``make stimuli`` first):
P(yes) is ψ of each pair's pooled S-CIELAB difference with each observer's
sensitivity (log-normal, shared by all conditions), a catch trial's is the
guess rate, and the truth is the population curve's 25 % point
(:meth:`~experiment.observers.image.ImageObserverModel.predicted_thresholds`),
so both RMSE columns hold it.

    .venv/bin/python bench/design_catch.py [--studies 25] [--boot 1000] [--catch 0 1 2] [--model weibull|image]
                                           [--quick] [--seed 0]
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, ".."))

from analysis.config import AnalysisConfig  # noqa: E402
from analysis.fitting import fit_group  # noqa: E402
from analysis.groups import ALL, Group  # noqa: E402
from analysis.simstudy import (answer_draws, condition_counts, coverage, observer_minutes,  # noqa: E402
                               paired_design_draws, population_threshold)
from experiment.config import load_experiment_config  # noqa: E402
from experiment.psychometric import psi, threshold  # noqa: E402
from stimuli.config import load_config  # noqa: E402
from stimuli.manifest import read_manifest  # noqa: E402


def paper_design(stimuli_config=None):
    """``(conditions, eps)``: (material, object, illumination) of every condition and the tested ε."""
    c = load_config(stimuli_config)
    scenes = [tuple(s.split("/")) for s in c.render.scenes]
    conds = [(m, o, i) for m in c.materials.names for o, i in scenes]
    return conds, np.asarray(c.quantize.eps, float)


def image_design(ex):
    """``(conditions, eps, d, model)`` of the image observer on the stimuli of ``ex``'s manifest: ``d[c, l]`` is
    the pooled difference of condition c's pair at eps[l] (:meth:`ImageObserverModel.difference`)."""
    from experiment.simulate import load_model        # the image observer needs the renders: only on request
    manifest = ex.resolve(ex.experiment.manifest)
    if not os.path.exists(manifest):
        raise SystemExit(f"--model image: {manifest} does not exist; run `make stimuli` first")
    rows = [r for r in read_manifest(manifest) if r["pair_kind"] == "reduction" and r["eps"] > 0]
    model = load_model("image", ex, manifest, rows)
    by = {}
    for r in rows:
        by.setdefault((r["material"], r["object"], r["illumination"]), {})[float(r["eps"])] = model.difference(r)
    conds = sorted(by)
    eps = np.array(sorted(by[conds[0]]), float)
    if any(sorted(v) != list(eps) for v in by.values()):
        raise SystemExit(f"--model image: {manifest}: the conditions were not all tested at the same eps")
    return conds, eps, np.array([[by[c][e] for e in eps] for c in conds]), model


def run(studies, n_boot, catches, seed, experiment_config=None, stimuli_config=None, alpha_spread=None,
        model="weibull"):
    """Per design (catch trials per condition): the numbers the module docstring lists."""
    ex = load_experiment_config(experiment_config)
    sim = ex.simulate
    if model == "image":
        conds, eps, d, img = image_design(ex)
        pop = img.cfg.population
        spread = pop.alpha_log_sd
        pred = img.predicted_thresholds()
        true25 = mix25 = np.array([pred[c][0] for c in conds])      # the population curve's 25 % point
        truths = [(pop.alpha_median, pop.beta, pop.guess, pop.lapse)]
    else:
        spread = sim.alpha_spread if alpha_spread is None else alpha_spread
        conds, eps = paper_design(stimuli_config)
        truths = [sim.params_for(*c) for c in conds]
        true25 = np.array([threshold(0.25, *t).value for t in truths])
        mix25 = np.array([population_threshold(0.25, *t, alpha_spread=spread) for t in truths])
    cfg = AnalysisConfig(n_boot=n_boot, family="weibull", families=("weibull",), workers=1)
    rng = np.random.default_rng(seed)
    out = {c: {"est": [], "lo": [], "hi": [], "true": [], "mix": [], "nofit": 0, "seconds": 0.0} for c in catches}
    for s in range(studies):
        if model == "image":           # each observer's sensitivity is shared by all conditions, as in simulate
            a = img.alphas(rng.standard_normal(sim.participants))
            p_main = psi(d[:, None, :], a[None, :, None], pop.beta, pop.guess, pop.lapse)
            pm, pc, um, uc = answer_draws(p_main, np.full(p_main.shape[:2], pop.guess), max(catches), rng)
        else:
            pm, pc, um, uc = paired_design_draws(truths, eps, sim.participants, spread, max(catches), rng)
        for ci, cond in enumerate(conds):
            for c in catches:
                x, k, n = condition_counts(pm[ci], pc[ci], um[ci], uc[ci], eps, c)
                g = Group("condition", *cond, ALL, x, k, n)
                rec = fit_group(g, cfg)
                o = out[c]
                o["seconds"] += rec.seconds
                if not rec.ok:
                    o["nofit"] += 1
                    continue
                t = rec.threshold(0.25)
                o["est"].append(t["value"])
                o["lo"].append(t["ci95"][0])
                o["hi"].append(t["ci95"][1])
                o["true"].append(true25[ci])
                o["mix"].append(mix25[ci])
    rows = []
    for c in catches:
        o = out[c]
        est, lo, hi, tr, mix = (np.asarray(o[k], float) for k in ("est", "lo", "hi", "true", "mix"))
        err = est - tr
        trials = len(conds) * (len(eps) + c)
        minutes = observer_minutes(trials, sim.rt_median_s, sim.rt_sigma, ex.timing.pause_s)
        rmse = float(np.sqrt(np.mean(err ** 2)))
        cov, mc = coverage(lo, hi, tr)
        cov_mix = coverage(lo, hi, mix)[0]
        w95 = float(np.median(hi - lo))
        rows.append({"catch": c, "trials": trials, "minutes": minutes, "fits": len(est), "no_fit": o["nofit"],
                     "bias": float(np.mean(err)), "rmse": rmse, "below": float(np.mean(est == 0.0)),
                     "w95": w95, "cov95": cov, "mc95": mc, "cov95_mix": cov_mix, "prec_per_min": 1.0 / (rmse ** 2 * minutes),
                     "wprec_per_min": 1.0 / (w95 ** 2 * minutes),
                     "ms_per_fit": 1e3 * o["seconds"] / max(len(est) + o["nofit"], 1)})
    base = next((r for r in rows if r["catch"] == 0), rows[0])
    for r in rows:
        r["rel_prec"] = r["prec_per_min"] / base["prec_per_min"]
        r["rel_wprec"] = r["wprec_per_min"] / base["wprec_per_min"]
    return rows, {"conditions": len(conds), "eps": eps, "observers": sim.participants, "alpha_spread": spread,
                  "model": model,
                  "beta": sorted({t[1] for t in truths}), "alpha": sorted({t[0] for t in truths}),
                  "gamma": sorted({t[2] for t in truths}), "lam": sorted({t[3] for t in truths}),
                  "trial_s": sim.rt_median_s * math.exp(sim.rt_sigma ** 2 / 2) + ex.timing.pause_s}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--studies", type=int, default=25,
                    help="simulated studies (each: 11 observers x 40 conditions, fitted once per design)")
    ap.add_argument("--boot", type=int, default=1000, help="bootstrap refits per fit")
    ap.add_argument("--catch", type=int, nargs="+", default=[0, 1, 2], help="catch trials per condition to compare")
    ap.add_argument("--alpha-spread", type=float, default=None,
                    help="log-sd of the observers' alpha (default: [simulate] alpha_spread)")
    ap.add_argument("--experiment-config", default=None, help="default: config/experiment.toml")
    ap.add_argument("--stimuli-config", default=None, help="default: config/default.toml")
    ap.add_argument("--model", choices=("weibull", "image"), default="weibull",
                    help="the simulated observers: Weibull psi per condition ([simulate] of the experiment config) "
                         "or the image observer (config/observer.toml) looking at the rendered stimuli of its "
                         "manifest (run `make stimuli` first)")
    ap.add_argument("--quick", action="store_true", help="2 studies, 200 refits: a smoke run")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    if args.quick:
        args.studies, args.boot = 2, 200
    if any(c < 0 for c in args.catch):
        ap.error("--catch: expected counts >= 0")
    t0 = time.perf_counter()
    rows, info = run(args.studies, args.boot, sorted(set(args.catch)), args.seed, args.experiment_config,
                     args.stimuli_config, args.alpha_spread, args.model)
    who = (f"{info['observers']} image observers (alpha_median {info['alpha'][0]:g}, beta {info['beta'][0]:g}, guess "
           f"{info['gamma'][0]:g}, lapse {info['lam'][0]:g}, alpha_log_sd {info['alpha_spread']:g}; truth: the "
           "population curve's 25 % point)" if args.model == "image" else
           f"{info['observers']} Weibull observers (alpha {info['alpha']}, beta {info['beta']}, gamma {info['gamma']}, "
           f"lambda {info['lam']}, alpha spread {info['alpha_spread']:g})")
    print(f"{args.studies} studies x {info['conditions']} conditions, eps {', '.join(f'{e:g}' for e in info['eps'])}; "
          f"{who}; {args.boot} bootstrap refits; seed {args.seed}")
    print(f"observer time: {info['trial_s']:.2f} s a trial (mean response time + pause; instructions and breaks "
          f"not counted); RMSE and cov95 against the median observer's eps25, cov95 mix against the pooled mixture's")
    print(f"{'catch/cond':>10s} {'trials':>6s} {'min':>6s} {'fits':>5s} {'bias':>7s} {'RMSE':>6s} {'below':>6s} "
          f"{'w95':>6s} {'cov95':>6s} {'±MC':>5s} {'cov95 mix':>9s} {'1/(RMSE²·min)':>13s} {'rel':>5s} {'1/(w95²·min)':>12s} "
          f"{'rel':>5s} {'ms/fit':>7s}")
    for r in rows:
        print(f"{r['catch']:10d} {r['trials']:6d} {r['minutes']:6.1f} {r['fits']:5d} {r['bias']:+7.3f} "
              f"{r['rmse']:6.3f} {r['below']:6.3f} {r['w95']:6.2f} {r['cov95']:6.3f} {r['mc95']:5.3f} {r['cov95_mix']:9.3f} "
              f"{r['prec_per_min']:13.5f} {r['rel_prec']:5.2f} {r['wprec_per_min']:12.5f} {r['rel_wprec']:5.2f} "
              f"{r['ms_per_fit']:7.1f}" + (f"  ({r['no_fit']} without a fit)" if r["no_fit"] else ""))
    print(f"total {time.perf_counter() - t0:.1f} s")


if __name__ == "__main__":
    main()
