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
* OpenEXR (half-float): the database stores them as CIE XYZ (D65), so an
  EXR whose header does not say otherwise is read as XYZ and converted to
  linear sRGB; channels named X, Y, Z, or a ``chromaticities`` attribute,
  decide where the header says; ``[materials] exr_colour`` overrides
  (:func:`exr_colour_matrix`).  Values keep their stored scale, Y = 1 being
  the reference white (values above 1 kept).  Needs the ``openexr`` package.

Grey images are replicated to RGB, alpha is dropped.  Image rows and columns
are kept as stored (row ``y``, column ``x``), φ as the file names give it.
"""
from __future__ import annotations

import io
import logging
import re
import struct
import threading
import warnings
import zlib
from pathlib import PurePosixPath

import numpy as np

from stimuli.colour import D65_XY, SRGB_PRIMARIES_XY, XYZ_PRIMARIES_XY, XYZ_TO_RGB, rgb_to_xyz_matrix
from stimuli.config import EXR_COLOUR
from stimuli.materials.btf import BTF, BTFError
from stimuli.materials.directions import Directions
from stimuli.materials.readers.source import assemble, check_view_folder, decode_pillow_srgb, lut16, open_source

_FILE = re.compile(r"^tl(\d+)_pl(\d+)_tv(\d+)_pv(\d+)\.(png|exr)$", re.IGNORECASE)
_IMAGE_EXT = (".png", ".exr")
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"

log = logging.getLogger(__name__)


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

#: What the R, G, B channels of a UTIA EXR hold when its header does not say: the
#: database stores its HDR images as half-float CIE XYZ (D65).
UTIA_EXR_UNSTATED = "xyz"

# An XYZ file's chromaticities need not carry white (1/3, 1/3) (the white of
# stored (1, 1, 1)); its primaries alone say that the channels are X, Y, Z.
_PRIMARIES_TOL = 1e-3


def exr_colour_matrix(channels, chromaticities=None, colour: str = "auto",
                      unstated: str = "linear_srgb"):
    """How an EXR's colour channels become linear sRGB: which channels, which matrix.

    The rule (docs/architecture.md, "Colour"), in order:

    1. channels ``X``, ``Y``, ``Z``: CIE XYZ (their names say it; no setting overrides them);
    2. channels ``R``, ``G``, ``B``: with ``colour="xyz"`` or ``"linear_srgb"`` that
       space, whatever the header says; with ``"auto"`` the header's ``chromaticities``
       where it has one (primaries (1, 0), (0, 1), (0, 0): CIE XYZ as stored; any other
       primaries: their normalised primary matrix, OpenEXR's meaning of the attribute,
       then XYZ → linear sRGB, no chromatic adaptation), else ``unstated``;
    3. ``Y`` alone: luminance, a grey of that Y (the same in XYZ and linear sRGB).

    Parameters
    ----------
    channels : collection of str
        The file's channel names (others, e.g. ``A``, are ignored).
    chromaticities : sequence of 8 floats, optional
        The header's attribute: red, green, blue and white ``(x, y)``.
    colour : str
        One of :data:`stimuli.config.EXR_COLOUR`.
    unstated : str
        ``"xyz"`` or ``"linear_srgb"``: what R, G, B hold when ``colour="auto"``
        and the header is silent (UTIA: :data:`UTIA_EXR_UNSTATED`; light probes:
        linear sRGB, OpenEXR's default of Rec. 709 primaries and D65).

    Returns
    -------
    names : tuple of str
        The three channels to stack (``("Y", "Y", "Y")`` for luminance).
    M : ndarray (3, 3) or None
        ``linear sRGB = M @ stored``; ``None`` when stored is linear sRGB already.
    how : str
        What was decided and why, for the provenance and the log.

    Raises
    ------
    BTFError
        Channels that are none of the three cases (e.g. luminance-chroma Y, RY, BY),
        or both R, G, B and X, Y, Z.
    """
    if colour not in EXR_COLOUR:
        raise ValueError(f"colour must be one of {EXR_COLOUR}, got {colour!r}")
    ch = set(channels)
    rgb, xyz = {"R", "G", "B"} <= ch, {"X", "Y", "Z"} <= ch
    if rgb and xyz:
        raise BTFError(f"EXR has both R, G, B and X, Y, Z channels ({sorted(ch)}): which is the image?")
    if rgb or xyz:
        names = ("X", "Y", "Z") if xyz else ("R", "G", "B")
        if xyz:
            space, why = "xyz", "channels X, Y, Z"
        elif colour != "auto":
            space, why = colour, "exr_colour of the config"
        elif chromaticities is not None:
            c = np.asarray(chromaticities, np.float64).reshape(4, 2)
            if np.abs(c[:3] - XYZ_PRIMARIES_XY).max() < _PRIMARIES_TOL:
                space, why = "xyz", "chromaticities: XYZ primaries"
            elif np.abs(c - np.vstack([SRGB_PRIMARIES_XY, D65_XY])).max() < _PRIMARIES_TOL:
                space, why = "linear_srgb", "chromaticities: sRGB primaries, D65"
            else:
                with np.errstate(all="ignore"):
                    try:
                        M = XYZ_TO_RGB @ rgb_to_xyz_matrix(c[:3], c[3])
                    except np.linalg.LinAlgError:
                        M = np.full((3, 3), np.nan)
                if not np.isfinite(M).all():
                    raise BTFError(f"EXR chromaticities {tuple(float(v) for v in c.ravel())} do not "
                                   "define a colour space (collinear primaries or white y = 0)")
                return names, M, ("primaries " + " ".join(f"({x:.4g}, {y:.4g})" for x, y in c)
                                  + " (chromaticities) -> linear sRGB")
        else:
            space, why = unstated, "header silent"
        return names, (XYZ_TO_RGB if space == "xyz" else None), f"{space} ({why})"
    if "Y" in ch and not ({"RY", "BY"} & ch) and "X" not in ch:
        return ("Y", "Y", "Y"), None, "luminance (channel Y alone)"
    raise BTFError(f"EXR has channels {sorted(ch)}; expected R, G, B, or X, Y, Z, or Y alone")


def decode_exr_as(data: bytes, colour: str = "auto", *, unstated: str = "linear_srgb"):
    """OpenEXR bytes → linear sRGB float32 ``(H, W, 3)`` and how its channels were read.

    The channels are chosen and converted by :func:`exr_colour_matrix`.  Values are
    taken on the scale they are stored in (values above 1 kept, the header's
    ``whiteLuminance`` not applied): the reader assumes relative colorimetry with
    Y = 1 for the reference white (docs/architecture.md, "Absolute scale"), so that
    a UTIA texel of Y = 1 is a white Lambertian facing the light (L* = 100) and
    stored XYZ = D65 white (0.9505, 1, 1.089) becomes linear sRGB (1, 1, 1).
    Colours outside the sRGB gamut keep their negative components; Y, and so L*,
    is exact.  Needs the ``openexr`` package (imageio has no EXR backend
    without plugins that download binaries).

    Returns
    -------
    rgb : ndarray (H, W, 3), float32
    how : str
        As :func:`exr_colour_matrix` returns it.
    """
    try:
        import OpenEXR
    except ImportError:
        raise BTFError("reading .exr needs the 'openexr' package (pip install openexr)") from None
    # One thread per file: the reader already decodes many files at once.
    with OpenEXR.File(io.BytesIO(data), separate_channels=True, num_threads=1) as f:
        chroma = f.header().get("chromaticities")
        ch = {k: v.pixels for k, v in f.channels().items()}
    names, M, how = exr_colour_matrix(ch, chroma, colour, unstated)
    stored = np.stack([ch[n] for n in names], axis=-1).astype(np.float32)
    if M is not None:
        # float32 is ample: half-float data carry 11 significant bits.
        stored = stored @ M.T.astype(np.float32)
    return stored, how


def decode_exr(data: bytes, colour: str = "auto", *, unstated: str = "linear_srgb") -> np.ndarray:
    """OpenEXR bytes → linear sRGB float32 ``(H, W, 3)`` (:func:`decode_exr_as`).

    The defaults suit a light probe (a header that does not say is linear sRGB,
    OpenEXR's own default); the UTIA reader passes ``unstated="xyz"``.
    """
    return decode_exr_as(data, colour, unstated=unstated)[0]


def native_dtype(data: bytes):
    """The storage type for ``dtype="auto"`` from the first image's bytes: float16 for an
    8-bit PNG, float32 for a 16-bit PNG or an OpenEXR image."""
    if is_exr(data) or (data[:8] == _PNG_SIGNATURE and len(data) > 28 and data[24] == 16):
        return np.float32
    return np.float16


def is_exr(data: bytes) -> bool:
    """Whether ``data`` starts with the OpenEXR magic number."""
    return data[:4] == b"\x76\x2f\x31\x01"


def read_utia(path, lights: Directions | None = None, views: Directions | None = None, *,
              ignore_extra: bool = False, workers: int | None = None,
              dtype=np.float32, exr_colour: str = "auto", cache=None) -> BTF:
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
    dtype : numpy dtype or "auto"
        ``np.float32`` (default) or ``np.float16``; ``"auto"`` by the first image
        (:func:`native_dtype`): float16 for 8-bit PNGs, float32 for 16-bit PNGs and for
        OpenEXR (half-float XYZ turned into linear sRGB by a matrix is no longer exact in
        half, and HDR values above 1 keep their relative precision in float32).
    cache : path, optional
        A ``NAME.btf`` folder the images are decoded straight into (bounded memory;
        :func:`stimuli.materials.readers.source.assemble`); the result is that cache, loaded.
    exr_colour : str
        How EXR colour channels are read, one of :data:`stimuli.config.EXR_COLOUR`
        (``[materials] exr_colour``); ``"auto"``: by the header where it says, else
        as CIE XYZ (:func:`exr_colour_matrix`).

    Returns
    -------
    BTF
        ``images[v, i]`` is the image under light ``i`` and view ``v``,
        linear sRGB; ``provenance = {"reader": "utia", "path": str(path)}``, plus
        ``"exr_colour"``, the sorted list of how its EXR images were read, when it has any.

    Raises
    ------
    BTFError
        Naming the files and ``(θi, φi, θv, φv)`` concerned, as
        :func:`stimuli.materials.readers.ubo2003.read_ubo2003` does.
    """
    if exr_colour not in EXR_COLOUR:
        raise ValueError(f"exr_colour must be one of {EXR_COLOUR}, got {exr_colour!r}")
    seen: dict[str, int] = {}
    lock = threading.Lock()

    def decode_one(data: bytes) -> np.ndarray:
        if not is_exr(data):
            return decode_png(data)
        rgb, how = decode_exr_as(data, exr_colour, unstated=UTIA_EXR_UNSTATED)
        with lock:
            seen[how] = seen.get(how, 0) + 1
        return rgb

    def found() -> dict:
        # Say how the colours were read: an XYZ file taken as RGB looked plausible and was wrong.
        return {"exr_colour": sorted(seen)} if seen else {}

    with open_source(path) as src:
        btf = assemble(src, reader="utia", parse=parse_name, decode=decode_one,
                       lights=lights, views=views, ignore_extra=ignore_extra,
                       workers=workers, dtype=dtype, cache=cache, native_dtype=native_dtype,
                       provenance=found)
    if seen:
        for how, n in sorted(seen.items()):
            log.info("%s: %d EXR images read as %s", path, n, how)
        if len(seen) > 1:
            log.warning("%s: its EXR images are not all read the same way (%s); set "
                        "[materials] exr_colour if they hold the same colour space",
                        path, "; ".join(f"{n} as {how}" for how, n in sorted(seen.items())))
    return btf
