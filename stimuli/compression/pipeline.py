"""The stages of ``stimuli compress`` and ``stimuli sampling``: the applications of Section 9
(Filip et al. 2008).  The commands' arguments are in :mod:`stimuli.cli`.

``stimuli compress MATERIAL... --eps E | --scaling FILE [--illumination NAME] [--accept-degenerate] [--scene OBJ/ILL]``

Per material: the substitution index at ε (given, or εσ = s·σ3 from the
analysis' scaling file, capped), then LPCA (local PCA of Müller et al. 2003 on
all images) and LPCA+ (the same on the k preserved images, the rest restored
through the index, eq. 2), side by side as in Table 4: compression ratio by
the paper's formula ``M·N + 3·r·k·(1+4c)``, by that formula plus the per-texel
weights, and by every stored byte; ΔE76 (CIE LAB) against the full data on
the BTF and on the rendered stimuli of one scene; compression time and traced
peak memory.  Then full / LPCA / LPCA+ renders of the Figure 14 scene and of
the Figure 13 experiment's scenes, a manifest of LPCA-vs-LPCA+ pairs
(``pair_kind = "compression"``) for the experiment runner, and the sampling
maps and summary of Section 9.2 / Figure 15 (:mod:`stimuli.compression.sampling`).

Outputs under ``--out`` (default ``OUTPUT_DIR/compress``), all written atomically::

    compression.csv           one row per material x method (LPCA, LPCA+): every number of the report
    compression.txt           the report tables as printed
    render_dE.csv             ΔE76 of the displayed renders per scene x material
    figure14_SCENE.png        full | LPCA | LPCA+ per material (Figure 14)
    manifest.csv              compression pairs (reference = LPCA, test = LPCA+), paths relative to it
    stimuli/SCENE/MATERIAL/   full, lpca, lpca_plus .png/.exr and render.json
    indices/MATERIAL.npy      the substitution index used for LPCA+
    sampling.csv, sampling_rings.csv, sampling_maps.png, sampling_summary.png   (Figure 15)

``stimuli sampling`` writes only the last line's outputs (no compression, no
rendering), under ``OUTPUT_DIR/sampling`` by default.

Expensive steps are cached by content: the indices (:mod:`stimuli.reduction.quantize`),
the statistics (:func:`stimuli.pipeline.statistics_of`), the compressions
(:mod:`stimuli.compression.cache`) and the renders (``render.json`` keys).
"""
from __future__ import annotations

import csv
import dataclasses
import io
import logging
import math
import os
from pathlib import Path

import numpy as np

from stimuli.compression import renders as rc
from stimuli.compression.cache import cached_compress, compression_key
from stimuli.compression.lpca_plus import result_row, side_by_side
from stimuli.compression.sampling import format_summary, plot_sampling, sampling_summary, summary_csv
from stimuli.errors import UserError
from stimuli.files import atomic_write_bytes, atomic_write_text, build_lock, npy_bytes
from stimuli.manifest import write_manifest
from stimuli.materials.btf import stored_hash
from stimuli.materials.resolve import material_name, resolve_material
from stimuli.pipeline import statistics_of
from stimuli.progress import bar as progress_bar
from stimuli.reduction.quantize import quantize_btf
from stimuli.render.pipeline import directions_key, scene_specs
from stimuli.scaling_file import load_scaling

log = logging.getLogger("stimuli.compress")


class CompressError(UserError):
    """A command-line mistake of ``stimuli compress`` / ``sampling``; the message says which."""


# --------------------------------------------------------------------------- thresholds
@dataclasses.dataclass
class Threshold:
    """How each material's ε is chosen: a fixed value or a scaling file."""

    eps: float | None = None
    scaling: object = None          # stimuli.scaling_file.Scaling
    illumination: str | None = None

    def of(self, sigma3: float) -> tuple[float, str]:
        if self.scaling is None:
            return self.eps, "fixed"
        return self.scaling.eps_sigma(sigma3, self.illumination), self.scaling.describe(sigma3, self.illumination)


