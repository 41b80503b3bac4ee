"""``make stimuli``, rendering stage: every scene × material × ε as a stimulus pair.

Job graph (each node cached by the hash of its inputs, redone only when one
changes)::

    scene spec ──► geometry pass (once per scene and direction set)
                        └─► every material: full-data render ──► the scene's exposure
                                 └─► per material: full.png, then per ε: reduced render (same exposure)

One exposure per scene (:func:`stimuli.render.tonemap.scene_exposure`) makes the
materials of a scene depend on each other, so the work is ordered scene by scene: one
geometry pass, then the full-data image of *every* material of the scene (kept in memory,
H·W·3 doubles each), from which the exposure follows; only then is anything written,
material by material, the full-data image and one image per ε.  The key of every image
includes the BTF hashes of all the scene's materials, so changing one material re-renders
its whole scene (the other materials' images change with the exposure).

A (scene, material) group writes its images (``full.png``/``.exr``,
``eps06.png``/``.exr``, …) and then, last, ``render.json`` with the key of
every image, the SHA-256 of every file, the exposure, and per image the share of the
object's pixels that clip and the realised difference (mean ΔE*ab of the displayed pair
over the object).  A group whose ``render.json`` matches the wanted keys and whose files
still hash the same is skipped without tracing or shading anything; if every group of a
scene is, its geometry pass is skipped too.  The files are hashed again only when
their stat fingerprints changed (``fingerprint.json`` of the group,
:func:`stimuli.files.hash_unless_unchanged`).  A run killed half-way leaves no
``render.json`` for the unfinished group, so the next run redoes that scene.  A stimulus
whose object clips on more than ``[render] max_clipped`` of its pixels is refused
(:class:`ClippingError`) before it is written.

The shading kernels use all cores through drjit's thread pool; PNG/EXR
encoding of one image overlaps the shading of the next in a writer thread.
The graph is plain data (:func:`plan`): :mod:`stimuli.build` runs the same groups as
tasks of a Dask graph, a full-data render per (scene, material) (:func:`full_render`),
then, once the scene's exposure is known (:func:`exposure_from`), a task per group
(:func:`render_group`).
"""
from __future__ import annotations

import hashlib
import json
import logging
import os
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from stimuli.errors import UserError
from stimuli.files import HashRecord, atomic_write_text, file_sha256, hash_unless_unchanged, source_hash
from stimuli.configfile import ConfigError
from stimuli.render.scene import OBJECTS, SceneSpec
from stimuli.render.geometry import trace
from stimuli.render.shade import auto_level, object_mean, prepare, shade, shade_in_groups, upload_bytes
from stimuli.render.tonemap import (add_grey_background, clipped_share, displayed_delta_e, scene_exposure,
                                    to_srgb8, write_exr, write_png)
from stimuli.scenes import envmap
from stimuli.progress import bar as progress_bar

log = logging.getLogger("stimuli.render")

#: Bump when the renderer's output changes for the same inputs in a way the
#: code hash below does not see: a dependency's behaviour, or a change in what
#: :func:`render_group` does with pixels (this module is left out of the hash so
#: that editing the job logic does not re-render everything).
RENDER_VERSION = 2

#: The modules whose source decides what a render looks like.
_RENDER_SOURCES = ("stimuli.render.drlookup", "stimuli.render.geometry", "stimuli.render.shade",
                   "stimuli.render.scene", "stimuli.render.tonemap", "stimuli.scenes.objects",
                   "stimuli.scenes.lights", "stimuli.scenes.envmap", "stimuli.materials.interp",
                   "stimuli.materials.triangulation",
                   "stimuli.colour")


class ClippingError(UserError):
    """A stimulus whose object clips on more of its pixels than ``[render] max_clipped``."""


def render_code_hash() -> str:
    """Hash of the renderer's source: editing it re-renders, nothing else does."""
    return source_hash(*_RENDER_SOURCES)


