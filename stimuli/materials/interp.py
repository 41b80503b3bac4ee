"""Continuous BTF lookup: barycentric interpolation of directions, bilinear of texels.

(docs/architecture.md, "Rendering"): *directions are interpolated barycentrically inside the
triangle that contains them in one fixed triangulation of the measured
directions (for example the Delaunay triangulation of their projection onto the
unit disk; beyond the outermost ring, clamp to the boundary), for light and for
view (9 lookups), and bilinearly in space; that is continuous by construction,
"the 3 nearest" is not.*  This module is that lookup as a pure numpy core, the
reference that the drjit renderer and the Mitsuba BSDF plugin are tested
against.

Directions
    :mod:`stimuli.materials.triangulation`: barycentric weights of a direction in
    one fixed triangulation of the measured directions, clamped to the hull.

Space
    :func:`bilinear_weights`: periodic bilinear interpolation between texel
    centres ``((x + 0.5) / W, (y + 0.5) / H)``; column x grows with u, row y with
    v (docs/architecture.md, "Orientation").

Lookup
    :func:`btf_lookup`: 3 light × 3 view weights × 4 texels = 36 stored values
    per query, each image read through the substitution index (eq. 2: image
    (i, v) is image ``I[v*ni + i]`` where that is ≥ 0).

Conventions: vectors are in the tangent frame (s, t, n) of
:mod:`stimuli.materials.directions`, θ from n, φ from s towards t; a query with z < 0 is
clamped to the horizon (its azimuth kept).  Weights below ``WEIGHT_TOL`` are
dropped (and the rest renormalised) so that a measured direction returns its
image exactly; that changes any value by at most ``3·WEIGHT_TOL`` of its range.
"""
from __future__ import annotations

import numpy as np

from stimuli.materials.btf import BTF
from stimuli.materials.triangulation import triangulation
from stimuli.reduction.reconstruction import checked_index


# --------------------------------------------------------------------------
# space
# --------------------------------------------------------------------------
def bilinear_weights(u, v, H: int, W: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Periodic bilinear texel weights at texture coordinates (u, v).

    Texel (row y, column x) has its centre at ``((x + 0.5) / W, (y + 0.5) / H)``;
    the texture repeats with period 1 in u and v (any real u, v is accepted), so
    u = 0.999 blends the last and the first column.

    Parameters
    ----------
    u, v : array_like, shape (N,)
        Texture coordinates; column x grows with u, row y with v.
    H, W : int
        Texels per column and per row.

    Returns
    -------
    rows, cols : ndarray, shape (N, 4), int64
        Texels in the order (y0, x0), (y0, x1), (y1, x0), (y1, x1).
    weight : ndarray, shape (N, 4), float64
        Bilinear weights, ≥ 0, summing to 1.
    """
    u = np.asarray(u, dtype=np.float64).reshape(-1)
    v = np.asarray(v, dtype=np.float64).reshape(-1)
    x = u * W - 0.5
    y = v * H - 0.5
    x0 = np.floor(x)
    y0 = np.floor(y)
    fx = x - x0
    fy = y - y0
    x0 = x0.astype(np.int64) % W
    y0 = y0.astype(np.int64) % H
    x1 = (x0 + 1) % W
    y1 = (y0 + 1) % H
    rows = np.stack([y0, y0, y1, y1], axis=-1)
    cols = np.stack([x0, x1, x0, x1], axis=-1)
    weight = np.stack([(1 - fy) * (1 - fx), (1 - fy) * fx, fy * (1 - fx), fy * fx], axis=-1)
    return rows, cols, weight


# --------------------------------------------------------------------------
# the full lookup
# --------------------------------------------------------------------------
def btf_lookup(btf: BTF, index, wi, wo, u, v, *, method: str = "fast",
               projection: str = "equidistant", chunk: int = 32768) -> np.ndarray:
    """Interpolated BTF value at N query points: the numpy reference lookup.

    Parameters
    ----------
    btf : BTF
        Images ``(nv, ni, H, W, 3)``, float32 or float16 (a memmap is fine: only
        the texels looked up are read).
    index : array_like of int, shape (ni*nv,), or None
        Substitution index I (flat ``m = v*ni + i``, -1 = preserved).  Where
        ``I[m] ≥ 0`` image m is read from image ``I[m]`` (eq. 2).  None = full data.
    wi, wo : array_like, shape (N, 3)
        Light and view directions (towards the light, towards the viewer) in
        the tangent frame (s, t, n).
    u, v : array_like, shape (N,)
        Texture coordinates (periodic).
    method : {"fast", "grid", "reference"}
        Triangle location, see :meth:`DirectionTriangulation.locate`.
    projection : str
        Disk projection of both triangulations, see :func:`project`.
    chunk : int
        Queries per vectorised block; temporaries are about ``chunk × 36 × 3``
        values, i.e. ≈ 30 MB at the default.

    Returns
    -------
    ndarray, shape (N, 3), float64
        Linear RGB apparent reflectance: Σ over 3 lights, 3 views, 4 texels of
        ``w_l · w_v · w_t · BTF``.
    """
    wi = np.asarray(wi, dtype=np.float64).reshape(-1, 3)
    wo = np.asarray(wo, dtype=np.float64).reshape(-1, 3)
    u = np.asarray(u, dtype=np.float64).reshape(-1)
    v = np.asarray(v, dtype=np.float64).reshape(-1)
    N = len(wi)
    if not (len(wo) == N and len(u) == N and len(v) == N):
        raise ValueError(f"wi, wo, u, v must hold the same number of queries, got "
                         f"{len(wi)}, {len(wo)}, {len(u)}, {len(v)}")
    ni, nv = btf.ni, btf.nv
    H, W = btf.shape_xy
    if index is None:
        src = np.arange(ni * nv, dtype=np.int64)
    else:
        index = checked_index(btf, index).astype(np.int64)
        src = np.where(index < 0, np.arange(ni * nv), index)
    light_tri = triangulation(btf.lights, projection)
    view_tri = triangulation(btf.views, projection)
    images = btf.images
    # One flat gather is ~4x faster than indexing four axes; a C-contiguous
    # array (a loaded cache's memmap included) reshapes to texels without a copy,
    # and its texel number is simply (m·H + y)·W + x with m = v·ni + i.
    texels = images.reshape(-1, 3) if images.flags.c_contiguous else None
    out = np.empty((N, 3), np.float64)
    for c0 in range(0, N, chunk):
        sl = slice(c0, min(N, c0 + chunk))
        li, wl = light_tri.locate(wi[sl], method)
        vi, wv = view_tri.locate(wo[sl], method)
        rows, cols, wt = bilinear_weights(u[sl], v[sl], H, W)
        # (k, 3 views, 3 lights) image numbers through eq. 2, then × 4 texels
        m = src[vi[:, :, None] * ni + li[:, None, :]]                  # (k, 3, 3)
        w_dir = wv[:, :, None] * wl[:, None, :]                          # (k, 3, 3)
        m = m.reshape(-1, 9, 1)
        w = (w_dir.reshape(-1, 9, 1) * wt[:, None, :])                   # (k, 9, 4)
        if texels is not None:
            vals = np.take(texels, (m * H + rows[:, None, :]) * W + cols[:, None, :], axis=0)
        else:  # a strided view (e.g. a crop): index the four axes
            vals = images[m // ni, m % ni, rows[:, None, :], cols[:, None, :]]
        out[sl] = np.einsum("kab,kabc->kc", w, vals.astype(np.float64, copy=False))
    return out
