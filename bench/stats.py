"""Benchmark: streaming σ1–σ3 (stimuli.reduction.statistics.btf_statistics) against the float64 brute force.

A 6561-image (81 × 81) BTF of 64×64 texels, float32, real-like: a smooth texture
whose brightness and contrast vary with light and view elevation.  Both methods
run in this process on the same array; peak memory is what tracemalloc sees of
each call (NumPy allocations are traced), time is wall-clock.

    .venv/bin/python bench/stats.py [--size 64] [--quick]
"""
from __future__ import annotations

import argparse

import numpy as np

from benchlib import measure  # bench/benchlib.py
from stimuli.materials.directions import ubo81
from stimuli.reduction.statistics import FIELDS, btf_statistics, btf_statistics_reference


def real_like_btf(size: int, n_dirs: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    d = ubo81()
    ci = np.cos(np.radians(d.theta[:n_dirs]))
    cv = np.cos(np.radians(d.theta[:n_dirs]))
    f = np.fft.rfft2(rng.standard_normal((size, size)))
    k = np.hypot(*np.meshgrid(np.fft.fftfreq(size), np.fft.rfftfreq(size), indexing="ij"))
    tex = np.fft.irfft2(f / (1 + (k * 12) ** 2), s=(size, size))
    tex = (tex - tex.mean()) / tex.std()
    out = np.empty((n_dirs, n_dirs, size, size, 3), np.float32)
    tint = np.array([1.0, 0.85, 0.7], np.float32)
    for v in range(n_dirs):
        bright = (0.05 + 0.4 * ci[:, None, None] * (0.6 + 0.4 * cv[v]))
        contrast = 0.3 * (1.2 - ci[:, None, None])
        img = bright * np.exp(contrast * tex[None])
        out[v] = (img[..., None] * tint).astype(np.float32)
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size", type=int, default=64)
    ap.add_argument("--chunk", type=int, default=256)
    ap.add_argument("--quick", action="store_true", help="16x16 texels, 27x27 directions")
    args = ap.parse_args()
    size, n = (16, 27) if args.quick else (args.size, 81)
    imgs = real_like_btf(size, n)
    print(f"BTF: {n}x{n} = {n * n} images of {size}x{size} texels, float32 "
          f"({imgs.nbytes / 2**20:.0f} MiB)")
    ref, t_ref, m_ref = measure(btf_statistics_reference, imgs)
    fast, t_fast, m_fast = measure(btf_statistics, imgs, chunk_images=args.chunk)
    err = max(abs(getattr(fast, f) - getattr(ref, f)) for f in FIELDS)
    rel = max(abs(getattr(fast, f) - getattr(ref, f)) / abs(getattr(ref, f)) for f in FIELDS)
    print(f"{'method':<34}{'time s':>9}{'peak MiB':>10}{'max |err| L*^2':>16}")
    print(f"{'float64 brute force (baseline)':<34}{t_ref:>9.2f}{m_ref / 2**20:>10.0f}{0.0:>16.2e}")
    print(f"{'streaming, chunk=' + str(args.chunk):<34}{t_fast:>9.2f}{m_fast / 2**20:>10.0f}{err:>16.2e}")
    print(f"ratio streaming/baseline: time {t_fast / t_ref:.2f}x, peak memory "
          f"{m_fast / m_ref:.3f}x; max relative error {rel:.1e}")
    sd = fast.sd()
    print("values: " + ", ".join(f"{f}={getattr(fast, f):.2f} (sd {sd[f]:.2f})" for f in FIELDS))


if __name__ == "__main__":
    main()
