"""Latitude-longitude environment maps: the lat-long convention, file I/O, procedural maps.

The paper lights its objects by two measured environments, *grace* and
*grassplain*, "approximated by a set of 144 discrete point-lights [Havran et
al. 2005]" (Section 6).  This module holds the map itself; ``stimuli.scenes.lights``
turns a map into directional lights.

Convention (Mitsuba 3.9's ``envmap`` emitter, checked against it in the tests)
-------------------------------------------------------------------------------
An environment map is a float32 linear-RGB array ``(H, W, 3)`` with ``W = 2H``,
holding radiance.  World frame: **+Y is up**.  Pixel ``(row y, column x)`` is
the sample of the direction

* ``θ_y = y · π / (H − 1)``: row 0 is the zenith (+Y), row H − 1 the nadir (−Y);
* ``φ_x = (x + ½) · 2π / W``: the left edge of the image (u = 0) is φ = 0;
* ``d(θ, φ) = (sin φ sin θ,  cos θ,  −cos φ sin θ)``: φ = 0 looks along −Z,
  φ = 90° along +X, the image centre (φ = 180°) along +Z, φ = 270° along −X.

and the map is the bilinear interpolant of those samples, periodic in φ.  This
is exactly what Mitsuba's ``envmap`` does with a bitmap (``dr::atan2(d.x, -d.z)``
for u with a half-texel shift in u, ``acos(d.y)`` for v with rows spread over
``[0, π]`` by ``H − 1``), so ``{'type': 'envmap', 'bitmap': mi.Bitmap(env)}``
renders the very function the lights are extracted from.  Note the θ rows are
*node*-centred, not the pixel-centred ``(y + ½)·π/H`` of many probe tools: the
difference is half a row (0.7° at H = 128); we follow the renderer.

Solid-angle weights
-------------------
``solid_angles(H, W)`` integrates that bilinear interpolant exactly: ∫ L dω =
Σ L[y, x] · w[y, x], where w is the integral of the pixel's hat function
times sin θ.  Inside the map ``w = (2π/W) · sin θ_y · 2(1 − cos Δ)/Δ`` with
``Δ = π/(H − 1)`` (i.e. ∝ sin θ, as the usual lat-long weights), the two
pole rows get ``(2π/W)(1 − sin Δ/Δ)``, and the weights sum to 4π exactly.

Files: Radiance RGBE ``.hdr`` (own reader/writer: the installed imageio has no
HDR backend without downloads) and OpenEXR ``.exr`` (the ``openexr`` package,
through ``stimuli.materials.readers.utia.decode_exr``: linear sRGB unless the header
says XYZ or other primaries).  Errors name the file.

References
----------
G. Ward, "Real pixels", Graphics Gems II, 1991 (the RGBE encoding); the
Radiance file format (``-Y H +X W`` scan order, new-style run-length scanlines).
CIE S 011/E:2003, Spatial distribution of daylight — CIE standard general sky
(the clear-sky luminance distribution of ``sky_grass``).
P. Debevec, "A median cut algorithm for light probe sampling", SIGGRAPH 2005
posters; V. Havran et al., "Interactive system for dynamic scene lighting using
captured video environment maps", EGSR 2005 (how the maps are used).
"""
from __future__ import annotations

import math
import re
import warnings
from pathlib import Path

import numpy as np
from stimuli.colour import luminance_y
from stimuli.files import atomic_write_bytes  # a half-written probe must never look complete
from stimuli.materials.btf import BTFError
from stimuli.materials.readers.utia import decode_exr

__all__ = [
    "EnvmapError", "PROCEDURAL", "angles", "direction", "direction_to_pixel", "pixel_directions",
    "solid_angles", "total_power", "read_envmap", "read_rgbe", "write_rgbe", "decode_rgbe",
    "encode_rgbe", "read_exr", "interior_windows", "sky_grass", "get_envmap", "check_envmap",
]


