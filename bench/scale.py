"""Benchmark: a real-scale BTF through every stage, against today's code where it can run.

A synthetic material, written as a UBO2003 database (8-bit JPEGs, real-like: a smooth
texture whose level and contrast vary with the light and view directions), goes through

    read → statistics → similarity → indices → one render of each default scene

once with this tree's code (the reader streams into a float16 cache, the L* stack is
float16 on disk, a render uploads only the images its scene reads, in float16, at its
mip level) and once with today's code: a ``git archive`` copy of ``--baseline-rev``
(main before issue 18) unpacked in the work folder.  Every stage of every code runs in
its own process, so each has its own peak: the peak of anonymous resident memory
(``RssAnon`` of ``/proc/self/status``, sampled every 20 ms; the pages of a memory-mapped
cache are file-backed and can be dropped, so they are left out), beside ``VmHWM`` (all
resident pages).  The table prints time and peak per stage side by side with their
ratios, and the error of the new code against today's: the read's largest image
difference, the statistics' largest σ difference, A's largest entry difference, k(ε),
and each render's mean and 99th-percentile ΔE over the object (full data, and at ε = 9
under the new code's indices for both codes, so that it measures the renderer alone).
A baseline stage that cannot run (its estimated memory above 80 % of this machine's) is
said and skipped; the later baseline stages then read the new code's files.

    .venv/bin/python bench/scale.py                   # 256² texels, 81 × 81 directions
    .venv/bin/python bench/scale.py --size 64 --width 200
    .venv/bin/python bench/scale.py --full            # 400², 151 × 151: ~37 GB disk, about 2 h

``--full`` checks the free disk before it starts; everything is written to one named
temporary folder (printed), removed afterwards unless ``--keep``.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
#: main before issue 18: "today's code".
BASELINE_REV = "e7ef172"
STAGES = ("read", "statistics", "similarity", "indices", "render")
EPS = (3.0, 6.0, 9.0, 12.0, 15.0, 18.0)
ETA = 0.8


# --- the measured child ----------------------------------------------------------------

class AnonPeak:
    """Peak of RssAnon (kB → bytes), sampled in a thread, and VmHWM at the end."""

    def __init__(self, period: float = 0.02):
        self.period, self.peak, self._stop = period, 0, threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)

    @staticmethod
    def status(key: str) -> int:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith(key + ":"):
                return int(line.split()[1]) * 1024
        return 0

    def _run(self):
        while not self._stop.is_set():
            self.peak = max(self.peak, self.status("RssAnon"))
            self._stop.wait(self.period)

    def __enter__(self):
        self.start_anon = self.status("RssAnon")
        self._t.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._t.join()
        self.peak = max(self.peak, self.status("RssAnon"))
        self.hwm = self.status("VmHWM")


def directions(name: str):
    """The database's directions (this tree's code: today's has no spiral; a child reads
    them from the work folder's ``dirs.json``)."""
    from stimuli.materials.directions import Directions, direction_set
    d = direction_set(name)
    # a UBO2003 file name holds whole degrees: the database's directions are those
    return Directions(np.round(d.theta), np.round(d.phi) % 360)


