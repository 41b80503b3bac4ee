"""Benchmark: the similarity matrix A of Section 5, naive NumPy against the fast kernel.

Input: a real-like float32 L* stack of 81 × 81 = 6561 images generated here (a
periodic height field with parallax that grows with the view elevation,
Lambertian shading with an ambient term, a Blinn–Phong highlight and a
textured albedo), so A spreads over roughly 0–50 L* as measured BTFs do.

Per texel size it prints, in one run on the same input:

* ``naive``: :func:`stimuli.reduction.similarity.similarity_naive` (blocked NumPy
  broadcasting, every one of the N² entries).  Run on the first ``--naive-images``
  images and extrapolated by (N / n)² unless ``--naive-full`` (the table says
  which);
* ``fast, all pairs``: the numba kernel without skipping (each pair once);
* ``fast, skip``: the same with the view mask ``hemi_dist < eta`` and the
  coarse-to-fine lower bound for ``eps_max`` (what ``stimuli quantize`` runs).

Columns: wall time, peak memory seen by tracemalloc during the call (NumPy
allocations, including A; the kernel's per-tile scratch is not traced and is
< 1 MiB per thread), max |error| against a float64 brute force over all pairs
of a random sample of images (computed on the same float32 L* values, so it
measures the kernel's accumulation; converting to L* in float32 adds < 2e-5),
the pairs skipped, and the time ratio naive / this.

    .venv/bin/python bench/similarity.py [--quick] [--sizes 16 32 64 256]
"""
from __future__ import annotations

import argparse
import os
import resource
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from benchlib import measure  # noqa: E402  (bench/benchlib.py)
from stimuli.reduction import similarity as S  # noqa: E402
from stimuli.materials.directions import ring_subset, ubo81  # noqa: E402


def real_like_lstar(size: int, lights, views, seed: int = 0) -> np.ndarray:
    """L* stack ``(ni*nv, size²)`` float32, row ``m = v*ni + i``."""
    rng = np.random.default_rng(seed)
    ni, nv = len(lights), len(views)
    y, x = np.mgrid[0:size, 0:size] * (2 * np.pi / size)
    h = sum(rng.uniform(0.3, 1.0) * np.sin(kx * x + ky * y + rng.uniform(0, 2 * np.pi))
            for kx, ky in rng.integers(1, 6, (6, 2)))
    h /= np.abs(h).max()
    gy, gx = np.gradient(h * size / 20.0, axis=(0, 1))  # slopes independent of resolution
    nrm = np.stack([-gx, -gy, np.ones_like(h)], -1)
    nrm /= np.linalg.norm(nrm, axis=-1, keepdims=True)
    f = np.fft.rfft2(rng.standard_normal((size, size)))
    k = np.hypot(*np.meshgrid(np.fft.fftfreq(size), np.fft.rfftfreq(size), indexing="ij"))
    tex = np.fft.irfft2(f / (1 + (k * size / 6) ** 2), s=(size, size))
    alb = 0.3 * np.exp(0.35 * (tex - tex.mean()) / tex.std()) * (0.8 + 0.2 * h)
    L = np.empty((ni * nv, size * size), np.float32)
    lv = lights.vectors
    for v, vd in enumerate(views.vectors):
        # parallax: the texture slides by up to ~6 % of the tile towards the view azimuth
        s = np.tan(np.radians(min(views.theta[v], 80.0))) * size / 60.0
        dy = int(round(s * np.sin(np.radians(views.phi[v]))))
        dx = int(round(s * np.cos(np.radians(views.phi[v]))))
        a = np.roll(alb, (dy, dx), axis=(0, 1))
        n_ = np.roll(nrm, (dy, dx), axis=(0, 1))
        dif = np.clip(np.einsum("yxc,ic->iyx", n_, lv), 0, None)
        hv = lv + vd
        hv /= np.linalg.norm(hv, axis=-1, keepdims=True)
        spec = 0.5 * np.clip(np.einsum("yxc,ic->iyx", n_, hv), 0, None) ** 30
        Y = a[None] * (0.03 + dif) + spec
        L[v * ni:(v + 1) * ni] = (116.0 * np.cbrt(Y) - 16.0).reshape(ni, -1)
    return L


