"""The BTF container and its on-disk cache.

A BTF (bidirectional texture function, Dana et al. 1999) is a stack of images,
one per pair of illumination direction i and view direction v.  Here it is an
array of shape ``(nv, ni, H, W, 3)``: linear-sRGB apparent reflectance
``π·L_o / E⊥`` (a white Lambertian facing the light is 1.0), so the flat image
index ``m = v * ni + i`` of the paper's Table 2 is simply the C order of the
first two axes.

The cache is a folder ``NAME.btf/`` holding ``images.npy`` (memory-mapped on
load, so 6561 images are never decoded twice), ``meta.json`` (directions,
provenance, content hash; :data:`META_SCHEMA`) and ``fingerprint.json`` (the stat
fingerprints of both files when their content hash was last computed,
:class:`stimuli.files.HashRecord`).  It is written to a temporary folder and
renamed, so a half-written cache never looks complete.

:func:`load` checks the whole schema (every key of ``meta.json`` and its type, the
array's shape and dtype against the directions) and then that the content hash
``meta.json`` claims is the hash of what is there, re-hashing only when a file's
stat fingerprint changed: every cache key downstream (statistics, indices,
renders, compressions) is a hash of the data actually read.  A cache that fails
raises :class:`BTFCacheError` naming the file and field; what happens then is
the caller's decision (:func:`stimuli.materials.resolve.resolve_material`: a
synthetic material is made again, a user's cache is never replaced).
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import re
import shutil
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from stimuli.errors import UserError
from stimuli.files import HashRecord, hash_unless_unchanged, temp_path
from stimuli.materials.directions import Directions

CACHE_SUFFIX = ".btf"
FORMAT_VERSION = 1
IMAGES_FILE, META_FILE, FINGERPRINT_FILE = "images.npy", "meta.json", "fingerprint.json"

#: ``meta.json``: every key, its JSON type and what it holds.  ``lights`` and ``views``
#: are ``{"theta": [...], "phi": [...]}`` in degrees, one entry per direction, the
#: order of the images' axes 1 and 0; ``content_hash`` is :meth:`BTF.content_hash`
#: of the stored images (after any float16 rounding) and those directions.
META_SCHEMA = {"format": (int, f"the cache format, {FORMAT_VERSION}"),
               "lights": (dict, "the ni light directions"),
               "views": (dict, "the nv view directions"),
               "provenance": (dict, "where the data came from"),
               "content_hash": (str, "32 hex digits")}

#: Element types a cache may store.
CACHE_DTYPES = (np.float32, np.float16)


class BTFError(UserError):
    """A BTF file or folder that cannot be used; the message names it."""


class BTFCacheError(BTFError):
    """A BTF cache whose files break its schema; ``file`` and ``field`` say where."""

    def __init__(self, file, field: str, problem: str):
        self.file, self.field = Path(file), field
        super().__init__(f"{file}: {field}: {problem}" if field else f"{file}: {problem}")


class BTFStaleError(BTFCacheError):
    """A BTF cache whose content does not hash to what its ``meta.json`` records."""


@dataclass
class BTF:
    """Images of a material under every (light, view) pair.

    Parameters
    ----------
    images : ndarray, shape (nv, ni, H, W, 3)
        Linear RGB apparent reflectance, float32 or float16 (may be a memmap).
    lights, views : Directions
        The ni illumination and nv view directions, in the order of the axes.
    provenance : dict
        Where the data came from (reader and path, or synthesis recipe and seed).
    """

    images: np.ndarray
    lights: Directions
    views: Directions
    provenance: dict = field(default_factory=dict)

    def __post_init__(self):
        a = self.images
        if a.ndim != 5 or a.shape[-1] != 3:
            raise BTFError(f"BTF images must have shape (nv, ni, H, W, 3), got {a.shape}")
        if a.shape[0] != len(self.views) or a.shape[1] != len(self.lights):
            raise BTFError(f"images hold {a.shape[0]} views x {a.shape[1]} lights but "
                           f"{len(self.views)} views and {len(self.lights)} lights were given")
        if a.dtype not in (np.float32, np.float16):
            raise BTFError(f"BTF images must be float32 or float16, got {a.dtype}")

    # --- shape -----------------------------------------------------------
    @property
    def ni(self) -> int:
        return len(self.lights)

    @property
    def nv(self) -> int:
        return len(self.views)

    @property
    def shape_xy(self) -> tuple[int, int]:
        """Spatial size (H, W) in texels."""
        return self.images.shape[2], self.images.shape[3]

    @property
    def n_images(self) -> int:
        return self.ni * self.nv

    def image(self, i: int, v: int) -> np.ndarray:
        """Image under light ``i`` and view ``v``, shape ``(H, W, 3)``."""
        return self.images[v, i]

    def flat_images(self) -> np.ndarray:
        """View of the images as ``(ni*nv, H, W, 3)`` indexed by ``m = v*ni + i``."""
        return self.images.reshape((self.n_images,) + self.images.shape[2:])

    # --- cheap slicing ---------------------------------------------------
    def subset(self, lights=None, views=None) -> "BTF":
        """A BTF restricted to the given light and view index lists."""
        li = np.arange(self.ni) if lights is None else np.asarray(lights, dtype=np.int64)
        vi = np.arange(self.nv) if views is None else np.asarray(views, dtype=np.int64)
        imgs = self.images[vi][:, li]
        prov = dict(derived_provenance(self.provenance), subset={"lights": li.tolist(), "views": vi.tolist()})
        return BTF(np.ascontiguousarray(imgs), self.lights.subset(li), self.views.subset(vi), prov)

    def crop(self, y0: int, y1: int, x0: int, x1: int) -> "BTF":
        """A spatial crop ``[y0:y1, x0:x1]`` (a view, no copy)."""
        H, W = self.shape_xy
        if not (0 <= y0 < y1 <= H and 0 <= x0 < x1 <= W):
            raise BTFError(f"crop [{y0}:{y1}, {x0}:{x1}] is outside the {H}x{W} texels")
        prov = dict(derived_provenance(self.provenance), crop=[y0, y1, x0, x1])
        return BTF(self.images[:, :, y0:y1, x0:x1], self.lights, self.views, prov)

    # --- identity --------------------------------------------------------
    def content_hash(self) -> str:
        """BLAKE2b of directions and image bytes; stable across save/load."""
        h = hashlib.blake2b(digest_size=16)
        h.update(json.dumps([self.lights.to_dict(), self.views.to_dict(),
                             list(self.images.shape), str(self.images.dtype)]).encode())
        for v in range(self.nv):  # one view at a time keeps memory bounded
            # the buffer itself, not a .tobytes() copy: a memory-mapped view is read once
            h.update(memoryview(np.ascontiguousarray(self.images[v])).cast("B"))
        return h.hexdigest()

    # --- cache -----------------------------------------------------------
    def save(self, path, dtype=np.float32) -> Path:
        """Write the cache folder atomically; returns its path."""
        with CacheWriter(path, self.images.shape, dtype) as w:
            for v in range(self.nv):
                w.images[v] = self.images[v]
            return w.finish(self.lights, self.views, self.provenance)


class CacheWriter:
    """A cache folder filled in place: images go straight into the memory-mapped
    ``images.npy`` of a temporary folder, so a reader never holds the whole BTF.

    Use as a context manager: write ``images[v, i]`` (shape ``(nv, ni, H, W, 3)``, of
    ``dtype``), then :meth:`finish`, which hashes what was stored (one view at a time,
    after any float16 rounding), writes ``meta.json`` and ``fingerprint.json`` and renames
    the folder into place.  Leaving the block without :meth:`finish` (an exception) removes
    the temporary folder: a half-written cache never looks complete.
    """

    def __init__(self, path, shape, dtype=np.float32):
        path = Path(path)
        if path.suffix != CACHE_SUFFIX:
            path = path.with_name(path.name + CACHE_SUFFIX)
        if np.dtype(dtype) not in CACHE_DTYPES:
            raise BTFError(f"{path}: a cache stores float32 or float16, not {np.dtype(dtype)}")
        self.path = path
        path.parent.mkdir(parents=True, exist_ok=True)
        self.tmp = temp_path(path, suffix="")
        self.tmp.mkdir()
        try:
            self.images = np.lib.format.open_memmap(self.tmp / IMAGES_FILE, mode="w+",
                                                    dtype=dtype, shape=tuple(shape))
        except BaseException:
            shutil.rmtree(self.tmp, ignore_errors=True)
            raise
        self._done = False

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        if not self._done:
            self.images = None
            shutil.rmtree(self.tmp, ignore_errors=True)

    def finish(self, lights: Directions, views: Directions, provenance: dict) -> Path:
        """Hash, describe and rename the filled cache into place; returns its path."""
        tmp, path = self.tmp, self.path
        self.images.flush()
        self.images = None
        # hash what was written, after any float16 rounding
        record = HashRecord(tmp / FINGERPRINT_FILE)
        before = record.fingerprints([tmp / IMAGES_FILE])
        stored = BTF(np.load(tmp / IMAGES_FILE, mmap_mode="r"), lights, views)
        content_hash = stored.content_hash()
        del stored
        meta = {"format": FORMAT_VERSION, "lights": lights.to_dict(),
                "views": views.to_dict(), "provenance": derived_provenance(provenance),
                "content_hash": content_hash}
        (tmp / META_FILE).write_text(json.dumps(meta, indent=1))
        # the fingerprints the hash was computed from: the first load hashes nothing
        if record.fingerprints([tmp / IMAGES_FILE]) == before:
            record.remember("content_hash", [tmp / IMAGES_FILE, tmp / META_FILE], content_hash)
            record.save()
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path)
        elif path.exists() or path.is_symlink():
            path.unlink()
        os.replace(tmp, path)
        self._done = True
        return path


def derived_provenance(provenance: dict) -> dict:
    """Provenance of a slice: the parent's, less its content hash."""
    return {k: v for k, v in provenance.items() if k != "content_hash"}


