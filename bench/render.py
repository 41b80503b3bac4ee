"""Benchmark: the deferred renderer against Mitsuba with the ``btf`` plugin, and light counts.

In one run, for one scene (``sphere/grace`` on the synthetic ``corduroy``, 81×81
directions, 64² texels), it prints

1. **renderers**, each against a high-sample reference (``mi.render`` with the
   plugin and the same 144 directional lights, ``--ref-spp`` samples per pixel):
   the deferred renderer (geometry pass + one shading, and one more shading alone,
   which is what each further material × ε costs), and ``mi.render`` with the
   plugin at about the deferred renderer's time (equal time).  Columns: seconds,
   ratio to the deferred time, mean and 99th-percentile CIE ΔE76 over the
   object's fully covered pixels (both images exposed alike);
2. **light count**: the deferred render with N = 16, 36, 144, 576 median-cut lights
   against ``mi.render`` of the *full* environment map (the plugin's cosine
   sampling MIS-combined with the map's importance sampling, ``--env-spp``):
   geometry seconds, shading seconds, ΔE; the last line is the reference's own
   noise (two seeds against each other), the floor under those errors;
3. **make stimuli** on the default config in a fresh output/cache folder: time
   from scratch (synthesis, statistics, similarity, indices, 280 renders) and of
   the second run with nothing changed (``--no-make`` skips this part; it takes
   minutes).

    .venv/bin/python bench/render.py [--size 200] [--ref-spp 4096] [--env-spp 2048] [--no-make]

The Monte Carlo references pick one of the 144 lights at random per sample, so
their noise (printed) is the floor under every ΔE of part 1; raise ``--ref-spp``
to lower it (it falls as 1/√spp).
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from stimuli.colour import linear_to_lab  # noqa: E402
from stimuli.config import load_config  # noqa: E402
from stimuli.materials.resolve import resolve_material  # noqa: E402
from stimuli.variant import mitsuba  # noqa: E402
from stimuli.render.geometry import trace  # noqa: E402
from stimuli.render.plugin import register  # noqa: E402
from stimuli.render.scene import SceneSpec, build, lights_of  # noqa: E402
from stimuli.render.shade import shade  # noqa: E402
from stimuli.render.tonemap import exposure_of  # noqa: E402


def delta_e(a, b, mask, exposure):
    d = np.sqrt(((linear_to_lab(np.clip(a[mask] * exposure, 0, None))
                  - linear_to_lab(np.clip(b[mask] * exposure, 0, None))) ** 2).sum(-1))
    return float(d.mean()), float(np.percentile(d, 99))


def sync(dr):
    dr.sync_thread()


def mi_render(mi, dr, scene, spp, seed=0, integrator=None):
    t0 = time.perf_counter()
    img = mi.render(scene, spp=spp, seed=seed, integrator=integrator)
    out = np.array(img, dtype=np.float64)
    sync(dr)
    return out, time.perf_counter() - t0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size", type=int, default=200, help="image side in pixels (default 200)")
    ap.add_argument("--material", default="corduroy")
    ap.add_argument("--ref-spp", type=int, default=4096)
    ap.add_argument("--env-spp", type=int, default=2048)
    ap.add_argument("--env-size", type=int, default=64, help="image side of the light-count study")
    ap.add_argument("--no-make", action="store_true", help="skip timing `stimuli make`")
    args = ap.parse_args(argv)
    mi, dr = mitsuba()
    register()
    cfg = load_config()
    cache = cfg.resolve(cfg.output.cache_dir)
    btf = resolve_material(args.material, cfg.materials, cache)
    path = next(cache.glob(f"materials/{args.material}-{cfg.materials.size}px-*.btf"))
    print(f"device: Mitsuba variant {mi.variant()}, {os.cpu_count()} CPU cores")
    print(f"scene sphere/grace, {args.material} ({btf.ni}x{btf.nv} directions, "
          f"{btf.shape_xy[0]}^2 texels), {args.size}^2 pixels")

    # --- 1. renderers -------------------------------------------------------------
    spec = SceneSpec("sphere", "grace", "interior_windows", width=args.size, height=args.size)
    lights = lights_of(spec)
    t0 = time.perf_counter()
    geom = trace(spec, btf.lights, btf.views)
    sync(dr)
    t_geom = time.perf_counter() - t0
    t0 = time.perf_counter()
    img, _ = shade(geom, btf)
    t_first = time.perf_counter() - t0
    from stimuli.render.drlookup import DrBTF
    d = DrBTF(btf)
    t0 = time.perf_counter()
    img, samples = shade(geom, btf, None, d)
    t_shade = time.perf_counter() - t0
    t_deferred = t_geom + t_first
    inner = geom.hits == geom.spp
    from stimuli.render.shade import object_mean
    e = exposure_of(object_mean(geom, samples), inner)

    scene = build(spec, bsdf={"type": "btf", "filename": str(path)},
                  emitters=lights.mitsuba_emitters(), with_envmap=False)
    direct = mi.load_dict({"type": "direct", "emitter_samples": 1, "bsdf_samples": 0})
    ref, t_ref = mi_render(mi, dr, scene, args.ref_spp, seed=1, integrator=direct)
    ref2, _ = mi_render(mi, dr, scene, args.ref_spp, seed=4, integrator=direct)
    # equal time: calibrate spp from a short run
    _, t_probe = mi_render(mi, dr, scene, 4, seed=2, integrator=direct)
    spp_eq = max(1, int(4 * t_deferred / max(t_probe, 1e-3)))
    eq, t_eq = mi_render(mi, dr, scene, spp_eq, seed=3, integrator=direct)

    print("\n1. renderers (reference: mi.render + btf plugin, 144 lights, "
          f"{args.ref_spp} spp, {t_ref:.1f} s)")
    print(f"{'renderer':44s} {'seconds':>8s} {'ratio':>7s} {'mean dE':>8s} {'p99 dE':>8s}")
    rows = [("deferred: geometry + first shading", t_deferred, delta_e(img, ref, inner, e)),
            ("deferred: one more shading (per material x eps)", t_shade, delta_e(img, ref, inner, e)),
            (f"mi.render + plugin, equal time ({spp_eq} spp)", t_eq, delta_e(eq, ref, inner, e)),
            ("reference vs itself (other seed): noise floor", t_ref, delta_e(ref2, ref, inner, e))]
    for name, t, (dm, d99) in rows:
        print(f"{name:44s} {t:8.2f} {t / t_deferred:7.2f} {dm:8.3f} {d99:8.3f}")
    print(f"(geometry pass alone {t_geom:.2f} s for {geom.n} hit samples x {len(lights)} lights)")

    # --- 2. light count against the full environment map --------------------------
    spec2 = SceneSpec("sphere", "grace", "interior_windows", width=args.env_size, height=args.env_size)
    full = build(spec2, bsdf={"type": "btf", "filename": str(path)}, with_envmap=True)
    mis = mi.load_dict({"type": "direct", "emitter_samples": 1, "bsdf_samples": 1})
    env_ref, t_env = mi_render(mi, dr, full, args.env_spp, seed=11, integrator=mis)
    env_ref2, _ = mi_render(mi, dr, full, args.env_spp, seed=12, integrator=mis)
    print(f"\n2. light count (reference: mi.render of the full map, {args.env_spp} spp, "
          f"{args.env_size}^2, {t_env:.1f} s)")
    print(f"{'lights':>8s} {'geometry s':>11s} {'shading s':>10s} {'mean dE':>8s} {'p99 dE':>8s}")
    for n in (16, 36, 144, 576):
        ls = lights_of(spec2, n)
        t0 = time.perf_counter()
        g = trace(spec2, btf.lights, btf.views, lights=ls)
        sync(dr)
        tg = time.perf_counter() - t0
        t0 = time.perf_counter()
        im, smp = shade(g, btf, None, d)
        ts = time.perf_counter() - t0
        inner2 = g.hits == g.spp
        e2 = exposure_of(object_mean(g, smp), inner2)
        dm, d99 = delta_e(im, env_ref, inner2, e2)
        print(f"{n:8d} {tg:11.2f} {ts:10.2f} {dm:8.3f} {d99:8.3f}")
    dm, d99 = delta_e(env_ref2, env_ref, inner2, e2)
    print(f"{'noise':>8s} {'':11s} {'':10s} {dm:8.3f} {d99:8.3f}   (reference vs itself, other seed)")

    # --- 3. make stimuli --------------------------------------------------------
    if not args.no_make:
        with tempfile.TemporaryDirectory() as tmp:
            conf = Path(tmp) / "config" / "default.toml"
            conf.parent.mkdir()
            text = (ROOT / "config" / "default.toml").read_text()
            conf.write_text(text.replace('dir = "out/default"', f'dir = "{tmp}/out"')
                            .replace('cache_dir = "cache"', f'cache_dir = "{tmp}/cache"'))
            cmd = [sys.executable, "-m", "stimuli.cli", "-q", "make", "--config", str(conf)]
            times = []
            for label in ("from scratch", "nothing changed"):
                t0 = time.perf_counter()
                # progress bars and logs are captured; only a failure shows them
                done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
                if done.returncode:
                    sys.stderr.write(done.stderr[-4000:])
                    raise SystemExit(f"bench/render: stimuli make failed ({done.returncode})")
                times.append((label, time.perf_counter() - t0))
            print("\n3. make stimuli, default config (8 materials, 5 scenes, 280 renders at "
                  f"{cfg.render.width}^2)")
            for label, t in times:
                print(f"{label:18s} {t:8.1f} s   ratio {t / times[0][1]:.4f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
