"""The BTF container and its on-disk cache.

A BTF (bidirectional texture function, Dana et al. 1999) is a stack of images,
one per pair of illumination direction i and view direction v.  Here it is an
array of shape ``(nv, ni, H, W, 3)``: linear-sRGB apparent reflectance
``π·L_o / E⊥`` (a white Lambertian facing the light is 1.0), so the flat image
index ``m = v * ni + i`` of the paper's Table 2 is simply the C order of the
first two axes.

The cache is a folder ``NAME.btf/`` holding ``images.npy`` (memory-mapped on
load, so 6561 images are never decoded twice) and ``meta.json`` (directions,
provenance, content hash).  It is written to a temporary folder and renamed, so
a half-written cache never looks complete.
"""
from __future__ import annotations

import hashlib
import json
import os
import shutil
import uuid
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from stimuli.errors import UserError
from stimuli.materials.directions import Directions

CACHE_SUFFIX = ".btf"
FORMAT_VERSION = 1


class BTFError(UserError):
    """A BTF file or folder that cannot be used; the message names it."""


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
            h.update(np.ascontiguousarray(self.images[v]).tobytes())
        return h.hexdigest()

    # --- cache -----------------------------------------------------------
    def save(self, path, dtype=np.float32) -> Path:
        """Write the cache folder atomically; returns its path."""
        path = Path(path)
        if path.suffix != CACHE_SUFFIX:
            path = path.with_name(path.name + CACHE_SUFFIX)
        tmp = path.with_name(f".{path.name}.tmp-{uuid.uuid4().hex[:8]}")
        tmp.mkdir(parents=True)
        try:
            out = np.lib.format.open_memmap(tmp / "images.npy", mode="w+",
                                            dtype=dtype, shape=self.images.shape)
            for v in range(self.nv):
                out[v] = self.images[v]
            out.flush()
            del out
            # hash what was written, after any float16 rounding
            stored = BTF(np.load(tmp / "images.npy", mmap_mode="r"), self.lights, self.views)
            meta = {"format": FORMAT_VERSION, "lights": self.lights.to_dict(),
                    "views": self.views.to_dict(), "provenance": self.provenance,
                    "content_hash": stored.content_hash()}
            del stored
            (tmp / "meta.json").write_text(json.dumps(meta, indent=1))
            if path.exists():
                shutil.rmtree(path)
            os.replace(tmp, path)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        return path


def derived_provenance(provenance: dict) -> dict:
    """Provenance of a slice: the parent's, less its content hash."""
    return {k: v for k, v in provenance.items() if k != "content_hash"}


def load(path, mmap: bool = True) -> BTF:
    """Load a cache folder written by :meth:`BTF.save` (memory-mapped by default)."""
    path = Path(path)
    meta_file, img_file = path / "meta.json", path / "images.npy"
    if not meta_file.is_file() or not img_file.is_file():
        raise BTFError(f"{path}: not a BTF cache (expected meta.json and images.npy inside)")
    try:
        meta = json.loads(meta_file.read_text())
        images = np.load(img_file, mmap_mode="r" if mmap else None)
    except (ValueError, OSError) as e:
        raise BTFError(f"{path}: unreadable BTF cache ({e})") from None
    if meta.get("format") != FORMAT_VERSION:
        raise BTFError(f"{meta_file}: format {meta.get('format')!r}, expected {FORMAT_VERSION}")
    btf = BTF(images, Directions.from_dict(meta["lights"]), Directions.from_dict(meta["views"]),
              meta.get("provenance", {}))
    if "content_hash" in meta:
        btf.provenance.setdefault("content_hash", meta["content_hash"])
    return btf


def stored_hash(btf: BTF) -> str:
    """The content hash, read from the cache's metadata when it is there."""
    return btf.provenance.get("content_hash") or btf.content_hash()