def child(args) -> dict:
    """One stage of one code; returns what the driver prints and compares."""
    work, code = Path(args.work), args.code
    new = code == "new"
    from stimuli.materials import btf as btf_mod
    from stimuli.materials.directions import Directions
    dirs = Directions.from_dict(json.loads((work / "dirs.json").read_text()))
    own = work / f"{code}.btf"
    btf_path = own if own.exists() else work / "new.btf"
    out: dict = {}
    with AnonPeak() as mem:
        t0 = time.perf_counter()
        if args.stage == "read":
            from stimuli.materials.readers import read_btf
            if new:
                btf = read_btf(work / "db", dirs, dirs, dtype="auto", cache=own)
            else:                                    # today: the whole BTF in memory, then saved
                btf = read_btf(work / "db", dirs, dirs)
                btf.save(own)
            out["dtype"] = str(btf.images.dtype)
        elif args.stage == "warm":
            # compile (and cache) the numba kernels of this code on tiny inputs, so the
            # timed stages measure work, not the JIT
            from stimuli.reduction import similarity as S
            from stimuli.reduction.substitution import substitution_indices
            d2 = dirs.subset([0, 1])
            L = np.random.default_rng(0).random((4, 64)).astype(np.float32) * 100
            sim = S.similarity_matrix(L, 2, 2, d2, eta=ETA, eps_max=9.0, shape_xy=(8, 8))
            substitution_indices(sim.A, 2, 2, d2, [3.0], ETA)
        elif args.stage == "statistics":
            from stimuli.reduction.statistics import btf_statistics
            st = btf_statistics(btf_mod.load(btf_path).images, chunk_images=256)
            out["sigma"] = [st.sigma1, st.sigma2, st.sigma3]
        elif args.stage == "similarity":
            from stimuli.reduction import similarity as S
            btf = btf_mod.load(btf_path)
            if new:
                L = np.lib.format.open_memmap(work / "new_L.npy", mode="w+", dtype=np.float16,
                                              shape=(btf.n_images, int(np.prod(btf.shape_xy))))
                S.lstar_stack(btf, out=L)
            else:
                L = S.lstar_stack(btf)
            sim = S.similarity_matrix(L, btf.ni, btf.nv, btf.views, eta=ETA, eps_max=max(EPS),
                                      shape_xy=btf.shape_xy)
            np.save(work / f"{code}_A.npy", sim.A)
            out["evaluated"] = sim.stats["evaluated"]
            del L, sim
            (work / "new_L.npy").unlink(missing_ok=True)
        elif args.stage == "indices":
            from stimuli.reduction.substitution import substitution_indices
            btf = btf_mod.load(btf_path)
            a_path = work / f"{code}_A.npy"
            A = np.load(a_path if a_path.exists() else work / "new_A.npy")
            I = substitution_indices(A, btf.ni, btf.nv, btf.views, list(EPS), ETA)
            np.save(work / f"{code}_I.npy", I)
            out["k"] = [int((row < 0).sum()) for row in I]
        else:
            out.update(render(args, work, code, btf_mod.load(btf_path)))
        out["seconds"] = time.perf_counter() - t0
    out["peak_anon"], out["hwm"] = mem.peak, mem.hwm
    return out


def render(args, work: Path, code: str, btf) -> dict:
    import dataclasses
    from stimuli.config import load_config
    from stimuli.render.geometry import trace
    from stimuli.render.pipeline import scene_specs
    from stimuli.render import shade as shade_mod
    cfg = load_config()               # the code's own default config (today's lacks new keys)
    spec = [s for s in scene_specs(cfg) if s.name == args.scene][0]
    spec = dataclasses.replace(spec, width=args.width, height=args.width)
    # both codes render under the new code's indices, so the ε = 9 error is the renderer's alone:
    # the float16 L* stack may move an A entry across ε (the indices row compares k(ε))
    I = np.load(work / "new_I.npy")[EPS.index(9.0)]
    g = trace(spec, btf.lights, btf.views)
    info = {}
    if code == "new":
        level = shade_mod.auto_level(g, btf, args.prefilter)
        total = shade_mod.upload_bytes(g, btf, [I], level, np.float16).sum()
        info = {"level": level, "ratio": g.texels_per_pixel(btf.shape_xy)}
        if args.max_upload_gb > 0 and total > args.max_upload_gb * 1e9:
            imgs, groups = [], 0
            for index in (None, I):
                img, _, groups = shade_mod.shade_in_groups(g, btf, index, args.max_upload_gb * 1e9, level,
                                                           np.float16)
                imgs.append(img)
            info.update(uploaded=f"{total / 1e9:.1f} GB in {groups} light groups", parts=groups)
        else:
            d = shade_mod.prepare(g, btf, [I], level=level, dtype=np.float16)
            info.update(uploaded=f"{d.uploaded} images", parts=len(d.images))
            imgs = [shade_mod.shade(g, btf, index, d)[0] for index in (None, I)]
    else:
        from stimuli.render.drlookup import DrBTF
        d = DrBTF(btf)                                # today: every image, float32
        imgs = [shade_mod.shade(g, btf, index, d)[0] for index in (None, I)]
    np.save(work / f"{code}_{spec.name}.npy", np.stack(imgs))
    np.save(work / f"cover_{spec.name}.npy", g.hits == g.spp)
    return info


