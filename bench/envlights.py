"""Benchmark: median cut to 144 lights (Debevec 2005), plain loops against the summed-area table.

In one run it prints

1. the time of ``stimuli.scenes.lights.median_cut_reference`` (plain Python loops) and
   of ``median_cut`` (int64 summed-area table + one ``bincount`` pass) for 144
   lights on a 256 × 128 and a 1024 × 512 map (the procedural interior, and the
   real ``grace.hdr`` probe when ../shared/assets has it), their ratio, and
   whether both produced the same regions (they must);
2. the irradiance error of N = 16, 36, 144, 576 lights against the map's own
   quadrature (``map_irradiance``), relative RMS and max over 400 normals spread
   over the sphere, per map.

Timings are wall clock, best of ``--repeat`` for the fast version, one run of the
reference (it takes seconds at 1024 × 512).

    .venv/bin/python bench/envlights.py [--repeat 5] [--lights 144]
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from stimuli.scenes import lights as L  # noqa: E402
from stimuli.scenes import envmap as E  # noqa: E402

ASSETS = Path(__file__).resolve().parents[1].parent / "shared" / "assets"


def timed(fn, *args, repeat=1):
    best, out = float("inf"), None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn(*args)
        best = min(best, time.perf_counter() - t0)
    return out, best


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=5, help="runs of the fast version (best is shown)")
    ap.add_argument("--lights", type=int, default=L.DEFAULT_LIGHTS)
    args = ap.parse_args(argv)

    maps = {"interior 256×128": E.interior_windows(128), "interior 1024×512": E.interior_windows(512),
            "sky 256×128": E.sky_grass(128)}
    if (ASSETS / "grace.hdr").exists():
        maps["grace.hdr 256×128"] = E.read_envmap(ASSETS / "grace.hdr")
        maps["wells.hdr 256×128"] = E.read_envmap(ASSETS / "wells.hdr")
    else:
        print(f"({ASSETS} absent: real probes skipped)")

    print(f"\nmedian cut to {args.lights} lights")
    print(f"{'map':<20} {'reference s':>12} {'fast s':>10} {'ratio':>8}  same regions  power error")
    for name, env in maps.items():
        if name.startswith("sky") or name.startswith("wells"):
            continue
        ref, t_ref = timed(L.median_cut_reference, env, args.lights)
        fast, t_fast = timed(L.median_cut, env, args.lights, repeat=args.repeat)
        same = bool(np.array_equal(ref.regions, fast.regions))
        perr = np.abs(fast.power.sum(0) / E.total_power(env) - 1).max()
        print(f"{name:<20} {t_ref:12.3f} {t_fast:10.4f} {t_ref / t_fast:8.0f}  {str(same):<12}  {perr:.1e}")

    normals = L.sphere_normals(400)
    print("\nirradiance of N lights vs the map (relative RMS / max over 400 normals)")
    ns = (16, 36, 144, 576)
    print(f"{'map':<20} " + " ".join(f"{'N=' + str(n):>17}" for n in ns))
    for name, env in maps.items():
        exact = L.map_irradiance(env, normals)
        cells = []
        for n in ns:
            irr = L.lights_irradiance(L.median_cut(env, n), normals)
            rms = np.sqrt(np.mean((irr - exact) ** 2)) / np.sqrt(np.mean(exact ** 2))
            mx = np.abs(irr - exact).max() / np.abs(exact).max()
            cells.append(f"{rms:8.2e}/{mx:8.2e}")
        print(f"{name:<20} " + " ".join(cells))


if __name__ == "__main__":
    main()
