"""Benchmark: the computational observer's image difference and the cost of a simulated run.

Three tables, each measured in this one run:

1. **Per stimulus pair at 800 × 800** (the paper's stimulus size) at the paper's
   61.9 px/deg: our S-CIELAB pipeline (mask, opponent transform, FFT
   filtering, ΔE76; :func:`experiment.observers.difference.compare_images`) against
   NVIDIA ꟻLIP (``flip-evaluator``, the baseline) on the same pair.  Columns:
   best of ``--repeat`` wall times, peak traced memory, and the time ratio
   FLIP / ours.  The error column for ours is max |ΔE(fast) − ΔE(reference)|
   of the fast float32 path against the direct-convolution float64 reference on
   a 32 × 32 crop of the same pair at the same pixels per degree (the reference
   is O(R²) per pixel, R = 537 px: not runnable at 800²).
2. **Agreement with FLIP** over a set of distortions of a 200 × 200 stimulus
   (noise, blur, shifted highlight, tint, texture change, at several strengths):
   Pearson r of log pooled differences and Spearman ρ, both metrics under the
   same mask and Minkowski pooling (p = 4), and under the mean over the mask.
3. **A simulated run, 11 observers × N stimuli** (N = 240 as in the paper) of
   800 × 800 synthetic pairs: with the cache (one comparison per distinct pair,
   then a second run that finds everything cached) against no cache (one
   comparison per observer and stimulus: 11 N; measured on ``--nocache-pairs``
   pairs × 11 and extrapolated, the table says so).

    .venv/bin/python bench/observer.py [--pairs 240] [--repeat 3] [--quick]
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests"))  # fixtures.pairs

from benchlib import measure  # noqa: E402
from experiment.observers.image import ImageObserverModel, ObserverConfig  # noqa: E402
from experiment.observers import difference as D  # noqa: E402
from fixtures import pairs as F  # noqa: E402
from stimuli.manifest import read_manifest, write_manifest  # noqa: E402

PPD = D.Display().ppd()
MB = 1 / 2 ** 20


def pair_800(eps=9.0, size=800, material="cloth", seed=0):
    m = F.SYNTH_MATERIALS[material]
    kw = dict(seed=seed, contrast=m.contrast, grain_px=m.grain_px * size / 64, tint=m.tint)
    ref = F.to_png_array(F.render_disc(size, **kw))
    off = F.degradation(size, material, "sphere", eps, seed)
    return ref, F.to_png_array(F.render_disc(size, texture_offset=off, **kw))


def table_per_pair(repeat: int):
    a, b = pair_800()
    params = D.MetricParams(ppd=PPD)
    D.compare_images(a, b, params)                      # warm-up (FFT plans, imports)
    D.flip_map(a, b, PPD)
    rows = []
    for name, fn in (("ours: S-CIELAB (FFT, float32)", lambda: D.compare_images(a, b, params)),
                     ("baseline: FLIP (flip-evaluator)", lambda: (D.flip_map(a, b, PPD), D.object_mask(a, b, 6)))):
        best, peak = np.inf, 0
        for _ in range(repeat):
            _, dt, pk = measure(fn)
            best, peak = min(best, dt), max(peak, pk)
        rows.append((name, best, peak))
    c = slice(384, 416)
    t0 = time.perf_counter()
    ref = D.scielab_map(a[c, c], b[c, c], PPD, implementation="reference")
    t_ref = time.perf_counter() - t0
    err = float(np.max(np.abs(D.scielab_map(a[c, c], b[c, c], PPD) - ref)))
    t_flip = rows[1][1]
    print(f"\n1. one stimulus pair, 800 x 800 at {PPD:.1f} px/deg (best of {repeat})")
    print(f"{'metric':34s} {'time s':>8s} {'peak MiB':>9s} {'FLIP/this':>10s} {'max err vs reference':>22s}")
    print(f"{rows[0][0]:34s} {rows[0][1]:8.3f} {rows[0][2] * MB:9.0f} {t_flip / rows[0][1]:10.2f} "
          f"{err:15.1e} ΔE (32² crop; reference took {t_ref:.1f} s)")
    print(f"{rows[1][0]:34s} {rows[1][1]:8.3f} {rows[1][2] * MB:9.0f} {1.0:10.2f} {'(baseline)':>22s}")
    return rows[0][1]


def table_agreement(size=200):
    from scipy.stats import pearsonr, spearmanr
    ref = F.render_disc(size, grain_px=1.5 * size / 64)
    dists = {}
    for s in (0.005, 0.01, 0.02, 0.04, 0.08):
        dists[f"noise {s}"] = F.add_noise(ref, s)
    for s in (0.5, 1.0, 2.0, 3.0):
        dists[f"blur {s}px"] = F.blur(ref, s)
    for s in (0.02, 0.05, 0.1, 0.2, 0.3):
        dists[f"highlight +{s}"] = F.render_disc(size, grain_px=1.5 * size / 64, highlight=(-0.35 + s, -0.35))
    for s in (0.02, 0.05, 0.1):
        dists[f"tint {s}"] = F.render_disc(size, grain_px=1.5 * size / 64, tint=(1.0, 0.85 + s, 0.7))
    for s in (0.1, 0.3, 0.6):
        dists[f"texture {s}"] = F.render_disc(size, grain_px=1.5 * size / 64,
                                              texture_offset=s * F.band_noise(size, 1.5 * size / 64, 99))
    a8 = F.to_png_array(ref)
    res = {"minkowski p=4": ([], []), "mean over mask": ([], [])}
    for img in dists.values():
        b8 = F.to_png_array(img)
        m = D.object_mask(a8, b8, D.margin_pixels(D.MetricParams(ppd=PPD)))
        o, f = D.scielab_map(a8, b8, PPD), D.flip_map(a8, b8, PPD)
        res["minkowski p=4"][0].append(D.pool_map(o, m, PPD, p=4.0))
        res["minkowski p=4"][1].append(D.pool_map(f, m, PPD, p=4.0))
        res["mean over mask"][0].append(o[m].mean())
        res["mean over mask"][1].append(f[m].mean())
    print(f"\n2. agreement with FLIP over {len(dists)} distortions of a {size}² stimulus "
          f"(noise, blur, highlight shift, tint, texture)")
    print(f"{'pooling':18s} {'Pearson r (log)':>16s} {'Spearman rho':>13s}")
    for k, (o, f) in res.items():
        print(f"{k:18s} {pearsonr(np.log(o), np.log(f)).statistic:16.3f} {spearmanr(o, f).statistic:13.3f}")


def synthetic_run_manifest(root: Path, n_pairs: int, size=800) -> Path:
    """n_pairs distinct 800² pairs: 8 material variants × objects × ε, references shared."""
    mats = list(F.SYNTH_MATERIALS)
    objs = list(F.SYNTH_OBJECTS)
    eps = (3.0, 6.0, 9.0, 12.0, 15.0, 18.0)
    rows, refs = [], {}
    i = 0
    while len(rows) < n_pairs:
        variant, rest = divmod(i, len(objs) * len(eps))
        obj, e = objs[rest // len(eps)], eps[rest % len(eps)]
        mat = mats[variant % len(mats)]
        seed = variant
        m = F.SYNTH_MATERIALS[mat]
        kw = dict(seed=seed, contrast=m.contrast, grain_px=m.grain_px * size / 64, tint=m.tint)
        key = (mat, seed)
        if key not in refs:
            rel = f"{mat}{seed}/reference.png"
            refs[key] = (rel, F.write_png(root / rel, F.to_png_array(F.render_disc(size, **kw))))
        ref_rel, ref_sha = refs[key]
        test_rel = f"{mat}{seed}/{obj}_eps{e:04.1f}.png"
        off = F.degradation(size, mat, obj, e, seed)
        sha = F.write_png(root / test_rel, F.to_png_array(F.render_disc(size, texture_offset=off, **kw)))
        rows.append(dict(stimulus_id=f"{obj}-point-{mat}{seed}-eps{e:04.1f}", pair_kind="reduction",
                         material=f"{mat}{seed}", object=obj, illumination="point", eps=e,
                         reference_png=ref_rel, test_png=test_rel, width=size, height=size, k=0,
                         n_images=0, sigma1=0.0, sigma2=0.0, sigma3=0.0, exposure=1.0, btf_hash="synthetic",
                         index_hash="", scene_hash="synthetic", reference_sha256=ref_sha, test_sha256=sha))
        i += 1
    return write_manifest(root / "manifest.csv", rows)


def table_run(n_pairs: int, n_obs: int, nocache_pairs: int):
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        t0 = time.perf_counter()
        manifest = synthetic_run_manifest(root / "stim", n_pairs)
        t_make = time.perf_counter() - t0
        rows = read_manifest(manifest)
        cfg = ObserverConfig(cache_dir=str(root / "cache"))
        rng = np.random.default_rng(0)

        def run():
            model = ImageObserverModel(cfg, manifest, rows)
            obs = model.draw_observers(n_obs, rng)
            answers = [[rng.random() < o.p_yes(r) for r in rows] for o in obs]
            return model, answers

        (m1, _), t_cold, pk_cold = measure(run)
        (m2, _), t_warm, pk_warm = measure(run)
        # No cache: every observer compares every pair itself.
        sub = rows[:nocache_pairs]
        params = cfg.metric_params()

        def nocache():
            for _ in range(n_obs):
                for r in sub:
                    D.compare_files(manifest.parent / r["reference_png"], manifest.parent / r["test_png"], params)
        _, t_sub, pk_sub = measure(nocache)
        per = t_sub / (n_obs * len(sub))
        t_nocache = per * n_obs * n_pairs
        print(f"\n3. a simulated run: {n_obs} observers x {n_pairs} stimuli of 800², S-CIELAB "
              f"(making the {n_pairs} synthetic pairs took {t_make:.0f} s, not counted)")
        print(f"{'scenario':44s} {'comparisons':>11s} {'time s':>9s} {'peak MiB':>9s} {'no-cache/this':>14s}")
        print(f"{'cache, first run (cold)':44s} {m1.cache.computed:11d} {t_cold:9.1f} {pk_cold * MB:9.0f} "
              f"{t_nocache / t_cold:14.1f}")
        print(f"{'cache, second run (all cached)':44s} {m2.cache.computed:11d} {t_warm:9.3f} {pk_warm * MB:9.0f} "
              f"{t_nocache / t_warm:14.0f}")
        print(f"{'no cache (extrapolated from ' + str(n_obs) + ' x ' + str(len(sub)) + ' measured)':44s} "
              f"{n_obs * n_pairs:11d} {t_nocache:9.1f} {pk_sub * MB:9.0f} {1.0:14.1f}")
        print(f"per comparison: {per:.3f} s without cache (read 2 PNGs + compare), "
              f"{t_cold / max(m1.cache.computed, 1):.3f} s amortised in the cold cached run")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--pairs", type=int, default=240, help="stimuli of the simulated run (the paper: 240)")
    ap.add_argument("--observers", type=int, default=11)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--nocache-pairs", type=int, default=2)
    ap.add_argument("--quick", action="store_true", help="24 pairs, one repeat: a smoke run")
    a = ap.parse_args(argv)
    if a.quick:
        a.pairs, a.repeat = 24, 1
    print(f"bench/observer: S-CIELAB (Zhang & Wandell 1996) vs FLIP at {PPD:.1f} px/deg "
          f"(1600 px over 40.6 cm at 0.9 m); {os.cpu_count()} CPUs")
    table_per_pair(a.repeat)
    table_agreement()
    table_run(a.pairs, a.observers, a.nocache_pairs)


if __name__ == "__main__":
    main()
