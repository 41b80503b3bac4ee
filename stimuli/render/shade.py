"""Deferred shading: one material × ε on a traced :class:`~stimuli.render.geometry.Geometry`.

For each hit sample (Clarifications, "Absolute scale", with the light weights
``W`` of :mod:`stimuli.render.geometry`)::

    L_o = Σ_a  W_a · Σ_{b=1..3} w_b · Σ_{t=1..4} w_t · BTF[I(a, v_b), texel_t]

a deterministic sum: ``a`` over the measured light directions with ``W_a ≠ 0``
(the geometry pass keeps only those, so lights below the horizon or in
shadow cost nothing), ``v_b`` the 3 view
directions of the triangle containing the view direction, ``texel_t`` the 4
bilinear texels, ``I`` the substitution index (eq. 2).  The pixel value is the
mean over its ``supersample²`` samples, the background filling the missing ones.

:func:`shade` is the drjit kernel (one symbolic loop over ``a``, compiled once
per texture size); :func:`shade_reference` is the plain
per-light numpy version through :func:`stimuli.materials.interp.btf_lookup`, which shares
none of its code (neither the drjit lookup nor the light weights) and is what
the tests compare it with.
"""
from __future__ import annotations

import math

import numpy as np

from stimuli.materials.interp import btf_lookup
from stimuli.variant import mitsuba, upload
from stimuli.render.drlookup import DrBTF, mip_level, texel_weights
from stimuli.render.geometry import Geometry


def _check(geom: Geometry, btf) -> None:
    if btf.ni != geom.ni:
        raise ValueError(f"the geometry was traced for {geom.ni} light directions, the BTF has {btf.ni}")


def shade_samples(geom: Geometry, drbtf: DrBTF):
    """Radiance of every hit sample, (n, 3) float64 (the drjit kernel)."""
    mi, dr = mitsuba()
    n = geom.n
    if n == 0:
        return np.zeros((0, 3))
    sample = dr.arange(mi.UInt32, n)
    u = upload(mi.Float, geom.uv[:, 0])
    v = upload(mi.Float, geom.uv[:, 1])
    texels, tw = texel_weights(u, v, drbtf.H, drbtf.W)
    vi = [upload(mi.UInt32, geom.view_index[:, b], np.uint32) for b in range(3)]
    vw = [upload(mi.Float, geom.view_weight[:, b]) for b in range(3)]
    wts = [[vw[b] * tw[t] for t in range(4)] for b in range(3)]
    K = geom.K
    dr.eval(texels, wts, vi)

    def cond(k, acc):
        return k < K

    def body(k, acc):
        slot = sample * K + k
        a = dr.gather(mi.UInt32, geom.light_index, slot)
        wa = dr.gather(mi.Color3f, geom.light_weight, slot)
        on = (wa.x > 0) | (wa.y > 0) | (wa.z > 0)
        if drbtf.light_group is not None:
            on &= dr.gather(mi.Bool, drbtf.light_group, a, on)
        for b in range(3):
            m = drbtf.image(a, vi[b], on & (vw[b] > 0))
            for t in range(4):
                acc += (wa * wts[b][t]) * drbtf.texel(m, texels[t], on & (vw[b] > 0))
        return k + 1, acc

    _, acc = dr.while_loop((dr.zeros(mi.UInt32, n), dr.zeros(mi.Color3f, n)), cond, body)
    return np.stack([np.array(acc[k], dtype=np.float64) for k in range(3)], axis=-1)


def to_image(geom: Geometry, samples: np.ndarray) -> np.ndarray:
    """Pixel means (height, width, 3) of per-sample radiance plus the background."""
    H, W = geom.spec.height, geom.spec.width
    img = geom.background.reshape(-1, 3).copy()
    for k in range(3):
        img[:, k] += np.bincount(geom.pixel, weights=samples[:, k], minlength=H * W)
    return (img / geom.spp).reshape(H, W, 3)


def object_mean(geom: Geometry, samples: np.ndarray) -> np.ndarray:
    """Per-pixel mean over the *hit* samples only (NaN where nothing hit), (H, W, 3):
    the object's own radiance, for the exposure."""
    H, W = geom.spec.height, geom.spec.width
    out = np.full((H * W, 3), np.nan)
    hits = geom.hits.reshape(-1)
    has = hits > 0
    for k in range(3):
        s = np.bincount(geom.pixel, weights=samples[:, k], minlength=H * W)
        out[has, k] = s[has] / hits[has]
    return out.reshape(H, W, 3)


#: How the mip level is chosen (``[render] prefilter``): texels below half a sample
#: spacing (the default), or below half a pixel (:func:`stimuli.render.drlookup.mip_level`).
PREFILTER = ("sample", "pixel")


def auto_level(geom: Geometry, btf, prefilter: str = "sample") -> int:
    """The mip level of ``btf`` on the scene ``geom`` from its texel-to-pixel ratio."""
    if prefilter not in PREFILTER:
        raise ValueError(f"prefilter must be one of {PREFILTER}, got {prefilter!r}")
    per = geom.spec.supersample if prefilter == "sample" else 1
    return mip_level(geom.texels_per_pixel(btf.shape_xy), btf.shape_xy, per)