@dataclass
class MaterialEntry:
    """One material as the rendering stage needs it."""

    label: str                # the name used in files and the manifest
    source: str               # what resolve_material takes (recipe or path)
    btf_hash: str
    sigma: tuple              # σ1, σ2, σ3 (variances, L*²)
    eps: np.ndarray           # thresholds
    indices: np.ndarray       # (n_eps, ni*nv) substitution indices
    k: np.ndarray             # preserved counts
    n_images: int
    directions_key: str       # hash of (lights, views): materials that share it share geometry
    lstar_error: np.ndarray   # (n_eps,) mean L* error of the reconstruction per index (eq. 2)


def directions_key(btf) -> str:
    """Hash of a BTF's light and view direction sets: materials with the same key share
    a scene's geometry pass (its view and light weights are located in those sets)."""
    return hashlib.sha256(np.concatenate([btf.lights.theta, btf.lights.phi, btf.views.theta,
                                          btf.views.phi]).tobytes()).hexdigest()[:16]


@dataclass
class Group:
    scene: SceneSpec
    material: MaterialEntry
    folder: Path
    keys: dict = field(default_factory=dict)   # image name -> key


def eps_tag(e: float) -> str:
    return f"eps{e:02g}" if float(e).is_integer() else f"eps{e:g}".replace(".", "p")


def scene_specs(cfg) -> list[SceneSpec]:
    """The configured scenes, validated (ConfigError names the key)."""
    r = cfg.render
    specs = []
    for k, entry in enumerate(r.scenes):
        where = f"{cfg.source}: render.scenes[{k}]"
        if entry.count("/") != 1:
            raise ConfigError(f"{where}: expected 'object/illumination', got {entry!r}")
        obj, ill = entry.split("/")
        if obj not in OBJECTS:
            raise ConfigError(f"{where}: unknown object {obj!r} (expected one of {', '.join(OBJECTS)})")
        if ill != "point" and ill not in cfg.illuminations:
            raise ConfigError(f"{where}: unknown illumination {ill!r} (expected 'point' or one of "
                              f"the [illuminations] table: {', '.join(cfg.illuminations)})")
        env = None
        if ill != "point":
            env = cfg.illuminations[ill]
            if env not in envmap.PROCEDURAL:
                path = cfg.resolve(env)
                if not path.is_file():
                    raise ConfigError(f"{cfg.source}: illuminations.{ill}: {env}: no such file, and not a "
                                      f"procedural map ({', '.join(sorted(envmap.PROCEDURAL))})")
                env = str(path)
        specs.append(SceneSpec(obj, ill, env, width=r.width, height=r.height, supersample=r.supersample,
                               uv_scale=r.uv_scale, object_fraction=r.object_fraction,
                               point_light_elevation=r.point_light_elevation, n_lights=r.n_lights,
                               env_height=r.env_height))
    if len({s.name for s in specs}) != len(specs):
        raise ConfigError(f"{cfg.source}: render.scenes lists a scene twice")
    return specs


def key_hash(*parts) -> str:
    h = hashlib.sha256()
    for p in parts:
        h.update(str(p).encode())
        h.update(b"\0")
    return h.hexdigest()[:20]


def index_hash(index) -> str:
    return hashlib.sha256(np.ascontiguousarray(index, np.int32).tobytes()).hexdigest()[:16]


def plan(cfg, materials: list[MaterialEntry], out: Path) -> list[Group]:
    """Every (scene, material) group with the key of each of its images."""
    r = cfg.render
    look = (r.background, r.exposure_key, r.exposure_percentile, r.exr, r.prefilter, r.max_upload_gb)
    code = render_code_hash()
    # the scene's exposure depends on every material rendered in it
    together = key_hash(*sorted(m.btf_hash for m in materials))
    groups = []
    for spec in scene_specs(cfg):
        for m in materials:
            g = Group(spec, m, out / "stimuli" / spec.name / m.label)
            full = key_hash(RENDER_VERSION, code, spec.key(), m.btf_hash, "full", look, together)
            g.keys["full"] = full
            for e, I in zip(m.eps, m.indices):
                g.keys[eps_tag(e)] = key_hash(full, index_hash(I))
            groups.append(g)
    return groups