def read_meta(path) -> dict:
    """``meta.json`` of the cache folder ``path``, checked against :data:`META_SCHEMA`.

    Returns the dict with ``lights`` and ``views`` as :class:`Directions`.

    Raises
    ------
    BTFCacheError
        Naming the file and the first key that is missing, of the wrong type or value.
    """
    f = Path(path) / META_FILE
    try:
        meta = json.loads(f.read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:
        raise BTFCacheError(f, "", f"unreadable BTF cache metadata ({e})") from None
    if not isinstance(meta, dict):
        raise BTFCacheError(f, "", f"expected a JSON object, got {type(meta).__name__}")
    for key, (kind, what) in META_SCHEMA.items():
        if key not in meta:
            raise BTFCacheError(f, key, f"missing ({what})")
        if not isinstance(meta[key], kind) or isinstance(meta[key], bool):
            raise BTFCacheError(f, key, f"expected a JSON {_json_type(kind)} ({what}), "
                                        f"got {type(meta[key]).__name__}")
    if meta["format"] != FORMAT_VERSION:
        raise BTFCacheError(f, "format", f"{meta['format']!r}, expected {FORMAT_VERSION}")
    if not re.fullmatch(r"[0-9a-f]{32}", meta["content_hash"]):
        raise BTFCacheError(f, "content_hash", f"{meta['content_hash']!r} is not 32 hex digits")
    out = dict(meta)
    for key in ("lights", "views"):
        out[key] = _directions(f, key, meta[key])
    return out


def _json_type(kind) -> str:
    return {int: "integer", dict: "object", str: "string"}[kind]


def _directions(f: Path, key: str, d: dict) -> Directions:
    for part in ("theta", "phi"):
        vals = d.get(part)
        if not isinstance(vals, list) or not all(
                isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in vals):
            raise BTFCacheError(f, f"{key}.{part}", "expected a list of finite numbers (degrees)")
    try:
        dirs = Directions.from_dict(d)
    except ValueError as e:
        raise BTFCacheError(f, key, str(e)) from None
    # two entries for one direction would make the index of a direction ambiguous
    # (the tolerance of Directions.index_of, 0.5°)
    vec = dirs.vectors
    same = np.triu(vec @ vec.T > np.cos(np.radians(0.5)), k=1)
    if same.any():
        j, k = (int(x) for x in np.argwhere(same)[0])
        raise BTFCacheError(f, key, f"entries {j} and {k} are the same direction "
                                    f"(θ, φ) = ({dirs.theta[k]:g}, {dirs.phi[k]:g})")
    return dirs


def load(path, mmap: bool = True, verify: bool = True) -> BTF:
    """Load a cache folder written by :meth:`BTF.save` (memory-mapped by default).

    Parameters
    ----------
    path : path
        The ``NAME.btf`` folder.
    mmap : bool
        Memory-map ``images.npy`` instead of reading it.
    verify : bool
        Check that the content hash ``meta.json`` records is that of the files (by
        their stat fingerprints, re-hashing only when one changed).  Only a verified
        hash is put in the provenance (:func:`stored_hash`); without ``verify`` the
        hash is computed when asked for.

    Raises
    ------
    BTFCacheError
        A missing file, a ``meta.json`` that breaks :data:`META_SCHEMA`, an array
        whose shape or dtype does not fit it (naming file and field);
        :class:`BTFStaleError` when the content does not match its hash.
    """
    path = Path(path)
    meta_file, img_file = path / META_FILE, path / IMAGES_FILE
    for f in (meta_file, img_file):
        if not f.is_file():
            raise BTFCacheError(f, "", "missing: not a BTF cache (expected meta.json and images.npy "
                                       "inside)")
    meta = read_meta(path)
    try:
        images = np.load(img_file, mmap_mode="r" if mmap else None, allow_pickle=False)
    except (ValueError, OSError, EOFError) as e:
        raise BTFCacheError(img_file, "", f"unreadable BTF cache images ({e})") from None
    lights, views = meta["lights"], meta["views"]
    want = f"(nv, ni, H, W, 3) = ({len(views)}, {len(lights)}, H, W, 3) by meta.json's directions"
    if images.ndim != 5 or images.shape[:2] != (len(views), len(lights)) or images.shape[4] != 3 \
            or 0 in images.shape:
        raise BTFCacheError(img_file, "shape", f"{images.shape}, expected {want}")
    if images.dtype not in CACHE_DTYPES:
        raise BTFCacheError(img_file, "dtype", f"{images.dtype}, expected float32 or float16")
    btf = BTF(images, lights, views, derived_provenance(meta["provenance"]))
    if verify:
        btf.provenance["content_hash"] = verify_content(path, btf, meta["content_hash"])
    return btf


def verify_content(path, btf: BTF, claimed: str) -> str:
    """``claimed`` if it is the content hash of the cache at ``path`` (whose loaded form is
    ``btf``); :class:`BTFStaleError` otherwise.  Hashes only when ``images.npy`` or
    ``meta.json`` changed since the last check (``fingerprint.json``)."""
    path = Path(path)
    got, _ = hash_unless_unchanged([path / IMAGES_FILE, path / META_FILE], path / FINGERPRINT_FILE,
                                   compute=btf.content_hash, key="content_hash")
    if got != claimed:
        raise BTFStaleError(path / IMAGES_FILE, "content",
                            f"hashes to {got[:12]}…, but {META_FILE} records {claimed[:12]}…: "
                            f"the images or the directions changed after the cache was written")
    return got


def stored_hash(btf: BTF) -> str:
    """The content hash: the verified one :func:`load` put in the provenance, else computed."""
    return btf.provenance.get("content_hash") or btf.content_hash()
