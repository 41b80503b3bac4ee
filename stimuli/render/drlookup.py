"""The BTF lookup of :mod:`stimuli.materials.interp` written in drjit, for the renderers.

Both the deferred shader (:mod:`stimuli.render.shade`) and the Mitsuba BSDF
plugin (:mod:`stimuli.render.plugin`) read the BTF through these functions, so
the two renderers differ only in how they integrate over lights and pixels.
The numpy functions of :mod:`stimuli.materials.interp` are the reference they are tested
against (``tests/test_drlookup.py``).

* :class:`DrTriangulation` — barycentric weights of a direction inside one fixed
  triangulation of the measured directions (docs/architecture.md, "Rendering"): the
  point is projected onto the unit disk, a precomputed grid cell lists the
  candidate triangles (no Qhull walk: the layout a GPU can use), the candidate
  in which the point is deepest is taken, and outside the hull the point is
  clamped to the nearest boundary edge.
* :func:`texel_weights` — periodic bilinear weights between texel centres.
* :class:`DrBTF` — the images a scene reads (only those, at a chosen mip level, in the
  cache's own float32 or float16) in flat buffers of at most 2³² entries each, plus the
  substitution index (eq. 2), and the 3 × 3 × 4-tap lookup.

Everything runs in float32 (the renderers' precision): weights agree with the
float64 reference to ~1e-6, and directions exactly on a triangle edge may pick
either neighbour, which is harmless because the weights are continuous there.
Integer ``%`` is avoided on purpose: on masked lanes it can see gathered zeros
and trap (a drjit pitfall: docs/architecture.md, "Variants").
"""
from __future__ import annotations

import math

import numpy as np

from stimuli.materials.triangulation import DirectionTriangulation, triangulation
from stimuli.variant import mitsuba, upload

#: float32 tolerance: below this (in disk units) a point counts as inside a
#: triangle, and a weight is dropped.
TOL = 1e-6


