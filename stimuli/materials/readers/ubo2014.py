"""Reader for the Bonn BTF database 2014 (UBO2014) container, ``NAME_W400xH400_L151xV151.btf``.

The files (Weinmann, Gall and Klein 2014, "Material classification based on training data
synthesized using a BTF database", ECCV) hold each material compressed: per colour channel
a truncated factorisation ``value(m, x) = Σ_c U[m, c] · SxV[x, c]`` of the images
(rows m = light × view, columns x = texels), stored as half floats, with the channels in
a log-luminance / chrominance colour model.  The layout read here is the one the public
reader of that database reads (the ``DFMF08FC`` signature, "decorrelated full matrix
factorisation"; the C++ reader that the btf-extractor package wraps), field by field:

* ``!`` then ``DFMF`` then ``08FC``, optionally ``R`` (rotations follow the sizes);
* the common header (little endian): ``Size`` (u32, the header's bytes from here on),
  ``Version`` (u32), three 80-byte strings (measurement setup, image sensor, light
  source), ``PPMM`` (f32), ``RGB`` (3 × f32); with ``Version > 1`` a cosine flag (u32),
  ``> 2`` an XML string (u32 length, bytes), ``> 3`` the channel count (u32) and each
  channel's name (u32 length, bytes);
* the directions: the view count (u32), then per view its (θ, φ) in radians (2 × f32),
  the light count (u32) and the lights' (θ, φ), the same list for every view; a
  direction is ``(cos φ sin θ, sin φ sin θ, cos θ)``;
* width and height (u32 each), and with ``R`` a rotation count (u32) and 3 × 3 f32 each;
* the factorisation: a component count (u32), the colour model (i32), a colour mean
  (3 × f32) and transform (9 × f32), unused; then per channel the scalar size (u8: 2, 4
  or 8 bytes), its component count ``nc`` (u32), rows and columns (u32 each; rows =
  views × lights, row ``v · ni + i``, columns = W · H, column ``y · W + x``), the
  ``nc`` singular values (unused: SxV holds them), ``U`` (rows × nc) and ``SxV``
  (columns × nc), row-major;
* nothing after the last channel.

A value is decoded as that reader does: colour model 0 is RGB as it stands; model 11
is ``Y = exp(c0) − 1e-5``, ``U = c1·Y + 1e-5``, ``V = c2·Y + 1e-5`` and RGB by the
BT.601 YUV matrix, clamped to [0, 1].  Rows are stored bottom first (the reader flips
them), so file row ``H − 1 − y`` is texel row ``y``.  The values are taken on the scale
they are stored in (docs/architecture.md, "Absolute scale").

Reading streams: ``U`` and ``SxV`` are memory-mapped from the file, the images are
multiplied out a chunk at a time straight into the cache when one is given.  With
``dtype="auto"`` they are stored as float16: the factors themselves are half floats.

The reader was checked against that C++ reader's layout and arithmetic by files this
project writes (``tests/stimuli_tests/test_readers.py``), and its field order and types
against two other public implementations of the container: the University of Bonn's own
MATLAB writer (btflib, ``write_common_header`` and ``write_ubo_dfmf``: the same fields in
the same order, the colour model an int32, rotations 3 × 3 singles each, ``U`` and
``SxV`` written transposed from column-major MATLAB, i.e. row-major here) and pysmtb's
Python reader (``read_ubo_btf_dfmf``: the same header, sampling and per-channel blocks,
and the same 1e-5 around the exponential).  No database file could be read here.  The
older ``FMF0``/``FMF1`` variants are refused with a message.
"""
from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

from stimuli.materials.btf import BTF, BTFError, CacheWriter, load
from stimuli.materials.directions import Directions, vector_to_angles

SIGNATURE = b"!DFMF08FC"
#: What the reader's decoding adds around the exponential of colour model 11.
DRR_EPS = 1e-5
#: YUV → RGB of colour model 11 (rows R, G, B).
YUV_TO_RGB = np.array([[1.0, 0.0, 1.13983], [1.0, -0.39465, -0.5806], [1.0, 2.03211, 0.0]])
_SCALARS = {2: np.float16, 4: np.float32, 8: np.float64}
_COMMON = struct.Struct("<II80s80s80sf3f")


def looks_like(path) -> bool:
    """Whether ``path`` is a file that starts like a UBO2014 container."""
    p = Path(path)
    if not p.is_file():
        return False
    with open(p, "rb") as f:
        head = f.read(5)
    return head in (b"!DFMF", b"!FMF0", b"!FMF1")


