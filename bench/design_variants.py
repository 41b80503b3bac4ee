"""Variant runs of the adaptive design (issue 17): which choice rule and prior make it efficient.

The README's variant table ("Adaptive design", "What made the difference") comes from these
runs.  The populations, the constant design and the fit are bench/design.py's; the fit has
no bootstrap (``n_boot = 0`` leaves ε̂25 as it is, only the intervals need the refits), on the
pooled counts, so a row takes seconds.  Per population: the constant design's RMSE and
median absolute error, then for every variant and budget the ratios of the adaptive RMSE
(and median error) to them, on the same observers.

A variant is ``RULE:WEIGHT[:N_FIXED:EPS,EPS...]``:

* RULE, what the next ε minimises after one more answer: ``H`` the entropy of the whole
  posterior (QUEST+'s rule), ``Ha`` the entropy of the α marginal, ``Ht`` the entropy of
  log ε̂25 binned into 24 quantile bins (Watson's marginal target), ``Vt`` the variance of
  log ε̂25 (the adopted ``target = "threshold"``), ``Vl`` of ε̂25, ``Vq`` of √ε̂25; a suffix
  ``rM`` picks at random one of the M best levels, ``sTAU`` draws a level with weight
  exp(−(relative excess of the criterion)/TAU);
* WEIGHT, the power of the earlier observers' likelihood in an observer's prior (0: a flat
  prior for every observer, the first version; 1: the adopted ``prior = "pooled"``);
* N_FIXED, EPS: an observer's first N_FIXED trials of a condition at these levels instead.

``fix=EPS*COUNT,...`` is a fixed allocation of the pooled trials over the levels (a design
that knows the threshold), for the ceiling of any placement.  ``--grid '{"alpha_n": 48}'``
overrides ``[adaptive]``'s grid; ALLOC=1 in the environment prints the mean pooled trials per level.

    .venv/bin/python bench/design_variants.py --studies 300 --trials 120 --seed 5 --image \
        --variants H:0 Vt:1 Ht:1 Vt:0.5 fix=7.5*8,10.5*9,12*8,15*8
"""
import argparse
import json
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.join(HERE, "..")
sys.path.insert(0, ROOT)
sys.path.insert(0, HERE)

import numpy as np  # noqa: E402

import design as D  # noqa: E402
from experiment.adaptive import ParamGrid, _xlogx, likelihood_yes  # noqa: E402
from experiment.config import load_experiment_config  # noqa: E402
from experiment.psychometric import threshold, thresholds_array  # noqa: E402
from stimuli.config import load_config  # noqa: E402


