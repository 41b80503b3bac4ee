"""Ray casting of a periodic height field with Mitsuba, and its shading.

This is the only module of the project's synthesis that imports Mitsuba and
drjit (lazily, in :func:`mitsuba`).

Geometry
--------
The height field of a :class:`~stimuli.materials.synth.heightfield.Surface` becomes a
triangle mesh (two triangles per grid cell, smooth vertex normals from periodic
central differences) that covers the unit tile plus a margin of its periodic
neighbours wide enough that no ray leaves it: every ray starts inside the
central tile (origins are wrapped modulo the period) and is limited to the slab
between the lowest and highest point of the relief, so it travels at most
``relief · tan θ`` sideways.  At θ ≤ 75° (the UBO sampling) and the recipes'
reliefs this is a fraction of a tile, i.e. the classic 3×3 tiling or less.
The mesh (with its maps) sits :data:`GRID_OFFSET` of a grid cell off the texel
grid, so that no ray runs exactly along a triangle edge.

Rectification (docs/architecture.md, "Synthetic materials"): the primary ray of the
sub-texel ``(u, v)`` and view direction ``ωo`` is the line through the point
``(u, v, 0)`` of the mean plane along ``-ωo``; its first hit is the visible
micro-surface point, which is then lit by each light through a shadow ray
towards ``ωi``.  The geometry of one view (primary hits, normals, material
lookups) is traced once and shaded for all lights in one drjit kernel.

Shading
-------
``value = π f_r(ωi, ωo) max(0, n·ωi) V(ωi) + albedo · ambient · openness · cos θi``

with ``f_r`` = Lambert (albedo/π, scaled by ``1 − mean F0``) + anisotropic GGX
(``D G F / (4 (n·ωi)(n·ωo))``, height-correlated Smith G, Schlick F) in the local
frame (tangent, bitangent, n), ``n`` the interpolated micro-surface normal and
``V`` the shadow-ray visibility.  ``value`` is apparent reflectance ``π L_o / E⊥``:
a flat white Lambertian lit along its normal gives exactly 1.0
(docs/architecture.md, "Absolute scale").  The last term is a cheap stand-in
for interreflection and subsurface scattering; ``openness`` is the fraction of
a fixed set of 32 sky directions that a surface point sees (precomputed per
grid point with Mitsuba shadow rays).

Cost model: per view, ``(size·ss)²`` primary rays and ``(size·ss)²·ni`` shadow
rays plus as many shading evaluations, in chunks of at most ``max_lanes``
lanes; memory is ``O(max_lanes)``, independent of the number of views.
"""
from __future__ import annotations


import numpy as np

from stimuli.materials.directions import Directions
from stimuli.materials.synth.heightfield import Surface
from stimuli.progress import bar as progress_bar
from stimuli.variant import mitsuba, upload

#: Largest θ (degrees) used to size the tiling margin; steeper rays are clamped there.
MAX_THETA = 88.0
#: Upper bound of lanes (rays) per drjit kernel launch.
MAX_LANES = 1 << 21
#: Number of sky directions of the openness map.
OPENNESS_DIRECTIONS = 32
#: Offset of the mesh (and the maps with it) from the texel grid, in grid cells (x, y).
#: Texel and sub-texel centres are dyadic fractions of the tile; without the offset a
#: ray at φ = 0°, 45° or 90° through such a point runs exactly along triangle edges and
#: can slip through the mesh.  Different x and y offsets also keep the diagonals clear.
GRID_OFFSET = (0.3183, 0.1416)



# --- the scene ------------------------------------------------------------------

def _sky_directions() -> np.ndarray:
    """``OPENNESS_DIRECTIONS`` fixed directions, a Fibonacci spiral cosine-distributed
    about the mean normal, ``(k, 3)``."""
    k = OPENNESS_DIRECTIONS
    j = np.arange(k) + 0.5
    r = np.sqrt(j / k)
    phi = j * np.pi * (3.0 - np.sqrt(5.0))
    return np.stack([r * np.cos(phi), r * np.sin(phi), np.sqrt(1.0 - r * r)], -1)


def _sky_tan_max() -> float:
    d = _sky_directions()
    return float(np.max(np.hypot(d[:, 0], d[:, 1]) / d[:, 2]))


def _margin(surface: Surface, lights: Directions, views: Directions, delta: float) -> float:
    """Sideways reach of any ray, in tile units (see the module docstring)."""
    theta = min(MAX_THETA, float(max(lights.theta.max(), views.theta.max())))
    return (surface.relief + 2.0 * delta) * np.tan(np.radians(theta))


def _up3(cls, a: np.ndarray):
    """``cls`` (a drjit 3-vector type) of the rows of ``a`` (n, 3), each component uploaded
    from aligned memory (:func:`stimuli.variant.upload`)."""
    mi, _ = mitsuba()
    return cls(*(upload(mi.Float, a[:, k]) for k in range(3)))