class _Cursor:
    def __init__(self, path: Path, data):
        self.path, self.data, self.pos = path, data, 0

    def take(self, n: int, what: str) -> bytes:
        if self.pos + n > len(self.data):
            raise BTFError(f"{self.path}: truncated at byte {self.pos}: {what} needs {n} more bytes")
        out = bytes(self.data[self.pos:self.pos + n])
        self.pos += n
        return out

    def u32(self, what: str) -> int:
        return struct.unpack("<I", self.take(4, what))[0]

    def f32(self, n: int, what: str) -> np.ndarray:
        return np.frombuffer(self.take(4 * n, what), "<f4").astype(np.float64)


def _angles(theta, phi) -> Directions:
    t, p = np.asarray(theta, np.float64), np.asarray(phi, np.float64)
    v = np.stack([np.cos(p) * np.sin(t), np.sin(p) * np.sin(t), np.cos(t)], axis=-1)
    th, ph = vector_to_angles(v)
    return Directions(th, ph)


def read_header(path) -> dict:
    """Everything before the image data: directions, size, colour model and, per
    channel, where its ``U`` and ``SxV`` lie in the file (offsets, shapes, scalar type)."""
    path = Path(path)
    data = np.memmap(path, mode="r", dtype=np.uint8)
    c = _Cursor(path, data)
    sig = c.take(9, "the signature")
    if sig[:5] in (b"!FMF0", b"!FMF1"):
        raise BTFError(f"{path}: an FMF container ({sig[1:5].decode()}); only DFMF08FC (UBO2014) is read")
    if sig != SIGNATURE:
        raise BTFError(f"{path}: not a UBO2014 BTF (signature {sig!r}, expected {SIGNATURE!r})")
    rotations = bytes(data[c.pos:c.pos + 1]) == b"R"
    if rotations:
        c.pos += 1
    start = c.pos
    size, version, setup, sensor, source, ppmm, *rgb = _COMMON.unpack(c.take(_COMMON.size, "the header"))
    channels = ["R", "G", "B"]
    cosine, xml = 0, ""
    if version > 1:
        cosine = c.u32("the cosine flag")
    if version > 2:
        xml = c.take(c.u32("the XML length"), "the XML").decode("utf-8", "replace")
    if version > 3:
        channels = [c.take(c.u32("a channel name's length"), "a channel name").decode("ascii", "replace")
                    for _ in range(c.u32("the channel count"))]
    if c.pos - start != size:
        raise BTFError(f"{path}: header: its size field says {size} bytes, the fields read take {c.pos - start}")
    if cosine:
        raise BTFError(f"{path}: header: the cosine flag is set; its meaning is not defined by the reader "
                       f"this one follows")
    if len(channels) != 3:
        raise BTFError(f"{path}: header: {len(channels)} channels ({', '.join(channels)}); 3 expected")
    nv = c.u32("the view count")
    view_angles, light_angles = [], None
    for v in range(nv):
        view_angles.append(c.f32(2, f"view {v}'s angles"))
        nl = c.u32(f"view {v}'s light count")
        la = c.f32(2 * nl, f"view {v}'s light angles").reshape(nl, 2)
        if light_angles is None:
            light_angles = la
        elif la.shape != light_angles.shape:
            raise BTFError(f"{path}: view {v} has {nl} lights, view 0 has {len(light_angles)}")
    if not nv or light_angles is None or not len(light_angles):
        raise BTFError(f"{path}: no view or light directions")
    W, H = c.u32("the width"), c.u32("the height")
    if rotations:
        c.take(36 * c.u32("the rotation count"), "the rotations")
    c.u32("the component count")
    model = struct.unpack("<i", c.take(4, "the colour model"))[0]
    c.f32(12, "the colour mean and transform")
    if model not in (0, 11):
        raise BTFError(f"{path}: colour model {model}; the reader knows 0 (RGB) and 11 (log-YUV)")
    ni = len(light_angles)
    planes = []
    for ch in range(3):
        scalar = c.take(1, f"channel {ch}'s scalar size")[0]
        if scalar not in _SCALARS:
            raise BTFError(f"{path}: channel {ch}: scalar size {scalar}, expected 2, 4 or 8 bytes")
        nc, rows, cols = c.u32("components"), c.u32("rows"), c.u32("columns")
        if rows != nv * ni or cols != W * H:
            raise BTFError(f"{path}: channel {ch}: a {rows} x {cols} factorisation, expected "
                           f"{nv} views x {ni} lights = {nv * ni} rows and {W} x {H} = {W * H} columns")
        c.take(nc * scalar, f"channel {ch}'s singular values")
        u_off = c.pos
        c.take(rows * nc * scalar, f"channel {ch}'s U")
        s_off = c.pos
        c.take(cols * nc * scalar, f"channel {ch}'s SxV")
        planes.append({"dtype": np.dtype(_SCALARS[scalar]).newbyteorder("<"), "nc": nc,
                       "u": (u_off, rows), "sxv": (s_off, cols)})
    if c.pos != len(data):
        raise BTFError(f"{path}: {len(data) - c.pos} bytes after the last channel")
    views = _angles([a[0] for a in view_angles], [a[1] for a in view_angles])
    lights = _angles(light_angles[:, 0], light_angles[:, 1])
    return {"lights": lights, "views": views, "width": W, "height": H, "model": model,
            "planes": planes, "channels": channels, "xml": xml,
            "setup": setup.rstrip(b"\0").decode("latin-1"), "ppmm": ppmm}