class DrTriangulation:
    """A :class:`~stimuli.materials.triangulation.DirectionTriangulation` uploaded for drjit.

    Parameters
    ----------
    tri : DirectionTriangulation
        A 2-D triangulation (``dim == 2``); a 0-/1-D direction set (a single
        direction, or collinear ones in tests) is handled by a tiny fallback.
    """

    def __init__(self, tri: DirectionTriangulation):
        mi, dr = mitsuba()
        self.tri = tri
        self.projection = tri.projection
        self.dim = tri.dim
        self.n = tri.n
        if tri.dim < 2:
            if tri.dim == 1:
                self._line = (tri._line_origin, tri._line_dir, tri._line_t, tri._line_idx)
            return
        table, cell = tri.grid_table()
        self.res = table.shape[0]
        self.K = table.shape[2]
        self.cell = float(cell)
        self._table = upload(mi.Int32, table, np.int32)
        S = tri.simplices
        self._simp = [upload(mi.UInt32, S[:, k], np.uint32) for k in range(3)]
        org, minv = tri._tri_origin, tri._tri_minv
        self._org = [upload(mi.Float, org[:, k]) for k in range(2)]
        self._minv = [upload(mi.Float, minv[:, i, j]) for i in range(2) for j in range(2)]
        # Hull edges as plain numbers: there are few (24 for the 81 directions),
        # so the clamp is unrolled over them in the kernel.
        self._edges = [(int(a), int(b), tri.points[a].astype(float), tri.points[b].astype(float))
                       for a, b in tri.hull_edges]

    @classmethod
    def of(cls, dirs, projection: str = "equidistant") -> "DrTriangulation":
        return cls(triangulation(dirs, projection))

    # --- projection ------------------------------------------------------
    def project(self, d):
        """Disk coordinates (x, y) of local directions ``d`` (mi.Vector3f)."""
        mi, dr = mitsuba()
        s = dr.sqrt(dr.fma(d.x, d.x, d.y * d.y))
        theta = dr.minimum(dr.atan2(s, d.z), math.pi / 2)   # z < 0 → the horizon
        if self.projection == "equidistant":
            r = theta * (2 / math.pi)
        elif self.projection == "equal_area":
            r = math.sqrt(2.0) * dr.sin(theta * 0.5)
        else:
            r = dr.sin(theta)
        scale = dr.select(s > 0, r / dr.select(s > 0, s, 1.0), 0.0)
        return d.x * scale, d.y * scale

    # --- location --------------------------------------------------------
    def locate(self, d, active=True):
        """Vertex indices ``(i0, i1, i2)`` (mi.UInt32) and weights ``(w0, w1, w2)``."""
        mi, dr = mitsuba()
        if self.dim < 2:
            return self._locate_low(d)
        x, y = self.project(d)
        col = dr.clip(mi.Int32(dr.floor((x + 1) / self.cell)), 0, self.res - 1)
        row = dr.clip(mi.Int32(dr.floor((y + 1) / self.cell)), 0, self.res - 1)
        base = (row * self.res + col) * self.K
        best = dr.full(mi.Float, -1e30, dr.width(x))
        best_t = dr.zeros(mi.UInt32, dr.width(x))
        l1 = dr.zeros(mi.Float, dr.width(x))
        l2 = dr.zeros(mi.Float, dr.width(x))
        for k in range(self.K):
            t = dr.gather(mi.Int32, self._table, mi.UInt32(base + k), active)
            ok = active & (t >= 0)
            tu = mi.UInt32(dr.select(ok, t, 0))
            dx = x - dr.gather(mi.Float, self._org[0], tu, ok)
            dy = y - dr.gather(mi.Float, self._org[1], tu, ok)
            a = dr.fma(dr.gather(mi.Float, self._minv[0], tu, ok), dx,
                       dr.gather(mi.Float, self._minv[1], tu, ok) * dy)
            b = dr.fma(dr.gather(mi.Float, self._minv[2], tu, ok), dx,
                       dr.gather(mi.Float, self._minv[3], tu, ok) * dy)
            score = dr.minimum(dr.minimum(1 - a - b, a), b)
            better = ok & (score > best)
            best = dr.select(better, score, best)
            best_t = dr.select(better, tu, best_t)
            l1 = dr.select(better, a, l1)
            l2 = dr.select(better, b, l2)
        inside = best >= -TOL
        i = [dr.gather(mi.UInt32, self._simp[k], best_t, active) for k in range(3)]
        w = [1 - l1 - l2, l1, l2]
        # Outside the hull: the nearest point of the boundary, weights on the
        # edge's two vertices (continuous with the inside on the boundary).
        dist = dr.full(mi.Float, 1e30, dr.width(x))
        ea = dr.zeros(mi.UInt32, dr.width(x))
        eb = dr.zeros(mi.UInt32, dr.width(x))
        ef = dr.zeros(mi.Float, dr.width(x))
        for a, b, pa, pb in self._edges:
            ex, ey = float(pb[0] - pa[0]), float(pb[1] - pa[1])
            inv = 1.0 / (ex * ex + ey * ey)
            rx, ry = x - float(pa[0]), y - float(pa[1])
            f = dr.clip(dr.fma(rx, ex, ry * ey) * inv, 0.0, 1.0)
            qx, qy = rx - f * ex, ry - f * ey
            d2 = dr.fma(qx, qx, qy * qy)
            closer = d2 < dist
            dist = dr.select(closer, d2, dist)
            ea = dr.select(closer, a, ea)
            eb = dr.select(closer, b, eb)
            ef = dr.select(closer, f, ef)
        i = [dr.select(inside, i[0], ea), dr.select(inside, i[1], eb), dr.select(inside, i[2], eb)]
        w = [dr.select(inside, w[0], 1 - ef), dr.select(inside, w[1], ef), dr.select(inside, w[2], 0.0)]
        return i, _snap(w)

    def _locate_low(self, d):
        mi, dr = mitsuba()
        width = dr.width(d.x)
        if self.dim == 0:
            k = int(self.tri.simplices[0, 0])
            return ([dr.full(mi.UInt32, k, width)] * 3,
                    [dr.full(mi.Float, 1.0, width), dr.zeros(mi.Float, width), dr.zeros(mi.Float, width)])
        origin, direction, ts, idx = self._line
        x, y = self.project(d)
        t = dr.clip((x - float(origin[0])) * float(direction[0]) + (y - float(origin[1])) * float(direction[1]),
                    float(ts[0]), float(ts[-1]))
        i0 = dr.zeros(mi.UInt32, width)
        i1 = dr.zeros(mi.UInt32, width)
        f = dr.zeros(mi.Float, width)
        for k in range(len(ts) - 1):
            inseg = (t >= float(ts[k])) if k > 0 else dr.full(mi.Bool, True, width)
            i0 = dr.select(inseg, int(idx[k]), i0)
            i1 = dr.select(inseg, int(idx[k + 1]), i1)
            f = dr.select(inseg, (t - float(ts[k])) / float(ts[k + 1] - ts[k]), f)
        return [i0, i1, i1], _snap([1 - f, f, dr.zeros(mi.Float, width)])