class HeightFieldScene:
    """A Mitsuba scene holding the periodically extended height field mesh.

    Parameters
    ----------
    surface : Surface
    margin : float
        How far beyond the unit tile the mesh must extend (tile units).
    smooth_normals : bool
        Shade with normals interpolated from the vertices (central differences)
        instead of the triangles' own.  Smooth normals bleed the tilt of a steep
        wall one grid cell into the flat faces beside it (dark fringes along tile
        and groove edges at grazing light), so the default is the facet normal,
        which is exactly the geometry that casts the shadows; supersampling
        averages the facets.
    """

    def __init__(self, surface: Surface, margin: float, smooth_normals: bool = False):
        mi, dr = mitsuba()
        self.surface = surface
        n = surface.n
        self.zmin = float(surface.height.min())
        self.zmax = float(surface.height.max())
        self.delta = 1e-3 * max(surface.relief, 1e-2)
        self.eps = 2e-5 + 1e-4 * surface.relief
        # the openness rays go lower than any light or view: the mesh must reach them too
        margin = max(margin, (surface.relief + 2 * self.delta) * _sky_tan_max())
        m = int(np.clip(np.ceil(margin * n) + 1, 1, 4 * n))
        idx = np.arange(-m, n + m + 1)
        w = idx.size
        X, Y = np.meshgrid((idx + GRID_OFFSET[0]) / n, (idx + GRID_OFFSET[1]) / n, indexing="xy")
        Z = surface.height[np.ix_(idx % n, idx % n)]
        nrm = surface.normals()[np.ix_(idx % n, idx % n)]
        verts = np.stack([X, Y, Z], axis=-1).reshape(-1, 3)
        vid = np.arange(w * w).reshape(w, w)
        a, b, c, d = vid[:-1, :-1], vid[:-1, 1:], vid[1:, :-1], vid[1:, 1:]
        # counter-clockwise seen from +z, so geometric normals point up
        faces = np.concatenate([np.stack([a, b, d], -1).reshape(-1, 3),
                                np.stack([a, d, c], -1).reshape(-1, 3)])
        mesh = mi.Mesh("heightfield", verts.shape[0], faces.shape[0],
                       has_vertex_normals=bool(smooth_normals))
        params = mi.traverse(mesh)
        params["vertex_positions"] = upload(mi.Float, verts)
        if smooth_normals:
            params["vertex_normals"] = upload(mi.Float, nrm)
        params["faces"] = upload(mi.UInt32, faces, np.uint32)
        params.update()
        self.scene = mi.load_dict({"type": "scene", "heightfield": mesh})
        self.extent = m / n
        self.openness = self._openness()
        # material maps sampled at the grid points, one (N, N, C) array for bilinear lookups
        t = surface.tangent_angle
        self.maps = np.concatenate([surface.albedo, surface.specular, surface.roughness,
                                    np.cos(t)[..., None], np.sin(t)[..., None],
                                    self.openness[..., None]], axis=-1)

    # --- helpers -------------------------------------------------------------
    def _ray_test(self, o: np.ndarray, d: np.ndarray, maxt: np.ndarray) -> np.ndarray:
        mi, dr = mitsuba()
        ray = mi.Ray3f(_up3(mi.Point3f, o), _up3(mi.Vector3f, d))
        ray.maxt = upload(mi.Float, maxt)
        return np.asarray(self.scene.ray_test(ray), dtype=bool)

    def _openness(self) -> np.ndarray:
        """Fraction of ``OPENNESS_DIRECTIONS`` cosine-distributed sky directions that
        each grid point sees, ``(N, N)`` in [0, 1]."""
        s = self.surface
        n = s.n
        dirs = _sky_directions()
        if s.relief <= 0:
            return np.ones((n, n))
        x, y = np.meshgrid((np.arange(n) + GRID_OFFSET[0]) / n,
                           (np.arange(n) + GRID_OFFSET[1]) / n, indexing="xy")
        p = np.stack([x, y, s.height], -1).reshape(-1, 3) + self.eps * s.normals().reshape(-1, 3)
        seen = np.zeros(n * n)
        top = self.zmax + self.delta
        for dvec in dirs:                         # n² rays per launch
            maxt = np.maximum(top - p[:, 2], 0.0) / dvec[2]
            seen += ~self._ray_test(p, np.broadcast_to(dvec, p.shape), maxt)
        return (seen / len(dirs)).reshape(n, n)

    def lookup(self, q: np.ndarray) -> np.ndarray:
        """Bilinear, periodic lookup of the material maps at tile points ``q`` (R, 2)."""
        n = self.surface.n
        g = np.asarray(q, dtype=np.float64) * n - np.asarray(GRID_OFFSET)
        g0 = np.floor(g)
        f = g - g0
        i0 = g0.astype(np.int64) % n
        i1 = (i0 + 1) % n
        mp = self.maps
        fx, fy = f[:, 0:1], f[:, 1:2]
        return ((mp[i0[:, 1], i0[:, 0]] * (1 - fx) + mp[i0[:, 1], i1[:, 0]] * fx) * (1 - fy)
                + (mp[i1[:, 1], i0[:, 0]] * (1 - fx) + mp[i1[:, 1], i1[:, 0]] * fx) * fy)

    # --- one view ------------------------------------------------------------
    def trace_view(self, wo: np.ndarray, uv: np.ndarray) -> dict:
        """Primary hits of the rectified rays of view ``wo`` through mean-plane points ``uv`` (R, 2).

        Returns per-hit numpy arrays: ``q`` (R, 3) wrapped hit point, ``ng`` geometric
        normal, ``n`` shading normal, ``t``/``b`` tangent frame, ``mat`` material
        values (R, C), and ``missed`` (count of rays that found no surface).
        """
        mi, dr = mitsuba()
        wo = np.asarray(wo, dtype=np.float64)
        wz = max(wo[2], np.cos(np.radians(MAX_THETA)))
        lift = (self.zmax + self.delta) / wz
        o = np.concatenate([uv, np.zeros((len(uv), 1))], axis=1) + lift * wo
        o[:, :2] -= np.floor(o[:, :2])              # start inside the central tile
        maxt = (self.zmax - self.zmin + 2.0 * self.delta) / wz
        ray = mi.Ray3f(_up3(mi.Point3f, o), _up3(mi.Vector3f, np.broadcast_to(-wo, o.shape)))
        ray.maxt = upload(mi.Float, np.full(len(o), maxt))
        si = self.scene.ray_intersect(ray)
        valid = np.asarray(si.is_valid(), dtype=bool)
        q = np.asarray(si.p, dtype=np.float64).T
        ng = np.asarray(si.n, dtype=np.float64).T
        ns = np.asarray(si.sh_frame.n, dtype=np.float64).T
        missed = int((~valid).sum())
        if missed:  # cannot happen for θ ≤ MAX_THETA; fall back to the mean plane
            q[~valid] = o[~valid] - lift * wo
            ng[~valid] = ns[~valid] = (0.0, 0.0, 1.0)
        q[:, :2] -= np.floor(q[:, :2])
        mat = self.lookup(q[:, :2])
        # tangent frame: the map's tangent direction projected onto the tangent plane
        d = np.concatenate([mat[:, 8:10], np.zeros((len(q), 1))], axis=1)
        t = d - ns * np.sum(d * ns, axis=1, keepdims=True)
        tl = np.linalg.norm(t, axis=1, keepdims=True)
        fallback = np.cross(ns, (0.0, 1.0, 0.0))
        t = np.where(tl > 1e-6, t / np.maximum(tl, 1e-12), fallback / np.linalg.norm(fallback, axis=1, keepdims=True))
        b = np.cross(ns, t)
        return {"q": q, "ng": ng, "n": ns, "t": t, "b": b, "mat": mat, "missed": missed}

    def shade(self, hit: dict, wo: np.ndarray, lights: np.ndarray) -> np.ndarray:
        """Apparent reflectance of every hit under every light: ``(nl, R, 3)`` float32."""
        mi, dr = mitsuba()
        R = len(hit["q"])
        nl = len(lights)
        chunk = max(1, MAX_LANES // max(R, 1))
        V3 = mi.Vector3f

        def up(a):
            return _up3(V3, a)

        q, ng, n, t, b = (up(hit[k]) for k in ("q", "ng", "n", "t", "b"))
        mat = hit["mat"].astype(np.float32)
        alb, f0 = up(mat[:, 0:3]), up(mat[:, 3:6])
        ax, ay, op = (upload(mi.Float, mat[:, k]) for k in (6, 7, 10))
        dr.eval(q, ng, n, t, b, alb, f0, ax, ay, op)
        w_o = V3(*(dr.opaque(mi.Float, float(c)) for c in wo))
        amb = dr.opaque(mi.Float, self.surface.ambient)
        top = dr.opaque(mi.Float, self.zmax + self.delta)
        eps = dr.opaque(mi.Float, self.eps)
        out = np.empty((nl, R, 3), dtype=np.float32)
        for s in range(0, nl, chunk):
            ls = np.asarray(lights[s:s + chunk], dtype=np.float32)
            c = len(ls)
            wi = dr.repeat(up(ls), R)
            val = _shade_lanes(mi, dr, self.scene, wi, w_o,
                               *(dr.tile(a, c) for a in (q, ng, n, t, b, alb, f0, ax, ay, op)),
                               amb, top, eps)
            out[s:s + c] = np.asarray(val, dtype=np.float32).T.reshape(c, R, 3)
        return out


def _shade_lanes(mi, dr, scene, wi, wo, q, ng, n, t, b, alb, f0, ax, ay, op, amb, top, eps):
    """One lane per (hit, light): shadow ray plus BRDF; returns a Color-like (3, L) array."""
    cos_i = dr.dot(n, wi)
    cos_o = dr.dot(n, wo)
    side = dr.select(dr.dot(ng, wi) >= 0, 1.0, -1.0)
    o = q + ng * (eps * side)
    wiz = dr.maximum(wi.z, 1e-4)
    ray = mi.Ray3f(o, wi)
    ray.maxt = dr.maximum(top - o.z, 0.0) / wiz
    active = cos_i > 0
    blocked = scene.ray_test(ray, active)
    lit = active & ~blocked

    # anisotropic GGX in the frame (t, b, n)
    h = dr.normalize(wi + wo)
    ht, hb, hn = dr.dot(h, t), dr.dot(h, b), dr.dot(h, n)
    ax2, ay2 = ax * ax, ay * ay
    den = ht * ht / ax2 + hb * hb / ay2 + hn * hn
    D = dr.select(hn > 0, 1.0 / (dr.pi * ax * ay * den * den), 0.0)

    def lam(w, wn):
        wt, wb = dr.dot(w, t), dr.dot(w, b)
        wn2 = dr.maximum(wn * wn, 1e-12)
        return 0.5 * (dr.sqrt(1.0 + (ax2 * wt * wt + ay2 * wb * wb) / wn2) - 1.0)

    G = dr.select((cos_i > 0) & (cos_o > 0), 1.0 / (1.0 + lam(wi, cos_i) + lam(wo, cos_o)), 0.0)
    c5 = dr.power(dr.maximum(1.0 - dr.dot(wi, h), 0.0), 5.0)
    F = dr.select(f0 > 0, f0 + (1.0 - f0) * c5, 0.0)   # F0 = 0: no specular lobe at all
    spec = F * (dr.pi * D * G / (4.0 * dr.maximum(cos_o, 1e-4)))
    kd = 1.0 - (f0.x + f0.y + f0.z) / 3.0
    diff = alb * (kd * dr.maximum(cos_i, 0.0))
    direct = dr.select(lit, diff + spec, 0.0)
    fill = alb * (amb * op * dr.maximum(wi.z, 0.0))
    return direct + fill


# --- the whole BTF ---------------------------------------------------------------

def subtexel_points(size: int, supersample: int) -> np.ndarray:
    """Mean-plane points of the sub-texel rays, ``(size·ss)², 2)``, row-major (y, then x)."""
    k = size * supersample
    c = (np.arange(k) + 0.5) / k
    X, Y = np.meshgrid(c, c, indexing="xy")
    return np.stack([X.ravel(), Y.ravel()], axis=1)


def render_btf(surface: Surface, size: int, lights: Directions, views: Directions,
               supersample: int = 2, progress: bool = False, desc: str = "synth",
               info: dict | None = None, out: np.ndarray | None = None) -> np.ndarray:
    """Images ``(nv, ni, size, size, 3)`` float32 of a surface, one view at a time.

    Texel ``(y, x)`` covers ``[x/size, (x+1)/size) × [y/size, (y+1)/size)`` of the tile
    (column x along s, row y along t) and averages ``supersample²`` rays.  If given,
    ``info`` receives ``missed_rays`` (primary rays that found no surface and fell
    back to the mean plane; 0 unless θ > MAX_THETA) and ``margin`` (tile units).
    ``out`` may be a preallocated array of that shape (e.g. a ``numpy.memmap``, so
    a 256² BTF never sits in memory whole); it is filled one view at a time.
    """
    if size < 1 or supersample < 1:
        raise ValueError("size and supersample must be >= 1")
    hf = HeightFieldScene(surface, _margin(surface, lights, views, 1e-3 * max(surface.relief, 1e-2)))
    uv = subtexel_points(size, supersample)
    L = lights.vectors
    shape = (len(views), len(lights), size, size, 3)
    if out is None:
        out = np.empty(shape, dtype=np.float32)
    elif out.shape != shape:
        raise ValueError(f"out has shape {out.shape}, expected {shape}")
    it = range(len(views))
    if progress:
        it = progress_bar(it, desc=desc, unit="view", leave=False)
    ss = supersample
    missed = 0
    for v in it:
        wo = views.vectors[v]
        hit = hf.trace_view(wo, uv)
        missed += hit["missed"]
        val = hf.shade(hit, wo, L)                               # (ni, R, 3)
        val = val.reshape(len(lights), size, ss, size, ss, 3)
        out[v] = val.mean(axis=(2, 4), dtype=np.float64)
    if info is not None:
        info.update(missed_rays=int(missed), margin=float(hf.extent))
    return out
