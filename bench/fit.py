"""Benchmark: parameter recovery and interval coverage of the psychometric fit, against psignifit 4.3.

For known Weibull ψ (equations 3–4) it simulates the paper's design, 11
observers answering once per level, and on the *same* simulated data sets:

A. the coverage study of our fit (analysis.fit.fit + the parametric
   bootstrap of analysis.bootstrap, 1000 refits): bias and RMSE of ε̂ at
   ψ = 0.25 (equation 5), coverage of the nominal 95 % and 68 % percentile
   intervals (target 0.92–0.98 for 95 %, the band the fit is held to; Monte
   Carlo SE ≈ 0.01 at 500 sets), the median 95 % width, time per fit with and
   without intervals, and two baselines on the same sets: the bounded MLE
   without our weak priors (bias, RMSE), and the classic parametric bootstrap
   that draws from ψ̂ instead of the predictive ψ̄ (``cov95 psi^``);
B. ours against psignifit 4.3 (PyPI ``psignifit``, Schütt et al. 2016) on the
   first ``--psignifit-sets`` sets of each scenario: bias, RMSE, 95 %/68 %
   coverage and time per fit for both, and the time ratio;
C. the time of 1000 bootstrap refits of one 7-level, 11-observer data set
   (the data of tests/analysis_tests/test_bootstrap.py, which checks their
   values and no longer times them) against the baseline of refitting the same
   bootstrap samples one :func:`analysis.fit.fit` at a time (its 32-start
   multistart; timed on the first ``--baseline-refits`` samples and scaled to 1000).

Each truth × design runs with two observer panels (``--scenarios``): identical
observers (the "homogeneous" scenarios: binomial pooled counts) and observers
whose α is drawn with a 30 % log-normal spread (``alpha 30 %``, the
"overdispersed" scenarios; :func:`analysis.simstudy.pooled_counts`).  Their
truth is the median observer's ε̂25; ``mix25`` is the threshold of the pooled
mixture ψ̄ and ``cov95 mix`` the coverage against it.  Coverage is printed with
its Monte Carlo SE (``±MC``), and part B with the paired RMSE ratio ours /
psignifit on the same sets and its 95 % bootstrap interval over the sets
(:func:`analysis.simstudy.paired_rmse_ratio`).

psignifit is set up as a lab would for this yes/no design: sigmoid
"weibull" (its Weibull is the Gumbel of log ε, so levels are passed as log ε;
an ε = 0 catch level goes to log(ε_min) − 5, where F ≈ 0), experiment type
"yes/no", stimulus range the tested positive ε, η (overdispersion) fixed at 0
with identical observers (≈0.5 s per fit instead of 4–8 s) and free with the
30 % spread.  Its point estimate is the MAP;
its interval is the equal-tailed credible interval of ε̂25 from 2000
posterior samples (its own ``threshold(…, return_ci=True)`` at 0.25 comes
out inverted or raises); a sample with γ ≥ 0.25 counts as 0
("below"), as for ours.  psignifit always computes the full posterior grid, so
its "fit" time already holds most of the interval's cost.

Each data set holds every observer's answers (rows), so our bootstrap gets
them (:func:`analysis.bootstrap.bootstrap`'s ``observers``); a tree whose
bootstrap does not take them (the "before" of issue 15) refits the pooled
counts only, on the same sets.  Set i of a scenario draws its bootstrap from
its own seed, so the numbers do not depend on ``--jobs``.  psignifit's results
depend on the data set alone and are kept in ``bench/.cache/psignifit`` (one
JSON per set, keyed by its counts and settings; ``--part psignifit`` fills it
ahead of time), so a before/after pair of runs pays its slow fits once.
With the 30 % spread psignifit runs on every truth's two designs (600 fits with η free;
``--psignifit-overdispersed-truths`` picks fewer).  Filling the whole cache from empty took
48 min on 2 cores (``--part psignifit --jobs 2``), the run itself with it 8.7 min.

psignifit is not a dependency of this package.  ``make bench`` installs it into
``bench/.psignifit`` (``pip install --target bench/.psignifit --no-deps
psignifit==4.3``; its own dependencies, numpy/scipy/matplotlib, are ours
already); without it part B is skipped with a message.

    .venv/bin/python bench/fit.py [--sets 500] [--boot 1000] [--psignifit-sets 300]
                                  [--psignifit-sets-overdispersed 100] [--baseline-refits 100]
                                  [--scenarios all|homogeneous|overdispersed] [--jobs N] [--no-baselines]
                                  [--part all|psignifit] [--quick] [--seed 0]
"""
from __future__ import annotations