def threshold_of(cfg, eps: float | None = None, scaling=None, illumination: str | None = None,
                 accept_degenerate: bool = False) -> Threshold:
    """The ε rule: ``--eps``, else ``--scaling`` (with ``--illumination``), else the config's
    ``[compress]`` scaling or ε; user errors raise before any work.

    An s that ``analyze`` marked degenerate (every input "below", or one extrapolated far beyond
    the tested range; :mod:`stimuli.scaling_file`) is refused when the prediction would use it,
    the one s of ``illumination`` or any s of the mean, unless ``accept_degenerate``; then
    it is used, logged as a warning and named in each material's ``eps_source``.

    Parameters
    ----------
    cfg : Config
        ``[compress] eps``, ``scaling``, ``illumination`` and ``accept_degenerate``: the defaults.
    eps : float, optional
        A fixed threshold (L*) for every material.
    scaling : path, optional
        A scaling file of ``analyze`` (as given: relative to the working folder).
    illumination : str, optional
        Whose s of the scaling file; only with a scaling.
    accept_degenerate : bool
        Use a degenerate s all the same (``--accept-degenerate``; ``[compress] accept_degenerate``
        says the same from the config).
    """
    if eps is not None and not (math.isfinite(eps) and eps >= 0):
        raise CompressError(f"--eps {eps:g}: expected a finite threshold >= 0 (L* units)")
    path = None if eps is not None else (scaling if scaling is not None else cfg.compress.scaling)
    if illumination is not None and not path:
        raise CompressError("--illumination needs --scaling (it picks the scale s of one illumination)")
    if eps is not None:
        return Threshold(eps=float(eps))
    if not path:
        return Threshold(eps=float(cfg.compress.eps))
    illum = illumination if illumination is not None else (cfg.compress.illumination or None)
    sc = load_scaling(path if scaling is not None else cfg.resolve(path))
    if illum is not None:
        sc.s_for(illum)              # fails now, naming the file and s.NAME
    # (cfg may be None where a caller passes the scaling itself)
    accept_degenerate = accept_degenerate or (cfg is not None and cfg.compress.accept_degenerate)
    if not accept_degenerate:
        sc.check_not_degenerate(illum, hint="rerun analyze with more data, choose another --illumination, or "
                                            "pass --accept-degenerate to use it anyway")
    elif any(k in sc.degenerate for k in sc.used(illum)):
        log.warning(f"{sc.path}: degenerate s accepted (--accept-degenerate or [compress] accept_degenerate): "
                    + "; ".join(f"s.{k}: {sc.degenerate[k]}" for k in sc.used(illum) if k in sc.degenerate))
    return Threshold(scaling=sc, illumination=illum)


def _scene_specs(cfg, names):
    if not names:
        return []
    sub = dataclasses.replace(cfg, render=dataclasses.replace(cfg.render, scenes=tuple(names)))
    return scene_specs(sub)


def materials_and_eta(cfg, materials, eta) -> tuple[list[str], float]:
    """The materials (default ``[materials] names``) and η (default ``[quantize] eta``) of a
    command, checked before any work.

    Raises
    ------
    CompressError
        Two materials with one output name, or η not a finite number ≥ 0.
    """
    names = list(materials) or list(cfg.materials.names)
    labels = [material_name(n) for n in names]
    if len(set(labels)) != len(labels):
        raise CompressError(f"two materials share an output name: {labels}")
    eta = cfg.quantize.eta if eta is None else eta
    if not (math.isfinite(eta) and eta >= 0):
        raise CompressError(f"--eta {eta:g}: expected a finite number >= 0")
    return names, eta


# --------------------------------------------------------------------------- per material
@dataclasses.dataclass
class Prepared:
    """A material with its statistics, threshold and index (what both commands need)."""

    label: str
    source: str
    btf: object
    stats: object
    eps: float
    eps_source: str
    index: np.ndarray


def prepare(cfg, name: str, rule: Threshold, eta: float, cache: Path) -> Prepared:
    """Load a material, its statistics (cached), its ε and its substitution index (cached)."""
    label = material_name(name)
    btf = resolve_material(name, cfg.materials, cache, progress=False)
    stats, _ = statistics_of(cfg, name, btf, progress=False)
    eps, source = rule.of(stats.sigma3)
    # the config's ε list hits the cache of `stimuli make`; any other ε gets its own entry
    eps_list = list(cfg.quantize.eps) if float(eps) in [float(e) for e in cfg.quantize.eps] else [eps]
    q = quantize_btf(btf, eps_list, eta, cache)
    return Prepared(label, name, btf, stats, float(eps), source, q.index_for(eps))


