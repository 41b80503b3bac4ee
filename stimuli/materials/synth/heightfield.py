"""Periodic height fields and material maps for the synthetic BTFs (pure numpy).

A synthetic material is one *tile* of micro-geometry, the unit square
``[0, 1)²`` of the texture plane, repeated without seams.  Everything here is
periodic with period 1 by construction: noise is a finite Fourier series over
integer frequencies (FFT-filtered), primitives (ribs, tiles, stitches, threads,
cells) come in integer counts per tile.

Conventions (docs/architecture.md, "Orientation")
-------------------------------------------------
Arrays are ``(N, N[, C])`` sampled at the grid points ``(x, y) = (j/N, i/N)``
for row ``i`` and column ``j``: columns run along the s axis (texture u, the
BTF's texel column x), rows along the t axis (texture v, texel row y).  Heights
are in tile units (the tile is 1 wide), z along the surface normal n; the mean
plane is ``z = 0``.

Resolution independence: a recipe's random numbers are drawn in an order that
does not depend on ``N`` (noise coefficients are indexed by frequency, cell
points by cell), so one seed gives the same surface sampled at any resolution,
and the BTF at 16 texels is a blurred version of the one at 64.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["Surface", "grid", "spectral_noise", "worley", "smoothstep", "periodic_gradient",
           "ribs", "tile_grid", "knit", "weave", "grain_rings", "blur", "lerp"]


# --- the material description ------------------------------------------------

@dataclass
class Surface:
    """One periodic tile of micro-geometry with its spatially varying BRDF.

    The BRDF at a surface point is Lambert plus an anisotropic GGX microfacet
    lobe (Smith masking, Schlick Fresnel), see :mod:`stimuli.materials.synth.trace`.

    Parameters
    ----------
    height : (N, N) array
        Height in tile units; the mean is removed (mean plane z = 0).
    albedo : (N, N, 3) array or broadcastable
        Diffuse reflectance (linear RGB).
    specular : (N, N, 3) array or broadcastable
        Fresnel reflectance at normal incidence F0 of the microfacet lobe
        (0.04 for lacquer and glaze, ≈0.9 for aluminium, 0 for none).
    roughness : (N, N, 2) array or broadcastable
        GGX α along the tangent and along the bitangent.
    tangent_angle : (N, N) array or broadcastable
        Direction of the tangent in the texture plane, radians from s towards t
        (brushing direction of anisotropic metal, thread direction of fabric).
    ambient : float
        Strength of the cheap interreflection / subsurface fill: a
        Lambertian term ``albedo · ambient · openness · cos θi`` that is not
        shadowed (openness is the fraction of the sky a point sees).
    """

    height: np.ndarray
    albedo: np.ndarray = 0.5
    specular: np.ndarray = 0.0
    roughness: np.ndarray = 0.3
    tangent_angle: np.ndarray = 0.0
    ambient: float = 0.0
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        h = np.asarray(self.height, dtype=np.float64)
        if h.ndim != 2 or h.shape[0] != h.shape[1] or h.shape[0] < 4:
            raise ValueError(f"height must be a square (N, N) array with N >= 4, got {h.shape}")
        if not np.all(np.isfinite(h)):
            raise ValueError("height contains NaN or infinite values")
        n = h.shape[0]
        self.height = h - h.mean()
        self.albedo = _map(self.albedo, n, 3, "albedo", 0.0, 1.0)
        self.specular = _map(self.specular, n, 3, "specular", 0.0, 1.0)
        self.roughness = _map(self.roughness, n, 2, "roughness", 1e-3, 4.0)
        self.tangent_angle = _map(self.tangent_angle, n, None, "tangent_angle", -np.inf, np.inf)
        self.ambient = float(self.ambient)
        if self.ambient < 0:
            raise ValueError("ambient must be >= 0")

    @property
    def n(self) -> int:
        """Grid resolution N (samples per tile side)."""
        return self.height.shape[0]

    @property
    def relief(self) -> float:
        """Peak-to-peak height, in tile units."""
        return float(self.height.max() - self.height.min())

    def normals(self) -> np.ndarray:
        """Unit normals ``(N, N, 3)`` of the height field, in the frame (s, t, n)."""
        gx, gy = periodic_gradient(self.height)
        nrm = np.stack([-gx, -gy, np.ones_like(gx)], axis=-1)
        return nrm / np.linalg.norm(nrm, axis=-1, keepdims=True)

    @classmethod
    def flat(cls, n: int = 16, **params) -> "Surface":
        """A flat tile (height 0) with uniform parameters, e.g.
        ``Surface.flat(albedo=1.0)``: a white Lambertian."""
        return cls(np.zeros((n, n)), **params)


def _map(value, n, channels, name, lo, hi) -> np.ndarray:
    a = np.asarray(value, dtype=np.float64)
    shape = (n, n) if channels is None else (n, n, channels)
    try:
        a = np.broadcast_to(a, shape).copy()
    except ValueError:
        raise ValueError(f"{name}: cannot broadcast shape {np.shape(value)} to {shape}") from None
    if not np.all(np.isfinite(a)) or a.min() < lo or a.max() > hi:
        raise ValueError(f"{name} must lie in [{lo}, {hi}]")
    return a


# --- grids and generic helpers -------------------------------------------------

def grid(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Coordinates ``(x, y)`` of the ``(n, n)`` grid, each in ``[0, 1)``; x along columns."""
    c = np.arange(n) / n
    return np.meshgrid(c, c, indexing="xy")


