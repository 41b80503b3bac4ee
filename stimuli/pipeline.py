"""The stimuli pipeline: materials → Table 1 statistics → substitution indices → stimuli + manifest.

The stages behind ``stimuli make``, ``synth``, ``stats`` and ``quantize``
(:mod:`stimuli.cli` only parses arguments and calls one function here):

* :func:`statistics_of`: Table 1 of one material (σ1, σ2, σ3 and the L, a, b
  variances, Section 4), cached under ``CACHE_DIR/statistics/HASH.json`` by the
  BTF's content hash;
* :func:`quantize`: Section 5's substitution indices I(ε), k(ε) and maps of
  some materials (:mod:`stimuli.reduction.quantize`);
* :func:`make`: all of it for every configured material, then Section 6's
  stimuli of every scene, ``manifest.csv`` and the contact sheet
  (:mod:`stimuli.render.pipeline`);
* :func:`probe`: a preview of each light probe with the point lights the
  renderer derives from it (:mod:`stimuli.scenes.preview`).

Every expensive step is cached by content, and so is every output: the figures,
tables, ``manifest.csv`` and the contact sheet are written only when the key of
their inputs or the file changed (:func:`stimuli.files.keyed_output`, one record
``OUT/outputs.json``).  Each says on the ``stimuli`` logger whether it was computed
or taken from the cache, and what was skipped and why.  Each command holds the build lock of its cache and output folders while
it runs and first removes the temporary files of killed builds there
(:func:`stimuli.files.build_lock`); every number of one material in a build comes
from one version of it (:func:`load_entry`).  The compression stages of Section 9 are in :mod:`stimuli.compression.pipeline`.
"""
from __future__ import annotations

import dataclasses
import json
import logging
import math
import time
from pathlib import Path

from stimuli.config import Config
from stimuli.errors import UserError
from stimuli.files import atomic_write_text, build_lock, keyed_output, output_record
from stimuli.manifest import falling_steps, manifest_key, write_manifest
from stimuli.materials.btf import BTF, BTFError, stored_hash
from stimuli.materials.resolve import material_name, resolve_material
from stimuli.reduction.quantize import QuantizeResult, quantize_btf, write_outputs, write_summary
from stimuli.reduction.statistics import BTFStatistics, btf_statistics
from stimuli.reduction.statistics_table import format_table, plot_statistics, table_key, write_csv
from stimuli.render.contact_sheet import contact_sheet, sheet_key
from stimuli.render.pipeline import MaterialEntry, directions_key, render_all, scene_specs
from stimuli.scenes import envmap, lights as envlights
from stimuli.scenes.preview import summary, write_preview

log = logging.getLogger("stimuli")


class PipelineError(UserError):
    """A request the pipeline cannot carry out (a bad threshold, two materials with one
    output name); the message says which, before any work."""


# --------------------------------------------------------------------------- Table 1
def statistics_of(cfg: Config, name: str, btf: BTF, progress: bool = True) -> tuple[BTFStatistics, dict]:
    """Table 1 of one material (Section 4), cached by the BTF's content hash.

    Parameters
    ----------
    cfg : Config
        ``[output] cache_dir`` (the cache) and ``[statistics] chunk_images``.
    name : str
        The material as given (for messages).
    btf : BTF
    progress : bool
        Show a progress bar while computing.

    Returns
    -------
    BTFStatistics
        σ1, σ2, σ3 and the L, a, b variances.
    dict
        ``ni``, ``nv``, ``height``, ``width``: the extra columns of ``statistics.csv``.

    Raises
    ------
    BTFError
        The images hold values the statistics cannot use (NaN, ...), naming the material.
    """
    H, W = btf.shape_xy
    shape = {"ni": btf.ni, "nv": btf.nv, "height": H, "width": W}
    cached = statistics_cache(cfg, stored_hash(btf))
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