# --------------------------------------------------------------------------- outputs
CSV_FIELDS = ("material", "method", "eps", "eps_source", "k", "n_images", "texels", "r", "c", "iterations",
              "converged", "seconds", "peak_MB", "ratio_paper", "ratio_paper_weights", "ratio_bytes",
              "stored_bytes", "paper_bytes", "raw_bytes", "bytes_labels", "bytes_weights", "bytes_means",
              "bytes_eigvecs", "bytes_index", "dE_btf_mean", "dE_btf_p95", "dE_btf_max", "render_scene",
              "dE_render_mean", "dE_render_p95", "from_cache")


def _csv_text(fields, rows) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=fields, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})
    return buf.getvalue()


def _csv_row(p: Prepared, res, de, cached, scene, de_render) -> dict:
    H, W = p.btf.shape_xy
    st = res.storage
    return {"material": p.label, "method": res.method, "eps": p.eps, "eps_source": p.eps_source, "k": res.k,
            "n_images": p.btf.n_images, "texels": f"{H}x{W}", "r": res.model.r, "c": res.model.c,
            "iterations": res.model.n_iter, "converged": res.model.converged, "seconds": res.seconds,
            "peak_MB": res.peak_bytes / 2**20, "ratio_paper": res.ratio_paper,
            "ratio_paper_weights": res.ratio_paper_weights, "ratio_bytes": res.ratio_bytes,
            "stored_bytes": st["total"], "paper_bytes": res.paper_bytes, "raw_bytes": res.raw_bytes,
            "bytes_labels": st["labels"], "bytes_weights": st["weights"], "bytes_means": st["means"],
            "bytes_eigvecs": st["eigvecs"], "bytes_index": st.get("substitution_index", 0),
            "dE_btf_mean": de["mean"], "dE_btf_p95": de["p95"], "dE_btf_max": de["max"],
            "render_scene": scene or "", "dE_render_mean": de_render.get("mean", ""),
            "dE_render_p95": de_render.get("p95", ""), "from_cache": cached}


def _write_sampling(preps: list[Prepared], near_deg: float, out: Path, figures: bool = True) -> str:
    sums = {p.label: sampling_summary(p.index, p.btf.lights, p.btf.views, near_deg) for p in preps}
    eps = {p.label: p.eps for p in preps}
    a, b = summary_csv(sums, eps)
    atomic_write_text(out / "sampling.csv", a)
    atomic_write_text(out / "sampling_rings.csv", b)
    shapes = {(p.btf.ni, p.btf.nv) for p in preps}
    if figures and len(shapes) == 1:
        ni, nv = shapes.pop()
        plot_sampling({p.label: p.index for p in preps}, sums, eps, ni, nv,
                      out / "sampling_maps.png", out / "sampling_summary.png")
    elif figures:
        log.warning("materials have different direction sets: sampling figures not drawn")
    return format_summary(sums, eps)


def _cache_dir(cfg, cache) -> Path:
    return Path(cache) if cache is not None else cfg.resolve(cfg.output.cache_dir)


# --------------------------------------------------------------------------- stimuli sampling
def sampling(cfg, names, rule: Threshold, eta: float, cache=None, out=None) -> Path:
    """``stimuli sampling``: Figure 15 maps and where the preserved directions concentrate (Section 9.2).

    Parameters
    ----------
    cfg : Config
    names : list of str
        Materials, checked by :func:`materials_and_eta`.
    rule : Threshold
        Each material's ε (:func:`threshold_of`).
    eta : float
        View-distance limit η of the substitution.
    cache, out : path, optional
        Cache root (default ``[output] cache_dir``) and output folder (default
        ``OUTPUT_DIR/sampling``).

    Returns
    -------
    Path
        The output folder.
    """
    cache = _cache_dir(cfg, cache)
    out = Path(out) if out is not None else cfg.resolve(cfg.output.dir) / "sampling"
    with build_lock(cache, out):
        preps = [prepare(cfg, n, rule, eta, cache) for n in names]
        print(_write_sampling(preps, cfg.compress.near_specular_deg, out))
    log.info("wrote %s", out)
    return out


