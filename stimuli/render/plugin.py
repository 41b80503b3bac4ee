"""A Mitsuba 3 BSDF plugin ``btf``: a measured (or synthetic) BTF on any surface.

The independent reference renderer of the project (docs/architecture.md, "Rendering") and
a way to use a BTF in any Mitsuba scene::

    from stimuli.render.plugin import register
    register()                                   # once, after choosing a variant
    bsdf = mi.load_dict({"type": "btf", "filename": "cache/materials/alu-64px-….btf",
                         "index": "out/quantize/alu/index_eps6.npy"})   # index optional

Lookup: :class:`stimuli.render.drlookup.DrBTF` (barycentric between the 3
measured directions around the light and around the view, bilinear between
texels, tile = one UV unit, through the substitution index of eq. 2).

Units (Clarifications, "Absolute scale"): a BTF value is π·L_o / E⊥ with the
cosine of the light direction included, so the BSDF Mitsuba wants (which also
includes that cosine) is ``BTF / π``.  ``sample`` draws cosine-weighted light
directions (the BTF has no closed-form lobe), so glossy materials under an
environment converge slowly; with delta lights only ``eval`` is used.

Frames: Mitsuba's ``si.sh_frame`` (s = ∂p/∂u made orthogonal to n, t = n × s) is
the BTF's tangent frame (s, t, n) of the Clarifications; ``si.wi`` is the view
direction and ``wo`` the light direction, both local.
"""
from __future__ import annotations

import math

import numpy as np

from stimuli.variant import mitsuba
from stimuli.render.drlookup import DrBTF
from stimuli.materials.btf import load

_registered = False


def make_class():
    mi, dr = mitsuba()

    class BTFBSDF(mi.BSDF):
        """``btf``: parameters ``filename`` (a ``.btf`` cache folder), ``index``
        (optional ``.npy`` substitution index), ``projection`` (default equidistant)."""

        def __init__(self, props):
            mi.BSDF.__init__(self, props)
            filename = props.get("filename", None) if hasattr(props, "get") else props["filename"]
            if filename is None:
                raise ValueError("the 'btf' BSDF needs a 'filename' (a .btf cache folder)")
            btf = load(str(filename))
            index = None
            if "index" in props:
                index = np.load(str(props["index"]))
            projection = str(props["projection"]) if "projection" in props else "equidistant"
            self.data = DrBTF(btf, index, projection)
            self.m_components = [mi.BSDFFlags.DiffuseReflection | mi.BSDFFlags.FrontSide
                                 | mi.BSDFFlags.SpatiallyVarying | mi.BSDFFlags.Anisotropic]
            self.m_flags = self.m_components[0]

        def _value(self, si, wo, active):
            active = active & (mi.Frame3f.cos_theta(si.wi) > 0) & (mi.Frame3f.cos_theta(wo) > 0)
            return self.data.eval(wo, si.wi, si.uv, active) * (1.0 / math.pi), active

        def eval(self, ctx, si, wo, active=True):
            value, on = self._value(si, wo, active)
            return dr.select(on, value, 0.0)

        def pdf(self, ctx, si, wo, active=True):
            on = active & (mi.Frame3f.cos_theta(si.wi) > 0)
            return dr.select(on, mi.warp.square_to_cosine_hemisphere_pdf(wo), 0.0)

        def eval_pdf(self, ctx, si, wo, active=True):
            return self.eval(ctx, si, wo, active), self.pdf(ctx, si, wo, active)

        def sample(self, ctx, si, sample1, sample2, active=True):
            wo = mi.warp.square_to_cosine_hemisphere(sample2)
            pdf = mi.warp.square_to_cosine_hemisphere_pdf(wo)
            value, on = self._value(si, wo, active)
            bs = dr.zeros(mi.BSDFSample3f)
            bs.wo = wo
            bs.pdf = dr.select(on, pdf, 0.0)
            bs.eta = 1.0
            bs.sampled_type = mi.UInt32(+mi.BSDFFlags.DiffuseReflection)
            bs.sampled_component = 0
            weight = dr.select(on & (pdf > 0), value / dr.maximum(pdf, 1e-12), 0.0)
            return bs, weight

        def traverse(self, callback):
            pass

        def to_string(self):
            return f"BTFBSDF[ni={self.data.ni}, nv={self.data.nv}, {self.data.H}x{self.data.W} texels]"

    return BTFBSDF


def register() -> None:
    """Register the ``btf`` BSDF with Mitsuba (for the current variant)."""
    global _registered
    mi, dr = mitsuba()
    key = mi.variant()
    if _registered == key:
        return
    cls = make_class()
    mi.register_bsdf("btf", lambda props: cls(props))
    _registered = key