def statistics_cache(cfg: Config, btf_hash: str) -> Path:
    """Where :func:`statistics_of` keeps the statistics of the BTF of content hash ``btf_hash``."""
    return cfg.resolve(cfg.output.cache_dir) / "statistics" / f"{btf_hash}.json"


def stats(cfg: Config, names, csv_path=None) -> Path:
    """``stimuli stats``: Table 1 of ``names``, printed and written to ``csv_path``
    (default ``OUTPUT_DIR/statistics.csv``); returns the CSV's path."""
    rows, extra = {}, {}
    out = Path(csv_path) if csv_path else cfg.resolve(cfg.output.dir) / "statistics.csv"
    # the output folder is a build's only when the table goes there, not a --csv anywhere
    with build_lock(cfg.resolve(cfg.output.cache_dir), *([] if csv_path else [out.parent])):
        for name in names:
            btf = resolve_material(name, cfg.materials, cfg.resolve(cfg.output.cache_dir), True)
            label = material_name(name)
            rows[label], extra[label] = statistics_of(cfg, name, btf, True)
        print(format_table(rows))
        write_csv(rows, out, extra)
    log.info("wrote %s", out)
    return out


def synth(cfg: Config, names) -> None:
    """``stimuli synth``: synthesise (or load from the cache) each recipe and say what it is."""
    with build_lock(cfg.resolve(cfg.output.cache_dir)):
        for name in names:
            btf = resolve_material(name, cfg.materials, cfg.resolve(cfg.output.cache_dir))
            print(f"{name}: {btf.nv} views x {btf.ni} lights, {btf.shape_xy[0]}x{btf.shape_xy[1]} texels")


# --------------------------------------------------------------------------- Section 5
def quantize(cfg: Config, materials, eps=None, eta=None, out=None, cache=None,
             figures: bool = True) -> dict[str, QuantizeResult]:
    """``stimuli quantize``: substitution indices I(ε), k(ε) and maps of some materials (Section 5).

    Parameters
    ----------
    cfg : Config
    materials : sequence of str
        Recipe names or paths (:func:`stimuli.materials.resolve.resolve_material`).
    eps : sequence of float, optional
        Thresholds ε in L* (default ``[quantize] eps``).
    eta : float, optional
        View-distance limit η of hemiDist (default ``[quantize] eta``).
    out, cache : path, optional
        Output root (``OUT/quantize/MATERIAL/``; default ``[output] dir``) and cache
        root (default ``[output] cache_dir``).
    figures : bool
        Also draw the maps and k(ε) plots.

    Returns
    -------
    dict
        Output name → :class:`~stimuli.reduction.quantize.QuantizeResult`.

    Raises
    ------
    PipelineError
        A threshold that is not a finite number ≥ 0, or two materials of one output name.
    """
    eps = list(eps) if eps is not None else list(cfg.quantize.eps)
    eta = eta if eta is not None else cfg.quantize.eta
    bad = [e for e in eps if not (math.isfinite(e) and e >= 0)]
    if bad:
        raise PipelineError(f"--eps {bad[0]:g}: thresholds must be finite numbers >= 0")
    if not (math.isfinite(eta) and eta >= 0):
        raise PipelineError(f"--eta {eta:g}: must be a finite number >= 0")
    out = Path(out) if out is not None else cfg.resolve(cfg.output.dir)
    cache = Path(cache) if cache is not None else cfg.resolve(cfg.output.cache_dir)
    names = [material_name(m) for m in materials]
    if len(set(names)) != len(names):
        raise PipelineError(f"two materials share an output name: {names}")
    with build_lock(cache, out):
        return _quantize(cfg, materials, names, eps, eta, out, cache, figures)


