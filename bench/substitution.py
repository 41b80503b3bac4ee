"""Benchmark: the substitution index of Table 2, plain-loop reference against numba.

A comes from the fast similarity kernel (with its skips, as ``stimuli quantize``
uses it) on the real-like L* stack of ``bench/similarity.py``.  Per case and ε
the table shows the reference loop's time, the fast version's time (one run
of :func:`stimuli.reduction.substitution.substitution_indices` for all ε together,
parallel over ε, so its time is given once per case), whether the two are
identical, and k(ε).

* a small set (21 × 21 = 441 images): the reference for every ε;
* the full set (81 × 81 = 6561 images): the same (``--ref-eps`` limits the
  ε at which the slow reference runs there).

The fast times exclude the exact-symmetry check of A, which is timed on its
own (it runs once per call of ``substitution_indices``).

    .venv/bin/python bench/substitution.py [--quick] [--size 16]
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

from similarity import real_like_lstar  # noqa: E402  (bench/similarity.py)

from stimuli.reduction import similarity as S  # noqa: E402
from stimuli.reduction import substitution as U  # noqa: E402
from stimuli.materials.directions import ring_subset, ubo81  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size", type=int, default=16, help="texels per side of the L* stack")
    ap.add_argument("--eps", type=float, nargs="+", default=[3, 6, 9, 12, 15, 18])
    ap.add_argument("--eta", type=float, default=0.8)
    ap.add_argument("--ref-eps", type=float, nargs="*", default=None,
                    help="eps at which the reference also runs on 6561 images (default: all)")
    ap.add_argument("--quick", action="store_true", help="small set only")
    args = ap.parse_args()
    eps = sorted(args.eps)
    ref_eps = eps if args.ref_eps is None else args.ref_eps
    cases = [("small", ring_subset(ubo81(), 4))] + ([] if args.quick else [("full", ubo81())])
    # compile outside the timings
    w = np.zeros((4, 4), np.float32)
    U.substitution_indices(w, 2, 2, ubo81().subset([0, 1]), eps, args.eta)
    print(f"substitution index (Table 2): eta = {args.eta:g}, A from {args.size}x{args.size} "
          f"texels (fast kernel, skips for eps_max = {eps[-1]:g})")
    hdr = f"{'case':<14}{'images':>7}{'eps':>6}{'ref s':>9}{'fast s':>9}{'ratio':>8}{'equal':>7}{'k':>7}"
    print(hdr)
    print("-" * len(hdr))
    for name, dirs in cases:
        n = len(dirs)
        L = real_like_lstar(args.size, dirs, dirs)
        sim = S.similarity_matrix(L, n, n, dirs, eta=args.eta, eps_max=eps[-1],
                                  shape_xy=(args.size, args.size))
        A = sim.A
        t0 = time.perf_counter()
        assert S.is_symmetric(A)
        t_sym = time.perf_counter() - t0
        t0 = time.perf_counter()
        fast = U.substitution_indices(A, n, n, dirs, eps, args.eta, check_symmetry=False)
        t_fast = time.perf_counter() - t0
        t0 = time.perf_counter()
        for e, I in zip(eps, fast):
            U.check_index(I, A, n, n, dirs, e, args.eta, full=False)
        t_check = time.perf_counter() - t0
        t0 = time.perf_counter()
        single = U.substitution_index(A, n, n, dirs, eps[0], args.eta, check_symmetry=False)
        t_single = time.perf_counter() - t0
        assert np.array_equal(single, fast[0])
        for j, (e, I) in enumerate(zip(eps, fast)):
            run_ref = name == "small" or e in ref_eps
            if run_ref:
                t0 = time.perf_counter()
                ref = U.substitution_index_reference(A, n, n, dirs, e, args.eta)
                t_ref = time.perf_counter() - t0
                same = bool(np.array_equal(ref, I))
                assert same, f"fast and reference differ at eps={e}"
            tf = t_fast / len(eps)
            print(f"{name:<14}{n * n:>7}{e:>6g}"
                  f"{(f'{t_ref:.2f}' if run_ref else '-'):>9}{tf:>9.3f}"
                  f"{(f'{t_ref / tf:.0f}' if run_ref else '-'):>8}"
                  f"{('yes' if run_ref and same else '-'):>7}{U.preserved_count(I):>7}")
        print(f"{'':<14}all {len(eps)} eps in one run: {t_fast:.3f} s (per eps above is that / "
              f"{len(eps)}); one eps alone ({eps[0]:g}): {t_single:.3f} s; symmetry check of A: "
              f"{t_sym:.3f} s; invariant check of all I: {t_check:.2f} s")
        del A, sim, L


if __name__ == "__main__":
    main()