# --- the driver ------------------------------------------------------------------------

def real_like_database(folder: Path, dirs, size: int, seed: int = 0) -> int:
    """A UBO2003 folder of 8-bit JPEGs; returns its bytes."""
    from PIL import Image
    from stimuli.colour import linear_to_srgb
    rng = np.random.default_rng(seed)
    f = np.fft.rfft2(rng.standard_normal((size, size)))
    k = np.hypot(*np.meshgrid(np.fft.fftfreq(size), np.fft.rfftfreq(size), indexing="ij"))
    tex = np.fft.irfft2(f / (1 + (k * 12) ** 2), s=(size, size))
    tex = (tex - tex.mean()) / tex.std()
    tint = np.array([1.0, 0.85, 0.7])
    ci, cv = np.cos(np.radians(dirs.theta)), np.cos(np.radians(dirs.theta))
    total, n = 0, 0
    for v in range(len(dirs)):
        tv, pv = int(dirs.theta[v]), int(dirs.phi[v])
        sub = folder / f"tv{tv:03d}_pv{pv:03d}"
        sub.mkdir(parents=True, exist_ok=True)
        for i in range(len(dirs)):
            bright = 0.05 + 0.4 * ci[i] * (0.6 + 0.4 * cv[v]) * (1 + 0.2 * np.cos(np.radians(dirs.phi[i] - dirs.phi[v])))
            img = bright * np.exp(0.3 * (1.2 - ci[i]) * tex)[..., None] * tint
            rgb8 = np.round(linear_to_srgb(np.clip(img, 0, 1)) * 255).astype(np.uint8)
            name = sub / f"{n:05d} tl{int(dirs.theta[i]):03d} pl{int(dirs.phi[i]):03d} tv{tv:03d} pv{pv:03d}.jpg"
            Image.fromarray(rgb8).save(name, "JPEG", quality=95)
            total += name.stat().st_size
            n += 1
    return total


def run_child(args, work: Path, code: str, stage: str, scene: str | None, src: Path) -> dict:
    code = "new" if code == "new" else "baseline"
    cmd = [sys.executable, str(Path(__file__).resolve()), "--child", "--work", str(work), "--code", code,
           "--stage", stage, "--dirs", args.dirs, "--width", str(args.width), "--prefilter", args.prefilter,
           "--max-upload-gb", str(args.max_upload_gb)] \
        + (["--scene", scene] if scene else [])
    env = dict(os.environ, PYTHONPATH=str(src))
    p = subprocess.run(cmd, env=env, capture_output=True, text=True)
    if p.returncode != 0:
        tail = "\n".join(p.stderr.strip().splitlines()[-6:])
        return {"failed": tail}
    return json.loads(p.stdout.strip().splitlines()[-1])