class EnvmapError(ValueError):
    """An environment map file or array that cannot be used; the message names it."""


# --- the lat-long convention -----------------------------------------------------

def angles(height: int, width: int | None = None):
    """``(θ, φ)`` of the map's rows ``(H,)`` and columns ``(W,)`` in radians (module docstring)."""
    height = int(height)
    width = 2 * height if width is None else int(width)
    if height < 3 or width < 2:
        # Mitsuba refuses such maps too, and Δ = π/(H − 1) needs H ≥ 2.
        raise EnvmapError(f"a lat-long map needs at least 3 rows and 2 columns, got {height}×{width}")
    theta = np.arange(height) * (math.pi / (height - 1))
    phi = (np.arange(width) + 0.5) * (2.0 * math.pi / width)
    return theta, phi


def direction(theta, phi) -> np.ndarray:
    """Unit world direction(s) ``(..., 3)`` of polar angle θ (from +Y) and azimuth φ."""
    theta = np.asarray(theta, np.float64)
    phi = np.asarray(phi, np.float64)
    st = np.sin(theta)
    return np.stack(np.broadcast_arrays(np.sin(phi) * st, np.cos(theta), -np.cos(phi) * st), axis=-1)


def direction_to_pixel(d, height: int, width: int | None = None):
    """Continuous ``(row, column)`` coordinates of world direction(s) ``d`` (..., 3).

    Integer values fall on pixel samples; the column is in ``[-½, W − ½)``.
    """
    height = int(height)
    width = 2 * height if width is None else int(width)
    d = np.asarray(d, np.float64)
    d = d / np.linalg.norm(d, axis=-1, keepdims=True)
    theta = np.arccos(np.clip(d[..., 1], -1.0, 1.0))
    phi = np.mod(np.arctan2(d[..., 0], -d[..., 2]), 2.0 * math.pi)
    row = theta * (height - 1) / math.pi
    col = phi * width / (2.0 * math.pi) - 0.5
    return row, col


def pixel_directions(height: int, width: int | None = None) -> np.ndarray:
    """World directions ``(H, W, 3)`` (float64) of the map's pixel samples."""
    theta, phi = angles(height, width)
    return direction(theta[:, None], phi[None, :])


def solid_angles(height: int, width: int | None = None) -> np.ndarray:
    """Per-pixel solid-angle weights ``(H, W)`` (float64, sum 4π) that integrate the
    bilinear interpolant of the samples exactly (module docstring)."""
    theta, phi = angles(height, width)
    h, w = len(theta), len(phi)
    delta = math.pi / (h - 1)
    # ∫ hat(θ − θ_y) sin θ dθ: the odd part of sin about θ_y cancels inside the map,
    # and the pole rows only see one half of their hat.
    row = np.sin(theta) * (2.0 * (1.0 - math.cos(delta)) / delta)
    row[0] = row[-1] = 1.0 - math.sin(delta) / delta
    return np.repeat((row * (2.0 * math.pi / w))[:, None], w, axis=1)


def check_envmap(env, name: str = "environment map") -> np.ndarray:
    """``env`` as a float32 ``(H, 2H, 3)`` array of finite radiance, or an error naming it.

    Negative values (resampling ringing in some EXR probes) are clipped to 0 with a
    warning: median cut needs non-negative energy.
    """
    a = np.asarray(env)
    if a.ndim != 3 or a.shape[2] != 3:
        raise EnvmapError(f"{name}: expected an RGB image (H, W, 3), got shape {a.shape}")
    h, w = a.shape[:2]
    if w != 2 * h:
        # A 1:1 image is most likely a mirror ball or angular map, which this is not.
        raise EnvmapError(f"{name}: a lat-long map is twice as wide as high, got {w}×{h}")
    if h < 3:
        raise EnvmapError(f"{name}: a lat-long map needs at least 3 rows, got {h}")
    a = a.astype(np.float32, copy=False)
    if not np.isfinite(a).all():
        raise EnvmapError(f"{name}: contains {int((~np.isfinite(a)).sum())} non-finite values")
    if (a < 0).any():
        warnings.warn(f"{name}: {int((a < 0).sum())} negative values clipped to 0", stacklevel=2)
        a = np.maximum(a, 0.0)
    return a


