"""Reader for the UTIA BTF database.

The UTIA database (Filip and Haindl 2009, "Bidirectional texture function
modeling: a state of the art survey", IEEE TPAMI 31(11); the UTIA samples of
Filip et al. 2008, Section 4) samples light and view with the same 81
directions as UBO2003, one folder per view, one image per light::

    <view folder>/tl000_pl000_tv000_pv000.png
    <view folder>/tl015_pl000_tv000_pv000.png
    ...

``tl``/``pl`` are the light's θ/φ and ``tv``/``pv`` the view's, integer
degrees.  The folder names are not relied on (the file name says where an
image goes), but a folder named ``tvTTT_pvPPP`` must agree with its files.
Images are

* PNG, 8 or 16 bit, sRGB-encoded: converted to linear RGB in [0, 1], the
  apparent-reflectance scale (docs/architecture.md, "Absolute scale").  Pillow reads 16-bit colour PNGs
  only as 8 bits, so those are decoded here (zlib and a numba un-filter);
  interlaced 16-bit PNGs are not supported.
* OpenEXR, already linear: taken as they are (values above 1 kept).  Needs
  the ``openexr`` package; imageio has no EXR backend without plugins that
  download binaries.

Grey images are replicated to RGB, alpha is dropped.  Image rows and columns
are kept as stored (row ``y``, column ``x``), φ as the file names give it.
"""
from __future__ import annotations

import io
import re
import struct
import warnings
import zlib
from pathlib import PurePosixPath

import numpy as np

from stimuli.materials.btf import BTF, BTFError
from stimuli.materials.directions import Directions
from stimuli.materials.readers.source import assemble, check_view_folder, decode_pillow_srgb, lut16, open_source

_FILE = re.compile(r"^tl(\d+)_pl(\d+)_tv(\d+)_pv(\d+)\.(png|exr)$", re.IGNORECASE)
_IMAGE_EXT = (".png", ".exr")
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def looks_like(name: str) -> bool:
    """Whether a relative file name fits the UTIA layout (for detection)."""
    return bool(_FILE.match(PurePosixPath(name).name))


def parse_name(name: str):
    """``(θi, φi, θv, φv)`` in degrees from a relative file name.

    Returns ``None`` for a file that is not a PNG or EXR (ignored); raises
    ``ValueError`` for an image whose name does not parse or whose
    ``tvTTT_pvPPP`` folder names another view.
    """
    p = PurePosixPath(name)
    if not p.name.lower().endswith(_IMAGE_EXT):
        return None
    m = _FILE.match(p.name)
    if not m:
        raise ValueError("name does not parse as 'tlTTT_plPPP_tvTTT_pvPPP.png' (or .exr)")
    tl, pl, tv, pv = (float(g) for g in m.groups()[:4])
    check_view_folder(p.parent.name, tv, pv)
    return tl, pl, tv, pv


# --- PNG ---------------------------------------------------------------------

def decode_png(data: bytes) -> np.ndarray:
    """PNG bytes (8 or 16 bit sRGB) → linear float32 ``(H, W, 3)``."""
    # IHDR is the first chunk by the standard: bit depth at byte 24.
    if data[:8] == _PNG_SIGNATURE and len(data) > 28 and data[12:16] == b"IHDR" and data[24] == 16:
        return np.take(lut16(), _png16_rgb(data))
    return decode_pillow_srgb(data, formats=["PNG"])


def _png16_rgb(data: bytes) -> np.ndarray:
    """A 16-bit PNG → uint16 ``(H, W, 3)`` (grey replicated, alpha dropped)."""
    pos, idat, ihdr = 8, [], None
    while pos + 8 <= len(data):
        length, ctype = struct.unpack(">I4s", data[pos:pos + 8])
        body = data[pos + 8:pos + 8 + length]
        crc = data[pos + 8 + length:pos + 12 + length]
        if len(body) != length or len(crc) != 4:
            raise BTFError("truncated PNG")
        if zlib.crc32(ctype + body) != struct.unpack(">I", crc)[0]:
            raise BTFError(f"PNG chunk {ctype.decode('latin-1')!r} fails its CRC")
        if ctype == b"IHDR":
            ihdr = struct.unpack(">IIBBBBB", body)
        elif ctype == b"IDAT":
            idat.append(body)
        elif ctype == b"IEND":
            break
        pos += 12 + length
    else:
        raise BTFError("truncated PNG (no IEND chunk)")
    if ihdr is None or not idat:
        raise BTFError("PNG without IHDR or IDAT")
    width, height, depth, colour, _, _, interlace = ihdr
    channels = {0: 1, 2: 3, 4: 2, 6: 4}.get(colour)
    if depth != 16 or channels is None:
        raise BTFError(f"unexpected PNG bit depth {depth} / colour type {colour}")
    if interlace:
        raise BTFError("interlaced 16-bit PNG is not supported")
    bpp = 2 * channels
    stride = width * bpp
    raw = np.frombuffer(zlib.decompress(b"".join(idat)), dtype=np.uint8)
    if raw.size != height * (stride + 1):
        raise BTFError(f"PNG data holds {raw.size} bytes, expected {height * (stride + 1)}")
    rows, bad = _unfilter(raw, height, stride, bpp)
    if bad >= 0:
        raise BTFError(f"PNG row {bad} has an unknown filter type")
    px = rows.view(">u2").reshape(height, width, channels)
    if channels <= 2:
        return np.repeat(px[..., :1], 3, axis=2).astype(np.uint16)
    return px[..., :3].astype(np.uint16)