def state_path(g: Group) -> Path:
    return g.folder / "render.json"


#: A group's record of the stat fingerprints its images had when hashed
#: (:func:`stimuli.files.hash_unless_unchanged`), beside its ``render.json``.
FINGERPRINT_FILE = "fingerprint.json"


def fingerprints(g: Group) -> HashRecord:
    return HashRecord(g.folder / FINGERPRINT_FILE)


def _files(g: Group, name: str, exr: bool) -> list[Path]:
    return [g.folder / f"{name}.png"] + ([g.folder / f"{name}.exr"] if exr else [])


def up_to_date(g: Group, exr: bool) -> dict | None:
    """The saved state of a group if it matches the wanted keys and files, else None."""
    p = state_path(g)
    if not p.is_file():
        return None
    try:
        state = json.loads(p.read_text())
    except (OSError, ValueError):
        return None
    if state.get("keys") != g.keys:
        return None
    # an image is hashed again only when its stat fingerprint changed since it was hashed
    record = fingerprints(g)
    for name in g.keys:
        for f in _files(g, name, exr):
            if not f.is_file() or state.get("sha256", {}).get(f.name) != hash_unless_unchanged(f, record)[0]:
                return None
    record.save()
    return state


def exposure_of_scene(sets, load_btf, cfg, label=None) -> tuple[float, dict]:
    """The exposure of one scene (:func:`stimuli.render.tonemap.scene_exposure`) from the
    full-data render of every material in it.

    ``sets`` are the ``(geometry, groups)`` of the scene (:func:`traced`; one per direction
    set), ``load_btf(material)`` gives a material's BTF, ``label(text)`` shows progress.
    Returns the exposure and the full-data images by group folder, for
    :func:`render_group` to write without shading them again.
    """
    fulls, objects = {}, []
    for geom, gs in sets:
        for g in gs:
            if label is not None:
                label(f"{g.scene.name}: {g.material.label}, full data")
            fulls[g.folder], obj = full_render(geom, load_btf(g.material), cfg)
            objects.append(obj)
    exposure = exposure_from(objects, cfg)
    if sets:
        log.info("%s: exposure %.4g from the full-data renders of %d materials", sets[0][0].spec.name,
                 exposure, len(objects))
    return exposure, fulls


def full_render(geom, btf, cfg) -> tuple[np.ndarray, tuple]:
    """The full-data render of ``btf`` on the traced scene ``geom`` and what the scene's
    exposure reads of it: ``(image, (object radiance, full cover))``."""
    r = cfg.render
    img, samples = shade_version(geom, btf, None, scene_upload(geom, btf, [], r), r)
    return img, (object_mean(geom, samples), geom.hits == geom.spp)


def exposure_from(objects, cfg) -> float:
    """The scene's exposure (:func:`stimuli.render.tonemap.scene_exposure`) from the
    ``(object radiance, full cover)`` of each material, in the scene's order."""
    return scene_exposure(objects, cfg.render.exposure_key, 1.0, cfg.render.exposure_percentile)