def smoothstep(e0, e1, x):
    t = np.clip((np.asarray(x, dtype=np.float64) - e0) / (e1 - e0), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def lerp(a, b, t):
    """``a + (b - a) t``; a 2-D weight ``t`` broadcasts over a trailing colour axis."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    if t.ndim == 2 and (a.ndim in (1, 3) or b.ndim in (1, 3)):
        t = t[..., None]
    return a + (b - a) * t


def periodic_gradient(h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(∂h/∂x, ∂h/∂y) by periodic central differences (x along columns)."""
    n = h.shape[0]
    gx = (np.roll(h, -1, axis=1) - np.roll(h, 1, axis=1)) * (n / 2.0)
    gy = (np.roll(h, -1, axis=0) - np.roll(h, 1, axis=0)) * (n / 2.0)
    return gx, gy


def blur(a: np.ndarray, radius: float) -> np.ndarray:
    """Periodic Gaussian blur (σ = ``radius`` in tile units) by FFT, over the first two axes."""
    n = a.shape[0]
    k = np.fft.fftfreq(n) * n
    g = np.exp(-2.0 * (np.pi * radius) ** 2 * (k[:, None] ** 2 + k[None, :] ** 2))
    if a.ndim == 3:
        g = g[..., None]
    return np.real(np.fft.ifft2(np.fft.fft2(a, axes=(0, 1)) * g, axes=(0, 1)))


# --- noise -----------------------------------------------------------------------

def spectral_noise(n: int, rng: np.random.Generator, kmax: float, kmin: float = 1.0,
                   beta: float = 2.0, stretch=(1.0, 1.0), angle: float = 0.0) -> np.ndarray:
    """Periodic Gaussian noise, unit standard deviation, zero mean.

    A Fourier series over integer frequencies ``(kx, ky)`` (cycles per tile)
    with amplitude ∝ ``|k'|^(-β/2)`` inside the band ``kmin ≤ |k'| ≤ kmax``
    (soft edges), where ``k'`` is ``k`` rotated by ``-angle`` and divided by
    ``stretch`` (so ``stretch=(1, 8)`` makes streaks along the first axis of
    the rotated frame, i.e. fibres or brush marks along ``angle``).

    The random coefficients are drawn for every frequency up to the band's
    reach in a fixed order, so the result does not depend on ``n`` except for
    frequencies above Nyquist, which are dropped: recipes keep the band's reach
    ``1.25 · kmax · max(stretch)`` below 64, so the 128-point minimum grid
    resolves all of it and every spatial size sees the same surface.
    """
    sx, sy = float(stretch[0]), float(stretch[1])
    K = int(np.ceil(kmax * max(sx, sy) * 1.25)) + 1
    coef = rng.standard_normal((2 * K + 1, 2 * K + 1, 2))
    k = np.arange(-K, K + 1, dtype=np.float64)
    KX, KY = np.meshgrid(k, k, indexing="xy")
    ca, sa = np.cos(angle), np.sin(angle)
    ku = (ca * KX + sa * KY) / sx
    kv = (-sa * KX + ca * KY) / sy
    r = np.hypot(ku, kv)
    with np.errstate(divide="ignore"):
        amp = np.where(r > 0, r, np.inf) ** (-beta / 2.0)
    amp *= smoothstep(0.5 * kmin, kmin, r) * (1.0 - smoothstep(kmax, 1.25 * kmax, r))
    amp[K, K] = 0.0
    c = (coef[..., 0] + 1j * coef[..., 1]) * amp
    keep = (np.abs(KX) < n / 2) & (np.abs(KY) < n / 2)
    spec = np.zeros((n, n), dtype=np.complex128)
    spec[(KY[keep].astype(int)) % n, (KX[keep].astype(int)) % n] = c[keep]
    f = np.real(np.fft.ifft2(spec)) * (n * n)
    s = f.std()
    return f / s if s > 0 else f


def worley(n: int, rng: np.random.Generator, cells: int, jitter: float = 0.9):
    """Periodic cellular (Worley) noise: distances to the nearest and second nearest of
    ``cells²`` jittered points, in units of the cell width, and the nearest cell's id.

    Returns ``(f1, f2, cell_id)``, each ``(n, n)``.
    """
    pts = 0.5 + jitter * (rng.random((cells, cells, 2)) - 0.5)   # (row, column, xy) in the cell
    pts[..., 0] += np.arange(cells)[None, :]       # x: column of the cell
    pts[..., 1] += np.arange(cells)[:, None]       # y: row of the cell
    x, y = grid(n)
    gx, gy = x * cells, y * cells
    ci, cj = np.floor(gy).astype(int), np.floor(gx).astype(int)
    best1 = np.full((n, n), np.inf)
    best2 = np.full((n, n), np.inf)
    ident = np.zeros((n, n), dtype=np.int64)
    for di in (-1, 0, 1):
        for dj in (-1, 0, 1):
            ii, jj = ci + di, cj + dj
            p = pts[ii % cells, jj % cells]
            px = p[..., 0] + (jj - jj % cells)
            py = p[..., 1] + (ii - ii % cells)
            d = np.hypot(gx - px, gy - py)
            closer = d < best1
            best2 = np.where(closer, best1, np.minimum(best2, d))
            ident = np.where(closer, (ii % cells) * cells + (jj % cells), ident)
            best1 = np.where(closer, d, best1)
    return best1, best2, ident


# --- structured primitives ------------------------------------------------------------

def ribs(n: int, count: int, axis: int = 0, sharpness: float = 0.5, gap: float = 0.0) -> np.ndarray:
    """Parallel rounded ribs with narrow grooves between them, in [0, 1].

    ``count`` ribs per tile; ``axis=0``: ribs run along s (vary with y),
    ``axis=1``: ribs run along t (vary with x).  ``sharpness`` < 1 flattens the
    rib tops and narrows the grooves; ``gap`` (fraction of the period) adds a
    flat-bottomed groove.
    """
    x, y = grid(n)
    c = (y if axis == 0 else x) * count
    f = c - np.floor(c)                          # position within the period
    w = 1.0 - gap
    inside = np.clip(f / w, 0.0, 1.0)
    prof = np.sin(np.pi * inside) ** sharpness
    return np.where(f < w, prof, 0.0)


def tile_grid(n: int, nx: int, ny: int, joint: float, bevel: float, offset_rows: bool = False):
    """Rectangular tiles separated by joints (pointing).

    Returns ``(top, tile_id, edge)``: ``top`` in [0, 1] (1 on a tile face,
    0 in a joint, a bevelled ramp of width ``bevel`` between), the integer id
    of the tile each point belongs to, and the distance to the tile border in
    tile units.  ``joint`` is the full joint width in tile units.
    """
    x, y = grid(n)
    gy = y * ny
    row = np.floor(gy).astype(int)
    gx = x * nx + (0.5 * (row % 2) if offset_rows else 0.0)
    col = np.floor(gx).astype(int)
    fx, fy = gx - col, gy - row
    dx = np.minimum(fx, 1.0 - fx) / nx           # distance to the vertical joint, tile units
    dy = np.minimum(fy, 1.0 - fy) / ny
    edge = np.minimum(dx, dy)
    top = smoothstep(joint / 2.0, joint / 2.0 + bevel, edge)
    ident = (row % ny) * nx + (col % nx)
    return top, ident, edge


def knit(n: int, cols: int, rows: int, leg_width: float = 0.22, tilt: float = 0.5):
    """Stockinette knit: each stitch is a 'V' of two tilted yarn legs.

    Returns ``(height, angle)``: yarn height in [0, 1] and the local yarn
    direction (radians from s towards t), useful for the fibre tangent.
    ``cols`` stitches across (along s), ``rows`` up (along t) per tile.
    """
    x, y = grid(n)
    gx, gy = x * cols, y * rows
    fx, fy = gx - np.floor(gx), gy - np.floor(gy)
    h = np.zeros((n, n))
    ang = np.zeros((n, n))
    # two legs per stitch, centred at x = 0.25 and 0.75 of the cell, leaning inwards;
    # neighbouring rows overlap, so evaluate the legs of this row and the row above/below
    for dy in (-1.0, 0.0, 1.0):
        for cx, sgn in ((0.27, 1.0), (0.73, -1.0)):
            for dx in (-1.0, 0.0, 1.0):
                u = fx - (cx + dx)
                v = fy - (0.5 + dy)
                # rotate into the leg frame (aspect: cell is 1 x 1 in stitch units)
                a = sgn * tilt
                lu = np.cos(a) * u - np.sin(a) * v
                lv = np.sin(a) * u + np.cos(a) * v
                r2 = (lu / leg_width) ** 2 + (lv / 0.58) ** 2
                bump = np.sqrt(np.clip(1.0 - r2, 0.0, None))
                take = bump > h
                h = np.where(take, bump, h)
                ang = np.where(take, np.pi / 2 + sgn * tilt, ang)
    return h, ang


def weave(n: int, threads: int, width: float = 0.8, twill: int = 1, crimp: float = 0.35):
    """Woven cloth: warp threads along t and weft threads along s.

    ``threads`` threads per tile in each direction; ``twill`` = 1 gives plain
    weave, 2 or 3 a twill.  Returns ``(height, angle, is_warp)`` with height in
    [0, ~1.3], the thread direction, and which thread is on top.
    """
    x, y = grid(n)
    gx, gy = x * threads, y * threads
    cx, cy = np.floor(gx).astype(int), np.floor(gy).astype(int)
    fx, fy = gx - cx, gy - cy
    period = 2 * twill
    # warp (runs along t, i.e. varies with x) is over the weft where this holds:
    warp_over = ((cx + cy) % period) < twill
    # thread cross-sections: elliptic profile across the thread
    pw = np.sqrt(np.clip(1.0 - ((fx - 0.5) / (width / 2)) ** 2, 0.0, None))  # warp at this x
    pf = np.sqrt(np.clip(1.0 - ((fy - 0.5) / (width / 2)) ** 2, 0.0, None))  # weft at this y
    # crimp: a thread rises where it goes over and dips where it goes under (smoothly along it)
    hw = pw * (1.0 + crimp * np.where(warp_over, 1.0, -1.0) * np.sin(np.pi * fy))
    hf = pf * (1.0 + crimp * np.where(warp_over, -1.0, 1.0) * np.sin(np.pi * fx))
    top_is_warp = hw >= hf
    h = np.maximum(hw, hf)
    ang = np.where(top_is_warp, np.pi / 2, 0.0)
    return h, ang, top_is_warp


def grain_rings(n: int, rng: np.random.Generator, rings: int, warp: float = 0.6,
                axis: int = 0) -> np.ndarray:
    """Wood grain: gently wandering growth rings, in [0, 1] (1 = dark late wood).

    ``axis=0``: grain lines run along s.  ``rings`` lines per tile; ``warp`` is
    the sideways wander of a line, in ring spacings.
    """
    x, y = grid(n)
    slow = spectral_noise(n, rng, kmax=2.0, kmin=1.0, beta=3.0)
    c = (y if axis == 0 else x) * rings + warp * slow
    f = c - np.floor(c)
    # asymmetric ring profile: slow early wood, sharp late-wood band
    return smoothstep(0.55, 0.85, f) * (1.0 - smoothstep(0.9, 1.0, f))
