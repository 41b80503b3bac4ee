"""Turning a material name from the config or the command line into a BTF.

A material is one of

* a ``.btf`` cache folder (:func:`stimuli.materials.btf.load`);
* real measured data, a UBO2003 folder or zip or a UTIA folder (:mod:`stimuli.materials.readers`),
  decoded once straight into a cache in ``CACHE_DIR/materials/imported`` (:func:`import_database`);
* the name of a synthetic recipe (:mod:`stimuli.materials.synth`), synthesised once and
  then kept in the cache under a key made of everything that determines it
  (recipe, size, directions, supersampling, seed and the synthesis code itself),
  so a changed recipe is re-made and an unchanged one is loaded memory-mapped.

A cache is used only as it checks out (:func:`stimuli.materials.btf.load`: the
schema, then the content hash by stat fingerprint).  One that does not is handled
by whose it is (``docs/architecture.md``, "Caches"): a synthetic material's cache
in ``CACHE_DIR/materials`` is the project's own and is synthesised again, with a
warning that says why; a ``.btf`` folder the user named is never replaced (only its
``fingerprint.json``, the record of the check, is kept up to date): if
its metadata names the database it was read from and that is still there, the
material is read again from it (in memory, with a warning each run), else the
error names the file and field.
"""
from __future__ import annotations

import hashlib
import json
import logging
import time
from pathlib import Path

import numpy as np

from stimuli.errors import UserError
from stimuli.files import source_hash
from stimuli.materials import btf as btf_mod
from stimuli.materials import synth  # light: Mitsuba itself is imported when a recipe is traced
from stimuli.materials.readers import read_btf
from stimuli.materials.directions import Directions, direction_set

log = logging.getLogger(__name__)


class MaterialError(UserError):
    """A material that cannot be found or read; the message names it."""


def material_name(name_or_path: str) -> str:
    """The output name of a material argument: a recipe as it is, a path by its stem
    (``data/wool.btf`` and ``data/wool.zip`` → ``wool``, a folder → its name)."""
    p = Path(str(name_or_path).rstrip("/\\"))
    if p.suffix.lower() in (btf_mod.CACHE_SUFFIX, ".zip"):
        return p.stem
    return p.name or str(name_or_path)


def config_directions(per_ring: int, directions: str = "ubo81") -> Directions:
    """The direction set ``directions`` (:data:`stimuli.materials.directions.DIRECTION_SETS`;
    the 81 UBO directions by default), or ``per_ring`` of each ring of it (0 = all)."""
    return direction_set(directions, per_ring)


#: The modules whose source decides what a synthesised material looks like.
SYNTH_SOURCES = ("stimuli.materials.synth", "stimuli.materials.synth.heightfield",
                 "stimuli.materials.synth.recipes", "stimuli.materials.synth.trace")


def _synth_code_hash() -> str:
    return source_hash(*SYNTH_SOURCES)


def synth_cache_key(name: str, size: int, lights: Directions, views: Directions,
                    supersample: int, seed: int, dtype: str) -> str:
    spec = json.dumps({"recipe": name, "size": size, "lights": lights.to_dict(),
                       "views": views.to_dict(), "supersample": supersample, "seed": seed,
                       "dtype": dtype, "code": _synth_code_hash()}, sort_keys=True)
    return hashlib.blake2b(spec.encode(), digest_size=8).hexdigest()


def resolve_material(name: str, materials_cfg, cache_dir: Path, progress: bool = True):
    """The BTF a config or command-line entry ``name`` stands for.

    Parameters
    ----------
    name : str
        A path (cache folder, UBO2003 folder/zip, UTIA folder) or a recipe name.
    materials_cfg : stimuli.config.MaterialsConfig
        Size, directions, supersampling, seed and dtype for synthetic recipes;
        ``exr_colour`` for the EXR images of a UTIA folder.
    cache_dir : Path
        Where synthesised materials are kept.
    """
    path = Path(name)
    if path.exists():
        if path.is_dir() and (path / btf_mod.META_FILE).is_file():
            return load_user_cache(path)
        return import_database(path, materials_cfg, Path(cache_dir))

    m = materials_cfg
    dirs = config_directions(m.per_ring, m.directions)
    cached = synth_cache_path(name, m, cache_dir)
    btf = load_own_cache(cached, name, "cached synthesis", "synthesising it again")
    if btf is not None:
        return btf
    log.info("%s: synthesising %dx%d texels, %d lights x %d views", name, m.size, m.size,
             len(dirs), len(dirs))
    t0 = time.perf_counter()
    # traced straight into the cache's memory map: the BTF is never held in memory whole
    with btf_mod.CacheWriter(cached, (len(dirs), len(dirs), m.size, m.size, 3), np.dtype(m.dtype)) as w:
        btf = synth.synthesize(name, size=m.size, lights=dirs, views=dirs, supersample=m.supersample,
                               seed=m.seed, progress=progress, out=w.images)
        w.finish(btf.lights, btf.views, btf.provenance)
        del btf
    log.info("%s: synthesised in %.1f s -> %s", name, time.perf_counter() - t0, cached)
    return btf_mod.load(cached)


def synth_cache_path(name: str, materials_cfg, cache_dir) -> Path:
    """Where the synthesis of recipe ``name`` for ``materials_cfg`` is cached.

    Raises
    ------
    MaterialError
        ``name`` is no recipe (and, as the caller has found, no file or folder).
    """
    if name not in synth.RECIPES:
        raise MaterialError(f"{name!r} is neither an existing file or folder nor a synthetic "
                            f"recipe (recipes: {', '.join(sorted(synth.RECIPES))})")
    m = materials_cfg
    dirs = config_directions(m.per_ring, m.directions)
    key = synth_cache_key(name, m.size, dirs, dirs, m.supersample, m.seed, m.dtype)
    return Path(cache_dir) / "materials" / f"{name}-{m.size}px-{key}.btf"