def compact_object(radiance: np.ndarray, cover: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The part of ``(radiance, cover)`` that the exposure reads, as a smaller pair it reads
    the same: the finite radiance of the covered pixels, in their order, as an ``(n, 1, 3)``
    column with an all-true cover.  :func:`exposure_from` of compacted objects is
    bit-identical to that of the full ones (for a build graph that ships them)."""
    x = np.asarray(radiance, np.float64)[np.asarray(cover, bool)]
    x = x[np.isfinite(x).all(axis=-1)]
    return x[:, None, :], np.ones((len(x), 1), bool)


def scene_level(geom, btf, prefilter: str) -> int:
    """The mip level of ``btf`` on the scene ``geom`` (:func:`stimuli.render.shade.auto_level`),
    logged once per scene and texture size."""
    level = auto_level(geom, btf, prefilter)
    said = geom.memo.setdefault("levels_said", set())
    if btf.shape_xy not in said:
        said.add(btf.shape_xy)
        H, W = btf.shape_xy
        log.info("%s: %.2f texels per pixel at %dx%d texels (median over the object), prefilter below "
                 "half a %s: mip level %d (%dx%d)", geom.spec.name, geom.texels_per_pixel(btf.shape_xy),
                 H, W, prefilter, level, H >> level, W >> level)
    return level


def scene_upload(geom, btf, indices, r):
    """The upload of ``btf`` for the scene (:func:`stimuli.render.shade.prepare`), or None
    where it would pass ``[render] max_upload_gb``: :func:`shade_version` then shades in
    groups of light directions."""
    level = scene_level(geom, btf, r.prefilter)
    if r.max_upload_gb > 0:
        total = upload_bytes(geom, btf, indices, level).sum()
        if total > r.max_upload_gb * 1e9:
            log.info("%s: the upload would be %.1f GB, above render.max_upload_gb = %g: shading in "
                     "groups of light directions", geom.spec.name, total / 1e9, r.max_upload_gb)
            return None
    return prepare(geom, btf, indices, level=level)


def shade_version(geom, btf, index, drbtf, r):
    """One render of ``btf`` under ``index``: from the upload ``drbtf``, or in light groups."""
    if drbtf is not None:
        return shade(geom, btf, index, drbtf)
    img, samples, _ = shade_in_groups(geom, btf, index, r.max_upload_gb * 1e9,
                                      scene_level(geom, btf, r.prefilter))
    return img, samples


def object_margin(geom) -> int:
    """Columns at the image's left and right edges that no object sample touches (the fewer
    of the two sides): what a display may cover at the seam of a pair without touching the
    object (``object_margin_px`` of the manifest)."""
    cols = np.flatnonzero(geom.hits.any(axis=0))
    if cols.size == 0:
        return int(geom.hits.shape[1])
    return int(min(cols[0], geom.hits.shape[1] - 1 - cols[-1]))


def check_clipping(where: str, share: float, limit: float) -> None:
    """Refuse a stimulus whose object clips on more than ``limit`` of its pixels."""
    if share > limit:
        raise ClippingError(f"{where}: {100 * share:.1f} % of the object's pixels clip at the scene's "
                            f"exposure, more than render.max_clipped = {100 * limit:g} %; lower "
                            f"render.exposure_percentile (a darker scene) or raise render.max_clipped")


def render_group(g: Group, geom, btf, cfg, writer: ThreadPoolExecutor, exposure: float,
                 full_img: np.ndarray | None = None, progress=None) -> dict:
    """Shade one material on one traced scene at the scene's ``exposure``: full data, then each ε.

    ``full_img`` is the full-data render if already shaded (for the exposure).  Each image's
    clipped share is checked (:func:`check_clipping`) before it is written.
    """

    r = cfg.render
    g.folder.mkdir(parents=True, exist_ok=True)
    drbtf = scene_upload(geom, btf, list(g.material.indices), r)
    if drbtf is not None:
        log.info("%s / %s: %d of %d images uploaded (%s, %dx%d texels)", g.scene.name, g.material.label,
                 drbtf.uploaded, btf.n_images, drbtf.dtype, drbtf.H, drbtf.W)
    cover = geom.hits == geom.spp
    futures = []
    state = {"keys": g.keys, "scene": g.scene.name, "material": g.material.label, "sha256": {},
             "index_hash": {}, "exposure": exposure, "clipped": {}, "delta_e": {},
             "object_margin_px": object_margin(geom)}
    shown_full = None
    versions = [("full", None)] + [(eps_tag(e), I) for e, I in zip(g.material.eps, g.material.indices)]
    for name, index in versions:
        if name == "full" and full_img is not None:
            img = full_img
        else:
            img, _ = shade_version(geom, btf, index, drbtf, r)
        state["clipped"][name] = clipped_share(img, exposure, cover)
        check_clipping(f"{g.scene.name} / {g.material.label} / {name}", state["clipped"][name], r.max_clipped)
        if g.scene.illumination == "point" or g.scene.envmap is None:
            img = add_grey_background(img, geom.misses / geom.spp, r.background, exposure)
        shown = to_srgb8(img, exposure)
        if index is None:
            shown_full = shown
        else:
            state["index_hash"][name] = index_hash(index)
            de = displayed_delta_e(shown_full, shown, cover)["mean"]
            state["delta_e"][name] = de if np.isfinite(de) else None     # no object in the image
        futures.append(writer.submit(write_images, g, name, img, shown, r.exr))
        if progress is not None:
            progress.update(1)
    for f in futures:
        state["sha256"].update(f.result())
    record = fingerprints(g)      # what was just hashed is not hashed again
    for fname, sha in state["sha256"].items():
        record.remember(fname, [g.folder / fname], sha)
    record.save()
    atomic_write_text(state_path(g), json.dumps(state, indent=1, sort_keys=True))
    return state


def write_images(g: Group, name: str, img: np.ndarray, shown: np.ndarray, exr: bool) -> dict:
    """Write ``name``.png (the 8-bit ``shown``) and, with ``exr``, the linear ``img``; their SHA-256."""
    png = g.folder / f"{name}.png"
    write_png(png, shown)
    out = {png.name: file_sha256(png)}
    if exr:
        e = g.folder / f"{name}.exr"
        write_exr(e, img.astype(np.float32))
        out[e.name] = file_sha256(e)
    return out


def render_all(cfg, materials: list[MaterialEntry], out: Path, load_btf, progress: bool = True) -> list[dict]:
    """Render every group that is not up to date; returns the manifest rows.

    ``load_btf(entry)`` returns the BTF of a material (from its cache).
    """
    use_config_variant(cfg)
    groups = plan(cfg, materials, out)
    todo = todo_groups(cfg, groups)
    n_images = sum(len(g.keys) for g in todo)
    bar = progress_bar(total=n_images, desc="stimuli: rendering", unit="img", disable=not progress or not todo)
    todo_ids = {id(g) for g in todo}
    with ThreadPoolExecutor(max_workers=1) as writer:
        for spec in dict.fromkeys(g.scene for g in todo):
            # Every material of the scene sets its exposure, also those already up to date.
            scene_groups = [g for g in groups if g.scene == spec]
            sets = list(traced(scene_groups, load_btf, lambda s: bar.set_postfix_str(f"{s.name}: geometry")))
            exposure, fulls = exposure_of_scene(sets, load_btf, cfg, bar.set_postfix_str)
            for geom, gs in sets:
                for g in gs:
                    if id(g) not in todo_ids:
                        continue
                    bar.set_postfix_str(f"{spec.name}: {g.material.label}")
                    t1 = time.perf_counter()
                    render_group(g, geom, load_btf(g.material), cfg, writer, exposure, fulls.pop(g.folder), bar)
                    log.info("%s / %s: %d images in %.1f s", spec.name, g.material.label, len(g.keys),
                             time.perf_counter() - t1)
            del sets, fulls
    bar.close()
    return manifest_rows(groups, out, cfg.render.exr, cfg.render.max_clipped)


def use_config_variant(cfg) -> None:
    """``[render] variant`` for this process's Mitsuba, unless ``STIMULI_VARIANT`` says otherwise."""
    if cfg.render.variant != "auto" and not os.environ.get("STIMULI_VARIANT"):
        os.environ["STIMULI_VARIANT"] = cfg.render.variant


