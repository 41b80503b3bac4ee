"""Benchmark: a tiny database built serially and on a LocalCluster of two workers.

Six synthetic materials at a small size (128² texels: big enough that the work of a
task outweighs a worker's start-up, the imports and kernel loads each process pays once)
go through every stage of ``stimuli make``
(synthesis, statistics, similarity and indices, the renders of two or three scenes,
the manifest and the contact sheet) twice from scratch, each build in its own
process and its own folders:

* baseline: the serial build (``--workers 1``: every stage in the one process, as
  before the build graph);
* cluster: the build graph on a LocalCluster of ``--workers`` workers (default 2),
  started by the build itself (its start-up is in the time).

Then each build is run again with nothing changed (no cluster starts).  The table
prints wall-clock seconds, the ratio cluster / serial (the goal: at most 0.65 from
scratch), the CPU seconds of all its processes (the cluster's overhead: what an idle
machine's cores must do), the peak resident memory of the largest process of the build (``ru_maxrss``
of its reaped processes: the client, or a worker) and whether the two builds' outputs
are identical (SHA-256 of every file of the output folder but the stat-fingerprint
records).  The load average before and after each build is printed: on a shared
machine the other jobs take cores from the workers.  Below the table come the cluster
build's own ``timing:`` lines (its log): its phases, the cluster's start, and its
workers' compute seconds by stage (Dask's task stream).

The serial build is no one-core baseline: its synthesis and renders run drjit kernels
on every core, so on a machine of two cores two workers of one thread each (the
cluster's rule: no worker oversubscribes the cores) halve only its one-threaded stages
(the statistics, the maps' figures, the similarity's Python); with the workers' compute
seconds W and the serial build's wall time S, the cluster can take no less than
W / 2 / S of it, its workers never idle.

``--estimates`` checks the memory estimates the tasks declare instead
(:func:`stimuli.build.estimate`): one material (``--size``, ``--per-ring``, default 64²
and all 81 directions, renders of ``--width``) goes through the build's own task
functions, each in a fresh process, and the table puts each task's peak resident memory
(``VmHWM``: every resident page, the memory-mapped BTF's too, as a worker's nanny counts
them) beside its estimate.

    .venv/bin/python bench/cluster.py                    # 6 materials at 128^2, 21 x 21 directions
    .venv/bin/python bench/cluster.py --size 32          # the first, smaller database
    .venv/bin/python bench/cluster.py --size 16 --per-ring 3 --width 64    # smaller
    .venv/bin/python bench/cluster.py --estimates --size 64 --per-ring 0 --width 800
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
MATERIALS = ("impalla", "leather_dark", "alu", "wool", "corduroy", "wood_dark")
#: Files of an output folder that record stat fingerprints (inodes, times), not outputs.
RECORDS = ("outputs.json", "fingerprint.json", ".build.lock")

CONFIG = """
[output]
dir = "out"
cache_dir = "cache"
[materials]
names = {names}
size = {size}
per_ring = {per_ring}
supersample = 1
[quantize]
eps = [3, 9]
[render]
scenes = {scenes}
width = {width}
height = {width}
supersample = 1
n_lights = 16
env_height = 16
thumbnail = 24
max_clipped = 0.5
"""

# Runs one build and prints, as its last line, its peak: the largest ru_maxrss of the
# processes it reaped (its workers are children of the build's process).
CHILD = """
import json, resource, subprocess, sys, time
t0 = time.perf_counter()
r = subprocess.run(sys.argv[1:], capture_output=True, text=True)
dt = time.perf_counter() - t0
if r.returncode:
    sys.stderr.write(r.stderr[-4000:])
    sys.exit(r.returncode)
