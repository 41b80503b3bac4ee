"""Benchmark: ``analyze`` on a pilot-sized study, this tree against a baseline revision in the same run.

The study is the synthetic pilot (``pilot --synthetic``: 11 simulated observers × 2 sessions,
22 session files, 2,640 trials; 53 pooled fits with 1,000 bootstrap refits each and 55
per-observer fits, 3 families each), or the session files of a folder given with ``--results``
(e.g. the 22 files of ``make pilot`` on the stimuli of ``make stimuli``, with ``--manifest``).
The baseline is a ``git archive`` copy of ``--baseline-rev`` (:data:`BASELINE_REV` by default)
unpacked in the work folder.  Each run is the console command ``analyze`` in its own process,
baseline and new code taking turns (``--runs`` each, default 3), so that both see the same load;
per run: wall time, CPU time (the process and its worker processes) and peak resident memory
(the largest process), from ``os.wait4``.  Printed: each run, the medians side by side and their ratios new /
baseline, the load average before and after, and the error: every number of every output CSV
of the last new run against the last baseline run, as the largest relative difference (the
``seconds`` column, a fit's own wall time, is left out).  ``analysis.log`` and ``report.html``
hold dates and are not compared.

    .venv/bin/python bench/analyze.py                       # synthetic pilot, 3 runs each
    .venv/bin/python bench/analyze.py --results out/default/pilot/weibull/results --manifest out/default/manifest.csv
    .venv/bin/python bench/analyze.py --workers 1 --no-figures --runs 1
"""
from __future__ import annotations

import argparse
import csv
import math
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
#: main at the start of the last round of issue 19's analysis work (issue 15's fitter with its width prior,
#: so its numbers are this tree's).  Main before issue 19's analysis work is 3373abb: its time is the
#: issue's first "before", its numbers those of the fitter before the width prior.
BASELINE_REV = "0e59c91"

# The measured child: the ``analyze`` console command of that code (its ``console``, where it has one:
# no cyclic collector, no interpreter teardown), else its ``main`` as the console script ran it then.
CHILD = """
import sys
from analysis import cli
sys.argv[0] = "analyze"
cli.console() if hasattr(cli, "console") else sys.exit(cli.main())
"""


def run(code: Path, files: list[Path], out: Path, args) -> dict:
    """One ``analyze`` of ``files`` into ``out`` with the code under ``code``; its measurements: wall time,
    CPU time of the process and the workers it waited for, and the peak resident memory of the largest
    of them (``os.wait4``)."""
    cmd = [sys.executable, "-c", CHILD, *map(str, files), "--out", str(out), "-q"]
    if args.manifest:
        cmd += ["--manifest", str(args.manifest)]
    if args.workers is not None:
        cmd += ["--workers", str(args.workers)]
    if args.no_figures:
        cmd += ["--no-figures"]
    env = dict(os.environ, PYTHONPATH=str(code))
    with tempfile.TemporaryFile() as err:
        t0 = time.perf_counter()
        p = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=err, cwd=code)
        _, status, ru = os.wait4(p.pid, 0)
        wall = time.perf_counter() - t0
        p.returncode = os.waitstatus_to_exitcode(status)
        if p.returncode != 0:
            err.seek(0)
            sys.exit(f"bench/analyze.py: analyze failed with {code}:\n"
                     + "\n".join(err.read().decode(errors="replace").splitlines()[-8:]))
    return {"wall": wall, "cpu": ru.ru_utime + ru.ru_stime, "peak_mb": ru.ru_maxrss / 1024}


def _number(cell: str):
    try:
        return float(cell)
    except ValueError:
        return None