def _quantize(cfg, materials, names, eps, eta, out, cache, figures) -> dict[str, QuantizeResult]:
    results, record = {}, output_record(out)
    for arg, name in zip(materials, names):
        btf = resolve_material(str(arg), cfg.materials, cache)
        t = time.perf_counter()
        res = quantize_btf(btf, eps, eta, cache, cfg.quantize.method, cfg.quantize.lstar)
        folder = write_outputs(name, res, out, figures, record)
        ks = ", ".join(f"k({e:g})={k}" for e, k in zip(res.eps, res.k))
        how = "cached" if res.from_cache else f"computed in {time.perf_counter() - t:.1f} s"
        print(f"{name}: {btf.ni} lights x {btf.nv} views, eta={eta:g}: {ks} [{how}] -> {folder}")
        results[name] = res
    write_summary(results, out, figures, record)
    return results


# --------------------------------------------------------------------------- make
def make(cfg: Config, render: bool = True) -> Path:
    """``stimuli make`` (``make stimuli``): every configured material → statistics,
    substitution indices, k(ε) and maps; then, if ``render``, the stimuli.

    Parameters
    ----------
    cfg : Config
        ``[materials] names`` and ``validation`` are the materials.
    render : bool
        Render every scene × material × ε and write ``manifest.csv`` and the
        contact sheet; False stops after the indices (``--no-render``).

    Returns
    -------
    Path
        The output folder (``[output] dir``).
    """
    names, out, cache = make_inputs(cfg, render)
    with build_lock(cache, out):
        return _make(cfg, names, out, cache, render)


def make_inputs(cfg: Config, render: bool) -> tuple[list[str], Path, Path]:
    """The materials, output and cache folders of a build, logged; a bad scene entry of
    the config fails here, before any work."""
    names = list(cfg.materials.names) + list(cfg.materials.validation)
    out, cache = cfg.resolve(cfg.output.dir), cfg.resolve(cfg.output.cache_dir)
    log.info("config %s: %d materials at %d texels -> %s", cfg.source, len(names),
             cfg.materials.size, out)
    if render:
        scene_specs(cfg)
    return names, out, cache


def _make(cfg, names, out, cache, render) -> Path:
    done = []
    record = output_record(out)               # the keys of the figures, tables and contact sheet
    for name in names:
        label = material_name(name)
        btf = resolve_material(name, cfg.materials, cache)
        st, shape = statistics_of(cfg, name, btf)
        res = quantize_btf(btf, cfg.quantize.eps, cfg.quantize.eta, cache, cfg.quantize.method,
                           cfg.quantize.lstar)
        write_material(label, res, out, record)
        done.append(MaterialDone(label, name, btf_info(btf), st, shape, res))
        del btf                               # one material's images in memory at a time
    entries = write_tables(done, out, record)
    if not render:
        log.info("--no-render: stimuli not rendered")
        return out
    t0 = time.perf_counter()
    rows = render_all(cfg, entries, out, lambda m: load_entry(cfg, m, cache))
    write_render_outputs(cfg, rows, out, cache, record, t0)
    return out


@dataclasses.dataclass(frozen=True)
class BTFInfo:
    """What the later stages of a build need of a material's BTF without loading it: its
    verified content hash, the key of its direction sets, and its shape and item size
    (for the memory estimates of :mod:`stimuli.build`)."""

    btf_hash: str
    directions_key: str
    ni: int
    nv: int
    height: int
    width: int
    itemsize: int

    @property
    def n_images(self) -> int:
        return self.ni * self.nv


def btf_info(btf: BTF) -> BTFInfo:
    H, W = btf.shape_xy
    return BTFInfo(stored_hash(btf), directions_key(btf), btf.ni, btf.nv, H, W, btf.images.dtype.itemsize)


@dataclasses.dataclass
class MaterialDone:
    """One material through the material stages of a build: statistics and indices."""

    label: str
    source: str
    info: BTFInfo
    stats: BTFStatistics
    shape: dict
    result: QuantizeResult


def write_material(label: str, res: QuantizeResult, out: Path, record) -> None:
    """One material's quantize outputs (indices, k(ε), maps; keyed), and its k(ε) logged."""
    write_outputs(label, res, out, record=record)
    log_k(label, res)