def sample_error(L, A, idx):
    """max |A − float64 brute force| over the finite entries among images ``idx``."""
    ref = S.similarity_bruteforce(L[idx].astype(np.float64))
    sub = A[np.ix_(idx, idx)].astype(np.float64)
    fin = np.isfinite(sub)
    return float(np.abs(sub[fin] - ref[fin]).max()), ref


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[16, 32, 64, 256])
    ap.add_argument("--naive-sizes", type=int, nargs="+", default=[16, 32],
                    help="sizes at which the naive baseline runs")
    ap.add_argument("--naive-images", type=int, default=1024,
                    help="images the naive baseline runs on before extrapolating")
    ap.add_argument("--naive-full", action="store_true", help="run the naive baseline on all images")
    ap.add_argument("--plain-max-size", type=int, default=64,
                    help="largest size at which the no-skip kernel runs")
    ap.add_argument("--eta", type=float, default=0.8)
    ap.add_argument("--eps-max", type=float, default=18.0)
    ap.add_argument("--sample", type=int, default=160, help="images in the error sample")
    ap.add_argument("--quick", action="store_true",
                    help="smoke run: 21 x 21 directions, sizes 16 and 32")
    args = ap.parse_args()
    dirs = ring_subset(ubo81(), 4) if args.quick else ubo81()
    sizes = [16, 32] if args.quick else args.sizes
    ni = nv = len(dirs)
    N = ni * nv
    print(f"similarity A: {ni} x {nv} = {N} images, eta = {args.eta:g}, eps_max = {args.eps_max:g} "
          f"(skip when bound >= {args.eps_max + S.BOUND_MARGIN:g}); {os.cpu_count()} CPUs, "
          f"numba threads {S.numba.get_num_threads()}")
    # compile outside the timings
    w = real_like_lstar(8, dirs.subset(range(3)), dirs.subset(range(2)))
    S.similarity_matrix(w, 3, 2, dirs.subset(range(2)), eta=args.eta, eps_max=1.0, shape_xy=(8, 8))
    S.similarity_matrix(w, 3, 2)
    hdr = (f"{'texels':>7} {'method':<34}{'time s':>9}{'peak MiB':>10}{'max|err| L*':>12}"
           f"{'skipped':>9}{'ratio':>8}")
    print(hdr)
    print("-" * len(hdr))
    rng = np.random.default_rng(1)
    for size in sizes:
        t0 = time.perf_counter()
        L = real_like_lstar(size, dirs, dirs)
        t_gen = time.perf_counter() - t0
        idx = np.sort(rng.choice(N, min(args.sample, N), replace=False))
        t_naive = None
        if size in args.naive_sizes:
            n = N if args.naive_full else min(N, args.naive_images)
            An, dt, peak = measure(S.similarity_naive, L[:n])
            t_naive = dt * (N / n) ** 2
            ref = S.similarity_bruteforce(L[:min(n, args.sample)].astype(np.float64))
            err = float(np.abs(An[:ref.shape[0], :ref.shape[0]] - ref).max())
            note = "all" if n == N else f"{n} imgs, x{(N / n) ** 2:.1f}"
            print(f"{size:>5}^2 {'naive numpy (' + note + ')':<34}{t_naive:>9.2f}"
                  f"{peak / 2**20:>10.0f}{err:>12.1e}{0:>9}{1.0:>8.1f}")
            del An
        runs = []
        if size <= args.plain_max_size:
            runs.append(("fast, all pairs", {}))
        runs.append(("fast, skip (eta, bound)", {"views": dirs, "eta": args.eta,
                                                   "eps_max": args.eps_max}))
        for name, kw in runs:
            sim, dt, peak = measure(S.similarity_matrix, L, ni, nv, shape_xy=(size, size), **kw)
            err, ref = sample_error(L, sim.A, idx)
            skipped = sim.skipped / sim.stats["pairs"]
            ratio = f"{t_naive / dt:>8.0f}" if t_naive else f"{'-':>8}"
            print(f"{size:>5}^2 {name:<34}{dt:>9.2f}{peak / 2**20:>10.0f}{err:>12.1e}"
                  f"{skipped:>8.1%} {ratio}")
            if kw:
                st = sim.stats
                # a skipped pair must be >= eps_max in truth (checked on the sample)
                sub = sim.A[np.ix_(idx, idx)]
                vi = idx // ni
                near = S.hemi_dist_matrix(dirs)[vi][:, vi] < args.eta
                assert np.all(ref[near & ~np.isfinite(sub)] >= args.eps_max)
                fin = sim.A[np.isfinite(sim.A)]
                print(f"{'':>8}  pairs {st['pairs']}: view-masked {st['masked_view']}, "
                      f"bound-skipped {st['skipped_bound']} (grids {st['grids']}), "
                      f"evaluated {st['evaluated']}; evaluated A spans "
                      f"{fin[fin > 0].min():.1f}..{fin.max():.1f} L* (median {np.median(fin):.1f}); "
                      f"input generated in {t_gen:.1f} s")
            del sim
        del L
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**10
    print(f"process peak RSS {rss:.0f} MiB (includes the L* stack of the largest size)")


if __name__ == "__main__":
    main()
