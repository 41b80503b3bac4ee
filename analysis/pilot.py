"""``make pilot``: the whole analysis chain on simulated observers; prints where the report is.

    pilot [--config config/default.toml] [--model weibull|image] [--out DIR] [--observers 11]

Each observer model has its own folder, ``<output.dir>/pilot/<model>/`` (``weibull``,
``image``, or ``synthetic`` when there is no manifest or ``--synthetic`` is given), so
``make pilot`` and ``make pilot MODEL=image`` never replace each other's report.

1. The stimuli: the manifest of ``make stimuli`` that the experiment config
   names (``[experiment] manifest``, ``out/default/manifest.csv``) when it
   exists; otherwise a
   synthetic manifest of the config's materials (the paper's five scenes,
   the config's ε, one catch pair per condition) whose σ1–σ3 come from
   ``<output.dir>/statistics.csv`` when ``make stimuli`` has run, else from
   the nominal values of :data:`analysis.synthetic.NOMINAL_SD`.
2. The observers: ``experiment simulate`` (the Weibull observers of
   ``[simulate]`` in the experiment config) on the real manifest, or
   :func:`analysis.synthetic.simulate` in the world of
   :func:`analysis.synthetic.pilot_world` (11 observers, spread 0.2).
3. ``analyze`` on the session files, into ``<out>/analysis``; the report
   puts the simulators' predicted thresholds beside the fitted ones, and for
   the synthetic world the true s is printed beside the fitted one.

Nothing is opened; the report's path is printed.
"""
from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

from stimuli.cliutil import add_verbosity, exit_now, run_command, setup_logging_from
from stimuli.config import load_config
from stimuli.errors import UserError
from experiment.config import load_experiment_config
from experiment.run import simulate_sessions

from analysis import synthetic as Y
from analysis.config import load_analysis_config
from analysis.pipeline import analyze

class PilotError(UserError):
    """A pilot that cannot run as asked; the message says why."""


def pilot_dir(out_root: Path, model: str) -> Path:
    """The folder of one observer model's pilot: ``<out_root>/pilot/<model>``."""
    return Path(out_root) / "pilot" / model


def experiment_manifest(exp_config=None) -> Path | None:
    """The stimuli manifest the experiment config points at, if it exists."""
    try:
        cfg = load_experiment_config(exp_config)
    except Exception:  # noqa: BLE001  (a config the runner rejects: the synthetic path)
        return None
    p = cfg.resolve(cfg.experiment.manifest)
    return p if p.is_file() else None


def run_experiment_simulate(results: Path, observers: int, seed: int, exp_config=None,
                            model: str = "weibull") -> list[Path]:
    """``experiment simulate`` into ``results``: ``model`` weibull (the experiment config's
    psychometric functions) or image (observers that look at the renders, issue 8).

    The runner's own :func:`experiment.run.simulate_sessions` with the experiment
    config's participant prefix, as ``experiment simulate --participants observers
    --seed seed --out results --model model`` does.
    """
    cfg = load_experiment_config(exp_config)
    paths = simulate_sessions(cfg, observers, model, seed, results, cfg.simulate.prefix)
    print(f"experiment: wrote {len(paths)} session files of {observers} simulated observers to {results}")
    return sorted(results.glob("*.csv"))


