"""``stimuli``: prepare the materials and stimuli of the experiment.

Sub-commands::

    stimuli make     [--config F]            everything `make stimuli` does (stimuli + manifest.csv)
    stimuli synth    NAME... [--size N]      synthesise recipes into the cache
    stimuli stats    MATERIAL... [--csv F]   Table 1: σ1, σ2, σ3 and L, a, b variances
    stimuli quantize MATERIAL... --eps ...   Section 5: substitution indices, k(ε), maps
    stimuli compress MATERIAL... --eps E | --scaling F   Section 9: LPCA vs LPCA+, Figures 13-15
    stimuli sampling MATERIAL... --eps E | --scaling F   Section 9.2: Figure 15 maps and summary

A user's mistake (a bad config key, a missing file, an unknown recipe) is one
line on stderr naming what is wrong, and exit status 2; never a traceback.
"""
from __future__ import annotations

import argparse
import dataclasses
import logging
import sys
import time
from pathlib import Path

from stimuli.materials.btf import BTFError
from stimuli.compression.pipeline import CompressError
from stimuli.config import load_config
from stimuli.configfile import ConfigError
from stimuli.materials.resolve import MaterialError, resolve_material
from stimuli.reduction.quantize import material_name
from stimuli.scaling_file import ScalingFileError

log = logging.getLogger("stimuli")

USER_ERRORS = (ConfigError, BTFError, MaterialError, FileNotFoundError, ScalingFileError,
               CompressError)


def _config(args):
    cfg = load_config(args.config)
    overrides = {k: getattr(args, k) for k in ("size", "per_ring", "seed")
                 if getattr(args, k, None) is not None}
    if overrides:
        cfg = dataclasses.replace(cfg, materials=dataclasses.replace(cfg.materials, **overrides))
    return cfg


def _statistics_of(cfg, name, btf, progress=True):
    """Table 1 of one material, cached by the BTF's content hash."""
    import json

    from stimuli.files import atomic_write_text
    from stimuli.materials.btf import stored_hash
    from stimuli.reduction.statistics import BTFStatistics, btf_statistics

    H, W = btf.shape_xy
    shape = {"ni": btf.ni, "nv": btf.nv, "height": H, "width": W}
    cached = cfg.resolve(cfg.output.cache_dir) / "statistics" / f"{stored_hash(btf)}.json"
    if cached.is_file():
        log.info("%s: statistics from cache %s", name, cached)
        return BTFStatistics(**json.loads(cached.read_text())), shape
    t0 = time.perf_counter()
    try:
        st = btf_statistics(btf.images, chunk_images=cfg.statistics.chunk_images,
                            progress=progress, label=f"{name}: statistics")
    except ValueError as e:
        raise BTFError(f"{name}: {e}") from None
    atomic_write_text(cached, json.dumps(dataclasses.asdict(st)))
    log.info("%s: statistics of %d images of %dx%d texels in %.2f s", name, btf.n_images,
             H, W, time.perf_counter() - t0)
    return st, shape


def _statistics(cfg, names, progress=True):
    rows, extra = {}, {}
    for name in names:
        btf = resolve_material(name, cfg.materials, cfg.resolve(cfg.output.cache_dir), progress)
        label = material_name(name)
        rows[label], extra[label] = _statistics_of(cfg, name, btf, progress)
    return rows, extra


def cmd_stats(args) -> int:
    from stimuli.reduction.statistics_table import format_table, write_csv

    cfg = _config(args)
    rows, extra = _statistics(cfg, args.materials)
    print(format_table(rows))
    out = Path(args.csv) if args.csv else cfg.resolve(cfg.output.dir) / "statistics.csv"
    write_csv(rows, out, extra)
    log.info("wrote %s", out)
    return 0


def cmd_synth(args) -> int:
    cfg = _config(args)
    for name in args.names:
        btf = resolve_material(name, cfg.materials, cfg.resolve(cfg.output.cache_dir))
        print(f"{name}: {btf.nv} views x {btf.ni} lights, {btf.shape_xy[0]}x{btf.shape_xy[1]} texels")
    return 0


