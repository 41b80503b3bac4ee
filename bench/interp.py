"""Benchmark: the continuous BTF lookup of stimuli.materials.interp (docs/architecture.md, "Rendering").

1. Triangle location + barycentric weights on the 81 UBO directions, queries
   uniform on the hemisphere (a quarter of them beyond the 75° ring, where the
   boundary clamp works): the per-query reference loop against the vectorised
   ``fast`` (scipy find_simplex + closed-form affine maps) and ``grid`` (a
   candidate table over the disk) paths, for 1e4 and 1e6 queries; time, ratio
   and the largest weight difference (as dense per-direction weights).  At 1e6
   the reference runs on the first ``--ref-limit`` queries and its time is
   scaled up (marked ``est``) unless ``--full-ref``.
2. ``btf_lookup`` throughput for 800×800×4 queries (an 800² stimulus with 2×2
   supersampling), 81×81 directions, ``--size``² texels: time, queries per second
   and traced peak memory (the BTF itself excluded; a second, traced run),
   with and without a substitution index; the reference path is checked on a
   subset.

    .venv/bin/python bench/interp.py [--quick] [--size 64] [--ref-limit 100000] [--full-ref]
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, ".."))
sys.path.insert(0, HERE)

from benchlib import measure  # noqa: E402

from stimuli.materials.btf import BTF  # noqa: E402
from stimuli.materials.directions import ubo81  # noqa: E402
from stimuli.materials.interp import btf_lookup  # noqa: E402
from stimuli.materials.triangulation import DirectionTriangulation  # noqa: E402


def hemisphere(n, seed):
    q = np.random.default_rng(seed).normal(size=(n, 3))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[:, 2] = np.abs(q[:, 2])
    return q


def timed(fn, *args):
    """``(result, seconds)``, untraced: tracemalloc slows the reference's many
    small allocations about tenfold."""
    t0 = time.perf_counter()
    out = fn(*args)
    return out, time.perf_counter() - t0


def max_dense_diff(tri, a, b):
    """Largest difference of two (index, weight) results as dense weights, in blocks."""
    worst = 0.0
    r = np.arange(len(a[0]))
    for c0 in range(0, len(r), 50000):
        sl = slice(c0, c0 + 50000)
        da = np.zeros((len(r[sl]), tri.n))
        db = np.zeros_like(da)
        rr = np.arange(len(r[sl]))
        for k in range(3):
            da[rr, a[0][sl, k]] += a[1][sl, k]
            db[rr, b[0][sl, k]] += b[1][sl, k]
        worst = max(worst, float(np.abs(da - db).max()))
    return worst


def bench_locate(sizes, ref_limit, full_ref):
    tri = DirectionTriangulation(ubo81())
    tri.locate(hemisphere(10, 0))                 # scipy import, first-call costs
    tri.locate(hemisphere(10, 0), "grid")         # builds the candidate table
    table = tri.grid_table()[0]
    print(f"triangle location + weights: 81 UBO directions, {len(tri.simplices)} triangles, "
          f"{len(tri.hull_edges)} hull edges, grid {table.shape[0]}² cells × {table.shape[2]} "
          f"candidates")
    hdr = (f"{'queries':>9}{'ref s':>11}{'fast s':>9}{'ratio':>8}{'maxdiff':>10}"
           f"{'grid s':>9}{'ratio':>8}{'maxdiff':>10}")
    print(hdr)
    print("-" * len(hdr))
    for n in sizes:
        q = hemisphere(n, 1)
        nref = n if full_ref else min(n, ref_limit)
        ref, t_ref = timed(tri.locate, q[:nref], "reference")
        est = n / nref
        fast, t_fast = timed(tri.locate, q, "fast")
        grid, t_grid = timed(tri.locate, q, "grid")
        d_fast = max_dense_diff(tri, ref, (fast[0][:nref], fast[1][:nref]))
        d_grid = max_dense_diff(tri, ref, (grid[0][:nref], grid[1][:nref]))
        ref_txt = f"{t_ref * est:.2f}" + (" est" if est > 1 else "")
        print(f"{n:>9}{ref_txt:>11}{t_fast:>9.3f}{t_ref * est / t_fast:>8.0f}{d_fast:>10.1e}"
              f"{t_grid:>9.3f}{t_ref * est / t_grid:>8.0f}{d_grid:>10.1e}")
        if est > 1:
            print(f"{'':>9}(reference timed on the first {nref} queries and scaled ×{est:g}; "
                  f"differences over those)")


def bench_lookup(size, n, check):
    dirs = ubo81()
    rng = np.random.default_rng(2)
    imgs = rng.random((81, 81, size, size, 3), dtype=np.float32)
    btf = BTF(imgs, dirs, dirs)
    # a valid substitution index keeping about a third of the images
    keep = rng.random(btf.n_images) < 0.3
    keep[0] = True
    index = np.full(btf.n_images, -1, np.int32)
    index[~keep] = rng.choice(np.flatnonzero(keep), size=int((~keep).sum()))
    wi, wo = hemisphere(n, 3), hemisphere(n, 4)
    u, v = rng.random(n), rng.random(n)
    # warm the triangulation cache and the caches of the first pass over the images
    btf_lookup(btf, None, wi[:n // 10], wo[:n // 10], u[:n // 10], v[:n // 10])
    side = int(round(np.sqrt(n / 4)))
    print(f"\nbtf_lookup: {n} queries ({side}×{side}×4), 81×81 directions, {size}×{size} texels "
          f"({imgs.nbytes / 2**20:.0f} MiB of float32 images, not counted in the peak)")
    hdr = f"{'case':<22}{'s':>8}{'Mquery/s':>10}{'peak MiB':>10}{'ref maxdiff':>13}"
    print(hdr)
    print("-" * len(hdr))
    for name, idx in [("full data", None), ("substitution index", index)]:
        out, dt = timed(btf_lookup, btf, idx, wi, wo, u, v)
        _, _, peak = measure(btf_lookup, btf, idx, wi, wo, u, v)   # second run, traced
        sub = slice(0, check)
        ref = btf_lookup(btf, idx, wi[sub], wo[sub], u[sub], v[sub], method="reference")
        diff = float(np.abs(ref - out[sub]).max())
        print(f"{name:<22}{dt:>8.2f}{n / dt / 1e6:>10.2f}{peak / 2**20:>10.0f}{diff:>13.1e}")
    print(f"{'':<22}(reference lookup on the first {check} queries; output itself "
          f"{n * 3 * 8 / 2**20:.0f} MiB float64)")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size", type=int, default=64, help="texels per side of the BTF")
    ap.add_argument("--ref-limit", type=int, default=100_000,
                    help="most queries the per-query reference runs on (time scaled up)")
    ap.add_argument("--full-ref", action="store_true", help="run the reference on all 1e6")
    ap.add_argument("--quick", action="store_true", help="1e4 queries, a 200×200×4 lookup")
    args = ap.parse_args()
    sizes = [10_000] if args.quick else [10_000, 1_000_000]
    bench_locate(sizes, args.ref_limit, args.full_ref)
    n = 200 * 200 * 4 if args.quick else 800 * 800 * 4
    bench_lookup(args.size, n, check=2000)


if __name__ == "__main__":
    t0 = time.perf_counter()
    main()
    print(f"\ntotal {time.perf_counter() - t0:.0f} s")