u = resource.getrusage(resource.RUSAGE_CHILDREN)
timing = [l.split("timing: ", 1)[1] for l in r.stderr.splitlines() if "timing: " in l]
print(json.dumps({"seconds": dt, "maxrss_kb": u.ru_maxrss, "cpu": u.ru_utime + u.ru_stime, "timing": timing}))
"""


def outputs(out: Path) -> dict:
    return {str(p.relative_to(out)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(out.rglob("*")) if p.is_file() and p.name not in RECORDS}


def build(folder: Path, text: str, workers: int) -> dict:
    conf = folder / "config" / "bench.toml"
    conf.parent.mkdir(parents=True, exist_ok=True)
    conf.write_text(text)
    cmd = [sys.executable, "-m", "stimuli.cli", "make", "--config", str(conf), "--workers", str(workers)]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    env.pop("STIMULI_WORKERS", None)
    load0 = os.getloadavg()[0]
    r = subprocess.run([sys.executable, "-c", CHILD, *cmd], capture_output=True, text=True, cwd=ROOT, env=env)
    if r.returncode:
        sys.stderr.write(r.stderr[-4000:])
        raise SystemExit(f"bench/cluster: the build with --workers {workers} failed ({r.returncode})")
    got = json.loads(r.stdout.strip().splitlines()[-1])
    got["load"] = (load0, os.getloadavg()[0])
    return got


# Runs one task of the build graph in this fresh process; prints its peak and estimate.
TASK = """
import json, sys
from pathlib import Path
import numpy as np
from stimuli import build, pipeline
from stimuli.config import load_config
from stimuli.render.pipeline import MaterialEntry, exposure_from, plan
conf, stage, name = sys.argv[1:4]
cfg = load_config(conf)
cache, out = cfg.resolve(cfg.output.cache_dir), cfg.resolve(cfg.output.dir)
info = json.loads(Path(conf).with_name("info.json").read_text()) if stage != "read" else None
kind = stage
if stage == "read":
    got = build.read_task(cfg, name, cache)
    Path(conf).with_name("info.json").write_text(json.dumps(got.__dict__))
    info = got.__dict__
elif stage == "statistics":
    build.statistics_task(cfg, name, info["btf_hash"], cache)
elif stage == "quantize":
    build.quantize_task(cfg, name, info["btf_hash"], cache, name, out)
else:
    btf = pipeline.load_version(cfg, name, info["btf_hash"], cache)
    st, _ = pipeline.statistics_of(cfg, name, btf, progress=False)
    q = cfg.quantize
    res = pipeline.quantize_btf(btf, q.eps, q.eta, cache, q.method, q.lstar)
    entry = MaterialEntry(name, name, info["btf_hash"], (st.sigma1, st.sigma2, st.sigma3), res.eps,
                          res.indices, res.k, info["ni"] * info["nv"], info["directions_key"], res.lstar_error)
    del btf
    g = [g for g in plan(cfg, [entry], out) if g.scene.name == stage.split(":")[1]][0]
    kind = "render-point" if g.scene.illumination == "point" else "render-env"
    full = build.full_task(cfg, g, cache)
    build.render_task(cfg, g, cache, exposure_from([full[0]], cfg), full)   # the scene's exposure, as a build sets it