def prepare(geom: Geometry, btf, indices=(), level="auto", dtype=None, prefilter: str = "sample") -> DrBTF:
    """The upload of ``btf`` for the scene ``geom``: only the images it reads
    (:meth:`~stimuli.render.geometry.Geometry.needed_images`), under no index and under each
    of ``indices`` (so a reduced BTF uploads its k distinct images), at mip ``level``.

    ``level="auto"``: :func:`auto_level` (the scene's texel-to-pixel ratio,
    :meth:`~stimuli.render.geometry.Geometry.texels_per_pixel`, and
    :func:`~stimuli.render.drlookup.mip_level`: texels below half a sample spacing, or
    with ``prefilter="pixel"`` below half a pixel, are prefiltered).  ``dtype``: the
    upload type (default the BTF's own).
    """
    _check(geom, btf)
    if level == "auto":
        level = auto_level(geom, btf, prefilter)
    return DrBTF(btf, needed=geom.needed_images(btf.nv), indices=[I for I in indices if I is not None],
                 level=level, dtype=dtype)


def upload_bytes(geom: Geometry, btf, indices=(), level: int = 0, dtype=None) -> np.ndarray:
    """Bytes :func:`prepare` would upload per light direction (the distinct stored images
    that light's needed pairs map to, under no index and each of ``indices``), ``(ni,)``."""
    need = geom.needed_images(btf.nv).reshape(btf.nv, btf.ni)
    n = btf.ni * btf.nv
    src = [np.arange(n)] + [np.where(np.asarray(I) < 0, np.arange(n), I) for I in indices if I is not None]
    item = np.dtype(btf.images.dtype if dtype is None else dtype).itemsize
    per_image = (btf.shape_xy[0] >> level) * (btf.shape_xy[1] >> level) * 3 * item
    out = np.zeros(btf.ni)
    for a in range(btf.ni):
        v = np.flatnonzero(need[:, a])
        out[a] = np.unique(np.concatenate([s[v * btf.ni + a] for s in src])).size * per_image
    return out


def light_groups(per_light: np.ndarray, max_bytes: float) -> list[np.ndarray]:
    """Consecutive light directions in groups whose summed upload stays within
    ``max_bytes`` (a light above it alone is a group of its own)."""
    groups, cur, total = [], [], 0.0
    for a, b in enumerate(per_light):
        if cur and total + b > max_bytes:
            groups.append(np.array(cur))
            cur, total = [], 0.0
        cur.append(a)
        total += b
    if cur:
        groups.append(np.array(cur))
    return groups


def shade_in_groups(geom: Geometry, btf, index=None, max_bytes: float = 4e9, level="auto", dtype=None,
                    prefilter: str = "sample") -> tuple[np.ndarray, np.ndarray, int]:
    """:func:`shade` with an upload of at most about ``max_bytes`` at a time: the light
    directions are split into groups (:func:`light_groups`), each group's images are
    uploaded alone and its terms of eq. ``L_o = Σ_a W_a BTF(x, a, v)`` shaded, and the
    groups' sums are added.  The same image as one pass up to float32 rounding (the
    terms are summed in another order).  Returns ``(image, samples, groups)``."""
    _check(geom, btf)
    if level == "auto":
        level = auto_level(geom, btf, prefilter)
    groups = light_groups(upload_bytes(geom, btf, [index], level, dtype), max_bytes)
    need = geom.needed_images(btf.nv)
    samples = np.zeros((geom.n, 3))
    for g in groups:
        d = DrBTF(btf, needed=need, indices=[index], level=level, dtype=dtype, light_group=g)
        d.set_index(index)
        samples += shade_samples(geom, d)
        del d
    return to_image(geom, samples), samples, len(groups)


def shade(geom: Geometry, btf, index=None, drbtf: DrBTF | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Render ``btf`` (reduced by ``index``) on ``geom``.

    Returns ``(image, samples)``: the linear radiance image (height, width, 3)
    with the background in the missing samples, and the per-sample radiance.
    Pass a :class:`DrBTF` (:func:`prepare`) to reuse its uploaded images across ε (its
    index is set to ``index``); without one, the images the scene reads under
    ``index`` are uploaded at full resolution (the same image as uploading them all).
    """
    _check(geom, btf)
    if drbtf is None:
        drbtf = prepare(geom, btf, [index], level=0)
    drbtf.set_index(index)
    samples = shade_samples(geom, drbtf)
    return to_image(geom, samples), samples


def shade_reference(geom: Geometry, btf, index=None) -> np.ndarray:
    """The same image by the plain route: per sample, per light, numpy lookup.

    Needs ``geom.raw`` (:func:`~stimuli.render.geometry.trace` with
    ``keep_raw=True``).  Point lights use the sample's distance to the light.
    """
    _check(geom, btf)
    raw = geom.raw
    if raw is None:
        raise ValueError("shade_reference needs a geometry traced with keep_raw=True")
    n = geom.n
    samples = np.zeros((n, 3))
    lights = geom.lights
    for l in range(len(lights)):
        vis = raw["visible"][:, l]
        if not vis.any():
            continue
        wi = raw["wi"][vis, l]
        val = btf_lookup(btf, index, wi, raw["wo"][vis], geom.uv[vis, 0], geom.uv[vis, 1])
        if lights.kind == "point":
            # E = I / r²: r from the sample's world position, rebuilt from the frame
            e = lights.values[l] / raw["r2"][vis, l][:, None]
        else:
            e = lights.values[l]
        samples[vis] += val * e / math.pi
    return to_image(geom, samples), samples