import argparse
import hashlib
import inspect
import json
import multiprocessing
import os
import sys
import time
import warnings

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, ".."))

from analysis.bootstrap import bootstrap  # noqa: E402
from analysis.fit import fit  # noqa: E402
from analysis.simstudy import coverage, observer_counts, paired_rmse_ratio, population_threshold  # noqa: E402
from experiment.psychometric import psi, threshold  # noqa: E402

#: (name, alpha, beta, gamma, lambda) of the true Weibull functions.
TRUTHS = (
    ("mid   (a=10, b=2.5, g=.05, l=.03)", 10.0, 2.5, 0.05, 0.03),
    ("low   (a=6,  b=2,   g=.10, l=.02)", 6.0, 2.0, 0.10, 0.02),
    ("steep (a=10, b=6,   g=.05, l=.03)", 10.0, 6.0, 0.05, 0.03),
)
#: The baseline: the bounded maximum-likelihood fit without the weak priors (Wichmann–Hill style).
MLE = dict(gamma_prior=(1.0, 1.0), lam_prior=(1.0, 1.0), slope_prior=None, width_prior=None)
#: (name, levels) of the experimental designs.
DESIGNS = (
    ("paper eps 3..18", np.array([3, 6, 9, 12, 15, 18], float)),
    ("with eps=0 catch", np.array([0, 3, 6, 9, 12, 15, 18], float)),
)
#: (name, log-sd of the observers' alpha) of the observer panels: identical observers (binomial pooled
#: counts, the "homogeneous" scenarios) and observers whose alpha differs by 30 % (log-normal; the
#: "overdispersed" scenarios of issue 15 item 3, analysis.simstudy.pooled_counts).
PANELS = (
    ("identical", 0.0),
    ("alpha 30 %", 0.3),
)
SCENARIOS = {"homogeneous": (0,), "overdispersed": (1,), "all": (0, 1)}
#: The truths whose overdispersed scenarios psignifit also fits (eta free, 4–8 s a fit: 100 sets of each of
#: the two designs is 7–13 min of one core): all three, as issue 15's paired rule asks of every scenario.
#: ``--psignifit-overdispersed-truths`` takes fewer (then the others' overdispersed scenarios run ours only).
PSIGNIFIT_OVERDISPERSED_TRUTHS = (0, 1, 2)


def import_psignifit():
    """psignifit from the environment or from bench/.psignifit; None (with the reason printed) if absent."""
    local = os.path.join(HERE, ".psignifit")
    if os.path.isdir(local) and local not in sys.path:
        sys.path.insert(0, local)
    try:
        import psignifit
        return psignifit
    except ImportError as e:
        print(f"psignifit 4.3 not available ({e}): part B skipped. Install it for the benchmark only with\n"
              f"  .venv/bin/pip install --target bench/.psignifit --no-deps psignifit==4.3   (make bench does this)")
        return None


# ----------------------------------------------------------------------------- the two methods


