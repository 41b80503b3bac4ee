"""``analyze``: Weibull fits, 25 % thresholds, correlations and the scaling s (Sections 6–8).

    analyze results/*.csv [--manifest M] [--out DIR] [--skip-bad] [--config F] [--scaling FILE]

Reads and validates the session files, fits a psychometric function to every
material × object × illumination (and the pooled ones of Figures 7 and 8),
bootstraps ε̂ at ψ = 0.25, 0.5, 0.75, correlates σ1–σ3 of the manifest with
ε̂, fits the scaling s and εσ = s·σ3 (or, with ``--scaling``, validates a saved
one), and writes tables, figures and ``report.html`` to the output folder
(see :mod:`analysis.pipeline`).  A bad input file stops everything with its
name, row and column unless ``--skip-bad`` is given.  Exit status 2 on user
errors, without a traceback.
"""
from __future__ import annotations

import argparse
import dataclasses
import gc

from stimuli.cliutil import add_config, add_verbosity, exit_now, run_command, setup_logging_from
from stimuli.scaling_file import load_scaling

from analysis.config import load_analysis_config
from analysis.pipeline import AnalysisError, analyze

#: Besides :data:`stimuli.cliutil.USER_ERRORS`, any OSError (e.g. an output folder that
#: cannot be written) is the user's to fix.
USER_ERRORS = (OSError,)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="analyze", description=__doc__.split("\n\n")[0],
                                 epilog="Settings: the [analysis] table of --config (default config/analysis.toml).")
    ap.add_argument("results", nargs="+", metavar="CSV", help="session files of the experiment (results/*.csv)")
    ap.add_argument("--manifest", metavar="M", help="stimuli manifest (default: the one named in the files)")
    ap.add_argument("--out", metavar="DIR", default="results/analysis", help="output folder (default: %(default)s)")
    ap.add_argument("--skip-bad", action="store_true", help="analyse the good files when some are bad")
    add_config(ap, help="TOML file with an [analysis] table")
    ap.add_argument("--scaling", metavar="FILE",
                    help="validate against this saved scaling.json instead of fitting s (Section 8)")
    ap.add_argument("--n-boot", type=int, metavar="B", help="bootstrap refits per fit (overrides the config)")
    ap.add_argument("--workers", type=int, metavar="N", help="worker processes (0 = one per core)")
    ap.add_argument("--no-figures", action="store_true", help="tables and report without figures")
    add_verbosity(ap)
    return ap


def _analyze(args) -> int:
    cfg = load_analysis_config(args.config)
    over = {}
    if args.n_boot is not None:
        if args.n_boot < 0:
            raise AnalysisError("--n-boot must be >= 0")
        over["n_boot"] = args.n_boot
    if args.workers is not None:
        if args.workers < 0:
            raise AnalysisError("--workers must be >= 0")
        over["workers"] = args.workers
    cfg = dataclasses.replace(cfg, **over)
    saved = load_scaling(args.scaling) if args.scaling else None
    res = analyze(args.results, args.out, cfg, manifest=args.manifest, skip_bad=args.skip_bad,
                  saved_scaling=saved, progress=not args.quiet,
                  figures=not args.no_figures)
    print(f"analyze: wrote {len(res.written)} files to {res.out_dir}; report: {res.report}")
    return 0


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    setup_logging_from(args, "analyze: %(message)s")
    return run_command("analyze", lambda: _analyze(args), user_errors=USER_ERRORS)


def console() -> None:
    """The ``analyze`` console command: :func:`main` without the cyclic garbage collector, then the process
    ends without the interpreter's teardown (:func:`stimuli.cliutil.exit_now`: half a second of
    ``analyze``'s five).

    Why no collector: its passes over every object loaded (numba's, SciPy's, matplotlib's), three full ones
    while the fitter loads alone, cost about 0.4 s of CPU on the pilot, in the parent and again in the
    forked workers that inherit those objects; the run makes few reference cycles (closed matplotlib
    figures, in the workers), and its peak memory stays the same (222 MB, the pilot)."""
    gc.disable()
    exit_now(main())


if __name__ == "__main__":
    console()