def _unfilter(raw, height, stride, bpp):
    # Paeth and Average predict from the byte just decoded to the left, so the
    # loop is sequential along a row: compiled, not numpy.
    global _unfilter_jit
    if _unfilter_jit is None:
        try:
            import numba

            _unfilter_jit = numba.njit(cache=True, nogil=True)(_unfilter_py)
        except Exception as e:  # numba's import can fail on a broken environment
            # Correct but ~1000x slower: fine for tests, slow for a database.
            warnings.warn(f"numba unavailable ({type(e).__name__}: {e}); 16-bit PNGs are "
                          "un-filtered in pure Python, slowly", RuntimeWarning, stacklevel=2)
            _unfilter_jit = _unfilter_py
    return _unfilter_jit(raw, height, stride, bpp)


_unfilter_jit = None


def _unfilter_py(raw, height, stride, bpp):
    """Undo the PNG row filters (ISO/IEC 15948, Section 9); returns rows and
    the first row with an unknown filter (-1 if none)."""
    out = np.zeros((height, stride), dtype=np.uint8)
    for y in range(height):
        base = y * (stride + 1)
        ft = raw[base]
        if ft > 4:
            return out, y
        for x in range(stride):
            c = np.int64(raw[base + 1 + x])
            a = np.int64(out[y, x - bpp]) if x >= bpp else np.int64(0)
            b = np.int64(out[y - 1, x]) if y > 0 else np.int64(0)
            d = np.int64(out[y - 1, x - bpp]) if (x >= bpp and y > 0) else np.int64(0)
            if ft == 1:
                c += a
            elif ft == 2:
                c += b
            elif ft == 3:
                c += (a + b) >> 1
            elif ft == 4:
                p = a + b - d
                pa, pb, pc = abs(p - a), abs(p - b), abs(p - d)
                if pa <= pb and pa <= pc:
                    c += a
                elif pb <= pc:
                    c += b
                else:
                    c += d
            out[y, x] = c & 0xFF
    return out, -1


# --- OpenEXR -----------------------------------------------------------------

def decode_exr(data: bytes) -> np.ndarray:
    """OpenEXR bytes (linear) → float32 ``(H, W, 3)``, values as stored."""
    try:
        import OpenEXR
    except ImportError:
        raise BTFError("reading .exr needs the 'openexr' package (pip install openexr)") from None
    # One thread per file: the reader already decodes many files at once.
    with OpenEXR.File(io.BytesIO(data), separate_channels=True, num_threads=1) as f:
        ch = {k: v.pixels for k, v in f.channels().items()}
    if all(k in ch for k in "RGB"):
        rgb = np.stack([ch["R"], ch["G"], ch["B"]], axis=-1)
    elif "Y" in ch:
        rgb = np.repeat(ch["Y"][..., None], 3, axis=2)
    else:
        raise BTFError(f"EXR has channels {sorted(ch)}, expected R, G, B (or Y)")
    return rgb.astype(np.float32)


def decode(data: bytes) -> np.ndarray:
    """PNG or EXR bytes → linear float32 ``(H, W, 3)``, told apart by content."""
    if data[:4] == b"\x76\x2f\x31\x01":  # the OpenEXR magic number
        return decode_exr(data)
    return decode_png(data)


def read_utia(path, lights: Directions | None = None, views: Directions | None = None, *,
              ignore_extra: bool = False, workers: int | None = None,
              dtype=np.float32) -> BTF:
    """Read a UTIA material from its folder (or a zip of it).

    Parameters
    ----------
    path : str or Path
        The material's folder of per-view folders.
    lights, views : Directions, optional
        The direction sets the images are indexed by; default
        :func:`stimuli.materials.directions.ubo81` for both.  ``ni != nv`` is fine.
    ignore_extra : bool
        Skip images whose directions are not in ``lights``/``views``.
    workers : int, optional
        Decoding threads.
    dtype : numpy dtype
        ``np.float32`` (default) or ``np.float16``.

    Returns
    -------
    BTF
        ``images[v, i]`` is the image under light ``i`` and view ``v``,
        linear RGB; ``provenance = {"reader": "utia", "path": str(path)}``.

    Raises
    ------
    BTFError
        Naming the files and ``(θi, φi, θv, φv)`` concerned, as
        :func:`stimuli.materials.readers.ubo2003.read_ubo2003` does.
    """
    with open_source(path) as src:
        return assemble(src, reader="utia", parse=parse_name, decode=decode,
                        lights=lights, views=views, ignore_extra=ignore_extra,
                        workers=workers, dtype=dtype)