def ours(levels, K_obs, per, n_boot, seed, baselines=True):
    """(ε̂25, (lo95, hi95), (lo68, hi68), seconds fit, seconds fit + bootstrap, ε̂25 of the bounded MLE,
    (lo95, hi95) of the classic bootstrap from ψ̂) of one data set; ``K_obs``: each observer's yes counts
    (rows) per level, ``per`` trials per observer and level.  The bootstrap gets the observers' rows when
    it takes them (a tree before it did refits the pooled counts only), so one bench file measures both."""
    k, n = K_obs.sum(axis=0), per * len(K_obs)
    t0 = time.perf_counter()
    f = fit(levels, k, n)
    t1 = time.perf_counter()
    if not f.ok:
        return None
    extra = ({"observers": (K_obs, np.broadcast_to(per, K_obs.shape))}
             if "observers" in inspect.signature(bootstrap).parameters else {})
    bs = bootstrap(f, n_boot, seed=np.random.default_rng(seed), **extra)
    t2 = time.perf_counter()
    c = bs[0.25]
    if not baselines:
        return c.value, c.ci95, c.ci68, t1 - t0, t2 - t0, np.nan, (np.nan, np.nan)
    classic = bootstrap(f, n_boot, seed=np.random.default_rng(seed), generator="fit")[0.25].ci95
    return c.value, c.ci95, c.ci68, t1 - t0, t2 - t0, fit(levels, k, n, **MLE).threshold().value, classic


def psignifit_fit(ps, levels, k, n, rng, n_samples=2000, eta_free=False):
    """psignifit 4.3 as the module docstring says: (ε̂25, ci95, ci68, seconds fit, seconds fit + interval).

    ``eta_free``: its beta-binomial η is estimated (the overdispersed scenarios) instead of fixed at 0.
    :func:`psignifit_cached` is the same with its results kept on disk."""
    pos = levels > 0
    lx = np.log(np.where(pos, levels, levels[pos].min() * np.exp(-5.0)))
    data = np.column_stack([lx, k, n]).astype(float)
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = ps.psignifit(data, sigmoid="weibull", experiment_type="yes/no",
                           fixed_parameters={} if eta_free else {"eta": 0.0},
                           stimulus_range=(float(lx[pos].min()), float(lx.max())), debug=True, verbose=False)
    t1 = time.perf_counter()
    sig = res.configuration.make_sigmoid()
    e = res.parameter_estimate

    def eps25(thr, width, g, l):
        thr, width, g, l = (np.atleast_1d(np.asarray(v, float)) for v in (thr, width, g, l))
        out = np.full(thr.shape, np.nan)
        below, above = g >= 0.25, (1 - l) <= 0.25
        ok = ~below & ~above
        pu = (0.25 - g[ok]) / (1 - g[ok] - l[ok])
        with np.errstate(all="ignore"):
            out[ok] = np.exp(np.asarray(sig.inverse(pu, thr[ok], width[ok]), float))
        out[below], out[above] = 0.0, np.inf
        return out

    est = float(eps25(e["threshold"], e["width"], e["gamma"], e["lambda"])[0])
    s = res.posterior_samples(n_samples, rng)
    v = eps25(s["threshold"], s["width"], s["gamma"], s["lambda"])
    v = np.where(np.isinf(v), 1e300, v)
    q = np.quantile(v, [0.025, 0.975, 0.16, 0.84])
    q = np.where(q > 1e299, np.inf, q)
    t2 = time.perf_counter()
    return est, (q[0], q[1]), (q[2], q[3]), t1 - t0, t2 - t0


#: Where psignifit's results are kept: they depend on the data set and its settings only, never on our
#: fitter, so a "before" and an "after" run (and a rerun) share them instead of paying 4–8 s a fit again.
PSIGNIFIT_CACHE = os.path.join(HERE, ".cache", "psignifit")
_PS = None                          # psignifit, imported once per worker process


def psignifit_key(levels, k, n, eta_free, n_samples=2000):
    """The cache key of one psignifit fit: its inputs and settings (version included), hashed."""
    h = hashlib.sha256(json.dumps({"v": "psignifit-4.3/bench-1", "x": list(map(float, levels)),
                                   "k": list(map(int, k)), "n": list(map(int, n)), "eta_free": bool(eta_free),
                                   "samples": n_samples}).encode())
    return h.hexdigest()[:32]