def _snap(w):
    """Drop weights below TOL and renormalise (a measured direction gets exactly its image)."""
    mi, dr = mitsuba()
    w = [dr.select(wk < TOL, 0.0, wk) for wk in w]
    total = w[0] + w[1] + w[2]
    return [wk / total for wk in w]


def texel_weights(u, v, H: int, W: int):
    """Periodic bilinear texels: ``(texel numbers y*W + x, weights)``, 4 of each.

    Same definition as :func:`stimuli.materials.interp.bilinear_weights` (texel centres
    at ``((x + 0.5)/W, (y + 0.5)/H)``, period 1), order (y0,x0),(y0,x1),(y1,x0),(y1,x1).
    """
    mi, dr = mitsuba()
    fx = (u - dr.floor(u)) * W - 0.5
    fy = (v - dr.floor(v)) * H - 0.5
    x0f, y0f = dr.floor(fx), dr.floor(fy)
    ax, ay = fx - x0f, fy - y0f
    x0 = mi.Int32(x0f)
    y0 = mi.Int32(y0f)
    x0 = dr.select(x0 < 0, x0 + W, dr.select(x0 >= W, x0 - W, x0))
    y0 = dr.select(y0 < 0, y0 + H, dr.select(y0 >= H, y0 - H, y0))
    x1 = dr.select(x0 + 1 >= W, 0, x0 + 1)
    y1 = dr.select(y0 + 1 >= H, 0, y0 + 1)
    texels = [mi.UInt32(y0 * W + x0), mi.UInt32(y0 * W + x1), mi.UInt32(y1 * W + x0), mi.UInt32(y1 * W + x1)]
    weights = [(1 - ay) * (1 - ax), (1 - ay) * ax, ay * (1 - ax), ay * ax]
    return texels, weights


#: Entries (floats) of one drjit array at most: drjit's arrays and their 32-bit gather
#: index stop at 2³²; larger uploads are split into parts by texel (a two-level index).
MAX_ENTRIES = (1 << 32) - 1
#: Images uploaded per scatter.
UPLOAD_CHUNK = 64


def mip_level(texels_per_pixel: float, shape_xy, supersample: int = 1) -> int:
    """The mip level for a scene whose pixel spans ``texels_per_pixel`` texels of level 0,
    prefiltering texels below half of ``1 / supersample`` pixels.

    ``supersample = s`` (``[render] prefilter = "sample"``, the default): a pixel's s × s
    samples resolve texels down to their spacing, so only a texel below half a sample
    spacing is prefiltered, ``floor(log2(ratio / s))`` (a texel of it spans half a sample
    to a sample).  ``supersample = 1`` (``"pixel"``): a texel below half a pixel is
    prefiltered, ``floor(log2(ratio))``; 4× less to upload from 2 texels per pixel on,
    but at 2 texels per pixel and 2 × 2 samples it moved a tiny test scene by mean ΔE
    1.4 from the full-resolution render, against 0 for ``"sample"`` (level 0 there).  0 below 2, and never past a level whose
    texel counts stop being whole (each level halves H and W; both must stay even).  At
    800² pixels the default scenes' 64² texels (0.29–0.45 per pixel) stay at level 0."""
    H, W = shape_xy
    per_sample = texels_per_pixel / max(1, int(supersample))
    want = int(math.floor(math.log2(per_sample))) if per_sample >= 2 else 0
    level = 0
    while level < want and H % 2 == 0 and W % 2 == 0 and H > 1 and W > 1:
        H, W, level = H // 2, W // 2, level + 1
    return level