def synthetic_sessions(out: Path, scfg, out_root: Path, observers: int = 11, seed: int = 2008):
    """The synthetic pilot's files into ``out``: ``manifest.csv`` of the config's materials (σ1–σ3 from
    ``<out_root>/statistics.csv`` when there, else nominal), ``truth.json`` and ``results/*.csv`` of
    ``observers`` simulated observers (:func:`analysis.synthetic.simulate` in
    :func:`analysis.synthetic.pilot_world`).  Returns (session files, where σ came from, materials)."""
    mats = tuple(scfg.materials.names) + tuple(scfg.materials.validation)
    stats = out_root / "statistics.csv"
    if stats.exists():
        known = Y.read_statistics(stats)
        src = str(stats)
    else:
        known = Y.sigmas_from_sd(Y.NOMINAL_SD)
        src = "nominal values (make stimuli has not written statistics.csv)"
    missing = [m for m in mats if m not in known]
    if missing:
        raise PilotError(f"no sigma for material(s) {', '.join(missing)} in {src}")
    sig = {m: known[m] for m in mats}
    manifest = out / "manifest.csv"
    Y.make_manifest(manifest, sig, Y.PAPER_SCENES, tuple(scfg.quantize.eps), catch=True,
                    compression=[(m, "sphere", ill) for m in scfg.materials.names for ill in ("point", "grace")])
    world = Y.pilot_world(sig)
    conds = [(m, o, i) for m in sig for o, i in Y.PAPER_SCENES]
    Y.write_truth(out / "truth.json", world, conds, sig, "pilot_world")
    paths = Y.simulate(manifest, out / "results", world, n_observers=observers, seed=seed, spread=0.2)
    return paths, src, len(sig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="pilot", description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", default=None, help="stimuli config (default config/default.toml)")
    ap.add_argument("--experiment-config", default=None, help="experiment config (default config/experiment.toml)")
    ap.add_argument("--out", default=None, help="pilot folder (default <output.dir>/pilot/MODEL, "
                                                "MODEL weibull, image or synthetic)")
    ap.add_argument("--observers", type=int, default=11)
    ap.add_argument("--seed", type=int, default=2008)
    ap.add_argument("--n-boot", type=int, default=None, help="bootstrap refits (default: the analysis config)")
    ap.add_argument("--synthetic", action="store_true", help="always use the synthetic manifest and observers")
    ap.add_argument("--model", choices=("weibull", "image"), default="weibull",
                    help="observer model of experiment simulate (image: the S-CIELAB observer of "
                         "config/observer.toml looks at the renders)")
    add_verbosity(ap)
    args = ap.parse_args(argv)
    setup_logging_from(args, "pilot: %(message)s")
    return run_command("pilot", lambda: _pilot(args), (PilotError,))


def _pilot(args) -> int:
    if args.observers < 1:
        raise PilotError(f"--observers: expected at least 1, got {args.observers}")
    scfg = load_config(args.config)
    out_root = scfg.resolve(scfg.output.dir)
    real_manifest = None if args.synthetic else experiment_manifest(args.experiment_config)
    out = Path(args.out) if args.out else pilot_dir(out_root, args.model if real_manifest else "synthetic")
    results = out / "results"
    if results.exists():                                  # a pilot's simulated sessions are redone each time
        for p in results.glob("*.csv"):
            p.unlink()
    truth_s = None
    if real_manifest is not None:
        print(f"pilot: experiment simulate --model {args.model} on {real_manifest}")
        try:
            paths = run_experiment_simulate(results, args.observers, args.seed, args.experiment_config,
                                            args.model)
        except UserError as e:                             # what experiment simulate says, and how
            raise PilotError(f"experiment simulate: {e}") from None
    else:
        paths, src, n_mats = synthetic_sessions(out, scfg, out_root, args.observers, args.seed)
        truth_s = Y.PILOT_S
        print(f"pilot: synthetic manifest of {n_mats} materials (sigma from {src}), "
              f"{args.observers} simulated observers, {len(paths)} session files")
    acfg = load_analysis_config(None)
    acfg = dataclasses.replace(acfg, validation=tuple(m for m in scfg.materials.validation))
    if args.n_boot is not None:
        acfg = dataclasses.replace(acfg, n_boot=args.n_boot)
    res = analyze(paths, out / "analysis", acfg, progress=not args.quiet)
    if res.section7 is not None and res.section7.scaling is not None:
        s = res.section7.scaling.s
        line = ", ".join(f"{k} {v:.3f}" + (f" (true {truth_s[k]:.2f})" if truth_s and k in truth_s else "")
                         for k, v in s.items())
        print(f"pilot: fitted s per illumination: {line}")
    print(f"pilot: report: {res.report.resolve()}")
    return 0


def console() -> None:
    """The ``pilot`` console command (and ``make pilot``): :func:`main`, then
    :func:`stimuli.cliutil.exit_now`."""
    exit_now(main())


if __name__ == "__main__":
    console()
