"""Benchmark: what checking a BTF cache's content hash costs (stimuli.materials.btf.load).

A cache of 81 × 81 directions, float32, ``SIZE²`` texels (322 MB at 64², 5.2 GB at
256²) is written with :meth:`BTF.save` into a temporary folder, then loaded three ways:

* baseline, as today's main: ``load(verify=False)``, the hash ``meta.json`` claims is
  trusted (the schema is still checked);
* full check: ``fingerprint.json`` removed, so the content hash is computed from every
  byte (warm: the file in the page cache, as right after a build; cold: its pages
  dropped first with ``posix_fadvise(DONTNEED)``, as after a reboot);
* fingerprint only: the stat fingerprints of ``images.npy`` and ``meta.json`` match the
  record, nothing is hashed (every run of a build after the first).

Time is the best of ``--repeat`` wall-clock runs; peak memory is what tracemalloc sees
(the memory map itself is not an allocation).  The last line puts the eight materials of
the default build against the 2 s no-op budget.

    .venv/bin/python bench/cachecheck.py [--sizes 64 256] [--repeat 3] [--dir /tmp] [--quick]
"""
from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, ".."))
sys.path.insert(0, HERE)

from benchlib import measure  # noqa: E402

from stimuli.materials import btf as btf_mod  # noqa: E402
from stimuli.materials.btf import BTF  # noqa: E402
from stimuli.materials.directions import ring_subset, ubo81  # noqa: E402

N_MATERIALS = 8      # the default build: five paper materials and three validation ones


def write_cache(folder: str, size: int, dirs) -> str:
    """A cache of ``size²`` texels: 81 distinct light images broadcast over the views, so the
    source costs no memory; the cache on disk holds every image as the build's would."""
    rng = np.random.default_rng(0)
    n = len(dirs)
    lights = rng.random((1, n, size, size, 3), dtype=np.float32)
    src = BTF(np.broadcast_to(lights, (n, n, size, size, 3)), dirs, dirs, {"source": "bench"})
    return str(src.save(os.path.join(folder, f"bench-{size}px")))


def drop_pages(path: str) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
        os.posix_fadvise(fd, 0, 0, os.POSIX_FADV_DONTNEED)
    finally:
        os.close(fd)


def best(repeat, fn, before=None):
    runs = []
    for _ in range(repeat):
        if before is not None:
            before()
        _, dt, peak = measure(fn)
        runs.append((dt, peak))
    return min(r[0] for r in runs), max(r[1] for r in runs)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[64], help="texels per side (default 64)")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--dir", default=None, help="where the caches are written (default: the system temp)")
    ap.add_argument("--quick", action="store_true", help="16² texels, 27 x 27 directions, one repeat")
    args = ap.parse_args()
    dirs = ring_subset(ubo81(), 2) if args.quick else ubo81()
    sizes, repeat = ([16], 1) if args.quick else (args.sizes, args.repeat)
    print(f"{'cache':<24}{'check':<34}{'time s':>10}{'peak MiB':>10}{'x full (warm)':>15}")
    for size in sizes:
        root = tempfile.mkdtemp(prefix="cachecheck-", dir=args.dir)
        try:
            p = write_cache(root, size, dirs)
            images, record = os.path.join(p, btf_mod.IMAGES_FILE), os.path.join(p, btf_mod.FINGERPRINT_FILE)
            mb = os.path.getsize(images) / 1e6
            label = f"{size}² ({mb:,.1f} MB)"

            def forget():
                if os.path.exists(record):
                    os.unlink(record)

            def forget_cold():
                forget()
                drop_pages(images)

            def full():
                return btf_mod.stored_hash(btf_mod.load(p))

            rows = [("baseline: hash trusted (main)", best(repeat, lambda: btf_mod.load(p, verify=False))),
                    ("full check, warm page cache", best(repeat, full, forget)),
                    ("full check, cold (pages dropped)", best(repeat, full, forget_cold))]
            full()                                     # leaves a record
            rows.append(("fingerprint only", best(repeat, full)))
            ref = rows[1][1][0]
            for name, (dt, peak) in rows:
                print(f"{label:<24}{name:<34}{dt:>10.4f}{peak / 2**20:>10.2f}{dt / ref:>15.4f}")
            print(f"{'':<24}{N_MATERIALS} materials per run: full check {N_MATERIALS * ref:.2f} s warm, "
                  f"{N_MATERIALS * rows[2][1][0]:.2f} s cold; fingerprint only "
                  f"{N_MATERIALS * rows[3][1][0] * 1e3:.1f} ms (no-op budget 2 s)")
        finally:
            shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