def total_power(env) -> np.ndarray:
    """∫ L dω of the map, RGB ``(3,)`` float64 (the bilinear interpolant, exactly)."""
    env = np.asarray(env)
    w = solid_angles(env.shape[0], env.shape[1])
    return np.einsum("hw,hwc->c", w, env.astype(np.float64))


# --- Radiance RGBE ---------------------------------------------------------------

_RES_RE = re.compile(rb"^([+-])([XY]) +(\d+) +([+-])([XY]) +(\d+)$")


def _rgbe_to_float(rgbe: np.ndarray) -> np.ndarray:
    e = rgbe[..., 3].astype(np.int32)
    # m·2^(e−136) without Radiance's +½ mantissa offset, as Mitsuba's and stb's readers do,
    # so a map read here equals the one Mitsuba loads from the same file.
    scale = np.where(e > 0, np.ldexp(np.float32(1.0), e - 136), np.float32(0.0)).astype(np.float32)
    return rgbe[..., :3].astype(np.float32) * scale[..., None]


def _float_to_rgbe(rgb: np.ndarray) -> np.ndarray:
    rgb = np.asarray(rgb, np.float64)
    v = rgb.max(axis=-1)
    mant, ex = np.frexp(v)                       # v = mant · 2^ex, mant ∈ [½, 1)
    ok = v > 1e-38
    scale = np.where(ok, np.ldexp(1.0, 8 - ex), 0.0)
    out = np.zeros(rgb.shape[:-1] + (4,), np.uint8)
    out[..., :3] = np.clip(np.floor(rgb * scale[..., None]), 0, 255).astype(np.uint8)
    out[..., 3] = np.where(ok, ex + 128, 0).astype(np.uint8)
    return out


def _decode_scanline_rle(buf, p: int, n: int, name: str, line: int):
    """One new-style run-length scanline (4 channels one after the other) at ``buf[p:]``."""
    out = np.empty((4, n), np.uint8)
    size = len(buf)
    for c in range(4):
        x = 0
        while x < n:
            if p >= size:
                raise EnvmapError(f"{name}: truncated in scanline {line}")
            count = buf[p]
            p += 1
            if count > 128:
                count -= 128
                if x + count > n or p >= size:
                    raise EnvmapError(f"{name}: bad run length in scanline {line}"
                                      if x + count > n else f"{name}: truncated in scanline {line}")
                out[c, x:x + count] = buf[p]
                p += 1
            else:
                if count == 0 or x + count > n:
                    raise EnvmapError(f"{name}: bad run length in scanline {line}")
                if p + count > size:
                    raise EnvmapError(f"{name}: truncated in scanline {line}")
                out[c, x:x + count] = np.frombuffer(buf, np.uint8, count, p)
                p += count
            x += count
    return out.T, p