def psignifit_cached(levels, k, n, eta_free, cache=PSIGNIFIT_CACHE):
    """:func:`psignifit_fit` of one data set, from ``cache`` when it was run before (then its times are the
    stored ones).  Its posterior samples come from a generator seeded by the key, so a result does not
    depend on the order the sets are fitted in.  Written by temporary name and rename."""
    global _PS
    key = psignifit_key(levels, k, n, eta_free)
    path = os.path.join(cache, key[:2], key + ".json")
    if os.path.exists(path):
        with open(path) as fh:
            r = json.load(fh)
    else:
        if _PS is None:
            _PS = import_psignifit()
        est, ci95, ci68, t_fit, t_ci = psignifit_fit(_PS, np.asarray(levels, float), k, n,
                                                     np.random.default_rng(int(key[:16], 16)), eta_free=eta_free)
        r = {"est": est, "ci95": [float(v) for v in ci95], "ci68": [float(v) for v in ci68],
             "t_fit": t_fit, "t_ci": t_ci}
        os.makedirs(os.path.dirname(path), exist_ok=True)
        tmp = f"{path}.tmp-{os.getpid()}"
        with open(tmp, "w") as fh:
            json.dump(r, fh)
        os.replace(tmp, path)
    return r["est"], tuple(r["ci95"]), tuple(r["ci68"]), r["t_fit"], r["t_ci"]