def cmd_make(args) -> int:
    """The main job: every configured material → statistics, substitution indices, k(ε), maps."""
    from stimuli.reduction import quantize
    from stimuli.reduction.statistics_table import format_table, plot_statistics, write_csv

    cfg = _config(args)
    names = list(cfg.materials.names) + list(cfg.materials.validation)
    out, cache = cfg.resolve(cfg.output.dir), cfg.resolve(cfg.output.cache_dir)
    log.info("config %s: %d materials at %d texels -> %s", cfg.source, len(names),
             cfg.materials.size, out)
    if not args.no_render:
        from stimuli.render.pipeline import scene_specs
        scene_specs(cfg)                      # a bad scene entry fails before any work
    rows, extra, results, entries = {}, {}, {}, []
    for name in names:
        label = material_name(name)
        btf = resolve_material(name, cfg.materials, cache)
        rows[label], extra[label] = _statistics_of(cfg, name, btf)
        res = quantize.quantize_btf(btf, cfg.quantize.eps, cfg.quantize.eta, cache)
        entries.append(_material_entry(label, name, btf, rows[label], res))
        quantize.write_outputs(label, res, out)
        extra[label].update({f"k_eps{e:g}": int(k) for e, k in zip(res.eps, res.k)})
        log.info("%s: k(eps) = %s [%s]", label, ", ".join(f"{e:g}:{k}" for e, k in
                                                         zip(res.eps, res.k)),
                 "cached" if res.from_cache else "computed")
        results[label] = res
        del btf
    quantize.write_summary(results, out)
    print(format_table(rows))
    write_csv(rows, out / "statistics.csv", extra)
    plot_statistics(rows, out / "statistics.png")
    log.info("wrote %s, %s and %s", out / "statistics.csv", out / "statistics.png",
             out / "quantize")
    if args.no_render:
        log.info("--no-render: stimuli not rendered")
        return 0
    return _render(cfg, entries, out, cache)


def _material_entry(label, name, btf, stats, res):
    from stimuli.materials.btf import stored_hash
    from stimuli.render.pipeline import MaterialEntry, directions_key
    return MaterialEntry(label=label, source=name, btf_hash=stored_hash(btf),
                         sigma=(stats.sigma1, stats.sigma2, stats.sigma3), eps=res.eps,
                         indices=res.indices, k=res.k, n_images=btf.n_images,
                         directions_key=directions_key(btf))


def _render(cfg, entries, out, cache) -> int:
    """Section 6's stimuli: every scene x material x eps, the manifest, the contact sheet."""
    from stimuli.manifest import write_manifest
    from stimuli.render.contact_sheet import contact_sheet
    from stimuli.render.pipeline import render_all

    t0 = time.perf_counter()
    rows = render_all(cfg, entries, out,
                      lambda m: resolve_material(m.source, cfg.materials, cache, progress=False))
    write_manifest(out / "manifest.csv", rows)
    contact_sheet(rows, out, out / "contact_sheet.png", cfg.render.thumbnail)
    log.info("wrote %s (%d stimuli) and %s in %.1f s", out / "manifest.csv", len(rows),
             out / "contact_sheet.png", time.perf_counter() - t0)
    return 0


def _add_common(p):
    p.add_argument("--config", default=None, metavar="FILE",
                   help="TOML configuration (default: config/default.toml)")
    p.add_argument("--size", type=int, default=None, help="override materials.size (texels)")
    p.add_argument("--per-ring", type=int, default=None, dest="per_ring",
                   help="override materials.per_ring (directions kept per ring, 0 = all 81)")
    p.add_argument("--seed", type=int, default=None, help="override materials.seed")


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="stimuli", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    ap.add_argument("-q", "--quiet", action="store_true", help="warnings only")
    sub = ap.add_subparsers(dest="command", metavar="COMMAND", required=True)

    p = sub.add_parser("make", help="everything `make stimuli` runs: materials, statistics, "
                                    "substitution indices, renders of every scene, manifest.csv")
    _add_common(p)
    p.add_argument("--no-render", action="store_true",
                   help="stop after statistics and substitution indices")
    p.set_defaults(func=cmd_make)

    p = sub.add_parser("synth", help="synthesise recipes into the cache")
    p.add_argument("names", nargs="+", metavar="NAME", help="recipe names")
    _add_common(p)
    p.set_defaults(func=cmd_synth)

    p = sub.add_parser("stats", help="Table 1: sigma1-3 and L, a, b variances of materials")
    p.add_argument("materials", nargs="+", metavar="MATERIAL",
                   help="recipe name, .btf cache folder, or UBO2003/UTIA folder or zip")
    p.add_argument("--csv", default=None, help="CSV output (default: OUTPUT_DIR/statistics.csv)")
    _add_common(p)
    p.set_defaults(func=cmd_stats)

    from stimuli.reduction import quantize
    p = sub.add_parser("quantize", help="Section 5: substitution indices I(eps), k(eps), maps")
    quantize.add_arguments(p)
    p.set_defaults(func=quantize.run)

    from stimuli.compression import pipeline as compress_cli
    p = sub.add_parser("compress", help="Section 9: LPCA vs LPCA+ compression (Table 4), Figure 14 "
                                        "renders, Figure 13 manifest, Figure 15 sampling maps")
    compress_cli.add_arguments(p)
    p.set_defaults(func=compress_cli.run)
    p = sub.add_parser("sampling", help="Section 9.2: preserved (i, v) pairs at each material's threshold "
                                        "(Figure 15) and where they concentrate")
    compress_cli.add_arguments(p, render=False)
    p.set_defaults(func=compress_cli.run_sampling)
    return ap


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    level = logging.DEBUG if args.verbose else logging.WARNING if args.quiet else logging.INFO
    logging.basicConfig(level=level, format="%(name)s: %(message)s")
    try:
        return args.func(args)
    except USER_ERRORS as e:
        print(f"stimuli: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("stimuli: interrupted; finished outputs are kept, nothing partial is left",
              file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