def downsample(images: np.ndarray, level: int) -> np.ndarray:
    """Box-filter images ``(..., H, W, 3)`` to mip ``level`` (2^level × 2^level texels
    averaged, in float64; the tile stays periodic, so no border is special)."""
    if level == 0:
        return images
    f = 1 << level
    a = np.asarray(images, dtype=np.float64)
    H, W = a.shape[-3] // f, a.shape[-2] // f
    return a.reshape(a.shape[:-3] + (H, f, W, f, 3)).mean(axis=(-4, -2))


class DrBTF:
    """BTF images in flat drjit buffers, read through a substitution index.

    Parameters
    ----------
    btf : BTF
        Images ``(nv, ni, H, W, 3)``.
    index : array of int, shape (ni*nv,), or None
        Substitution index I (``-1`` = preserved).  :meth:`set_index` swaps it
        without re-uploading the images (one BTF, many ε).
    needed : bool array, shape (ni*nv,), optional
        The measured images the scene reads (:meth:`stimuli.render.geometry.Geometry.needed_images`);
        default all.  Only the stored images these map to, under no index and under
        each of ``indices``, are uploaded: after the substitution a reduced BTF has
        only k distinct images.
    indices : sequence of index arrays, optional
        Every index :meth:`set_index` will be given besides ``index`` (their
        substitutes are uploaded too).
    level : int
        Mip level (:func:`mip_level`): the images are box-filtered to ``H / 2^level``.
    dtype : numpy dtype, optional
        Upload type, float32 or float16; default the BTF's own (a float16 cache is
        uploaded as float16, exactly; a float32 one as float32).
    max_entries : int
        Largest drjit array (floats); a larger upload is split by texel ranges.
    light_group : sequence of int, optional
        Light directions this upload serves (:func:`stimuli.render.shade.shade` in
        groups, for an upload above a memory budget); default all.
    """

    def __init__(self, btf, index=None, projection: str = "equidistant", *, needed=None, indices=(),
                 level: int = 0, dtype=None, max_entries: int = MAX_ENTRIES, light_group=None):
        mi, dr = mitsuba()
        self.ni, self.nv = btf.ni, btf.nv
        n = self.ni * self.nv
        f = 1 << int(level)
        H0, W0 = btf.shape_xy
        if H0 % f or W0 % f:
            raise ValueError(f"mip level {level} needs texel counts divisible by {f}, got {H0}x{W0}")
        self.level = int(level)
        self.H, self.W = H0 // f, W0 // f
        dtype = np.dtype(btf.images.dtype if dtype is None else dtype)
        if dtype not in (np.float32, np.float16):
            raise ValueError(f"upload dtype must be float32 or float16, got {dtype}")
        self.dtype = dtype
        need = np.ones(n, bool) if needed is None else np.asarray(needed, bool).reshape(-1)
        if need.shape != (n,):
            raise ValueError(f"needed has {need.size} entries, expected ni*nv = {n}")
        # A group of light directions: only their images are uploaded, and the shading
        # adds only their terms (the rest come from the other groups' passes).
        self.light_group = None
        if light_group is not None:
            group = np.zeros(self.ni, bool)
            group[np.asarray(light_group, np.int64)] = True
            need = need & np.tile(group, self.nv)
            self.light_group = upload(mi.Bool, group, bool)
        self.needed = need
        m = np.flatnonzero(need)
        stored = [m] + [self._source(I)[m] for I in ([index] if index is not None else []) + list(indices)]
        stored = np.unique(np.concatenate(stored))
        self.stored = stored                              # flat indices of the uploaded images
        self.slot = np.full(n, -1, np.int64)
        self.slot[stored] = np.arange(stored.size)
        self.n_images = max(1, stored.size)               # slots per texel
        # Texel-major layout [texel][slot][rgb]: one sample reads up to ni×3
        # images at the same 4 texels, which then lie within a few tens of KB
        # (neighbouring pixels share them), instead of one page per image.  Split
        # by texel ranges into arrays of at most max_entries floats.
        T = self.H * self.W
        per_part = max(1, int(max_entries) // (3 * self.n_images))
        self.part_texels = per_part
        # Filled 64 images at a time by scatters into the drjit array, so the host holds
        # one chunk besides the upload itself (not a second, texel-major copy).
        flat = btf.flat_images()
        F = dr.float16_array_t(mi.Float) if dtype == np.float16 else mi.Float
        self.images = []
        for t0 in range(0, T, per_part):
            t1 = min(T, t0 + per_part)
            part = dr.zeros(F, (t1 - t0) * self.n_images * 3)
            rows = np.arange(t1 - t0, dtype=np.int64)[:, None] * self.n_images
            for s0 in range(0, stored.size, UPLOAD_CHUNK):
                ids = stored[s0:s0 + UPLOAD_CHUNK]
                imgs = downsample(np.asarray(flat[ids]), self.level).reshape(len(ids), T, 3)[:, t0:t1]
                slots = rows + (s0 + np.arange(len(ids)))[None, :]              # (texels, k)
                at = slots[:, :, None] * 3 + np.arange(3)
                dr.scatter(part, upload(F, imgs.transpose(1, 0, 2), dtype), upload(mi.UInt32, at, np.uint32))
                dr.eval(part)
            self.images.append(part)
        self.lights = DrTriangulation.of(btf.lights, projection)
        self.views = DrTriangulation.of(btf.views, projection)
        self.set_index(index)

    def _source(self, index):
        n = self.ni * self.nv
        src = np.arange(n, dtype=np.int64)
        if index is None:
            return src
        index = np.asarray(index, dtype=np.int64).reshape(-1)
        if index.shape != (n,):
            raise ValueError(f"substitution index has {index.size} entries, expected ni*nv = {n}")
        return np.where(index < 0, src, index)

    @property
    def uploaded(self) -> int:
        """Images uploaded (distinct stored images the scene reads)."""
        return int(self.stored.size)

    def set_index(self, index):
        """Use substitution index ``index`` (eq. 2) from now on; None = full data."""
        mi, dr = mitsuba()
        slot = self.slot[self._source(index)]
        lost = self.needed & (slot < 0)
        if lost.any():
            raise ValueError(f"the index maps {int(lost.sum())} images the scene reads to images that "
                             f"were not uploaded: pass it in indices= when the DrBTF is made")
        self.src = upload(mi.UInt32, np.maximum(slot, 0), np.uint32)

    def texel(self, m, texel, active=True):
        """Linear RGB of uploaded slot ``m`` (already substituted) at texel number ``texel``."""
        mi, dr = mitsuba()
        if len(self.images) == 1:
            return _gather_rgb(mi, dr, self.images[0], texel * self.n_images + m, active)
        out = dr.zeros(mi.Color3f, dr.width(texel))
        for p, part in enumerate(self.images):
            t0 = p * self.part_texels
            here = active & (texel >= t0) & (texel < t0 + self.part_texels)
            out = dr.select(here, _gather_rgb(mi, dr, part, (texel - t0) * self.n_images + m, here), out)
        return out

    def image(self, i, v, active=True):
        """Uploaded slot of measured pair (light i, view v) through eq. 2."""
        mi, dr = mitsuba()
        return dr.gather(mi.UInt32, self.src, v * self.ni + i, active)

    def eval(self, wi, wo, uv, active=True):
        """Interpolated BTF at light ``wi`` and view ``wo`` (local frame) and ``uv``:
        3 lights × 3 views × 4 texels (the drjit twin of :func:`stimuli.materials.interp.btf_lookup`)."""
        mi, dr = mitsuba()
        li, lw = self.lights.locate(wi, active)
        vi, vw = self.views.locate(wo, active)
        texels, tw = texel_weights(uv.x, uv.y, self.H, self.W)
        out = dr.zeros(mi.Color3f, dr.width(uv.x))
        for b in range(3):
            for a in range(3):
                wab = vw[b] * lw[a]
                on = active & (wab > 0)
                m = self.image(li[a], vi[b], on)
                for t in range(4):
                    out += (wab * tw[t]) * self.texel(m, texels[t], on)
        return out


def _gather_rgb(mi, dr, buf, idx, active):
    """RGB at element ``idx`` of a flat buffer, as Color3f (a float16 buffer is widened)."""
    if isinstance(buf, mi.Float):
        return dr.gather(mi.Color3f, buf, idx, active)
    return mi.Color3f(dr.gather(dr.float16_array_t(mi.Color3f), buf, idx, active))