def largest_difference(a: Path, b: Path) -> tuple[float, str, int]:
    """(largest relative difference, where, numbers compared) over every CSV of ``a`` against ``b``;
    text cells must be equal and both folders must hold the same tables with the same shapes."""
    worst, where, count = 0.0, "", 0
    names = sorted(p.name for p in a.glob("*.csv"))
    if names != sorted(p.name for p in b.glob("*.csv")):
        sys.exit(f"bench/analyze.py: the outputs differ in their tables: {names} against "
                 f"{sorted(p.name for p in b.glob('*.csv'))}")
    for name in names:
        ra = list(csv.reader((a / name).open(encoding="utf-8")))
        rb = list(csv.reader((b / name).open(encoding="utf-8")))
        if len(ra) != len(rb) or ra[:1] != rb[:1]:
            sys.exit(f"bench/analyze.py: {name} differs in shape or header")
        for line, (x, y) in enumerate(zip(ra[1:], rb[1:]), start=2):
            if len(x) != len(y):
                sys.exit(f"bench/analyze.py: {name} line {line} differs in its number of fields")
            for col, u, v in zip(ra[0], x, y):
                if col == "seconds":
                    continue
                fu, fv = _number(u), _number(v)
                if fu is None or fv is None:
                    if u != v:
                        sys.exit(f"bench/analyze.py: {name} line {line} column {col}: {u!r} against {v!r}")
                    continue
                count += 1
                if fu == fv or (math.isnan(fu) and math.isnan(fv)):
                    continue
                rel = abs(fu - fv) / max(abs(fu), abs(fv)) if math.isfinite(fu) and math.isfinite(fv) else math.inf
                if rel > worst:
                    worst, where = rel, f"{name} line {line} {col}: {u} against {v}"
    return worst, where, count


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--results", type=Path, help="a folder of session files (default: the synthetic pilot)")
    ap.add_argument("--manifest", type=Path, help="the manifest of --results (default: the one the files name)")
    ap.add_argument("--runs", type=int, default=3, help="runs of each code (default 3)")
    ap.add_argument("--workers", type=int, help="analyze --workers (default: the config's, one per core)")
    ap.add_argument("--no-figures", action="store_true", help="analyze --no-figures")
    ap.add_argument("--baseline-rev", default=BASELINE_REV, help="git revision of today's code")
    ap.add_argument("--keep", action="store_true", help="keep the work folder")
    args = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="bench-analyze-"))
    print(f"work folder: {work}")
    try:
        if args.results:
            files = sorted(args.results.resolve().glob("*.csv"))
            args.manifest = args.manifest.resolve() if args.manifest else None
        else:
            from stimuli.config import load_config
            from analysis.pilot import synthetic_sessions
            scfg = load_config(None)
            files, src, n = synthetic_sessions(work / "pilot", scfg, scfg.resolve(scfg.output.dir))
            print(f"synthetic pilot: {len(files)} session files, {n} materials (sigma from {src})")
        base = work / "baseline"
        base.mkdir()
        arch = subprocess.run(["git", "-C", str(ROOT), "archive", args.baseline_rev], capture_output=True, check=True)
        subprocess.run(["tar", "-x", "-C", str(base)], input=arch.stdout, check=True)
        codes = {"baseline": base, "new": ROOT}
        print(f"analyze on {len(files)} files; {args.runs} runs each, taking turns; load average before: "
              + " ".join(f"{v:.2f}" for v in os.getloadavg()))
        for code, src in codes.items():          # once each, unmeasured: numba's cache, the page cache
            run(src, files, work / f"warm-{code}", args)
        res = {code: [] for code in codes}
        for i in range(args.runs):
            for code, src in codes.items():
                r = run(src, files, work / f"out-{code}", args)
                res[code].append(r)
                print(f"  run {i + 1} {code:8s}: {r['wall']:6.2f} s wall, {r['cpu']:6.2f} s CPU, "
                      f"peak {r['peak_mb']:6.0f} MB")
        print("load average after: " + " ".join(f"{v:.2f}" for v in os.getloadavg()))
        med = {c: {k: statistics.median(r[k] for r in rs) for k in ("wall", "cpu", "peak_mb")}
               for c, rs in res.items()}
        print(f"\n{'median':10s} {'baseline':>10s} {'new':>10s} {'new/baseline':>13s}")
        for k, unit in (("wall", "s"), ("cpu", "s"), ("peak_mb", "MB")):
            b, n = med["baseline"][k], med["new"][k]
            print(f"{k + ' ' + unit:10s} {b:10.2f} {n:10.2f} {n / b:12.2f}x")
        worst, where, count = largest_difference(work / "out-new", work / "out-baseline")
        print(f"error: {count} numbers of every output CSV compared; largest relative difference {worst:.3g}"
              + (f" ({where})" if where else ""))
    finally:
        if args.keep:
            print(f"kept {work}")
        else:
            shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