class Post:
    """Posteriors (n, G) with a log prior; criteria for the next level."""
    def __init__(self, levels, grid, criterion, nbins=24):
        self.levels = np.asarray(levels, float)
        x = np.concatenate([[0.0], self.levels])
        yes = likelihood_yes(x, grid).reshape(len(x), -1)
        self.L = np.stack([yes, 1 - yes])            # (2, 1+Lv, G)
        self.logL = np.log(self.L)
        self.LlogL = _xlogx(self.L[:, 1:])
        a, b, g, l = grid.mesh()
        t, _ = thresholds_array(0.25, a, b, g, l)
        t = t.reshape(-1)
        t = np.where(np.isfinite(t) & (t > 0), t, 1e-3)
        self.t = np.log(t)
        self.alpha_idx = np.repeat(np.arange(len(grid.alpha)), grid.size // len(grid.alpha))
        edges = np.quantile(self.t, np.linspace(0, 1, nbins + 1)[1:-1])
        self.tbin = np.searchsorted(edges, self.t)
        self.nb = nbins
        self.criterion = criterion
        self.grid = grid
        self.rng = np.random.default_rng(123)

    def choose(self, P):
        c = self.criterion
        if "r" in c:
            c, m = c.split("r")
            out = self.crit(P, c)
            order = np.argsort(out, axis=1)[:, :int(m)]
            pick = self.rng.integers(int(m), size=len(P))
            return order[np.arange(len(P)), pick]
        if "s" in c:                      # softmax over the relative criterion
            c, tau = c.split("s")
            out = self.crit(P, c)
            rel = out / out.min(1, keepdims=True) - 1
            w = np.exp(-rel / float(tau)); w /= w.sum(1, keepdims=True)
            u = self.rng.random((len(P), 1))
            return np.minimum((w.cumsum(1) < u).sum(1), w.shape[1] - 1)
        return np.argmin(self.crit(P, c), axis=1)

    def crit(self, P, c):
        if c == "H":
            logP = np.log(np.where(P > 0, P, 1.0)); PlogP = P * logP
            out = 0
            for o in range(2):
                Lo = self.L[o, 1:]
                out = out + _xlogx(P @ Lo.T) - PlogP @ Lo.T - P @ self.LlogL[o].T
            return out
        if c in ("Vt", "Vl", "Vq"):
            tt = self.t if c == "Vt" else np.exp(self.t) if c == "Vl" else np.exp(self.t / 2)
            out = 0
            for o in range(2):
                Lo = self.L[o, 1:]
                A = P @ Lo.T; B = (P * tt) @ Lo.T; C = (P * tt ** 2) @ Lo.T
                out = out + C - B ** 2 / np.maximum(A, 1e-300)
            return out
        if c in ("Ha", "Ht"):
            idx, nb = (self.alpha_idx, len(self.grid.alpha)) if c == "Ha" else (self.tbin, self.nb)
            Bm = np.zeros((P.shape[1], nb)); Bm[np.arange(P.shape[1]), idx] = 1
            out = 0
            for o in range(2):
                Lo = self.L[o, 1:]
                M = (P[:, None, :] * Lo[None]) @ Bm           # (n, Lv, nb)
                out = out + _xlogx(M.sum(-1)) - _xlogx(M).sum(-1)
            return out
        raise ValueError(c)


def seq_counts(p, levels, grid, trials, catch, rng, crit="H", share=0.0, post=None, fixed=(), fixed_n=0):
    """Observers one after another; observer j's prior = (earlier observers' likelihood)^share."""
    S, O, W = p.shape
    post = post or Post(levels, grid, crit)
    G = grid.size
    acc = np.zeros((S, G))                            # log likelihood of the earlier observers
    k, n = np.zeros((S, W)), np.zeros((S, W))
    base, extra = divmod(trials, D.CONDITIONS)
    for j in range(O):
        n_main = base + (rng.random(S) < extra / D.CONDITIONS)
        kinds = D.trial_kinds(n_main, catch, rng)
        lp = share * acc
        own = np.zeros((S, G))
        cnt = np.zeros(S, int)
        for kind, who in D.trial_steps(kinds):
            if kind == 1:
                z = lp[who] + own[who]
                P = np.exp(z - z.max(1, keepdims=True)); P /= P.sum(1, keepdims=True)
                col = 1 + post.choose(P)
                if fixed_n:
                    f = cnt[who] < fixed_n
                    if f.any():
                        col[f] = 1 + np.searchsorted(levels, np.asarray(fixed)[(j + cnt[who][f]) % len(fixed)])
                cnt[who] += 1
            else:
                col = np.zeros(who.size, int)
            yes = rng.random(who.size) < p[who, j, col]
            ll = post.logL[np.where(yes, 0, 1), col]
            own[who] += ll
            np.add.at(k, (who, col), yes); np.add.at(n, (who, col), 1)
        acc += own
    return k, n


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--studies", type=int, default=100)
    ap.add_argument("--trials", type=int, nargs="+", default=[60, 120, 240])
    ap.add_argument("--targets", type=float, nargs="*", default=[2.0, 10.0, 18.0])
    ap.add_argument("--variants", nargs="+", default=["H:0"])
    ap.add_argument("--image", action="store_true")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--grid", default=None, help="json overrides of [adaptive]")
    a = ap.parse_args()
    ex = load_experiment_config(None)
    sim, catch = ex.simulate, ex.experiment.catch_per_condition
    grid = ParamGrid.from_config(ex.adaptive)
    if a.grid:
        d = dict(alpha_min=ex.adaptive.alpha_min, alpha_max=ex.adaptive.alpha_max, alpha_n=ex.adaptive.alpha_n,
                 beta=ex.adaptive.beta, gamma=ex.adaptive.gamma, lam=ex.adaptive.lam)
        d.update(json.loads(a.grid))
        grid = ParamGrid.geometric(d["alpha_min"], d["alpha_max"], d["alpha_n"], d["beta"], d["gamma"], d["lam"])
    levels = np.asarray(load_config(os.path.join(ROOT, "config/adaptive.toml")).quantize.eps, float)
    paper = np.asarray(load_config(os.path.join(ROOT, "config/default.toml")).quantize.eps, float)
    cols = 1 + np.searchsorted(levels, paper)
    x = np.concatenate([[0.0], levels])
    rng = np.random.default_rng(a.seed)
    unit = threshold(0.25, 1.0, sim.beta, sim.gamma, sim.lam).value
    pops = []
    for target in a.targets:
        tab = D.weibull_tables(target / unit, sim.beta, sim.gamma, sim.lam, levels, sim.participants, a.studies,
                               sim.alpha_spread, rng)
        pops.append((f"w{target:g}", tab, np.full(a.studies, target)))
    if a.image:
        tab, tr = D.image_tables(levels, sim.participants, a.studies, rng, os.path.join(ROOT, "out/adaptive/manifest.csv"))
        pops.append(("image", tab, tr))
    posts = {}
    t0 = time.time()
    for name, tab, tr in pops:
        K, N = D.constant_counts(tab, cols, catch, np.random.default_rng(a.seed + 1))
        base = D.summarise(D.fit_all(x, K, N, 0, a.seed, a.workers), tr)
        line = [f"{name:6s} const rmse {base['rmse']:.3f} med {base['mae50']:.3f}"]
        for v in a.variants:
            if v.startswith("fix="):
                # fix=eps*count,eps*count,... pooled over the observers (round robin), counts for 11 observers
                alloc = [(float(a.split("*")[0]), int(a.split("*")[1])) for a in v[4:].split(",")]
                rr = np.random.default_rng(a.seed + 3)
                S, O, W = tab.shape
                K, N = np.zeros((S, W)), np.zeros((S, W))
                j = 0
                for e, m in alloc:
                    c = 0 if e == 0 else 1 + int(np.searchsorted(levels, e))
                    for _ in range(m):
                        K[:, c] += rr.random(S) < tab[:, j % O, c]; N[:, c] += 1; j += 1
                K, N = K[:, None], N[:, None]
                r = D.summarise(D.fit_all(x, K, N, 0, a.seed, a.workers), tr)
                line.append(f"  {v:30s} n={int(N[0, 0].sum())} {r['rmse'] / base['rmse']:5.2f} (med {r['mae50'] / base['mae50']:4.2f}"
                            + (f", nofit {r['no_fit']}" if r['no_fit'] else "") + ")")
                continue
            parts = v.split(":")
            crit, share = parts[0], float(parts[1])
            fixed_n = int(parts[2]) if len(parts) > 2 else 0
            fixed = [float(e) for e in parts[3].split(",")] if len(parts) > 3 else ()
            post = posts.setdefault(crit, Post(levels, grid, crit))
            cells = []
            for T in a.trials:
                K, N = seq_counts(tab, levels, grid, T, catch, np.random.default_rng(a.seed + 2 + T), crit, share, post,
                                  fixed, fixed_n)
                K, N = K[:, None], N[:, None]
                r = D.summarise(D.fit_all(x, K, N, 0, a.seed, a.workers), tr)
                if os.environ.get("ALLOC"):
                    print(name, v, T, "alloc", " ".join(f"{e:g}:{m:.1f}" for e, m in zip(x, N[:, 0].mean(0))), flush=True)
                cells.append(f"{T}:{r['rmse'] / base['rmse']:5.2f} (med {r['mae50'] / base['mae50']:4.2f}"
                             + (f", nofit {r['no_fit']}" if r['no_fit'] else "") + ")")
            line.append(f"  {v:14s} " + "  ".join(cells))
        print("\n".join(line), flush=True)
    print(f"total {time.time() - t0:.0f} s")


if __name__ == "__main__":
    main()
