"""``stimuli``: prepare the materials and stimuli of the experiment.

Sub-commands::

    stimuli make     [--config F]            everything `make stimuli` does (stimuli + manifest.csv)
    stimuli synth    NAME... [--size N]      synthesise recipes into the cache
    stimuli stats    MATERIAL... [--csv F]   Table 1: σ1, σ2, σ3 and L, a, b variances
    stimuli quantize MATERIAL... --eps ...   Section 5: substitution indices, k(ε), maps
    stimuli compress MATERIAL... --eps E | --scaling F   Section 9: LPCA vs LPCA+, Figures 13-15
    stimuli sampling MATERIAL... --eps E | --scaling F   Section 9.2: Figure 15 maps and summary
    stimuli probe    [NAME|FILE...]          preview of a light probe with its 144 lights marked

A user's mistake (a bad config key, a missing file, an unknown recipe) is one
line on stderr naming what is wrong, and exit status 2; never a traceback.
"""
from __future__ import annotations

import argparse
import sys

from stimuli import build, pipeline
from stimuli.cliutil import (add_cache_dir, add_common, add_verbosity, config_from, run_command,
                             setup_logging_from)


# --------------------------------------------------------------------------- commands
def cmd_make(args) -> int:
    build.make(config_from(args), render=not args.no_render, scheduler=args.scheduler, workers=args.workers)
    return 0


def cmd_synth(args) -> int:
    pipeline.synth(config_from(args), args.names)
    return 0


def cmd_stats(args) -> int:
    pipeline.stats(config_from(args), args.materials, args.csv)
    return 0


def cmd_quantize(args) -> int:
    pipeline.quantize(config_from(args), args.materials, args.eps, args.eta, args.out, args.cache_dir,
                      figures=not args.no_figures)
    return 0


def cmd_probe(args) -> int:
    pipeline.probe(config_from(args), args.probes, args.out)
    return 0


def _compression_inputs(args):
    """Config, materials, η and the ε rule of ``compress`` / ``sampling``, checked in that order."""
    from stimuli.compression import pipeline as compression    # lazy: scipy.linalg, for these two only
    cfg = config_from(args)
    names, eta = compression.materials_and_eta(cfg, args.materials, args.eta)
    return cfg, names, eta, compression.threshold_of(cfg, args.eps, args.scaling, args.illumination,
                                                     args.accept_degenerate)


def cmd_compress(args) -> int:
    from stimuli.compression import pipeline as compression
    cfg, names, eta, rule = _compression_inputs(args)
    compression.compress(cfg, names, rule, eta, args.cache_dir, args.out, scene=args.scene,
                         experiment_scenes=args.experiment_scenes, render=not args.no_render)
    return 0


def cmd_sampling(args) -> int:
    from stimuli.compression import pipeline as compression
    cfg, names, eta, rule = _compression_inputs(args)
    compression.sampling(cfg, names, rule, eta, args.cache_dir, args.out)
    return 0