def estimates(n: int, texels: int, width: int) -> dict:
    """Bytes today's code holds at its peak, per stage (to skip what cannot run)."""
    img32 = texels * 3 * 4
    return {"read": n * img32, "statistics": 256 * img32 * 4, "similarity": n * texels * 4 + n * n * 4,
            "indices": n * n * 4, "render": 2 * n * img32 + (width * 2) ** 2 * 81 * 16}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size", type=int, default=256, help="texels per side (default 256)")
    ap.add_argument("--dirs", default="ubo81", help="a named direction set: ubo81 (default) or spiral151")
    ap.add_argument("--width", type=int, default=800, help="render size in pixels (default 800)")
    ap.add_argument("--full", action="store_true", help="400² texels, 151 × 151 directions (~37 GB disk, about 2 h)")
    ap.add_argument("--max-upload-gb", type=float, default=0.0, dest="max_upload_gb",
                    help="the new renderer's upload budget ([render] max_upload_gb; --full: 4)")
    ap.add_argument("--prefilter", default="sample", choices=("sample", "pixel"),
                    help="the new renderer's mip rule ([render] prefilter; default sample)")
    ap.add_argument("--baseline-rev", default=BASELINE_REV, help="git revision of today's code")
    ap.add_argument("--no-baseline", action="store_true")
    ap.add_argument("--keep", action="store_true", help="keep the work folder")
    ap.add_argument("--tmp", default=None, help="parent of the work folder (default the system's)")
    # the child process of one stage (internal)
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--work", help=argparse.SUPPRESS)
    ap.add_argument("--code", help=argparse.SUPPRESS)
    ap.add_argument("--stage", help=argparse.SUPPRESS)
    ap.add_argument("--scene", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        print(json.dumps(child(args)))
        return
    if args.full:
        args.size, args.dirs = 400, "spiral151"
        args.max_upload_gb = args.max_upload_gb or 4.0
    dirs = directions(args.dirs)
    n = len(dirs) ** 2
    texels = args.size ** 2
    mem_total = _meminfo("MemTotal")
    est = estimates(n, texels, args.width)
    # today's float32 cache is written only by today's reader, which is skipped where it cannot run
    baseline_cache = not args.no_baseline and est["read"] <= 0.8 * mem_total
    need = n * texels * (0.3 + 6 + (12 if baseline_cache else 0) + 2) + 3 * n * n * 4
    parent = Path(args.tmp or tempfile.gettempdir())
    free = shutil.disk_usage(parent).free
    print(f"BTF: {len(dirs)} x {len(dirs)} = {n} images of {args.size}² texels; renders {args.width}²; "
          f"disk needed ~{need / 1e9:.1f} GB, free {free / 1e9:.1f} GB in {parent}")
    if need > free:
        sys.exit(f"bench/scale.py: not enough free disk in {parent} (~{need / 1e9:.0f} GB needed)")
    work = Path(tempfile.mkdtemp(prefix="bench-scale-", dir=parent))
    print(f"work folder: {work}")
    print("columns per code: seconds, peak anonymous MiB, VmHWM MiB (all resident pages)")
    try:
        (work / "dirs.json").write_text(json.dumps(dirs.to_dict()))
        codes = {"new": ROOT}
        if not args.no_baseline:
            base = work / "baseline"
            base.mkdir()
            arch = subprocess.run(["git", "-C", str(ROOT), "archive", args.baseline_rev], capture_output=True, check=True)
            subprocess.run(["tar", "-x", "-C", str(base)], input=arch.stdout, check=True)
            codes["today"] = base
        t0 = time.perf_counter()
        db = real_like_database(work / "db", dirs, args.size)
        print(f"database written in {time.perf_counter() - t0:.0f} s ({db / 1e6:.0f} MB of JPEGs)\n")
        from stimuli.config import load_config
        from stimuli.render.pipeline import scene_specs
        scenes = [s.name for s in scene_specs(load_config(ROOT / "config" / "default.toml"))]
        for code, src in codes.items():
            warm = run_child(args, work, code, "warm", None, src)
            if "failed" in warm:
                print(f"{code}: warm-up failed: {warm['failed']}")
        rows = []
        for stage in STAGES:
            for scene in (scenes if stage == "render" else [None]):
                res = {}
                for code, src in codes.items():
                    if code == "today" and est[stage] > 0.8 * mem_total:
                        res[code] = {"failed": f"cannot run: needs ~{est[stage] / 2**30:.0f} GiB"}
                        continue
                    res[code] = run_child(args, work, code, stage, scene, src)
                rows.append((stage if scene is None else f"render {scene}", res, compare(work, stage, scene, res)))
                print_row(*rows[-1])
        if "today" in codes:
            ok = [(r["new"], r["today"]) for _, r, _ in rows if "failed" not in r["today"] and "failed" not in r["new"]]
            if ok:
                t_ratio = sum(a["seconds"] for a, _ in ok) / sum(b["seconds"] for _, b in ok)
                m_ratio = max(a["peak_anon"] for a, _ in ok) / max(b["peak_anon"] for _, b in ok)
                print(f"\nover the stages both codes ran: time new/today {t_ratio:.2f}x, "
                      f"largest peak anonymous memory new/today {m_ratio:.2f}x")
        peak = max(r["new"].get("peak_anon", 0) for _, r, _ in rows)
        print(f"new code: largest peak anonymous memory of a stage {peak / 2**30:.2f} GiB")
    finally:
        if args.keep:
            print(f"kept {work}")
        else:
            shutil.rmtree(work, ignore_errors=True)
            print(f"removed {work}")


def _meminfo(key: str) -> int:
    for line in Path("/proc/meminfo").read_text().splitlines():
        if line.startswith(key + ":"):
            return int(line.split()[1]) * 1024
    return 0


def compare(work: Path, stage: str, scene, res) -> str:
    """The new code's error against today's, where both ran."""
    a, b = res.get("new", {}), res.get("today", {})
    if "failed" in a or "failed" in b or not b:
        return ""
    if stage == "read":
        from stimuli.materials import btf as btf_mod
        x, y = btf_mod.load(work / "new.btf").images, btf_mod.load(work / "baseline.btf").images
        d = max(float(np.abs(x[v].astype(np.float32) - y[v]).max()) for v in range(0, x.shape[0], max(1, x.shape[0] // 9)))
        return f"max |Δ| {d:.1e} ({a['dtype']} vs {b['dtype']})"
    if stage == "statistics":
        return f"max |Δσ| {max(abs(p - q) for p, q in zip(a['sigma'], b['sigma'])):.1e} L*²"
    if stage == "similarity":
        x, y = np.load(work / "new_A.npy", mmap_mode="r"), np.load(work / "baseline_A.npy", mmap_mode="r")
        d = 0.0
        for r in range(0, x.shape[0], 512):
            xs, ys = np.asarray(x[r:r + 512]), np.asarray(y[r:r + 512])
            ok = np.isfinite(xs) & np.isfinite(ys)
            if ok.any():
                d = max(d, float(np.abs(xs[ok] - ys[ok]).max()))
        return f"max |ΔA| {d:.4f} L*"
    if stage == "indices":
        return "k new/today " + " ".join(f"{p}/{q}" for p, q in zip(a["k"], b["k"]))
    from stimuli.render.tonemap import displayed_lab, exposure_of, to_srgb8
    x, y = np.load(work / f"new_{scene}.npy"), np.load(work / f"baseline_{scene}.npy")
    cover = np.load(work / f"cover_{scene}.npy")
    if not cover.any():
        return "no object pixels"
    ex = exposure_of(np.where(cover[..., None], y[0], np.nan), cover)
    out = []
    for k, what in enumerate(("full", "eps9")):
        de = np.linalg.norm(displayed_lab(to_srgb8(x[k], ex)[cover]) - displayed_lab(to_srgb8(y[k], ex)[cover]), axis=-1)
        out.append(f"{what} ΔE {de.mean():.3f}/{np.percentile(de, 99):.2f}")
    info = a
    return (", ".join(out) + f"; uploaded {info['uploaded']}, level {info['level']} "
            f"({info['ratio']:.2f} texels/px), parts {info['parts']}")


def print_row(name: str, res: dict, err: str):
    def cell(r):
        if "failed" in r:
            return f"{'—':>8} {'—':>9} {'—':>9}"
        return f"{r['seconds']:>8.1f} {r['peak_anon'] / 2**20:>9.0f} {r['hwm'] / 2**20:>9.0f}"
    a = res["new"]
    line = f"{name:<30} new {cell(a)}"
    if "today" in res:
        b = res["today"]
        line += f" | today {cell(b)}"
        if "failed" not in a and "failed" not in b:
            line += f" | ratio t {a['seconds'] / b['seconds']:.2f} mem {a['peak_anon'] / max(1, b['peak_anon']):.2f}"
    print(line + (f" | {err}" if err else ""))
    for code, r in res.items():
        if "failed" in r:
            print(f"    {code}: {r['failed']}")
    sys.stdout.flush()


if __name__ == "__main__":
    main()