def log_k(label: str, res: QuantizeResult) -> None:
    """Log a material's k(ε), and whether its indices were cached or computed."""
    log.info("%s: k(eps) = %s [%s]", label, ", ".join(f"{e:g}:{k}" for e, k in zip(res.eps, res.k)),
             "cached" if res.from_cache else "computed")


def write_tables(done: list[MaterialDone], out: Path, record) -> list[MaterialEntry]:
    """Over all materials (``done``, in the config's order): k(ε) and Figure 4, Table 1
    printed, ``statistics.csv`` and ``.png`` (keyed); the render stage's entries."""
    rows = {d.label: d.stats for d in done}
    extra = {d.label: {**d.shape, **{f"k_eps{e:g}": int(k) for e, k in zip(d.result.eps, d.result.k)}}
             for d in done}
    write_summary({d.label: d.result for d in done}, out, record=record)
    print(format_table(rows))
    key = table_key(rows, extra)
    written = [p.name for p, write in ((out / "statistics.csv", lambda p: write_csv(rows, p, extra)),
                                       (out / "statistics.png", lambda p: plot_statistics(rows, p)))
               if keyed_output(p, key, record, write)]
    record.save()
    log.info("%s in %s: %s", "statistics.csv and .png", out,
             f"written ({', '.join(written)})" if written else "up to date, not redrawn")
    return material_entries(done)


def material_entries(done: list[MaterialDone]) -> list[MaterialEntry]:
    """The render stage's entries of ``done`` (what :func:`write_tables` returns)."""
    return [_material_entry(d) for d in done]


def _material_entry(d: MaterialDone) -> MaterialEntry:
    st, res = d.stats, d.result
    return MaterialEntry(label=d.label, source=d.source, btf_hash=d.info.btf_hash,
                         sigma=(st.sigma1, st.sigma2, st.sigma3), eps=res.eps,
                         indices=res.indices, k=res.k, n_images=d.info.n_images,
                         directions_key=d.info.directions_key, lstar_error=res.lstar_error)


def write_render_outputs(cfg, rows, out, cache, record, t0: float) -> None:
    """After the renders: the manifest, the contact sheet (keyed by the manifest rows it
    shows: rebuilt only when one of them changed), and the falling-difference warnings."""
    manifest, sheet = out / "manifest.csv", out / "contact_sheet.png"
    wrote = keyed_output(manifest, manifest_key(rows), record, lambda p: write_manifest(p, rows))
    drawn = bool(rows) and keyed_output(sheet, sheet_key(rows, cfg.render.thumbnail), record,
                                        lambda p: contact_sheet(rows, out, p, cfg.render.thumbnail, cache))
    record.save()
    log.info("%s (%d stimuli) %s; %s %s (%.1f s)", manifest, len(rows),
             "written" if wrote else "up to date, not rewritten", sheet,
             "rebuilt" if drawn else "up to date, not rebuilt", time.perf_counter() - t0)
    log_falling_steps(rows)


def log_falling_steps(rows) -> int:
    """Warn, per condition, where the realised difference falls as ε rises (a psychometric
    function assumes it grows): the BTF's mean L* error per material, the displayed pair's
    mean ΔE per scene and material.  Returns the number of conditions flagged."""
    flagged = set()
    for column, by, what in (("lstar_error", ("material",), "BTF mean L* error"),
                             ("delta_e", ("object", "illumination", "material"), "displayed mean dE")):
        for cond, a, b, va, vb in falling_steps(rows, column, by):
            flagged.add((column, cond))
            log.warning("%s: %s falls from eps %g to %g (%.3g -> %.3g): not monotone in eps",
                        " / ".join(map(str, cond)), what, a, b, va, vb)
    n_mat = len({c for col, c in flagged if col == "lstar_error"})
    n_pair = len({c for col, c in flagged if col == "delta_e"})
    if flagged:
        log.warning("realised difference not monotone in eps: %d materials (BTF L* error), %d of %d "
                    "scene x material conditions (displayed dE); [quantize] method = \"nested\" keeps the "
                    "preserved sets nested", n_mat, n_pair,
                    len({(r["object"], r["illumination"], r["material"]) for r in rows}))
    return len(flagged)


