"""Benchmark: LPCA against LPCA+ (Filip et al. 2008, Section 9.1, Table 4), in one run.

Per material: the local PCA of Müller et al. 2003 (r = 5 clusters, c = 10
components) on all images (LPCA) and on the k preserved images of the
substitution index at ε (LPCA+, the rest restored through the index, eq. 2);
time and traced peak memory of the compression, compression ratios by the
paper's formula ``M·N + 3·r·k·(1+4c)``, by that formula plus the 4-byte
per-texel weights, and by every stored byte, and ΔE76 (CIE LAB) against the
full BTF, mean and 95th percentile.  The last lines give LPCA/LPCA+ time and
memory ratios (the paper: about 4× and 3×) and the compression ratios (the
paper: 1:125–1:319 for LPCA+ against 1:48 for LPCA at 100×100 texels).

Materials: by default two of the eight, ``impalla`` and ``wood_dark`` (the
largest and the smallest σ3, so the largest and the smallest k at their
threshold), which keeps one run at a few minutes on two cores (one LPCA of
4096 texels × 19 683 values takes 1–3 minutes); ``--all`` runs the eight
default materials of ``config/default.toml``.  They are resolved like
``stimuli`` does (cache ``cache/materials``, synthesised when missing; point
``--cache-dir`` at another project's cache to reuse its materials);
``--synthetic`` uses a real-like random BTF made here instead.  The threshold
is ``--eps`` for every material, or εσ = s·σ3 of ``--scaling FILE`` (the
analysis' scaling.json read by :func:`stimuli.scaling_file.load_scaling`, mean
over its illuminations), as Section 9 uses the thresholds.  The index comes
from :func:`stimuli.reduction.quantize.quantize_btf` (cached); the compressions
are always recomputed (this is their timing).

    .venv/bin/python bench/compress.py [--materials alu wool | --all] [--eps 6 | --scaling F] [--r 5] [--c 10]
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.join(HERE, "..")
sys.path.insert(0, ROOT)

from stimuli.materials.btf import BTF  # noqa: E402
from stimuli.compression.lpca_plus import compare  # noqa: E402
from stimuli.config import load_config  # noqa: E402
from stimuli.materials.directions import ubo81  # noqa: E402
from stimuli.reduction.quantize import quantize_btf  # noqa: E402
from stimuli.reduction.statistics import btf_statistics  # noqa: E402
from stimuli.scaling_file import load_scaling  # noqa: E402


def real_like_btf(size: int = 64, seed: int = 0) -> BTF:
    """A random BTF with what LPCA sees in measured data: shading by a periodic
    height field, a glossy lobe, parallax, a coloured albedo texture (81×81)."""
    rng = np.random.default_rng(seed)
    lights = views = ubo81()
    y, x = np.mgrid[0:size, 0:size] * (2 * np.pi / size)
    h = sum(rng.uniform(0.3, 1.0) * np.sin(kx * x + ky * y + rng.uniform(0, 2 * np.pi))
            for kx, ky in rng.integers(1, 6, (6, 2)))
    h /= np.abs(h).max()
    gy, gx = np.gradient(h * size / 20.0, axis=(0, 1))
    nrm = np.stack([-gx, -gy, np.ones_like(h)], -1)
    nrm /= np.linalg.norm(nrm, axis=-1, keepdims=True)
    f = np.fft.rfft2(rng.standard_normal((size, size)))
    k = np.hypot(*np.meshgrid(np.fft.fftfreq(size), np.fft.rfftfreq(size), indexing="ij"))
    tex = np.fft.irfft2(f / (1 + (k * size / 6) ** 2), s=(size, size))
    tex = (tex - tex.mean()) / tex.std()
    alb = 0.3 * np.exp(0.35 * tex[..., None] * np.array([1.0, 0.8, 0.6])) * (0.8 + 0.2 * h[..., None])
    imgs = np.empty((len(views), len(lights), size, size, 3), np.float32)
    lv = lights.vectors
    for v, vd in enumerate(views.vectors):
        s = np.tan(np.radians(min(views.theta[v], 80.0))) * size / 60.0
        dy = int(round(s * np.sin(np.radians(views.phi[v]))))
        dx = int(round(s * np.cos(np.radians(views.phi[v]))))
        a = np.roll(alb, (dy, dx), axis=(0, 1))
        n_ = np.roll(nrm, (dy, dx), axis=(0, 1))
        dif = np.clip(np.einsum("yxc,ic->iyx", n_, lv), 0, None)
        hv = lv + vd
        hv /= np.linalg.norm(hv, axis=-1, keepdims=True)
        spec = 0.4 * np.clip(np.einsum("yxc,ic->iyx", n_, hv), 0, None) ** 30
        imgs[v] = a[None] * (0.03 + dif[..., None]) + spec[..., None]
    return BTF(imgs, lights, views, {"source": "bench/compress real_like_btf", "seed": seed})


DEFAULT_SUBSET = ("impalla", "wood_dark")


def materials(names, cfg, cache_dir):
    from stimuli.materials.resolve import resolve_material
    for name in names:
        yield name, resolve_material(name, cfg.materials, cache_dir, progress=False)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--materials", nargs="*", default=None,
                    help=f"names (default: {' '.join(DEFAULT_SUBSET)})")
    ap.add_argument("--all", action="store_true", help="the eight default materials of the config")
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--eps", type=float, default=6.0, help="threshold of the index (default 6)")
    g.add_argument("--scaling", default=None, help="scaling.json: each material at its eps_sigma")
    ap.add_argument("--r", type=int, default=5)
    ap.add_argument("--c", type=int, default=10)
    ap.add_argument("--max-iter", type=int, default=50)
    ap.add_argument("--float16-weights", action="store_true")
    ap.add_argument("--synthetic", action="store_true", help="use the real-like random BTF only")
    ap.add_argument("--cache-dir", default=os.path.join(ROOT, "cache"))
    args = ap.parse_args()
    cfg = load_config(os.path.join(ROOT, "config", "default.toml"))
    cache_dir = Path(args.cache_dir)
    scaling = None
    if args.scaling:
        scaling = load_scaling(args.scaling)
    wdt = np.float16 if args.float16_weights else np.float32
    names = list(cfg.materials.names) if args.all else (args.materials or list(DEFAULT_SUBSET))
    gen = [("real_like", real_like_btf())] if args.synthetic else materials(names, cfg, cache_dir)
    summary = []
    for name, btf in gen:
        t0 = time.perf_counter()
        eps = args.eps
        if scaling is not None:
            eps = scaling.eps_sigma(btf_statistics(btf.images).sigma3)
        # the config's list hits the cache of `make stimuli`
        eps_list = sorted(set(cfg.quantize.eps)) if eps in cfg.quantize.eps else [eps]
        q = quantize_btf(btf, eps_list, cfg.quantize.eta, cache_dir=cache_dir)
        I = q.index_for(eps)
        tq = time.perf_counter() - t0
        H, W = btf.shape_xy
        print(f"\n=== {name}: {H}x{W} texels, {btf.ni}x{btf.nv} images, eps = {eps:.3g}, "
              f"eta = {cfg.quantize.eta:g}, r = {args.r}, c = {args.c} "
              f"(index {'cached' if q.from_cache else 'computed'} in {tq:.1f} s)")
        text, rows = compare(btf, I, args.r, args.c, weight_dtype=wdt, max_iter=args.max_iter)
        print(text, flush=True)
        summary.append((name, eps, rows))
    print("\nsummary: material, eps, k, time LPCA/LPCA+, memory LPCA/LPCA+, C.R. LPCA | LPCA+ "
          "(formula, formula+weights, bytes), dE mean LPCA | LPCA+")
    for name, eps, rows in summary:
        a, b, rt = rows["LPCA"], rows["LPCA+"], rows["ratio"]
        print(f"{name:14s} eps={eps:4.2f} k={b['k']:5d}  time x{rt['time']:.2f}  mem x{rt['memory']:.2f}  "
              f"1:{a['ratio_paper']:.0f} 1:{a['ratio_paper_weights']:.0f} 1:{a['ratio_bytes']:.0f} | "
              f"1:{b['ratio_paper']:.0f} 1:{b['ratio_paper_weights']:.0f} 1:{b['ratio_bytes']:.0f}  "
              f"dE {a['dE_mean']:.2f} | {b['dE_mean']:.2f}")
    if summary:
        tr = [r["ratio"]["time"] for _, _, r in summary]
        mr = [r["ratio"]["memory"] for _, _, r in summary]
        print(f"geometric mean over {len(summary)}: time x{np.exp(np.mean(np.log(tr))):.2f}, "
              f"memory x{np.exp(np.mean(np.log(mr))):.2f} (the paper: about 4x and 3x; "
              f"C.R. 1:125-1:319 against 1:48 at 100x100 texels)")


if __name__ == "__main__":
    main()
