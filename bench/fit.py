"""Benchmark: parameter recovery and bootstrap coverage of the psychometric fit (Sections 6–7).

For known Weibull ψ (equation 3/4) it simulates the paper's design, 11 observers
answering once per level, fits each data set (analysis.psychometric.fit), runs
the parametric bootstrap (analysis.bootstrap.bootstrap), and prints, per
scenario, the bias and RMSE of ε̂ at ψ = 0.25 (equation 5), the coverage of
the nominal 95 % and 68 % percentile intervals (target 0.92–0.98 for 95 %,
DESIGN.md Clarifications), the median interval width, and the time per fit
with and without intervals.  "below" estimates enter as 0.0, as in the paper.

Scenarios: three true functions (a mid-range threshold, a low one close to
the smallest tested ε, a steep one) × two designs (the paper's ε = 3…18, and
the same with ε = 0 catch trials, which identify γ).  The baseline column is
the bounded MLE without the weak priors (``MLE`` below) on the same data: its
bias and RMSE, and the ratio RMSE(default) / RMSE(MLE).

If ``psignifit`` (PyPI psignifit 4.3) imports, a comparison column is added:
its threshold at 0.25 from the same data (error only; its own intervals are
unreliable at 0.25, DESIGN.md), fitted with default options except fixed η.

    .venv/bin/python bench/fit.py [--sets 500] [--boot 1000] [--quick] [--seed 0]

The default run (500 sets × 6 scenarios × 1000 refits) took 797 s on a
shared 2-core machine; its table is reproduced in analysis/bootstrap.py.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from analysis.bootstrap import bootstrap  # noqa: E402
from analysis.psychometric import fit, psi, threshold  # noqa: E402

#: (name, alpha, beta, gamma, lambda) of the true Weibull functions.
TRUTHS = (
    ("mid   (a=10, b=2.5, g=.05, l=.03)", 10.0, 2.5, 0.05, 0.03),
    ("low   (a=6,  b=2,   g=.10, l=.02)", 6.0, 2.0, 0.10, 0.02),
    ("steep (a=10, b=6,   g=.05, l=.03)", 10.0, 6.0, 0.05, 0.03),
)
#: The baseline: the bounded maximum-likelihood fit without the weak priors
#: (Wichmann–Hill style), point estimates on the same data.
MLE = dict(gamma_prior=(1.0, 1.0), lam_prior=(1.0, 1.0), slope_prior=None)
#: (name, levels) of the experimental designs.
DESIGNS = (
    ("paper eps 3..18", np.array([3, 6, 9, 12, 15, 18], float)),
    ("with eps=0 catch", np.array([0, 3, 6, 9, 12, 15, 18], float)),
)


_PS_ERRORS: list = []


def _psignifit_threshold(x, k, n):
    """ε at ψ = 0.25 from psignifit 4 (yes/no, Weibull, η fixed for speed), or NaN."""
    import psignifit as ps  # noqa: F401  (only when installed)
    data = np.column_stack([x, k, n]).astype(float)
    try:
        res = ps.psignifit(data, sigmoid="weibull", experiment_type="yes/no", fixed_parameters={"eta": 0.0})
        return float(np.asarray(res.threshold(0.25, return_ci=False)))
    except Exception as e:  # noqa: BLE001  (psignifit raises on some data; count as missing)
        if not _PS_ERRORS:
            print(f"psignifit failed once ({type(e).__name__}: {e}); such sets count as missing")
        _PS_ERRORS.append(e)
        return float("nan")


def run_scenario(truth, levels, n_sets, n_boot, rng, observers=11, with_psignifit=False):
    _, a, b, g, l = truth
    true = threshold(0.25, a, b, g, l).value
    n = np.full(len(levels), observers)
    est, lo95, hi95, lo68, hi68, ps_est, mle = [], [], [], [], [], [], []
    t_fit = t_boot = 0.0
    n_nofit = 0
    for _ in range(n_sets):
        k = rng.binomial(n, psi(levels, a, b, g, l))
        t0 = time.perf_counter()
        f = fit(levels, k, n)
        t1 = time.perf_counter()
        t_fit += t1 - t0
        if not f.ok:
            n_nofit += 1
            continue
        bs = bootstrap(f, n_boot, seed=rng)
        t_boot += time.perf_counter() - t1
        c = bs[0.25]
        est.append(c.value)
        fm = fit(levels, k, n, **MLE)
        mle.append(fm.threshold().value)
        lo95.append(c.ci95[0]); hi95.append(c.ci95[1])
        lo68.append(c.ci68[0]); hi68.append(c.ci68[1])
        if with_psignifit:
            ps_est.append(_psignifit_threshold(levels, k, n))
    est, lo95, hi95, lo68, hi68 = map(np.asarray, (est, lo95, hi95, lo68, hi68))
    fitted = len(est)
    out = {
        "true": true,
        "sets": n_sets,
        "no_fit": n_nofit,
        "bias": float(np.mean(est - true)),
        "median_err": float(np.median(est - true)),
        "rmse": float(np.sqrt(np.mean((est - true) ** 2))),
        "cov95": float(np.mean((lo95 <= true) & (true <= hi95))),
        "cov68": float(np.mean((lo68 <= true) & (true <= hi68))),
        "width95": float(np.median(hi95 - lo95)),
        "ms_fit": 1e3 * t_fit / n_sets,
        "ms_fit_ci": 1e3 * (t_fit + t_boot) / max(fitted, 1),
        "mle_bias": float(np.mean(np.asarray(mle) - true)),
        "mle_rmse": float(np.sqrt(np.mean((np.asarray(mle) - true) ** 2))),
    }
    if with_psignifit:
        pe = np.asarray(ps_est)
        good = np.isfinite(pe)
        out["psignifit_rmse"] = float(np.sqrt(np.mean((pe[good] - true) ** 2))) if good.any() else float("nan")
        out["psignifit_bias"] = float(np.mean(pe[good] - true)) if good.any() else float("nan")
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sets", type=int, default=500, help="simulated data sets per scenario (>= 500 for the study)")
    ap.add_argument("--boot", type=int, default=1000, help="bootstrap refits per data set")
    ap.add_argument("--observers", type=int, default=11)
    ap.add_argument("--quick", action="store_true", help="100 sets, 300 refits: a smoke run, not the study")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    if args.quick:
        args.sets, args.boot = 100, 300
    try:
        import psignifit  # noqa: F401
        with_ps = True
    except ImportError:
        with_ps = False
        print("psignifit not installed: skipped")
    rng = np.random.default_rng(args.seed)
    print(f"{args.sets} sets per scenario, {args.boot} bootstrap refits, {args.observers} observers, seed {args.seed}")
    head = (f"{'truth':34s} {'design':17s} {'eps25':>6s} {'bias':>7s} {'med.err':>7s} {'RMSE':>6s} "
            f"{'cov95':>6s} {'cov68':>6s} {'w95':>6s} {'ms/fit':>7s} {'ms/fit+CI':>9s} "
            f"{'MLE bias':>8s} {'MLE RMSE':>8s} {'RMSE/MLE':>8s}")
    if with_ps:
        head += f" {'psig RMSE':>9s} {'psig bias':>9s}"
    print(head)
    t_all = time.perf_counter()
    for truth in TRUTHS:
        for dname, levels in DESIGNS:
            r = run_scenario(truth, levels, args.sets, args.boot, rng, args.observers, with_ps)
            line = (f"{truth[0]:34s} {dname:17s} {r['true']:6.2f} {r['bias']:+7.3f} {r['median_err']:+7.3f} "
                    f"{r['rmse']:6.3f} {r['cov95']:6.3f} {r['cov68']:6.3f} {r['width95']:6.2f} "
                    f"{r['ms_fit']:7.1f} {r['ms_fit_ci']:9.1f} "
                    f"{r['mle_bias']:+8.3f} {r['mle_rmse']:8.3f} {r['rmse'] / r['mle_rmse']:8.3f}")
            if with_ps:
                line += f" {r['psignifit_rmse']:9.3f} {r['psignifit_bias']:+9.3f}"
            if r["no_fit"]:
                line += f"  ({r['no_fit']} sets without a fit)"
            print(line, flush=True)
    print(f"total {time.perf_counter() - t_all:.1f} s")


if __name__ == "__main__":
    main()
