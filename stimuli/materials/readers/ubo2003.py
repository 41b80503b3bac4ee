"""Reader for the Bonn BTF database 2003 (UBO2003).

The database (Sattler, Sarlette and Klein 2003, "Efficient and realistic
visualization of cloth", Eurographics Symposium on Rendering; used by Filip
et al. 2008, Section 4) holds each material as 81 x 81 = 6561 rectified
256 x 256 images, 8-bit sRGB JPEG, one folder per view direction::

    tv000_pv000/00000 tl000 pl000 tv000 pv000.jpg
    tv000_pv000/00001 tl015 pl000 tv000 pv000.jpg
    ...
    tv075_pv345/06560 tl075 pl345 tv075 pv345.jpg

``tl``/``pl`` are the light's θ/φ and ``tv``/``pv`` the view's, integer
degrees; ``NNNNN`` is a running number that this reader does not rely on
(the angles say where an image goes).  A material comes as such a folder or
as a zip of it, possibly with one extra top-level folder (``wool/tv000_pv000/
...``).  At the pole (θ = 0) any φ names the same direction.

Pixels are decoded with Pillow and converted from sRGB to linear RGB in
[0, 1], the apparent-reflectance scale (docs/architecture.md, "Absolute scale": 8-bit
sRGB images decode to the same scale).  Image rows and columns are kept as stored: row
``y`` and column ``x`` of the file are texel ``(x, y)``, and φ is taken as
the file names give it, measured from the s axis (x) towards t (y).
"""
from __future__ import annotations

import re
from pathlib import PurePosixPath

import numpy as np

from stimuli.materials.btf import BTF
from stimuli.materials.directions import Directions
from stimuli.materials.readers.source import VIEW_FOLDER as _FOLDER
from stimuli.materials.readers.source import assemble, check_view_folder, decode_pillow_srgb, open_source

_FILE = re.compile(r"^(\d+)\s+tl(\d+)\s+pl(\d+)\s+tv(\d+)\s+pv(\d+)\.jpe?g$", re.IGNORECASE)
_IMAGE_EXT = (".jpg", ".jpeg")


def looks_like(name: str) -> bool:
    """Whether a relative file name fits the UBO2003 layout (for detection)."""
    p = PurePosixPath(name)
    return bool(_FILE.match(p.name)) and bool(_FOLDER.match(p.parent.name))


def parse_name(name: str):
    """``(θi, φi, θv, φv)`` in degrees from a relative file name.

    Returns ``None`` for a file that is not part of the layout (ignored:
    databases carry read-me files and previews): one that is not a JPEG, or a
    JPEG outside the view folders whose name is not an image name.  Raises
    ``ValueError`` for a JPEG in a view folder whose name does not parse, an
    image name outside a view folder, or a folder naming another view.
    """
    p = PurePosixPath(name)
    if not p.name.lower().endswith(_IMAGE_EXT):
        return None
    m, f = _FILE.match(p.name), _FOLDER.match(p.parent.name)
    if not m and not f:
        return None  # a preview picture beside the view folders, not a BTF image
    if not m:
        raise ValueError("name does not parse as 'NNNNN tlTTT plPPP tvTTT pvPPP.jpg'")
    if not f:
        raise ValueError("not inside a per-view folder 'tvTTT_pvPPP'")
    tl, pl, tv, pv = (float(g) for g in m.groups()[1:])
    check_view_folder(p.parent.name, tv, pv)
    return tl, pl, tv, pv


def decode(data: bytes) -> np.ndarray:
    """JPEG bytes → linear float32 ``(H, W, 3)``."""
    return decode_pillow_srgb(data, formats=["JPEG"])


def read_ubo2003(path, lights: Directions | None = None, views: Directions | None = None, *,
                 ignore_extra: bool = False, workers: int | None = None,
                 dtype=np.float32, cache=None) -> BTF:
    """Read a UBO2003 material from its folder or zip.

    Parameters
    ----------
    path : str or Path
        The material's folder (holding the ``tvTTT_pvPPP`` folders, or one
        folder that does) or a ``.zip`` of it.
    lights, views : Directions, optional
        The direction sets the images are indexed by; default
        :func:`stimuli.materials.directions.ubo81` for both.  ``ni != nv`` is fine.
    ignore_extra : bool
        Skip images whose directions are not in ``lights``/``views``, so a
        subset of the database can be read; by default they are an error.
    workers : int, optional
        Decoding threads; Pillow releases the GIL while decoding.
    dtype : numpy dtype or "auto"
        ``np.float32`` (default) or ``np.float16``; ``"auto"`` is float16 (the JPEGs are
        8-bit: float16 keeps every code value distinct, within 2⁻¹¹ ≈ 4.9e-4 relative).  The
        full database is 6561 x 256 x 256 x 3 values: 5.2 GB in float32, 2.6 GB in float16.
    cache : path, optional
        A ``NAME.btf`` folder the images are decoded straight into (bounded memory;
        :func:`stimuli.materials.readers.source.assemble`); the result is that cache, loaded.

    Returns
    -------
    BTF
        ``images[v, i]`` is the image under light ``i`` and view ``v``,
        linear RGB; ``provenance = {"reader": "ubo2003", "path": str(path)}``.

    Raises
    ------
    BTFError
        Naming the files and ``(θi, φi, θv, φv)`` concerned: names that do
        not parse, directions outside the sets, duplicated and missing
        images (all listed before anything is decoded), an undecodable file,
        or an image whose size differs from the first one's.
    """
    with open_source(path) as src:
        return assemble(src, reader="ubo2003", parse=parse_name, decode=decode,
                        lights=lights, views=views, ignore_extra=ignore_extra,
                        workers=workers, dtype=dtype, cache=cache, native_dtype=native_dtype)


def native_dtype(data: bytes):
    """The storage type for ``dtype="auto"``: float16, as for every 8-bit source."""
    return np.float16