# --------------------------------------------------------------------------- light probes
def probe(cfg: Config, probes, out=None) -> list[Path]:
    """``stimuli probe``: a preview PNG of each light probe with its point lights marked (Section 6).

    Parameters
    ----------
    cfg : Config
        ``[illuminations]`` (names), ``[render] n_lights`` and ``env_height`` (the
        size procedural maps are made at), ``[output] dir``.
    probes : list of str
        ``[illuminations]`` names, or ``.hdr``/``.exr`` files (relative to the
        current folder); empty: every configured illumination.
    out : str or Path, optional
        Output folder (default ``<output.dir>/illuminations``).

    Returns
    -------
    list of Path
        The preview files, ``NAME.png``.
    """
    probes = list(probes) or list(cfg.illuminations)
    folder = Path(out) if out else cfg.resolve(cfg.output.dir) / "illuminations"
    with build_lock(folder):                  # so a build's cleaning leaves its temporary files alone
        return _probe(cfg, probes, folder)


def _probe(cfg, probes, folder) -> list[Path]:
    written = []
    for p in probes:
        if p in cfg.illuminations:
            spec = cfg.illuminations[p]
            source = spec if spec in envmap.PROCEDURAL else str(cfg.resolve(spec))
            name = p
        else:
            source, name = p, Path(p).stem
        if any(w.stem == name for w in written):
            raise PipelineError(f"probe {p!r}: a second probe named {name!r} in one call (its preview would "
                                f"replace the first one's); give --out another folder for it")
        if source not in envmap.PROCEDURAL and not Path(source).is_file():
            raise PipelineError(f"probe {p!r}: not an [illuminations] name of {cfg.source} "
                                f"({', '.join(cfg.illuminations)}) and no such file")
        env = envmap.get_envmap(source, cfg.render.env_height)
        lights = envlights.median_cut(env, cfg.render.n_lights)
        path = write_preview(folder / f"{name}.png", env, lights, title=f"{name} ({source})")
        s = summary(env, lights)
        print(f"{name}: {s['width']}x{s['height']} px, {s['lights']} lights, irradiance Y {s['irradiance_Y']:.4g}, "
              f"brightest light {100 * s['brightest_share']:.1f} %, upper hemisphere "
              f"{100 * s['upper_share']:.0f} % -> {path}")
        written.append(path)
    return written



def load_entry(cfg: Config, entry: MaterialEntry, cache: Path) -> BTF:
    """The BTF of ``entry`` for rendering: the same version its statistics and indices are of.

    The renders load each material again (one in memory at a time); a material that
    changed since (its verified content hash is not ``entry.btf_hash``) would give
    images that the manifest pairs with the old σ and k, so it stops the build.

    Raises
    ------
    BTFError
        The material's content changed during the build.
    """
    return load_version(cfg, entry.source, entry.btf_hash, cache)


def load_version(cfg: Config, source: str, btf_hash: str, cache: Path) -> BTF:
    """The BTF of ``source`` if its verified content hash is still ``btf_hash`` (the
    version the build's earlier stages read), else :class:`BTFError`."""
    btf = resolve_material(source, cfg.materials, cache, progress=False)
    got = stored_hash(btf)
    if got != btf_hash:
        raise BTFError(f"{source}: its content changed during the build (hash {got[:12]}…, its "
                       f"statistics and indices are of {btf_hash[:12]}…); run the build again")
    return btf


__all__ = ["PipelineError", "statistics_of", "statistics_cache", "stats", "synth", "quantize", "make", "make_inputs",
           "BTFInfo", "btf_info", "MaterialDone", "write_material", "log_k", "write_tables", "material_entries",
           "write_render_outputs", "load_entry", "load_version", "probe"]
