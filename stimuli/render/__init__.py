"""Rendering of the stimuli (Section 6): scenes, the deferred renderer, the BSDF plugin.

* :mod:`stimuli.render.drlookup` — the BTF lookup (barycentric in directions,
  bilinear in space, through the substitution index of eq. 2) in drjit;
* :mod:`stimuli.render.plugin` — a Mitsuba BSDF plugin ``btf`` doing that lookup:
  the independent reference renderer, usable in any Mitsuba scene;
* :mod:`stimuli.render.scene` — objects × illuminations as Mitsuba scenes;
* :mod:`stimuli.render.geometry` — the geometry pass: per sub-pixel hit, uv,
  shading frame, view weights and per-light visibility folded into light weights;
* :mod:`stimuli.render.shade` — deferred shading of any material × ε from it;
* :mod:`stimuli.render.tonemap` — one exposure per pair, 8-bit sRGB PNG + linear EXR;
* :mod:`stimuli.render.pipeline` — ``make stimuli``: jobs, caching, manifest.

Only these modules import Mitsuba/drjit (lazily, through
:func:`stimuli.variant.mitsuba`, which picks the variant).
"""