def _starmap(fn, jobs, args):
    """``fn(*a)`` for each ``a`` of ``args``, in order; over ``jobs`` processes when ``jobs`` > 1."""
    if jobs <= 1 or len(args) < 2:
        return [fn(*a) for a in args]
    with multiprocessing.get_context("fork").Pool(jobs) as pool:
        return pool.starmap(fn, args, chunksize=max(1, len(args) // (8 * jobs)))


# ----------------------------------------------------------------------------- summaries


def summarise(true, est, ci95, ci68, t_fit, t_ci):
    est = np.asarray(est, float)
    lo95, hi95 = np.asarray(ci95, float).T
    lo68, hi68 = np.asarray(ci68, float).T
    cov95, mc95 = coverage(lo95, hi95, true)
    return {"n": len(est), "bias": float(np.mean(est - true)), "median_err": float(np.median(est - true)),
            "rmse": float(np.sqrt(np.mean((est - true) ** 2))), "err": est - true,
            "cov95": cov95, "mc95": mc95,
            "cov68": float(np.mean((lo68 <= true) & (true <= hi68))),
            "width95": float(np.median(hi95 - lo95)),
            "ms_fit": 1e3 * float(np.mean(t_fit)), "ms_ci": 1e3 * float(np.mean(t_ci))}


def scenario_data(truth, levels, n_sets, observers, data_seed, alpha_spread):
    """The simulated data sets of one scenario: ``n_sets`` matrices of each observer's answers (rows) at
    ``levels``, one trial per observer and level, drawn from their own seed (the same sets whatever the
    fitter, the bootstrap or the psignifit subset do)."""
    _, a, b, g, l = truth
    drng = np.random.default_rng(data_seed)
    return [observer_counts(levels, a, b, g, l, observers, 1, alpha_spread, drng)[0] for _ in range(n_sets)]


def run_scenario(truth, levels, n_sets, n_boot, n_ps, ps=None, observers=11, data_seed=0, alpha_spread=0.0,
                 jobs=1, part="all", baselines=True):
    """Parts A and B of one truth × design × panel.  The truth ε̂25 is the median observer's (equation 5 at
    α, as the predictions file states it); with a spread, ``cov95 mix`` is also taken against the threshold
    of the pooled mixture ψ̄ (analysis.simstudy.population_threshold).  Set i's bootstrap draws from the seed
    ``data_seed + (i,)``.  ``part="psignifit"`` only fills psignifit's cache (returns None, None)."""
    _, a, b, g, l = truth
    true = threshold(0.25, a, b, g, l).value
    per = np.ones(len(levels), int)
    n = per * observers
    data = scenario_data(truth, levels, n_sets, observers, data_seed, alpha_spread)
    eta_free = alpha_spread > 0
    ps_args = [(levels, K.sum(axis=0), n, eta_free) for K in data[:n_ps]] if ps is not None else []
    if part == "psignifit":
        _starmap(psignifit_cached, jobs, ps_args)
        return None, None
    mine = _starmap(ours, jobs, [(levels, K, per, n_boot, tuple(np.atleast_1d(data_seed)) + (s,), baselines)
                                 for s, K in enumerate(data)])
    nofit = sum(r is None for r in mine)
    ok = [r for r in mine if r is not None]
    A = summarise(true, [r[0] for r in ok], [r[1] for r in ok], [r[2] for r in ok], [r[3] for r in ok],
                  [r[4] for r in ok])
    mle = np.array([r[5] for r in ok])
    cl = np.array([r[6] for r in ok], float)
    A.update(true=true, no_fit=nofit, mle_bias=float(np.mean(mle - true)),
             mle_rmse=float(np.sqrt(np.mean((mle - true) ** 2))),
             cov95_classic=float(np.mean((cl[:, 0] <= true) & (true <= cl[:, 1]))))
    mix = population_threshold(0.25, a, b, g, l, alpha_spread)
    ci = np.array([r[1] for r in ok], float)
    A.update(mix=mix, cov95_mix=coverage(ci[:, 0], ci[:, 1], mix)[0])
    B = None
    if ps is not None and n_ps:
        # sets where our fit is undefined (all "no"/all "yes") count as misses for both
        pr = _starmap(psignifit_cached, jobs, ps_args)
        both = [(r, p) for r, p in zip(mine[:n_ps], pr) if r is not None]
        B = {"ours": summarise(true, [r[0] for r, _ in both], [r[1] for r, _ in both], [r[2] for r, _ in both],
                               [r[3] for r, _ in both], [r[4] for r, _ in both]),
             "psignifit": summarise(true, [p[0] for _, p in both], [p[1] for _, p in both], [p[2] for _, p in both],
                                    [p[3] for _, p in both], [p[4] for _, p in both])}
        B["ratio"] = paired_rmse_ratio(B["ours"]["err"], B["psignifit"]["err"])
        if eta_free:                  # ours against psignifit on the mixture threshold, the pooled fit's target
            B["ratio_mix"] = paired_rmse_ratio(B["ours"]["err"] + true - mix, B["psignifit"]["err"] + true - mix)
    return A, B


def refit_timing(n_boot=1000, n_baseline=100, seed=4):
    """Part C: seconds of ``bootstrap(f, n_boot)`` and of the one-fit-per-sample baseline scaled to ``n_boot``,
    on the data set of test_bootstrap.py (ε = 0, 3, …, 18; 11 observers; truth α = 10, β = 2.5, γ = .05, λ = .03)."""
    levels = np.array([0, 3, 6, 9, 12, 15, 18], float)
    n = np.full(len(levels), 11)
    k = np.random.default_rng(seed).binomial(n, psi(levels, 10.0, 2.5, 0.05, 0.03))
    f = fit(levels, k, n)
    bootstrap(f, 50, seed=0)                          # warm-up: imports and first-call costs out of the timing
    t0 = time.perf_counter()
    r = bootstrap(f, n_boot, seed=0)
    t_vec = time.perf_counter() - t0
    rng = np.random.default_rng(0)
    K = rng.binomial(f.n.astype(int), f.psi(f.x), size=(n_baseline, len(f.x)))
    t0 = time.perf_counter()
    for row in K:
        fit(f.x, row, f.n)
    t_one = (time.perf_counter() - t0) / n_baseline
    return t_vec, t_one * n_boot, r.n_not_converged


def psignifit_sets(args, i, h):
    """How many of scenario (truth i, panel h)'s sets psignifit fits too."""
    if h == 0:
        return args.psignifit_sets
    return args.psignifit_sets_overdispersed if i in args.psignifit_overdispersed_truths else 0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sets", type=int, default=500, help="simulated data sets per scenario (>= 500 for the study)")
    ap.add_argument("--sets-overdispersed", type=int, default=None,
                    help="simulated data sets per overdispersed scenario (default: --sets)")
    ap.add_argument("--skip", nargs="*", default=[], metavar="I.J.H",
                    help="scenarios to leave out, as truth.design.panel indices (e.g. 0.0.0: mid, paper, identical)")
    ap.add_argument("--boot", type=int, default=1000, help="bootstrap refits per data set")
    ap.add_argument("--psignifit-sets", type=int, default=300,
                    help="of those, how many psignifit fits too (>= 300 for the paired ratio's pass rule)")
    ap.add_argument("--observers", type=int, default=11)
    ap.add_argument("--baseline-refits", type=int, default=100,
                    help="part C: samples refitted one fit() at a time for the baseline")
    ap.add_argument("--psignifit-sets-overdispersed", type=int, default=100,
                    help="psignifit fits (eta free, 4-8 s each) per overdispersed scenario")
    ap.add_argument("--scenarios", choices=sorted(SCENARIOS), default="all",
                    help="observer panels: homogeneous (identical observers), overdispersed (alpha with a 30 %% "
                         "log-normal spread; psignifit with eta free, 4-8 s a fit) or all")
    ap.add_argument("--psignifit-overdispersed-truths", type=int, nargs="*", default=list(PSIGNIFIT_OVERDISPERSED_TRUTHS),
                    help="indices into TRUTHS (0 mid, 1 low, 2 steep) whose overdispersed scenarios psignifit fits")
    ap.add_argument("--no-baselines", dest="baselines", action="store_false",
                    help="skip the bounded-MLE fit and the classic bootstrap from psi^ (half the time: for a "
                         "'before' run that only needs ours and psignifit)")
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1,
                    help="processes for the per-set fits (default: all cores); the numbers do not depend on it")
    ap.add_argument("--part", choices=("all", "psignifit"), default="all",
                    help="psignifit: only fill psignifit's result cache (bench/.cache/psignifit), e.g. ahead of a "
                         "before/after comparison; all: parts A-C")
    ap.add_argument("--quick", action="store_true", help="60 sets, 300 refits, 20 psignifit sets: a smoke run")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    if args.quick:
        args.sets, args.boot, args.psignifit_sets, args.baseline_refits = 60, 300, 20, 20
        args.psignifit_sets_overdispersed = 5
    args.psignifit_sets = min(args.psignifit_sets, args.sets)
    args.psignifit_sets_overdispersed = min(args.psignifit_sets_overdispersed, args.sets)
    ps = import_psignifit()
    print(f"{args.sets} sets per scenario, {args.boot} bootstrap refits, {args.observers} observers, seed {args.seed}, "
          f"{args.jobs} processes" + (f"; psignifit {getattr(ps, '__version__', '4.3')} on the first {args.psignifit_sets} "
                                      f"({args.psignifit_sets_overdispersed} overdispersed)" if ps else ""))
    if args.part == "psignifit":
        for i, truth in enumerate(TRUTHS):
            for j, (dname, levels) in enumerate(DESIGNS):
                for h in SCENARIOS[args.scenarios]:
                    n_ps = psignifit_sets(args, i, h)
                    t0 = time.perf_counter()
                    run_scenario(truth, levels, args.sets, args.boot, n_ps, ps, args.observers, (args.seed, i, j, h),
                                 PANELS[h][1], args.jobs, part="psignifit")
                    print(f"psignifit cache: {truth[0]} {dname} {PANELS[h][0]}: {n_ps} sets, "
                          f"{time.perf_counter() - t0:.0f} s", flush=True)
        return
    print("A. our fit: recovery of eps25 and coverage of its bootstrap intervals")
    head = (f"{'truth':34s} {'design':17s} {'observers':10s} {'eps25':>6s} {'bias':>7s} {'med.err':>7s} "
            f"{'RMSE':>6s} {'cov95':>6s} {'±MC':>5s} {'cov68':>6s} {'w95':>6s} {'ms/fit':>7s} {'ms/fit+CI':>9s} "
            f"{'MLE bias':>8s} {'MLE RMSE':>8s} {'RMSE/MLE':>8s} {'cov95 psi^':>10s} {'mix25':>6s} {'cov95 mix':>9s}")
    print(head)
    t_all = time.perf_counter()
    part_b = []
    for i, truth in enumerate(TRUTHS):
        for j, (dname, levels) in enumerate(DESIGNS):
            for h in SCENARIOS[args.scenarios]:
                pname, spread = PANELS[h]
                if f"{i}.{j}.{h}" in args.skip:
                    continue
                n_sets = args.sets if h == 0 or args.sets_overdispersed is None else args.sets_overdispersed
                n_ps = psignifit_sets(args, i, h)
                A, B = run_scenario(truth, levels, n_sets, args.boot, min(n_ps, n_sets), ps, args.observers,
                                    (args.seed, i, j, h), spread, args.jobs, baselines=args.baselines)
                line = (f"{truth[0]:34s} {dname:17s} {pname:10s} {A['true']:6.2f} {A['bias']:+7.3f} "
                        f"{A['median_err']:+7.3f} {A['rmse']:6.3f} {A['cov95']:6.3f} {A['mc95']:5.3f} {A['cov68']:6.3f} "
                        f"{A['width95']:6.2f} {A['ms_fit']:7.1f} {A['ms_ci']:9.1f} "
                        f"{A['mle_bias']:+8.3f} {A['mle_rmse']:8.3f} {A['rmse'] / A['mle_rmse']:8.3f} "
                        f"{A['cov95_classic']:10.3f} {A['mix']:6.2f} {A['cov95_mix']:9.3f}")
                if A["no_fit"]:
                    line += f"  ({A['no_fit']} sets without a fit)"
                print(line, flush=True)
                if B:
                    part_b.append((truth[0], dname, pname, A["true"], B))
    if part_b:
        print(f"\nB. ours vs psignifit 4.3 on the same {args.psignifit_sets} ({args.psignifit_sets_overdispersed} "
              "overdispersed) sets per scenario "
              "(interval: ours bootstrap percentile, psignifit posterior credible)")
        print("  (psignifit: eta fixed at 0 with identical observers, eta free with the 30 % spread; "
              "RMSE ours/psi: paired ratio on the same sets, 95 % bootstrap interval over the sets)")
        print(f"{'truth':34s} {'design':17s} {'observers':10s} {'method':9s} {'bias':>7s} {'RMSE':>6s} {'cov95':>6s} "
              f"{'±MC':>5s} {'cov68':>6s} {'w95':>6s} {'ms/fit':>8s} {'ms/fit+CI':>9s}  RMSE ours/psi [95 %]")
        ratios = []
        for name, dname, pname, true, B in part_b:
            for meth in ("ours", "psignifit"):
                r = B[meth]
                first = meth == "ours"
                rr = B["ratio"]
                print(f"{name if first else '':34s} {dname if first else '':17s} {pname if first else '':10s} "
                      f"{meth:9s} {r['bias']:+7.3f} {r['rmse']:6.3f} {r['cov95']:6.3f} {r['mc95']:5.3f} "
                      f"{r['cov68']:6.3f} {r['width95']:6.2f} {r['ms_fit']:8.1f} {r['ms_ci']:9.1f}"
                      + (f"  {rr[0]:.3f} [{rr[1]:.3f}, {rr[2]:.3f}]" if first else "")
                      + (f"  on mix25: {B['ratio_mix'][0]:.3f} [{B['ratio_mix'][1]:.3f}, {B['ratio_mix'][2]:.3f}]"
                         if first and "ratio_mix" in B else ""))
            ratios.append((B["psignifit"]["ms_fit"] / B["ours"]["ms_fit"], B["psignifit"]["ms_ci"] / B["ours"]["ms_ci"]))
        rf, rc = np.mean(ratios, axis=0)
        print(f"time psignifit / ours: {rf:.1f}x per point fit, {rc:.1f}x per fit with interval")
    t_vec, t_base, n_nc = refit_timing(1000, args.baseline_refits)
    print("\nC. 1000 bootstrap refits of one 7-level, 11-observer data set (test_bootstrap.py's)")
    print(f"{'method':44s} {'s':>7s}")
    print(f"{'one fit() per sample (baseline, scaled)':44s} {t_base:7.2f}")
    print(f"{'vectorised refits (analysis.bootstrap)':44s} {t_vec:7.2f}   ({n_nc} not converged)")
    print(f"ratio baseline / vectorised: {t_base / t_vec:.1f}x")
    print(f"total {time.perf_counter() - t_all:.1f} s")


if __name__ == "__main__":
    main()