hwm = [int(l.split()[1]) * 1024 for l in open("/proc/self/status") if l.startswith("VmHWM:")][0]
est, basis = build.estimate(kind, pipeline.BTFInfo(**info), cfg)
print(json.dumps({"hwm": hwm, "estimate": est, "basis": basis}))
"""


def check_estimates(args, tmp: Path) -> int:
    """Each task of one material in a fresh process: its peak beside its estimate."""
    text = CONFIG.format(names=json.dumps([MATERIALS[0]]), size=args.size, per_ring=args.per_ring,
                         scenes=json.dumps(args.scenes), width=args.width)
    for small, default in (("supersample = 1", "supersample = 2"), ("n_lights = 16", "n_lights = 144"),
                           ("env_height = 16", "env_height = 128")):
        text = text.replace(small, default)          # the default build's sampling and lights
    conf = tmp / "config" / "bench.toml"
    conf.parent.mkdir(parents=True)
    conf.write_text(text)
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    print(f"{'task':28s} {'peak MiB':>9s} {'estimate MiB':>13s} {'est/peak':>9s}   estimated from")
    worst = float("inf")
    for stage in ["read", "statistics", "quantize"] + [f"render:{s.replace('/', '-')}" for s in args.scenes]:
        r = subprocess.run([sys.executable, "-c", TASK, str(conf), stage, MATERIALS[0]], capture_output=True,
                           text=True, cwd=ROOT, env=env)
        if r.returncode:
            sys.stderr.write(r.stderr[-4000:])
            raise SystemExit(f"bench/cluster: the {stage} task failed")
        got = json.loads(r.stdout.strip().splitlines()[-1])
        ratio = got["estimate"] / got["hwm"]
        worst = min(worst, ratio)
        print(f"{MATERIALS[0] + ': ' + stage:28s} {got['hwm'] / 2**20:9.0f} {got['estimate'] / 2**20:13.0f} "
              f"{ratio:9.2f}   {got['basis']}")
    print(f"smallest estimate / peak {worst:.2f} ({'every estimate covers its task' if worst >= 1 else 'an estimate is short'})")
    return 0 if worst >= 1 else 1


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size", type=int, default=None,
                    help="texels per side (default 128; 64 with --estimates)")
    ap.add_argument("--per-ring", type=int, default=4, dest="per_ring",
                    help="directions per ring of the 81 (default 4: 21 x 21 images)")
    ap.add_argument("--width", type=int, default=96, help="render size in pixels (default 96)")
    ap.add_argument("--scenes", nargs="+", default=["sphere/point", "sphere/grace", "sphere/grassplain"])
    ap.add_argument("--workers", type=int, default=2, help="LocalCluster workers (default 2)")
    ap.add_argument("--dir", default=None, help="where the temporary folder goes (default: the system's)")
    ap.add_argument("--keep", action="store_true", help="keep the temporary folder")
    ap.add_argument("--estimates", action="store_true",
                    help="check the tasks' memory estimates against their peaks instead (one material)")
    args = ap.parse_args()
    if args.size is None:
        args.size = 64 if args.estimates else 128
    if args.estimates:
        tmp = Path(tempfile.mkdtemp(prefix="bench-cluster-", dir=args.dir))
        try:
            return check_estimates(args, tmp)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    text = CONFIG.format(names=json.dumps(list(MATERIALS)), size=args.size, per_ring=args.per_ring,
                         scenes=json.dumps(args.scenes), width=args.width)
    tmp = Path(tempfile.mkdtemp(prefix="bench-cluster-", dir=args.dir))
    print(f"bench/cluster: {len(MATERIALS)} materials at {args.size}^2, per_ring {args.per_ring}, "
          f"{len(args.scenes)} scenes at {args.width}^2, eps 3 and 9; {os.cpu_count()} cores; in {tmp}")
    try:
        rows = []
        # the cluster first: where a kernel cache (drjit's, numba's) is still cold, the serial build
        # after it is the one that finds it warm
        for label, workers in ((f"cluster x{args.workers}", args.workers), ("serial", 1)):
            folder = tmp / label.split()[0]
            first = build(folder, text, workers)
            again = build(folder, text, workers)
            rows.insert(0, (label, first, again, outputs(folder / "out")))
        base = rows[0]
        print(f"{'build':12s} {'scratch s':>10s} {'ratio':>6s} {'CPU s':>7s} {'ratio':>6s} {'no-op s':>8s} "
              f"{'ratio':>6s} {'peak MiB':>9s} {'outputs':>10s}   load before/after")
        for label, first, again, hashes in rows:
            same = "identical" if hashes == base[3] else "DIFFER"
            print(f"{label:12s} {first['seconds']:10.1f} {first['seconds'] / base[1]['seconds']:6.2f} "
                  f"{first['cpu']:7.1f} {first['cpu'] / base[1]['cpu']:6.2f} "
                  f"{again['seconds']:8.2f} {again['seconds'] / base[2]['seconds']:6.2f} "
                  f"{first['maxrss_kb'] / 1024:9.0f} {same:>10s}   "
                  f"{first['load'][0]:.1f}/{first['load'][1]:.1f}")
        print(f"where the {rows[1][0]} build's {rows[1][1]['seconds']:.1f} s went (its log):")
        for line in rows[1][1]["timing"]:
            print("  " + line)
        busy = [float(m.group(1)) for line in rows[1][1]["timing"]
                for m in [re.search(r"workers computed ([0-9.]+) s", line)] if m]
        if busy:
            print(f"  its workers' compute time / {args.workers} / serial wall time = "
                  f"{busy[0] / args.workers / base[1]['seconds']:.2f}: the least these tasks could take of the "
                  f"serial time, no worker ever idle")
        ratio = rows[1][1]["seconds"] / base[1]["seconds"]
        print(f"{len(base[3])} output files compared; cluster / serial from scratch {ratio:.2f} "
              f"(goal <= 0.65: {'met' if ratio <= 0.65 else 'not met'})")
        if rows[1][3] != base[3]:
            print("outputs differ: " + ", ".join(k for k in sorted(set(base[3]) | set(rows[1][3]))
                                                 if base[3].get(k) != rows[1][3].get(k))[:2000])
            return 1
    finally:
        if args.keep:
            print(f"kept {tmp}")
        else:
            shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