# --------------------------------------------------------------------------- stimuli compress
def compress(cfg, names, rule: Threshold, eta: float, cache=None, out=None, scene=None,
             experiment_scenes=None, render: bool = True) -> Path:
    """``stimuli compress``: LPCA vs LPCA+ (Table 4), Figure 14 renders, Figure 13 manifest, Figure 15.

    Parameters
    ----------
    cfg : Config
        ``[compress]``: r, c, iterations, seed and weight type of the local PCA.
    names : list of str
        Materials, checked by :func:`materials_and_eta`.
    rule : Threshold
        Each material's ε (:func:`threshold_of`).
    eta : float
        View-distance limit η of the substitution.
    cache, out : path, optional
        Cache root (default ``[output] cache_dir``) and output folder (default
        ``OUTPUT_DIR/compress``).
    scene : str, optional
        ``OBJ/ILL`` of Figure 14 and of the ΔE on renders (default ``[compress] scene``).
    experiment_scenes : list of str, optional
        Scenes of the manifest's LPCA-vs-LPCA+ pairs (default ``[compress] experiment_scenes``).
    render : bool
        False: no renders, no manifest, no Figure 14.

    Returns
    -------
    Path
        The output folder (see the module docstring for what is in it).
    """
    cc = cfg.compress
    cache = _cache_dir(cfg, cache)
    out = Path(out) if out is not None else cfg.resolve(cfg.output.dir) / "compress"
    scene = scene if scene is not None else cc.scene
    exp_scenes = list(experiment_scenes) if experiment_scenes is not None else list(cc.experiment_scenes)
    specs = []
    if render:
        # scenes are checked before any work; the figure scene first, each scene once
        specs = _scene_specs(cfg, list(dict.fromkeys([scene] + exp_scenes)))
    with build_lock(cache, out):
        preps, results, mats = _compress_materials(cfg, names, rule, eta, cache, out, render)
        render_de = _render_compressed(cfg, specs, preps, mats, out, exp_scenes) if specs else {}
        report = _report(cfg, preps, results, render_de, specs[0].name if specs else None, out)
    print(report, end="")
    log.info("wrote %s", out)
    return out


def _compress_materials(cfg, names, rule, eta, cache, out, render):
    """Each material's index, LPCA and LPCA+ (cached); with ``render``, what the renders need."""
    cc = cfg.compress
    wdt = np.float16 if cc.weights == "float16" else np.float32
    bar = progress_bar(total=2 * len(names), desc="stimuli compress", unit="step")
    preps, mats, results = [], [], {}
    for name in names:
        bar.set_postfix_str(f"{name}: index")
        p = prepare(cfg, name, rule, eta, cache)
        preps.append(p)
        atomic_write_bytes(out / "indices" / f"{p.label}.npy", npy_bytes(p.index))
        bar.set_postfix_str(f"{p.label}: LPCA of {p.btf.n_images} images")
        full, de_f, c_f = cached_compress(p.btf, None, cc.r, cc.c, cc.max_iter, cc.seed, wdt, cache)
        bar.update(1)
        bar.set_postfix_str(f"{p.label}: LPCA+ of {int(np.count_nonzero(p.index < 0))} images")
        plus, de_p, c_p = cached_compress(p.btf, p.index, cc.r, cc.c, cc.max_iter, cc.seed, wdt, cache)
        bar.update(1)
        results[p.label] = (full, de_f, c_f, plus, de_p, c_p)
        if render:
            h = stored_hash(p.btf)
            st = p.stats
            mats.append(rc.CompressedMaterial(
                p.label, h, (st.sigma1, st.sigma2, st.sigma3), p.eps, p.index, p.btf.n_images, full,
                compression_key(h, None, cc.r, cc.c, cc.max_iter, cc.seed, wdt), plus,
                compression_key(h, p.index, cc.r, cc.c, cc.max_iter, cc.seed, wdt), directions_key(p.btf)))
    bar.close()
    return preps, results, mats