def todo_groups(cfg, groups: list[Group]) -> list[Group]:
    """The groups that are not up to date (:func:`up_to_date`), logged with the rest."""
    todo = [g for g in groups if up_to_date(g, cfg.render.exr) is None]
    if not todo:
        log.info("stimuli: all %d renders of %d scenes are up to date; nothing rendered",
                 sum(len(g.keys) for g in groups), len({g.scene.name for g in groups}))
    else:
        log.info("stimuli: %d of %d (scene, material) groups to render (%d images); %d up to date",
                 len(todo), len(groups), sum(len(g.keys) for g in todo), len(groups) - len(todo))
    return todo


def scene_sets(groups: list[Group]) -> dict:
    """``{(scene, directions key): groups}``, in the groups' order: the groups that share a
    geometry pass, in the order the scene's exposure takes them."""
    by_scene: dict = {}
    for g in groups:
        by_scene.setdefault((g.scene, g.material.directions_key), []).append(g)
    return by_scene


def trace_scene(spec: SceneSpec, btf):
    """The geometry pass of ``spec`` for ``btf``'s direction sets, logged with its time."""
    t0 = time.perf_counter()
    geom = trace(spec, btf.lights, btf.views)
    log.info("%s: geometry pass, %d hit samples x %d lights, %.1f s", spec.name, geom.n,
             len(geom.lights), time.perf_counter() - t0)
    return geom