def cached_material(name: str, materials_cfg, cache_dir):
    """The BTF of ``name`` if :func:`resolve_material` would only load it (its cache is there
    and checks out), else None: it would synthesise, import or read it.  Logs nothing;
    raises :class:`MaterialError` for a name that is nothing."""
    path = Path(name)
    if path.exists():
        if path.is_dir() and (path / btf_mod.META_FILE).is_file():
            cached = path
        else:
            cached = import_cache_path(path, materials_cfg, Path(cache_dir))
    else:
        cached = synth_cache_path(name, materials_cfg, cache_dir)
    if not cached.exists():
        return None
    try:
        return btf_mod.load(cached)
    except btf_mod.BTFCacheError:
        return None


def load_own_cache(cached: Path, label, kind: str, redo: str):
    """The project's own cache at ``cached`` if it is there and checks out, else None (a
    cache that fails is logged with why and what is done instead: what it holds can be
    made again, exactly)."""
    if not cached.exists():
        return None
    try:
        btf = btf_mod.load(cached)
    except btf_mod.BTFCacheError as e:
        log.warning("%s: %s cannot be used, %s (%s)", label, kind, redo, e)
        return None
    log.info("%s: loading %s %s", label, kind, cached)
    return btf


#: The modules whose source decides what an imported database holds.
READER_SOURCES = ("stimuli.materials.readers", "stimuli.materials.readers.source",
                  "stimuli.materials.readers.ubo2003", "stimuli.materials.readers.utia")


def source_listing(path: Path) -> list:
    """``[relative name, size, mtime_ns]`` of every file of a database folder (or of the
    zip file itself): what an imported cache's key sees of its source."""
    if path.is_file():
        st = path.stat()
        return [[path.name, st.st_size, st.st_mtime_ns]]
    out = []
    for f in sorted(p for p in path.rglob("*") if p.is_file()):
        st = f.stat()
        out.append([f.relative_to(path).as_posix(), st.st_size, st.st_mtime_ns])
    return out


def import_database(path: Path, materials_cfg, cache_dir: Path, lights: Directions | None = None,
                    views: Directions | None = None):
    """Real measured data (a UBO2003 folder or zip, a UTIA folder), read once into
    ``CACHE_DIR/materials/imported/`` and memory-mapped from there afterwards.

    The reader decodes each image straight into the cache's memory-mapped file (bounded
    memory, :func:`stimuli.materials.readers.source.assemble`), stored as float16 where
    the source is 8-bit and as float32 for 16-bit PNGs and OpenEXR (``dtype="auto"``).
    The key holds the source's listing (names, sizes, mtimes), ``exr_colour`` and the
    readers' source, so an edited database or reader is imported again.  ``lights`` and
    ``views``: the database's direction sets (default the 81 of each hemisphere).
    """
    cached = import_cache_path(path, materials_cfg, cache_dir, lights, views)
    btf = load_own_cache(cached, path, "imported cache", "reading the database again")
    if btf is not None:
        return btf
    t0 = time.perf_counter()
    btf = read_btf(path, lights, views, dtype="auto", exr_colour=materials_cfg.exr_colour, cache=cached)
    log.info("%s: imported %d images (%s) in %.1f s -> %s", path, btf.n_images, btf.images.dtype,
             time.perf_counter() - t0, cached)
    return btf


def import_cache_path(path: Path, materials_cfg, cache_dir: Path, lights: Directions | None = None,
                      views: Directions | None = None) -> Path:
    """Where :func:`import_database` keeps the import of the database ``path``."""
    sets = {k: d.to_dict() for k, d in (("lights", lights), ("views", views)) if d is not None}
    spec = json.dumps({"path": str(path.resolve()), "files": source_listing(path), **sets,
                       "exr_colour": materials_cfg.exr_colour, "dtype": "auto",
                       "code": source_hash(*READER_SOURCES)}, sort_keys=True)
    key = hashlib.blake2b(spec.encode(), digest_size=8).hexdigest()
    return Path(cache_dir) / "materials" / "imported" / f"{material_name(str(path))}-{key}.btf"


def load_user_cache(path: Path):
    """A ``.btf`` folder the user named: loaded if it checks out; its data never replaced.

    A cache that fails its check (:class:`~stimuli.materials.btf.BTFCacheError`) whose
    ``meta.json`` still says which database it was read from (``reader`` and ``path``
    and nothing derived: no subset, no crop), with that database still there, is read
    again from it, for the cache's directions, with a warning; otherwise the error
    stands, naming the file and field.
    """
    try:
        return btf_mod.load(path)
    except btf_mod.BTFCacheError as e:
        source = _import_source(path)
        if source is None:
            raise
        src, lights, views = source
        log.warning("%s cannot be used (%s); reading the material again from %s, which its "
                    "meta.json names. The cache is left as it is: save it again "
                    "(BTF.save) or point the config at %s", path, e, src, src)
        return read_btf(src, lights, views, ignore_extra=True)


def _import_source(path: Path):
    """``(source, lights, views)`` a user's cache was imported from, or None."""
    try:
        meta = btf_mod.read_meta(path)
    except btf_mod.BTFCacheError:
        return None
    prov = meta["provenance"]
    if set(prov) - {"content_hash"} != {"reader", "path"} or not isinstance(prov["path"], str):
        return None
    src = Path(prov["path"])
    if not src.exists() or src.resolve() == Path(path).resolve():
        return None
    return src, meta["lights"], meta["views"]