def _decode_scanline_flat(buf, p: int, n: int, name: str, line: int):
    """One flat scanline, with the old-style (1, 1, 1, k) repeat codes if it has any."""
    k = min(n, (len(buf) - p) // 4)
    px = np.frombuffer(buf, np.uint8, 4 * k, p).reshape(k, 4)
    if k == n and not ((px[:, 0] == 1) & (px[:, 1] == 1) & (px[:, 2] == 1)).any():
        return px, p + 4 * n
    # Repeat codes (or a short line, which only repeat codes can make legal): pixel by pixel.
    out = np.empty((n, 4), np.uint8)
    x, shift = 0, 0
    while x < n:
        if p + 4 > len(buf):
            raise EnvmapError(f"{name}: truncated in scanline {line}")
        q = buf[p:p + 4]
        p += 4
        if q[0] == 1 and q[1] == 1 and q[2] == 1:
            if x == 0:
                raise EnvmapError(f"{name}: run code at the start of scanline {line}")
            count = q[3] << shift
            if x + count > n:
                raise EnvmapError(f"{name}: bad run length in scanline {line}")
            out[x:x + count] = out[x - 1]
            x += count
            shift += 8
        else:
            out[x] = np.frombuffer(q, np.uint8)
            x += 1
            shift = 0
    return out, p


def decode_rgbe(data: bytes, name: str = "<RGBE bytes>") -> np.ndarray:
    """Radiance RGBE bytes → float32 linear RGB ``(H, W, 3)``, rows top (+Y) first.

    Reads flat, old-style and new-style run-length scanlines and any of the eight
    scan orders (``-Y H +X W`` is the standard one).  The ``EXPOSURE`` header is
    ignored, as Mitsuba's reader does, so both see the same values.
    """
    buf = bytes(data)
    if not (buf.startswith(b"#?")):
        raise EnvmapError(f"{name}: not a Radiance RGBE file (no '#?' signature)")
    end = buf.find(b"\n\n")
    if end < 0:
        raise EnvmapError(f"{name}: truncated header (no blank line before the resolution)")
    for line in buf[:end].split(b"\n")[1:]:
        if line.startswith(b"FORMAT="):
            fmt = line[7:].strip()
            if fmt != b"32-bit_rle_rgbe":
                raise EnvmapError(f"{name}: unsupported pixel format {fmt.decode(errors='replace')!r} "
                                  "(only 32-bit_rle_rgbe)")
    nl = buf.find(b"\n", end + 2)
    if nl < 0:
        raise EnvmapError(f"{name}: truncated (no resolution line)")
    m = _RES_RE.match(buf[end + 2:nl].strip())
    if m is None:
        raise EnvmapError(f"{name}: bad resolution line {buf[end + 2:nl][:40]!r}")
    s1, a1, n1, s2, a2, n2 = m.groups()
    if a1 == a2:
        raise EnvmapError(f"{name}: bad resolution line (axis {a1.decode()} twice)")
    n_outer, n_inner = int(n1), int(n2)
    if n_outer == 0 or n_inner == 0:
        raise EnvmapError(f"{name}: empty image {n_outer}×{n_inner}")
    p = nl + 1
    lines = np.empty((n_outer, n_inner, 4), np.uint8)
    for i in range(n_outer):
        if (8 <= n_inner < 32768 and p + 4 <= len(buf) and buf[p] == 2 and buf[p + 1] == 2
                and not buf[p + 2] & 0x80):
            if (buf[p + 2] << 8 | buf[p + 3]) != n_inner:
                raise EnvmapError(f"{name}: scanline {i} has width {buf[p + 2] << 8 | buf[p + 3]}, "
                                  f"expected {n_inner}")
            lines[i], p = _decode_scanline_rle(buf, p + 4, n_inner, name, i)
        else:
            lines[i], p = _decode_scanline_flat(buf, p, n_inner, name, i)
    # Map the scan order onto (row from the top, column from the left).
    if a1 == b"Y":
        img = lines                                  # [row, col]
        flip_rows, flip_cols = s1 == b"+", s2 == b"-"
    else:
        img = lines.transpose(1, 0, 2)               # scanlines are columns
        flip_rows, flip_cols = s2 == b"+", s1 == b"-"
    if flip_rows:
        img = img[::-1]
    if flip_cols:
        img = img[:, ::-1]
    return _rgbe_to_float(np.ascontiguousarray(img))


def _rle_channel(b: np.ndarray) -> bytes:
    """New-style run-length code of one channel of one scanline (runs of ≥ 4 equal bytes)."""
    out = bytearray()
    n = len(b)
    x = 0
    while x < n:
        # Find the next run of at least 4 equal bytes starting at or after x.
        run_start, run_len = n, 0
        j = x
        while j < n:
            k = j + 1
            while k < n and k - j < 127 and b[k] == b[j]:
                k += 1
            if k - j >= 4:
                run_start, run_len = j, k - j
                break
            j = k
        while x < run_start:                         # literal bytes before the run
            cnt = min(128, run_start - x)
            out.append(cnt)
            out += bytes(b[x:x + cnt])
            x += cnt
        if run_len:
            out.append(128 + run_len)
            out.append(int(b[run_start]))
            x = run_start + run_len
    return bytes(out)


def encode_rgbe(img, rle: bool = True) -> bytes:
    """Float linear RGB ``(H, W, 3)`` → Radiance RGBE file bytes (``-Y H +X W``).

    ``rle=False`` writes flat scanlines; widths outside [8, 32767] are always flat
    (the run-length format cannot describe them).
    """
    a = np.asarray(img)
    if a.ndim != 3 or a.shape[2] != 3:
        raise EnvmapError(f"RGBE needs an RGB image (H, W, 3), got shape {a.shape}")
    if not np.isfinite(a).all() or (a < 0).any():
        raise EnvmapError("RGBE can only store finite, non-negative values")
    if a.max(initial=0.0) >= 2.0 ** 127:
        raise EnvmapError("RGBE cannot store values of 2^127 or more")
    h, w = a.shape[:2]
    q = _float_to_rgbe(a)
    head = (b"#?RADIANCE\n# Written by stimuli.scenes.envmap\nFORMAT=32-bit_rle_rgbe\n\n"
            + f"-Y {h} +X {w}\n".encode())
    parts = [head]
    if rle and 8 <= w < 32768:
        for y in range(h):
            parts.append(bytes((2, 2, w >> 8, w & 255)))
            for c in range(4):
                parts.append(_rle_channel(q[y, :, c]))
    else:
        parts.append(q.tobytes())
    return b"".join(parts)


def read_rgbe(path) -> np.ndarray:
    """Read a Radiance ``.hdr`` file → float32 linear RGB ``(H, W, 3)`` (no shape check)."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as e:
        raise EnvmapError(f"{path}: cannot read ({e.strerror or e})") from e
    return decode_rgbe(data, str(path))


def write_rgbe(path, img, rle: bool = True) -> Path:
    """Write float linear RGB ``(H, W, 3)`` as a Radiance ``.hdr`` file; returns the path."""
    return atomic_write_bytes(path, encode_rgbe(img, rle=rle))


def read_exr(path) -> np.ndarray:
    """Read an OpenEXR file → float32 linear RGB ``(H, W, 3)`` (no shape check)."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as e:
        raise EnvmapError(f"{path}: cannot read ({e.strerror or e})") from e
    if data[:4] != b"\x76\x2f\x31\x01":
        raise EnvmapError(f"{path}: not an OpenEXR file (bad magic number)")
    try:
        return decode_exr(data)
    except BTFError as e:
        raise EnvmapError(f"{path}: {e}") from e
    except Exception as e:  # the OpenEXR binding raises plain RuntimeErrors on damaged files
        raise EnvmapError(f"{path}: cannot decode EXR ({e})") from e


def read_envmap(path) -> np.ndarray:
    """Read a lat-long map (``.hdr``/``.pic`` RGBE or ``.exr``, told apart by content)
    → checked float32 ``(H, 2H, 3)`` in the module's convention."""
    path = Path(path)
    try:
        with open(path, "rb") as f:
            magic = f.read(4)
    except OSError as e:
        raise EnvmapError(f"{path}: cannot read ({e.strerror or e})") from e
    if magic == b"\x76\x2f\x31\x01":
        img = read_exr(path)
    elif magic.startswith(b"#?"):
        img = read_rgbe(path)
    else:
        raise EnvmapError(f"{path}: neither Radiance RGBE nor OpenEXR")
    return check_envmap(img, str(path))


# --- procedural maps ---------------------------------------------------------------

def _smoothstep(e0, e1, x):
    t = np.clip((x - e0) / (e1 - e0), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def _normalise_luminance(rgb) -> np.ndarray:
    rgb = np.asarray(rgb, np.float64)
    return rgb / luminance_y(rgb)


#: Windows of ``interior_windows``: (θ centre, φ centre, half-height, half-width) in
#: degrees, or a round window with half-width None, and the radiance.  Placed high
#: (θ 25–75°) and round the room like a nave's clerestory and rose windows.
WINDOWS = (
    (50.0, 30.0, 15.0, 8.0, (2.0, 4.5, 14.0)),      # tall blue lancet
    (40.0, 150.0, 11.0, None, (16.0, 6.0, 2.0)),   # red-orange rose window
    (60.0, 235.0, 16.0, 6.0, (14.0, 12.0, 7.0)),   # warm white lancet
    (62.0, 305.0, 12.0, 7.0, (3.0, 10.0, 5.0)),    # green lancet
    (18.0, 95.0, 3.5, None, (60.0, 42.0, 24.0)),   # a small bright lamp near the vault
)


def interior_windows(height: int = 128) -> np.ndarray:
    """A dim warm interior with a few bright coloured windows, ``(H, 2H, 3)`` float32.

    Deterministic stand-in for the paper's *grace* probe (a cathedral interior):
    most of the power comes from small, strongly coloured sources, the rest from
    a dim warm room (vault, walls and a darker floor).  Window edges are blurred by
    about one pixel so the map is band-limited at any ``height``.
    """
    theta, phi = angles(height)
    T, P = np.meshgrid(theta, phi, indexing="ij")
    d = direction(T, P)
    up = np.cos(T)
    warm = _normalise_luminance((1.0, 0.78, 0.55))
    # Room: a brighter vault, walls, a darker floor, joined smoothly.
    lum = 0.06 + 0.06 * _smoothstep(-0.2, 0.6, up) - 0.03 * _smoothstep(0.0, -0.5, up)
    env = lum[..., None] * warm
    edge = math.radians(180.0 / (height - 1))       # one row in angle
    for tc, pc, hh, hw, rgb in WINDOWS:
        tc, pc = math.radians(tc), math.radians(pc)
        if hw is None:                                # round: angular distance from the centre
            ang = np.arccos(np.clip(d @ direction(tc, pc), -1.0, 1.0))
            mask = _smoothstep(math.radians(hh) + edge, math.radians(hh) - edge, ang)
        else:                                         # (θ, φ) rectangle, φ wrapped
            dphi = np.abs((P - pc + math.pi) % (2 * math.pi) - math.pi) * np.maximum(np.sin(T), 1e-6)
            mask = (_smoothstep(math.radians(hh) + edge, math.radians(hh) - edge, np.abs(T - tc))
                    * _smoothstep(math.radians(hw) + edge, math.radians(hw) - edge, dphi))
        env = env + mask[..., None] * np.asarray(rgb)
    return env.astype(np.float32)


def _cie_clear_sky(theta, gamma, theta_sun):
    """Relative luminance of the CIE standard clear sky (type 12: a=−1, b=−0.32,
    c=10, d=−3, e=0.45) at zenith angle θ and angle γ from the sun, 1 at the zenith."""
    a, b, c, dd, e = -1.0, -0.32, 10.0, -3.0, 0.45

    def grad(t):
        return 1.0 + a * np.exp(b / np.maximum(np.cos(t), 1e-3))

    def indic(g):
        return 1.0 + c * (np.exp(dd * g) - math.exp(dd * math.pi / 2)) + e * np.cos(g) ** 2

    return grad(theta) * indic(gamma) / (grad(0.0) * indic(theta_sun))


def sky_grass(height: int = 128, sun_elevation: float = 40.0, sun_azimuth: float = 60.0,
              sun_to_sky: float = 4.0) -> np.ndarray:
    """A clear sky with a sun above green grass, ``(H, 2H, 3)`` float32.

    Deterministic stand-in for the paper's *grassplain* probe.  The sky follows
    the CIE clear-sky luminance distribution (zenith luminance 1), tinted from a
    deep zenith blue to a pale horizon; the sun (elevation and azimuth φ in
    degrees, φ as in the module's convention) is a disc widened to about two rows
    so that it is resolved at any ``height``, scaled so that its irradiance at normal
    incidence is ``sun_to_sky`` times the sky's irradiance on a horizontal plane.
    Below the horizon lies grass, a Lambertian green (albedo ≈ 0.2 in green) lit by
    that sun and sky, with a deterministic low-frequency mottling.
    """
    theta, phi = angles(height)
    T, P = np.meshgrid(theta, phi, indexing="ij")
    d = direction(T, P)
    w = solid_angles(height)
    ts = math.radians(90.0 - sun_elevation)
    sun = direction(ts, math.radians(sun_azimuth))
    gamma = np.arccos(np.clip(d @ sun, -1.0, 1.0))
    above = T < math.pi / 2
    # Sky.
    lum = np.where(above, _cie_clear_sky(np.minimum(T, math.pi / 2 - 1e-3), gamma, ts), 0.0)
    t = np.clip(T / (math.pi / 2), 0.0, 1.0) ** 2
    zenith, horizon = _normalise_luminance((0.22, 0.42, 1.0)), _normalise_luminance((0.72, 0.84, 1.0))
    sky = lum[..., None] * ((1.0 - t)[..., None] * zenith + t[..., None] * horizon)
    # Irradiance the sky gives a horizontal plane (what lights the grass).
    e_sky = np.einsum("hw,hwc->c", w * np.maximum(np.cos(T), 0.0), sky)
    # Sun: a smooth disc of about two rows radius, normalised to its irradiance.
    r = max(math.radians(0.27), 2.0 * math.pi / (height - 1))
    disc = _smoothstep(r, 0.5 * r, gamma) * above
    sun_rgb = _normalise_luminance((1.0, 0.93, 0.82)) * (sun_to_sky * luminance_y(e_sky))
    sun_img = disc[..., None] * (sun_rgb / np.sum(w * disc))
    # Grass: Lambertian under sun and sky, mottled, fading into the horizon haze.
    e_ground = e_sky + sun_rgb * math.cos(ts)
    albedo = np.array([0.09, 0.20, 0.045])
    mottle = 1.0 + 0.15 * np.sin(7.0 * P + 3.0 * np.cos(5.0 * T)) * np.sin(11.0 * T + 2.0 * np.sin(3.0 * P))
    grass = (~above)[..., None] * (albedo * e_ground / math.pi) * mottle[..., None]
    haze = _smoothstep(math.pi / 2 + 0.12, math.pi / 2, T) * (~above)
    grass = grass * (1.0 - haze[..., None]) + haze[..., None] * horizon * _cie_clear_sky(
        math.pi / 2 - 1e-3, gamma, ts)[..., None] * 0.6
    return (sky + sun_img + grass).astype(np.float32)


#: Procedural maps by config name.
PROCEDURAL = {"interior_windows": interior_windows, "sky_grass": sky_grass}


def get_envmap(spec, height: int = 128) -> np.ndarray:
    """A map by config value: a ``PROCEDURAL`` name (made at ``height``) or a file path
    (``.hdr``/``.exr``, used at its own size)."""
    if str(spec) in PROCEDURAL:
        return PROCEDURAL[str(spec)](height)
    p = Path(spec)
    if not p.exists():
        raise EnvmapError(f"{spec}: no such file, and not a procedural map "
                          f"({', '.join(sorted(PROCEDURAL))})")
    return read_envmap(p)