def _render_compressed(cfg, specs, preps, mats, out, exp_scenes) -> dict:
    """Full / LPCA / LPCA+ renders of every scene, their ΔE (render_dE.csv), Figure 14 and
    the manifest of the experiment's scenes; returns ΔE by (scene, material)."""
    if cfg.render.variant != "auto":
        os.environ.setdefault("STIMULI_VARIANT", cfg.render.variant)
    by_label = {p.label: p for p in preps}
    rbar = progress_bar(total=len(specs) * len(mats), desc="stimuli compress: rendering", unit="group")
    groups = rc.render_all(cfg, specs, mats, out, lambda m: by_label[m.label].btf, rbar)
    rbar.close()
    render_de, rows_de = {}, []
    for g in groups:
        st = rc.state_of(g)
        render_de[(g.scene.name, g.material.label)] = st["dE"]
        for what, d in st["dE"].items():
            rows_de.append({"scene": g.scene.name, "material": g.material.label, "compared": what,
                            "dE_mean": d["mean"], "dE_p95": d["p95"], "dE_max": d["max"],
                            "exposure": st["exposure"]})
    atomic_write_text(out / "render_dE.csv", _csv_text(
        ("scene", "material", "compared", "dE_mean", "dE_p95", "dE_max", "exposure"), rows_de))
    for spec in specs:
        rc.figure14([g for g in groups if g.scene == spec], out / f"figure14_{spec.name}.png")
    exp = {s.name for s in _scene_specs(cfg, exp_scenes)}
    write_manifest(out / "manifest.csv",
                   rc.manifest_rows([g for g in groups if g.scene.name in exp], out, cfg.render.exr))
    return render_de


def _report(cfg, preps, results, render_de, fig_scene, out) -> str:
    """Table 4 side by side per material, the summary and Figure 15 (compression.csv,
    compression.txt, the sampling outputs); returns the report as printed."""
    cc = cfg.compress
    csv_rows, texts, summary = [], [], []
    for p in preps:
        full, de_f, c_f, plus, de_p, c_p = results[p.label]
        rd = render_de.get((fig_scene, p.label), {})
        csv_rows.append(_csv_row(p, full, de_f, c_f, fig_scene, rd.get("LPCA", {})))
        csv_rows.append(_csv_row(p, plus, de_p, c_p, fig_scene, rd.get("LPCA+", {})))
        a, b = result_row(full, de_f), result_row(plus, de_p)
        extra = []
        if rd:
            extra = [f"{'dE76 mean (render)':24s}{rd['LPCA']['mean']:14.2f}{rd['LPCA+']['mean']:14.2f}",
                     f"{'  LPCA+ vs LPCA':24s}{'':14s}{rd['LPCA+ vs LPCA']['mean']:14.2f}"]
        text, ratio = side_by_side(a, b, extra)
        cached = " (compressions from cache: time and memory as measured then)" if (c_f and c_p) else ""
        H, W = p.btf.shape_xy
        texts.append(f"=== {p.label}: {H}x{W} texels, {p.btf.ni}x{p.btf.nv} images, eps = {p.eps:.3g} "
                     f"[{p.eps_source}], r = {cc.r}, c = {cc.c}{cached}"
                     + (f"\n(render: the {fig_scene} stimuli, displayed sRGB, object pixels)" if rd else "")
                     + f"\n{text}")
        summary.append(f"{p.label:16s} eps {p.eps:5.2f} k {plus.k:5d}  time x{ratio['time']:.2f}  "
                       f"mem x{ratio['memory']:.2f}  C.R. 1:{full.ratio_paper:.0f} | 1:{plus.ratio_paper:.0f} "
                       f"(formula), 1:{full.ratio_bytes:.0f} | 1:{plus.ratio_bytes:.0f} (bytes)  "
                       f"dE {de_f['mean']:.2f} | {de_p['mean']:.2f}")
    sampling_text = _write_sampling(preps, cc.near_specular_deg, out)
    report = "\n\n".join(texts) + (
        "\n\nsummary (LPCA | LPCA+): material, eps, k, time and memory LPCA/LPCA+, compression ratios, "
        "mean dE76 on the BTF\n" + "\n".join(summary) +
        f"\n\nsampling (Figure 15): preserved pairs within {cc.near_specular_deg:g} deg of the specular "
        f"direction vs a uniform choice\n" + sampling_text + "\n")
    atomic_write_text(out / "compression.csv", _csv_text(CSV_FIELDS, csv_rows))
    atomic_write_text(out / "compression.txt", report)
    return report


__all__ = ["CompressError", "Threshold", "threshold_of", "materials_and_eta", "Prepared", "prepare",
           "CSV_FIELDS", "sampling", "compress"]
