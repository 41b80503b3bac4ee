"""The geometry pass: everything about a scene that does not depend on the material.

(docs/architecture.md, "Rendering"): *the geometry of a scene (primary hits, uv, shading
frame, per-light visibility) does not depend on the material or ε, so trace it
once and shade every material × ε from it.*  This pass traces with Mitsuba, per
sub-pixel sample (``supersample²`` stratified samples per pixel):

* the primary hit, its texture coordinates and its shading frame;
* the view direction in that frame, already located in the view triangulation
  (3 view indices and weights);
* for every light above the local horizon and not shadowed, its direction in the
  frame located in the light triangulation, folded into **light weights**
  ``W[sample, a] = Σ_l λ_{l,a} · E⊥_l / π`` over the measured light directions a
  (RGB).  The rendering equation of the Clarifications, ``L_o = Σ_l BTF(x, i_l, v)
  E⊥_l / π``, with the barycentric light interpolation ``BTF(x, i_l, v) =
  Σ_a λ_{l,a} BTF(x, a, v)``, is then exactly ``L_o = Σ_a W_a BTF(x, a, v)``: the
  shading loops over the ni measured directions instead of 144 lights × 3, and
  lights below the horizon or in shadow cost nothing there;
* the background (environment radiance seen by the sub-samples that miss the
  object), summed per pixel.

Cost: one primary pass, plus one shadow ray and one triangulation lookup per
(hit sample, light).  Memory: ``ni · 3`` float32 light weights per hit sample
(81 directions: ≈ 1 KB; an 800² sphere at 2×2 has ≈ 1.3 M hits → ≈ 1.3 GB).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from stimuli.variant import mitsuba, upload
from stimuli.render.drlookup import DrTriangulation
from stimuli.render.scene import Lights, SceneSpec, build, lights_of, mesh_of
from stimuli.scenes import objects

#: Hit samples per drjit launch of the light loop (bounds the temporaries).
CHUNK = 1 << 20


@dataclass
class Geometry:
    """The result of :func:`trace` for one scene and one pair of direction sets.

    Attributes (hit samples are numbered 0..n-1)
    ----------
    spec : SceneSpec
    pixel : (n,) int64 — flat pixel (row·width + col) of each hit sample
    uv : (n, 2) float32 — texture coordinates (one unit = one tile)
    view_index, view_weight : (n, 3) — the view direction in the view triangulation
    light_index : drjit UInt32, n·K — for each sample its K measured light
        directions with nonzero weight (padded with weight 0), K = the most any
        sample has (3 for one point light, up to ni under an environment)
    light_weight : drjit Float, n·K·3 — their weights W (module docstring), [sample][k][rgb]
    K : int
    hits : (height, width) int — hit samples per pixel
    background : (height, width, 3) float64 — sum of background radiance over
        the pixel's missing samples (zero for the point light)
    misses : (height, width) int — missing samples per pixel
    ni : int — light directions of the triangulation used
    raw : dict or None — per-sample frames and per-light local directions and
        visibility, for the numpy reference shading (``keep_raw=True``; tests)
    """

    spec: SceneSpec
    lights: Lights
    pixel: np.ndarray
    uv: np.ndarray
    view_index: np.ndarray
    view_weight: np.ndarray
    light_index: object
    light_weight: object
    K: int
    hits: np.ndarray
    background: np.ndarray
    misses: np.ndarray
    ni: int
    raw: dict | None = None
    #: what :meth:`needed_images` and :meth:`texels_per_pixel` computed, by argument
    memo: dict = field(default_factory=dict, repr=False)

    @property
    def n(self) -> int:
        return len(self.pixel)

    @property
    def spp(self) -> int:
        return self.spec.supersample ** 2

    def coverage(self) -> np.ndarray:
        """Fraction of each pixel covered by the object, (height, width)."""
        return self.hits / self.spp

    def needed_images(self, nv: int, chunk: int = 1 << 16) -> np.ndarray:
        """Which measured images the scene reads: a bool array over the flat index
        ``m = v*ni + a`` (Table 2), true where some hit sample gives light direction
        ``a`` a nonzero weight W and view direction ``v`` a nonzero view weight.  Every
        other image is multiplied by 0 in the shading and need not be uploaded."""
        key = ("needed", int(nv))
        if key not in self.memo:
            need = self._needed_images(int(nv), chunk)
            need.flags.writeable = False
            self.memo[key] = need
        return self.memo[key]

    def _needed_images(self, nv: int, chunk: int) -> np.ndarray:
        need = np.zeros(nv * self.ni, bool)
        mi, dr = mitsuba()
        K = self.K
        for c0 in range(0, self.n, chunk):
            c1 = min(self.n, c0 + chunk)
            slots = upload(mi.UInt32, np.arange(c0 * K, c1 * K), np.uint32)
            li = np.array(dr.gather(mi.UInt32, self.light_index, slots)).reshape(c1 - c0, K)
            lw = np.array(dr.gather(mi.Color3f, self.light_weight, slots))
            lon = (lw > 0).any(axis=0).reshape(c1 - c0, K)
            m = self.view_index[c0:c1, :, None] * self.ni + li[:, None, :]       # (c, 3, K)
            on = (self.view_weight[c0:c1, :, None] > 0) & lon[:, None, :]
            need[m[on]] = True
        return need

    def texels_per_pixel(self, shape_xy) -> float:
        """The scene's texel-to-pixel ratio for a texture of ``shape_xy`` = (H, W) texels
        per tile: the median over the object's fully covered pixels of the larger of the
        texel distances (in texels) from a pixel's mean uv to its right and lower
        neighbours'.  The median keeps the sphere's seam (where u jumps by a tile) out."""
        key = ("texels_per_pixel", tuple(int(x) for x in shape_xy))
        if key not in self.memo:
            self.memo[key] = self._texels_per_pixel(*key[1])
        return self.memo[key]

    def _texels_per_pixel(self, H: int, W: int) -> float:
        uv = np.zeros((self.spec.height * self.spec.width, 2))
        for k in range(2):
            uv[:, k] = np.bincount(self.pixel, weights=self.uv[:, k], minlength=uv.shape[0])
        full = (self.hits == self.spp).reshape(-1)
        uv[full] /= self.spp
        uv = uv.reshape(self.spec.height, self.spec.width, 2) * np.array([W, H])
        full = full.reshape(self.spec.height, self.spec.width)
        right = np.full(full.shape, np.nan)
        down = np.full(full.shape, np.nan)
        ok = full[:, :-1] & full[:, 1:]
        right[:, :-1][ok] = np.linalg.norm(uv[:, 1:] - uv[:, :-1], axis=-1)[ok]
        ok = full[:-1] & full[1:]
        down[:-1][ok] = np.linalg.norm(uv[1:] - uv[:-1], axis=-1)[ok]
        d = np.fmax(right, down)[np.isfinite(np.fmax(right, down))]
        return float(np.median(d)) if d.size else 0.0


def sample_positions(spec: SceneSpec) -> tuple[np.ndarray, np.ndarray]:
    """Film positions in [0, 1]² of the stratified sub-pixel samples, and their pixel."""
    s, W, H = spec.supersample, spec.width, spec.height
    off = (np.arange(s) + 0.5) / s
    py, px, sy, sx = np.meshgrid(np.arange(H), np.arange(W), off, off, indexing="ij")
    pos = np.stack([(px + sx) / W, (py + sy) / H], axis=-1).reshape(-1, 2)
    pixel = (py * W + px).reshape(-1)
    return pos, pixel


def _rays(mi, sensor, pos):
    p = mi.Point2f(upload(mi.Float, pos[:, 0]), upload(mi.Float, pos[:, 1]))
    ray, _ = sensor.sample_ray(time=0.0, sample1=0.5, sample2=p, sample3=mi.Point2f(0.5, 0.5))
    return ray


def _np(x) -> np.ndarray:
    return np.array(x)


def _vec_np(v) -> np.ndarray:
    return np.stack([_np(v.x), _np(v.y), _np(v.z)], axis=-1)


def shadow_origin(mi, dr, mesh, si):
    """Shadow-ray origins on the smooth surface the shading normals describe.

    Interpolated normals make a coarse mesh look round, but shadow rays from the
    flat triangles still see the facets: the terminator comes out as a staircase.
    Hanika's fix ("Hacking the shadow terminator", Ray Tracing Gems II, 2021):
    move the hit point to the barycentric mean of its projections onto the
    vertices' tangent planes, where it lies below them, i.e.
    ``p' = p − Σ_i b_i min(0, (p − p_i)·n_i) n_i``.
    """
    f = mesh.face_indices(si.prim_index)
    pa, pb, pc = (mesh.vertex_position(f[k]) for k in range(3))
    na, nb, nc = (mesh.vertex_normal(f[k]) for k in range(3))
    v0, v1, v2 = pb - pa, pc - pa, si.p - pa
    d00, d01, d11 = dr.dot(v0, v0), dr.dot(v0, v1), dr.dot(v1, v1)
    d20, d21 = dr.dot(v2, v0), dr.dot(v2, v1)
    inv = dr.rcp(dr.maximum(d00 * d11 - d01 * d01, 1e-30))
    bv = (d11 * d20 - d01 * d21) * inv
    bw = (d00 * d21 - d01 * d20) * inv
    bu = 1 - bv - bw
    shift = (bu * dr.minimum(0.0, dr.dot(si.p - pa, na)) * na
             + bv * dr.minimum(0.0, dr.dot(si.p - pb, nb)) * nb
             + bw * dr.minimum(0.0, dr.dot(si.p - pc, nc)) * nc)
    return si.p - shift


def smooth_frame(mi, dr, mesh, si):
    """Replace Mitsuba's shading frame of ``si`` by the smooth one of
    :func:`stimuli.scenes.objects.shading_frame` (and re-express ``si.wi`` in it).

    Mitsuba's ``sh_frame.s`` is ∂p/∂u of the hit triangle, constant over it: where the
    chart's u direction turns from one triangle to the next (on the sphere towards the
    poles, everywhere on the bunny's conformal chart) the BTF's azimuths jump at every
    edge and an anisotropic material such as brushed ``alu`` shows each triangle as a
    facet.  The mesh's vertex tangents (attribute
    :data:`stimuli.scenes.objects.TANGENT_ATTRIBUTE`), interpolated and made orthogonal
    to the interpolated normal, are continuous across edges.  A mesh without that
    attribute keeps Mitsuba's frame.
    """
    if not mesh.has_attribute(objects.TANGENT_ATTRIBUTE):
        return si
    n = si.sh_frame.n
    c = mesh.eval_attribute_3(objects.TANGENT_ATTRIBUTE, si)
    s = mi.Vector3f(c[0], c[1], c[2])
    s = s - n * dr.dot(n, s)
    ok = dr.squared_norm(s) > 1e-12
    s = dr.select(ok, dr.normalize(s), si.sh_frame.s)
    wi_world = si.to_world(si.wi)
    si.sh_frame = mi.Frame3f(s, dr.cross(n, s), n)
    si.wi = si.to_local(wi_world)
    return si


def ground_shadow(mi, dr, scene, origins: np.ndarray, dirs: np.ndarray, floor_y: float,
                  lights: Lights) -> np.ndarray:
    """Shadow of the object on the ground, as a factor on the background radiance (RGB).

    A shadow catcher: the ground is the plane ``y = floor_y`` under an object that stands on
    it (the tablecloth's floor), seen only through what it does to the environment behind:
    where a background ray meets the plane at ``q``, the factor is the share of the
    irradiance the lights above the plane give ``q`` that the object does not block,
    ``Σ_l E_l max(0, d_l·y) vis_l(q) / Σ_l E_l max(0, d_l·y)`` per channel.  So the
    ground looks like the environment's own (factor 1) away from the object and darkens
    in its shadow and at its foot, which is what shows that it stands there.  Rays that do
    not reach the plane, and the point light (no environment), keep factor 1.

    Parameters
    ----------
    origins, dirs : (n, 3) arrays
        The background samples' camera rays.
    floor_y : float
    lights : Lights
        Directional lights (the environment's median cut).
    """
    n = len(origins)
    f = np.ones((n, 3))
    down = dirs[:, 1] < -1e-9
    if lights.kind != "directional" or not down.any():
        return f
    t = (floor_y - origins[down, 1]) / dirs[down, 1]
    on = np.flatnonzero(down)[t > 0]
    q = origins[on] + ((floor_y - origins[on, 1]) / dirs[on, 1])[:, None] * dirs[on]
    q[:, 1] = floor_y + 1e-4                     # just above the plane: no self-shadow
    radius = float(np.sqrt(3.0))                 # the object lies in [-1, 1]^3
    total = np.zeros(3)
    lit = np.zeros((len(on), 3))
    qo = mi.Point3f(*[upload(mi.Float, q[:, k]) for k in range(3)])
    for d, e in zip(lights.vectors, lights.values):
        w = e * max(0.0, float(d[1]))
        if not np.any(w > 0):
            continue
        total += w
        # only rays that pass the object's bounding sphere can be blocked
        tc = np.maximum(-(q @ d), 0.0)
        near = np.linalg.norm(q + tc[:, None] * d[None, :], axis=1) < radius
        blocked = np.zeros(len(on), bool)
        if near.any():
            ray = mi.Ray3f(qo, mi.Vector3f(*[float(c) for c in d]))
            blocked = np.array(scene.ray_test(ray, upload(mi.Bool, near, bool))).astype(bool) & near
        lit += np.where(blocked[:, None], 0.0, w[None, :])
    ok = total > 0
    f[np.ix_(on, np.flatnonzero(ok))] = lit[:, ok] / total[ok]
    return f


def compact_weights(W: np.ndarray, chunk: int = 1 << 17):
    """Keep, per sample, only the light directions with a nonzero weight.

    ``W`` (n, ni, 3) → ``(index (n, K) uint32, weight (n, K, 3) float32, K)``
    with K the largest count of nonzero directions over the samples (at least
    1); shorter rows are padded with index 0 and weight 0.  Under one point
    light K is 3, so the shading loop runs 3 iterations instead of ni.
    """
    n, ni, _ = W.shape
    nz = (W > 0).any(axis=2)
    K = max(1, int(nz.sum(axis=1).max(initial=0)))
    index = np.zeros((n, K), np.uint32)
    weight = np.zeros((n, K, 3), np.float32)
    for c0 in range(0, n, chunk):
        sl = slice(c0, min(n, c0 + chunk))
        # stable: the nonzero directions first, in index order
        order = np.argsort(~nz[sl], axis=1, kind="stable")[:, :K]
        index[sl] = order
        weight[sl] = np.take_along_axis(W[sl], order[..., None], axis=1)
    return index, weight, K


def trace(spec: SceneSpec, light_dirs, view_dirs, lights: Lights | None = None,
          projection: str = "equidistant", keep_raw: bool = False, scene=None) -> Geometry:
    """The geometry pass of ``spec`` for BTFs measured on ``light_dirs`` × ``view_dirs``.

    Parameters
    ----------
    spec : SceneSpec
    light_dirs, view_dirs : Directions
        The BTF's direction sets (all materials of one config share them).
    lights : Lights, optional
        Default :func:`stimuli.render.scene.lights_of` (``spec.n_lights`` lights).
    keep_raw : bool
        Also return per-sample frames and per-light data for the reference shading.
    """
    mi, dr = mitsuba()
    lights = lights if lights is not None else lights_of(spec)
    scene = scene if scene is not None else build(spec)
    sensor = scene.sensors()[0]
    mesh = scene.shapes()[0]
    H, W = spec.height, spec.width
    pos, pixel = sample_positions(spec)

    # Pass 1: which samples hit, and what the misses see.
    ray = _rays(mi, sensor, pos)
    si = scene.ray_intersect(ray)
    valid = _np(si.is_valid()).astype(bool)
    background = np.zeros((H * W, 3))
    env = scene.environment()
    if env is not None:
        le = env.eval(si, ~si.is_valid())
        le = np.stack([_np(le[k]) for k in range(3)], axis=-1)
        floor_y = mesh_of(spec.object, spec.uv_scale, spec.mesh_detail).info.get("floor_y")
        if floor_y is not None:          # an object standing on the ground: its shadow there
            miss = ~valid
            le[miss] *= ground_shadow(mi, dr, scene, _vec_np(ray.o)[miss], _vec_np(ray.d)[miss],
                                      float(floor_y), lights)
        for k in range(3):
            background[:, k] = np.bincount(pixel[~valid], weights=le[~valid, k], minlength=H * W)
    hits = np.bincount(pixel[valid], minlength=H * W)
    misses = np.bincount(pixel[~valid], minlength=H * W)
    del si, ray

    # Pass 2: the hits only, with their frames.
    hpos, hpix = pos[valid], pixel[valid]
    n = len(hpix)
    lt = DrTriangulation.of(light_dirs, projection)
    vt = DrTriangulation.of(view_dirs, projection)
    ni = len(light_dirs)
    wbuf = dr.zeros(mi.Float, max(1, n) * ni * 3)
    uv = np.zeros((n, 2), np.float32)
    vidx = np.zeros((n, 3), np.int64)
    vw = np.zeros((n, 3), np.float32)
    raw = ({"frame_s": [], "frame_t": [], "frame_n": [], "wo": [], "wi": [], "visible": [], "r2": []}
           if keep_raw else None)
    vectors = [tuple(map(float, v)) for v in lights.vectors]
    values = [tuple(map(float, e / math.pi)) for e in lights.values]
    for c0 in range(0, n, CHUNK):
        c1 = min(n, c0 + CHUNK)
        si = smooth_frame(mi, dr, mesh, scene.ray_intersect(_rays(mi, sensor, hpos[c0:c1])))
        dr.eval(si)
        uv[c0:c1] = np.stack([_np(si.uv.x), _np(si.uv.y)], axis=-1)
        wo = si.wi
        vi, w = vt.locate(wo)
        vidx[c0:c1] = np.stack([_np(x) for x in vi], axis=-1)
        vw[c0:c1] = np.stack([_np(x) for x in w], axis=-1)
        sample = dr.arange(mi.UInt32, c0, c1)
        origin = shadow_origin(mi, dr, mesh, si)
        dr.eval(origin)
        if keep_raw:
            raw["frame_s"].append(_vec_np(si.sh_frame.s))
            raw["frame_t"].append(_vec_np(si.sh_frame.t))
            raw["frame_n"].append(_vec_np(si.sh_frame.n))
            raw["wo"].append(_vec_np(wo))
            wis, vis, r2s = [], [], []
        for vec, val in zip(vectors, values):
            # Opaque: one compiled kernel for all lights, not one per light.
            vec_o = mi.Vector3f(*[dr.opaque(mi.Float, c) for c in vec])
            val_o = mi.Color3f(*[dr.opaque(mi.Float, c) for c in val])
            if lights.kind == "point":
                to = vec_o - si.p
                r2 = dr.squared_norm(to)
                d = to * dr.rsqrt(r2)
                e = val_o / r2
                shadow = si.spawn_ray_to(vec_o)
            else:
                d = vec_o
                e = val_o
                shadow = si.spawn_ray(d)
            shadow.o = origin + (shadow.o - si.p)       # keep Mitsuba's self-hit offset
            wi = si.to_local(d)
            up = wi.z > 0
            vis_l = up & ~scene.ray_test(shadow, up)
            li, lw = lt.locate(wi, vis_l)
            for k in range(3):
                on = vis_l & (lw[k] > 0)
                dr.scatter_add(wbuf, e * lw[k], sample * ni + li[k], on)
            dr.eval(wbuf)
            if keep_raw:
                wis.append(_vec_np(wi))
                vis.append(_np(vis_l).astype(bool))
                r2s.append(_np(r2) if lights.kind == "point" else np.ones(c1 - c0))
        if keep_raw:
            raw["wi"].append(np.stack(wis, axis=1))
            raw["visible"].append(np.stack(vis, axis=1))
            raw["r2"].append(np.stack(r2s, axis=1))
    if keep_raw:
        raw = {k: (np.concatenate(v) if v else np.zeros((0,))) for k, v in raw.items()}
    light_index, light_weight, K = compact_weights(np.array(wbuf, dtype=np.float32)[: n * ni * 3]
                                                   .reshape(n, ni, 3))
    del wbuf
    return Geometry(spec=spec, lights=lights, pixel=hpix.astype(np.int64), uv=uv, view_index=vidx,
                    view_weight=vw, light_index=upload(mi.UInt32, light_index, np.uint32),
                    light_weight=upload(mi.Float, light_weight), K=K, hits=hits.reshape(H, W),
                    background=background.reshape(H, W, 3), misses=misses.reshape(H, W), ni=ni, raw=raw)