def _plane(path: Path, p: dict, which: str) -> np.ndarray:
    off, n = p[which]
    return np.memmap(path, mode="r", dtype=p["dtype"], offset=off, shape=(n, p["nc"]))


def decode(channels: np.ndarray, model: int) -> np.ndarray:
    """The reader's colour decoding of ``(..., 3)`` channel values → RGB."""
    if model == 0:
        return channels
    y = np.exp(channels[..., 0]) - DRR_EPS
    yuv = np.stack([y, channels[..., 1] * y + DRR_EPS, channels[..., 2] * y + DRR_EPS], axis=-1)
    return np.clip(yuv @ YUV_TO_RGB.T, 0.0, 1.0)


def fetch_reference(path, header: dict, i: int, v: int, x: int, y: int) -> np.ndarray:
    """RGB of one texel, the plain way: the reader's per-texel sums over the components
    (float32 accumulation, one component at a time), its colour decoding and its row
    flip.  The definition :func:`read_ubo2014`'s chunked products are tested against."""
    ni, W, H = len(header["lights"]), header["width"], header["height"]
    m, col = v * ni + i, (H - 1 - y) * W + x
    out = np.zeros(3)
    for ch, p in enumerate(header["planes"]):
        u, sxv = _plane(Path(path), p, "u")[m], _plane(Path(path), p, "sxv")[col]
        acc = np.float32(0.0)
        for k in range(p["nc"]):
            acc = np.float32(acc + np.float32(u[k]) * np.float32(sxv[k]))
        out[ch] = acc
    return decode(out, header["model"])


def read_ubo2014(path, lights: Directions | None = None, views: Directions | None = None, *,
                 dtype=np.float32, cache=None, chunk_images: int = 64, **_ignored) -> BTF:
    """Read a UBO2014 ``.btf`` container (see the module docstring).

    Parameters
    ----------
    path : str or Path
        The ``.btf`` file.
    lights, views : Directions, optional
        If given, must be the file's own directions (it carries them).
    dtype : numpy dtype or "auto"
        float32 (default) or float16; ``"auto"`` is float16 (the factors are half floats).
    cache : path, optional
        A ``NAME.btf`` folder the images are multiplied out straight into, a chunk of
        ``chunk_images`` at a time; the result is that cache, loaded memory-mapped.

    Returns
    -------
    BTF
        ``images[v, i]`` under light ``i`` and view ``v``; provenance ``reader`` =
        ``"ubo2014"``, ``path``.
    """
    path = Path(path)
    h = read_header(path)
    for want, have, what in ((lights, h["lights"], "light"), (views, h["views"], "view")):
        if want is not None and want != have:
            raise BTFError(f"{path}: carries its own {len(have)} {what} directions; the {len(want)} "
                           f"asked for are not those")
    lights, views = h["lights"], h["views"]
    ni, nv, H, W = len(lights), len(views), h["height"], h["width"]
    dtype = np.float16 if isinstance(dtype, str) and dtype == "auto" else np.dtype(dtype)
    shape = (nv, ni, H, W, 3)
    writer = CacheWriter(cache, shape, dtype) if cache is not None else None
    try:
        images = writer.images if writer is not None else np.empty(shape, dtype)
        flat = images.reshape(nv * ni, H, W, 3)
        sxv = [np.asarray(_plane(path, p, "sxv"), np.float32) for p in h["planes"]]
        us = [_plane(path, p, "u") for p in h["planes"]]
        for m0 in range(0, nv * ni, chunk_images):
            m1 = min(nv * ni, m0 + chunk_images)
            ch = np.stack([np.asarray(u[m0:m1], np.float32) @ s.T for u, s in zip(us, sxv)], axis=-1)
            rgb = decode(ch.astype(np.float64), h["model"]).reshape(m1 - m0, H, W, 3)
            flat[m0:m1] = rgb[:, ::-1]                  # stored bottom row first
        prov = {"reader": "ubo2014", "path": str(path)}
        if writer is None:
            return BTF(images, lights, views, prov)
        del images, flat
        return load(writer.finish(lights, views, prov))
    finally:
        if writer is not None:
            writer.__exit__(None, None, None)
