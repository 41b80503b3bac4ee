"""Readers for measured BTF data.

:func:`read_btf` looks at a path and hands it to the reader for its layout:

``UBO2003`` (:mod:`stimuli.materials.readers.ubo2003`)
    The Bonn BTF database 2003 (Sattler, Sarlette and Klein 2003, "Efficient
    and realistic visualization of cloth", EGSR): one folder per view,
    ``tvTTT_pvPPP/NNNNN tlTTT plPPP tvTTT pvPPP.jpg``, 8-bit sRGB JPEG, as a
    folder or a ``.zip`` (optionally with one extra top-level folder).
``UTIA`` (:mod:`stimuli.materials.readers.utia`)
    The UTIA BTF database (Filip and Haindl 2009): per-view folders of
    ``tlTTT_plPPP_tvTTT_pvPPP.png`` (8 or 16 bit sRGB) or ``.exr`` (half-float
    CIE XYZ, D65, unless the header or ``exr_colour`` says otherwise).
``UBO2014`` (:mod:`stimuli.materials.readers.ubo2014`)
    The Bonn BTF database 2014: one ``NAME_W400xH400_L151xV151.btf`` file per material
    (``DFMF08FC``: per-channel factors in half floats), carrying its own directions.
``.btf`` cache
    A folder written by :meth:`stimuli.materials.btf.BTF.save`, loaded memory-mapped.

Both database layouts sample light and view with the 81 directions of
Filip et al. 2008, Figure 3 (:func:`stimuli.materials.directions.ubo81`) by default;
any other set can be passed (``lights=``, ``views=``).  Whatever the
layout, the result is a :class:`stimuli.materials.btf.BTF` of linear RGB apparent
reflectance, ``images[v, i]`` being the image under light ``i`` and view ``v``.

The machinery both database readers share (folders and zips as named images,
decoding, assembly) is :mod:`stimuli.materials.readers.source`.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from stimuli.materials.btf import CACHE_SUFFIX, BTF, BTFError, load
from stimuli.materials.directions import Directions
from stimuli.materials.readers import ubo2003, ubo2014, utia
from stimuli.materials.readers.source import LAYOUTS, MAX_LISTED, fmt_angles, open_source  # noqa: F401
from stimuli.materials.readers.ubo2003 import read_ubo2003
from stimuli.materials.readers.ubo2014 import read_ubo2014
from stimuli.materials.readers.utia import read_utia

__all__ = ["read_btf", "read_ubo2003", "read_ubo2014", "read_utia", "detect_layout", "fmt_angles", "LAYOUTS"]


# --- dispatch ----------------------------------------------------------------

def detect_layout(path) -> str:
    """``"btf"``, ``"ubo2003"``, ``"ubo2014"`` or ``"utia"`` for ``path``; ``BTFError`` if none fits.

    The database layouts are told apart by the first image file whose name
    fits one of them, so a stray file does not decide.
    """
    path = Path(path)
    if path.is_dir() and (path.suffix == CACHE_SUFFIX or (path / "meta.json").is_file()):
        return "btf"
    if ubo2014.looks_like(path):
        return "ubo2014"
    with open_source(path) as src:
        for name in src.names():
            if ubo2003.looks_like(name):
                return "ubo2003"
            if utia.looks_like(name):
                return "utia"
    raise BTFError(f"{path}: unrecognised BTF layout (no file name fits); expected one of:\n  "
                   + "\n  ".join(LAYOUTS))


def read_btf(path, lights: Directions | None = None, views: Directions | None = None, *,
             ignore_extra: bool = False, workers: int | None = None, dtype=np.float32,
             exr_colour: str = "auto", cache=None) -> BTF:
    """Read a measured BTF, whatever its layout (see the module docstring).

    Parameters
    ----------
    path : str or Path
        A UBO2003 folder or zip, a UTIA folder (or zip), or a ``.btf`` cache.
    lights, views : Directions, optional
        Direction sets (default :func:`~stimuli.materials.directions.ubo81`).  For a
        cache, the subset of its directions to keep (each must be in it).
    ignore_extra : bool
        Database layouts: skip images outside ``lights``/``views``.
    workers : int, optional
        Database layouts: decoding threads.
    dtype : numpy dtype or "auto"
        Database layouts: float32, float16, or ``"auto"``, the reader's choice for its
        source (float16 for 8-bit images; float32 for 16-bit PNGs and OpenEXR).  A cache
        keeps its stored dtype.
    exr_colour : str
        UTIA: how EXR colour channels are read (:data:`stimuli.config.EXR_COLOUR`,
        :func:`stimuli.materials.readers.utia.exr_colour_matrix`).
    cache : path, optional
        Database layouts: a ``NAME.btf`` folder to decode the images straight into, in
        bounded memory; the cache is returned, loaded memory-mapped.

    Returns
    -------
    BTF
        Images ``(nv, ni, H, W, 3)``, linear RGB apparent reflectance.

    Raises
    ------
    BTFError
        For an unrecognised layout (naming the path and the layouts expected)
        or any problem the reader finds.
    """
    layout = detect_layout(path)
    if layout == "btf":
        return _read_cache(Path(path), lights, views)
    if layout == "ubo2014":
        return read_ubo2014(path, lights, views, dtype=dtype, cache=cache)
    if layout == "ubo2003":
        return read_ubo2003(path, lights, views, ignore_extra=ignore_extra, workers=workers,
                            dtype=dtype, cache=cache)
    return read_utia(path, lights, views, ignore_extra=ignore_extra, workers=workers, dtype=dtype,
                     exr_colour=exr_colour, cache=cache)


def _read_cache(path: Path, lights, views) -> BTF:
    btf = load(path)

    def pick(have: Directions, want: Directions | None, what: str):
        if want is None or want == have:
            return None  # keep the memory map rather than copying the lot
        idx, absent = [], []
        for t, p in zip(want.theta, want.phi):
            try:
                idx.append(have.index_of(t, p))
            except KeyError:
                absent.append(f"(θ, φ) = ({t:g}, {p:g})")
        if absent:
            raise BTFError(f"{path}: {len(absent)} requested {what} directions are not in the "
                           f"cache: " + ", ".join(absent[:MAX_LISTED])
                           + (" ..." if len(absent) > MAX_LISTED else ""))
        return idx

    li = pick(btf.lights, lights, "light")
    vi = pick(btf.views, views, "view")
    if li is None and vi is None:
        return btf
    return btf.subset(lights=li, views=vi)