# --------------------------------------------------------------------------- arguments
def add_quantize_arguments(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Arguments of ``stimuli quantize``."""
    p.add_argument("materials", nargs="+", metavar="MATERIAL",
                   help="a .btf cache folder, a folder or zip of BTF images, or a recipe name")
    p.add_argument("--eps", nargs="+", type=float, metavar="EPS", default=None,
                   help="luminance thresholds ε in L* (default: [quantize] eps of the config)")
    p.add_argument("--eta", type=float, default=None,
                   help="view-distance limit η of hemiDist (default: [quantize] eta, 0.8)")
    p.add_argument("--out", default=None, help="output folder (default: [output] dir)")
    add_cache_dir(p)
    add_common(p)
    p.add_argument("--no-figures", action="store_true", help="write indices and k(ε) only")
    return p


def add_compression_arguments(p: argparse.ArgumentParser, render: bool = True) -> argparse.ArgumentParser:
    """Arguments of ``stimuli compress`` (``render``) and ``stimuli sampling``."""
    p.add_argument("materials", nargs="*", metavar="MATERIAL",
                   help="recipe name, .btf cache folder, or UBO2003/UTIA folder or zip "
                        "(default: [materials] names of the config)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--eps", type=float, default=None, metavar="E",
                   help="threshold ε in L* for every material (default: [compress] eps or scaling)")
    g.add_argument("--scaling", default=None, metavar="FILE",
                   help="the analysis' scaling.json: each material at εσ = s·σ3 (capped)")
    p.add_argument("--illumination", default=None, metavar="NAME",
                   help="which s of the scaling file (default: the mean over its illuminations)")
    p.add_argument("--accept-degenerate", action="store_true",
                   help="use an s that analyze marked degenerate in the scaling file (refused otherwise)")
    p.add_argument("--eta", type=float, default=None, help="view-distance limit η (default: [quantize] eta)")
    if render:
        p.add_argument("--scene", default=None, metavar="OBJ/ILL",
                       help="scene of Figure 14 and of the ΔE on renders (default: [compress] scene)")
        p.add_argument("--experiment-scenes", nargs="*", default=None, metavar="OBJ/ILL",
                       help="scenes of the manifest's LPCA-vs-LPCA+ pairs (default: [compress] "
                            "experiment_scenes)")
        p.add_argument("--no-render", action="store_true", help="no renders, no manifest, no Figure 14")
    p.add_argument("--out", default=None, help="output folder")
    add_cache_dir(p)
    add_common(p)
    return p


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="stimuli", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    add_verbosity(ap)
    sub = ap.add_subparsers(dest="command", metavar="COMMAND", required=True)

    def command(name, help, description):
        return sub.add_parser(name, help=help, description=description)

    p = command("make", "everything `make stimuli` runs: materials, statistics, substitution indices, "
                        "renders of every scene, manifest.csv",
                "Bring every output of the config up to date: synthesise or import the materials "
                "(cached), their statistics (Table 1), the substitution indices at each ε (Section 5), "
                "the renders of every scene (Section 6) and manifest.csv. What is up to date is skipped, "
                "and the log says so. The stages run as tasks on a Dask LocalCluster, or on the "
                "cluster of --scheduler.")
    add_common(p)
    p.add_argument("--no-render", action="store_true",
                   help="stop after statistics and substitution indices")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run the tasks on the Dask cluster of this scheduler, e.g. tcp://login1:8786 "
                        "(default: [cluster] scheduler; none: a LocalCluster, started only when there is work)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="workers of the LocalCluster (default: [cluster] workers, 0 = one per core); "
                        "1 = no cluster, the serial build in this process")
    p.set_defaults(func=cmd_make)

    p = command("synth", "synthesise recipes into the cache",
                "Synthesise the named recipes (config/recipes) into BTF caches of the config's size "
                "and directions; a cached material is not synthesised again.")
    p.add_argument("names", nargs="+", metavar="NAME", help="recipe names")
    add_common(p)
    p.set_defaults(func=cmd_synth)

    p = command("stats", "Table 1: sigma1-3 and L, a, b variances of materials",
                "Print Table 1 of the paper for the materials (sigma1, sigma2, sigma3 and the L*, a*, b* "
                "variances, equations 1-2) and write them to a CSV.")
    p.add_argument("materials", nargs="+", metavar="MATERIAL",
                   help="recipe name, .btf cache folder, or UBO2003/UTIA folder or zip")
    p.add_argument("--csv", default=None, help="CSV output (default: OUTPUT_DIR/statistics.csv)")
    add_common(p)
    p.set_defaults(func=cmd_stats)

    p = command("quantize", "Section 5: substitution indices I(eps), k(eps), maps",
                "Reduce the materials by the vector quantisation of Section 5 (Table 2) at each ε: "
                "the substitution indices, k(ε) (Figure 5) and the substitution maps (Figure 4).")
    add_quantize_arguments(p)
    p.set_defaults(func=cmd_quantize)

    p = command("compress", "Section 9: LPCA vs LPCA+ compression (Table 4), Figure 14 renders, "
                            "Figure 13 manifest, Figure 15 sampling maps",
                "Compress each material by LPCA with all images and with only the images its threshold "
                "preserves (LPCA+, Section 9): Table 4, the Figure 14 renders and the Figure 13 manifest. "
                "The threshold is --eps or each material's εσ from the analysis' scaling.json.")
    add_compression_arguments(p)
    p.set_defaults(func=cmd_compress)
    p = command("sampling", "Section 9.2: preserved (i, v) pairs at each material's threshold "
                            "(Figure 15) and where they concentrate",
                "Map which (light, view) pairs each material's threshold preserves (Figure 15) and "
                "summarise where they concentrate (Section 9.2), without compressing.")
    add_compression_arguments(p, render=False)
    p.set_defaults(func=cmd_sampling)

    p = command("probe", "preview a light probe with the point lights it becomes (Section 6)",
                "Write NAME.png for each light probe: the lat-long map as the renderer reads it "
                "(+Y up, θ from the zenith, φ = 0 along -Z at the left edge) with the [render] n_lights "
                "median-cut lights marked, circles sized by their power, and print its irradiance. "
                "Check a new .hdr/.exr with it before naming it in [illuminations].")
    p.add_argument("probes", nargs="*", metavar="NAME|FILE",
                   help="[illuminations] names or .hdr/.exr files (default: every configured illumination)")
    p.add_argument("--out", default=None, help="output folder (default: OUTPUT_DIR/illuminations)")
    add_common(p)
    p.set_defaults(func=cmd_probe)
    return ap


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    setup_logging_from(args, "%(name)s: %(message)s")
    return run_command("stimuli", lambda: args.func(args),
                       interrupted="interrupted; finished outputs are kept, nothing partial is left")


if __name__ == "__main__":
    sys.exit(main())
