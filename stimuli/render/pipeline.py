"""``make stimuli``, rendering stage: every scene × material × ε as a stimulus pair.

Job graph (each node cached by the hash of its inputs, redone only when one
changes)::

    scene spec ──► geometry pass (once per scene and direction set)
                        └─► per material: full-data render ──► exposure
                                             └─► per ε: reduced render (same exposure)

A (scene, material) group writes its images (``full.png``/``.exr``,
``eps06.png``/``.exr``, …) and then, last, ``render.json`` with the key of
every image and the SHA-256 of every file.  A group whose ``render.json`` matches
the wanted keys and whose files still hash the same is skipped without
tracing or shading anything; if every group of a scene is, its geometry pass
is skipped too.  A run killed half-way leaves no ``render.json`` for the
unfinished group, so the next run redoes exactly that group.

The shading kernels use all cores through drjit's thread pool; PNG/EXR
encoding of one image overlaps the shading of the next in a writer thread.
The graph is plain data (:func:`plan`), so a lab that outgrows one machine
can hand the groups to a distributed engine (e.g. Dask) one per task.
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

from stimuli.files import atomic_write_text, file_sha256, source_hash
from stimuli.configfile import ConfigError
from stimuli.render.scene import OBJECTS, SceneSpec
from stimuli.render.drlookup import DrBTF
from stimuli.render.geometry import trace
from stimuli.render.shade import object_mean, shade
from stimuli.render.tonemap import add_grey_background, exposure_of, to_srgb8, write_exr, write_png
from stimuli.scenes import envmap
from stimuli.progress import bar as progress_bar

log = logging.getLogger("stimuli.render")

#: Bump when the renderer's output changes for the same inputs in a way the
#: code hash below does not see: a dependency's behaviour, or a change in what
#: :func:`render_group` does with pixels (this module is left out of the hash so
#: that editing the job logic does not re-render everything).
RENDER_VERSION = 1

#: The modules whose source decides what a render looks like.
_RENDER_SOURCES = ("stimuli.render.drlookup", "stimuli.render.geometry", "stimuli.render.shade",
                   "stimuli.render.scene", "stimuli.render.tonemap", "stimuli.scenes.objects",
                   "stimuli.scenes.lights", "stimuli.scenes.envmap", "stimuli.materials.interp",
                   "stimuli.materials.triangulation",
                   "stimuli.colour")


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
    look = (r.background, r.exposure_key, r.exposure_percentile, r.exr)
    code = render_code_hash()
    groups = []
    for spec in scene_specs(cfg):
        for m in materials:
            g = Group(spec, m, out / "stimuli" / spec.name / m.label)
            full = key_hash(RENDER_VERSION, code, spec.key(), m.btf_hash, "full", look)
            g.keys["full"] = full
            for e, I in zip(m.eps, m.indices):
                g.keys[eps_tag(e)] = key_hash(full, index_hash(I))
            groups.append(g)
    return groups


def state_path(g: Group) -> Path:
    return g.folder / "render.json"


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
    for name in g.keys:
        for f in _files(g, name, exr):
            if not f.is_file() or state.get("sha256", {}).get(f.name) != file_sha256(f):
                return None
    return state


def render_group(g: Group, geom, btf, cfg, writer: ThreadPoolExecutor, progress=None) -> dict:
    """Shade one material on one traced scene: full data, then each ε, one exposure."""

    r = cfg.render
    g.folder.mkdir(parents=True, exist_ok=True)
    drbtf = DrBTF(btf)
    futures = []
    state = {"keys": g.keys, "scene": g.scene.name, "material": g.material.label, "sha256": {},
             "index_hash": {}}
    exposure = None
    versions = [("full", None)] + [(eps_tag(e), I) for e, I in zip(g.material.eps, g.material.indices)]
    for name, index in versions:
        img, samples = shade(geom, btf, index, drbtf)
        if exposure is None:       # the full-data render comes first and sets the pair's exposure
            exposure = exposure_of(object_mean(geom, samples), geom.hits == geom.spp, r.exposure_key,
                                   1.0, r.exposure_percentile)
            state["exposure"] = exposure
        if g.scene.illumination == "point" or g.scene.envmap is None:
            img = add_grey_background(img, geom.misses / geom.spp, r.background, exposure)
        if index is not None:
            state["index_hash"][name] = index_hash(index)
        futures.append(writer.submit(write_images, g, name, img, exposure, r.exr))
        if progress is not None:
            progress.update(1)
    for f in futures:
        state["sha256"].update(f.result())
    atomic_write_text(state_path(g), json.dumps(state, indent=1, sort_keys=True))
    return state


def write_images(g: Group, name: str, img: np.ndarray, exposure: float, exr: bool) -> dict:
    png = g.folder / f"{name}.png"
    write_png(png, to_srgb8(img, exposure))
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
    if cfg.render.variant != "auto" and not os.environ.get("STIMULI_VARIANT"):
        os.environ["STIMULI_VARIANT"] = cfg.render.variant
    groups = plan(cfg, materials, out)
    todo = [g for g in groups if up_to_date(g, cfg.render.exr) is None]
    n_images = sum(len(g.keys) for g in todo)
    if not todo:
        log.info("stimuli: all %d renders of %d scenes are up to date; nothing rendered",
                 sum(len(g.keys) for g in groups), len({g.scene.name for g in groups}))
    else:
        log.info("stimuli: %d of %d (scene, material) groups to render (%d images); %d up to date",
                 len(todo), len(groups), n_images, len(groups) - len(todo))
    bar = progress_bar(total=n_images, desc="stimuli: rendering", unit="img", disable=not progress or not todo)
    with ThreadPoolExecutor(max_workers=1) as writer:
        for geom, gs in traced(todo, load_btf, lambda spec: bar.set_postfix_str(f"{spec.name}: geometry")):
            for g in gs:
                bar.set_postfix_str(f"{g.scene.name}: {g.material.label}")
                t1 = time.perf_counter()
                btf = load_btf(g.material)
                render_group(g, geom, btf, cfg, writer, bar)
                log.info("%s / %s: %d images in %.1f s", g.scene.name, g.material.label, len(g.keys),
                         time.perf_counter() - t1)
    bar.close()
    return manifest_rows(groups, out, cfg.render.exr)


def traced(todo, load_btf, on_geometry=None):
    """Yield ``(geometry, groups)``: one geometry pass per scene and direction set of the
    groups ``todo`` (materials measured on the same directions share it).  The
    geometry is dropped before the next scene's is traced, so one is held at a time.
    ``on_geometry(spec)`` is called before each pass (a progress bar's label)."""
    by_scene: dict = {}
    for g in todo:
        by_scene.setdefault((g.scene, g.material.directions_key), []).append(g)
    for (spec, _), gs in by_scene.items():
        btf0 = load_btf(gs[0].material)
        if on_geometry is not None:
            on_geometry(spec)
        t0 = time.perf_counter()
        geom = trace(spec, btf0.lights, btf0.views)
        log.info("%s: geometry pass, %d hit samples x %d lights, %.1f s", spec.name, geom.n,
                 len(geom.lights), time.perf_counter() - t0)
        yield geom, gs
        del geom


def manifest_rows(groups: list[Group], out: Path, exr: bool) -> list[dict]:
    """One row per (scene, material, ε): the pair full-data / reduced."""
    rows = []
    for g in groups:
        state = json.loads(state_path(g).read_text())
        m = g.material
        rel = g.folder.relative_to(out)
        for e, k, I in zip(m.eps, m.k, m.indices):
            tag = eps_tag(e)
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
            })
    return rows