def traced(todo, load_btf, on_geometry=None):
    """Yield ``(geometry, groups)``: one geometry pass per scene and direction set of the
    groups ``todo`` (materials measured on the same directions share it).  The
    geometry is dropped before the next scene's is traced, so one is held at a time.
    ``on_geometry(spec)`` is called before each pass (a progress bar's label)."""
    for (spec, _), gs in scene_sets(todo).items():
        btf0 = load_btf(gs[0].material)
        if on_geometry is not None:
            on_geometry(spec)
        geom = trace_scene(spec, btf0)
        yield geom, gs
        del geom


def manifest_rows(groups: list[Group], out: Path, exr: bool, max_clipped: float = 1.0) -> list[dict]:
    """One row per (scene, material, ε): the pair full-data / reduced, with its realised
    difference (the BTF's mean L* error, the displayed pair's mean ΔE over the object) and
    the clipped shares.  A stimulus above ``max_clipped`` is refused here too, so a lowered
    limit also applies to renders that are up to date."""
    rows = []
    for g in groups:
        state = json.loads(state_path(g).read_text())
        m = g.material
        rel = g.folder.relative_to(out)
        for e, k, I, err in zip(m.eps, m.k, m.indices, m.lstar_error):
            tag = eps_tag(e)
            for name in ("full", tag):
                check_clipping(f"{g.scene.name} / {m.label} / {name}", state["clipped"][name], max_clipped)
            rows.append({
                "stimulus_id": f"{g.scene.object}-{g.scene.illumination}-{m.label}-{tag}",
                "pair_kind": "reduction", "material": m.label, "object": g.scene.object,
                "illumination": g.scene.illumination, "eps": float(e),
                "reference_png": str(rel / "full.png"), "test_png": str(rel / f"{tag}.png"),
                "reference_exr": str(rel / "full.exr") if exr else "",
                "test_exr": str(rel / f"{tag}.exr") if exr else "",
                "width": g.scene.width, "height": g.scene.height, "k": int(k), "n_images": m.n_images,
                "sigma1": m.sigma[0], "sigma2": m.sigma[1], "sigma3": m.sigma[2],
                "exposure": state["exposure"], "btf_hash": m.btf_hash,
                "index_hash": state["index_hash"].get(tag, index_hash(I)),
                "scene_hash": g.scene.key(),
                "reference_sha256": state["sha256"]["full.png"],
                "test_sha256": state["sha256"][f"{tag}.png"],
                "lstar_error": float(err), "delta_e": state["delta_e"][tag],
                "clipped_reference": state["clipped"]["full"], "clipped_test": state["clipped"][tag],
                "object_margin_px": state["object_margin_px"],
            })
    return rows
