"""Synthetic BTFs: Mitsuba ray casting of periodic micro-geometry.

Real BTF databases cannot be downloaded here, so the project's default
materials are made by tracing rays against a periodic height field with a
spatially varying microfacet BRDF (shadowing, masking and parallax included),
rectified onto the texture plane: the value of texel ``(x, y)`` under light
``i`` and view ``v`` is the apparent reflectance ``π L_o / E⊥`` of the surface
seen along ``-v`` through the mean-plane point ``(x, y, 0)``, lit from ``i``
(docs/architecture.md, "Synthetic materials").

Public API::

    from stimuli.synth import synthesize, RECIPES, PAPER_SET, VALIDATION_SET
    btf = synthesize("corduroy", size=64)                 # all 81 x 81 directions
    btf = synthesize_surface(Surface.flat(albedo=1.0), size=8, lights=..., views=...)

Modules: :mod:`.heightfield` (pure numpy periodic height fields and maps),
:mod:`.recipes` (the named materials), :mod:`.trace` (Mitsuba; imported only
when something is synthesised, so ``import stimuli.materials.synth`` stays light).
"""
from __future__ import annotations

import dataclasses
import zlib

import numpy as np

from stimuli.materials.btf import BTF
from stimuli.materials.directions import Directions, ubo81
from stimuli.materials.synth.heightfield import Surface
from stimuli.materials.synth.recipes import PAPER_SET, RECIPES, VALIDATION_SET, Recipe
from stimuli.materials.synth import trace

__all__ = ["RECIPES", "PAPER_SET", "VALIDATION_SET", "Recipe", "Surface", "synthesize",
           "synthesize_surface", "recipe_surface", "get_recipe", "grid_resolution"]

#: Generator version, recorded in the provenance; bump when outputs change.
GENERATOR_VERSION = 1
#: Smallest height-field grid (points per tile side) whatever the texel count.
MIN_RESOLUTION = 128


def get_recipe(name: str) -> Recipe:
    """The recipe called ``name``; ``KeyError`` listing the known names otherwise."""
    try:
        return RECIPES[name]
    except (KeyError, TypeError):
        raise KeyError(f"unknown synthetic material {name!r}; known recipes: "
                       f"{', '.join(sorted(RECIPES))}") from None


def grid_resolution(size: int, supersample: int) -> int:
    """Height-field grid points per tile side: at least one per sub-texel ray and at
    least :data:`MIN_RESOLUTION`, so tiny BTFs still see the same geometry."""
    return max(MIN_RESOLUTION, int(size) * int(supersample))


def _rng(name: str, seed: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([int(seed), zlib.crc32(name.encode())]))


def recipe_surface(name: str, resolution: int = MIN_RESOLUTION, seed: int = 2008) -> Surface:
    """The micro-geometry and maps of recipe ``name`` on a ``resolution²`` grid."""
    return get_recipe(name).surface(int(resolution), _rng(name, seed))


def _directions(d: Directions | None) -> Directions:
    return ubo81() if d is None else d


def synthesize_surface(surface: Surface, size: int = 64, lights: Directions | None = None,
                       views: Directions | None = None, supersample: int = 2,
                       progress: bool = False, provenance: dict | None = None,
                       desc: str = "synth", out: np.ndarray | None = None) -> BTF:
    """Render the BTF of an explicit :class:`Surface` (for tests and custom materials).

    ``out``: optional preallocated float32 array ``(nv, ni, size, size, 3)`` (a memmap
    keeps large BTFs out of memory); the returned BTF wraps it.
    """
    lights, views = _directions(lights), _directions(views)
    info: dict = {}
    images = trace.render_btf(surface, int(size), lights, views, int(supersample), progress, desc,
                              info, out)
    prov = {"source": "synthetic", "generator": f"stimuli.materials.synth v{GENERATOR_VERSION}",
            "size": int(size), "supersample": int(supersample), "resolution": surface.n,
            "variant": trace.mitsuba()[0].variant(), "missed_rays": info["missed_rays"]}
    prov.update(provenance or {})
    return BTF(images, lights, views, prov)


def synthesize(name: str, size: int = 64, lights: Directions | None = None,
               views: Directions | None = None, supersample: int = 2, seed: int = 2008,
               progress: bool = False, out: np.ndarray | None = None) -> BTF:
    """The synthetic BTF of recipe ``name``: ``size × size`` texels, one periodic tile.

    Parameters
    ----------
    name : str
        A key of :data:`RECIPES` (``KeyError`` listing them otherwise).
    size : int
        Texels per side; the tile is the same at any size, sampled more finely.
    lights, views : Directions, optional
        Default: the 81-direction UBO sampling for both.
    supersample : int
        Rays per texel side, averaged (box filter).
    seed : int
        The result is deterministic for (name, size, supersample, directions, seed).
    progress : bool
        A tqdm bar over the views.
    out : ndarray, optional
        Preallocated float32 ``(nv, ni, size, size, 3)`` array to fill (e.g. a memmap).

    Cost: about ``(size·supersample)² · ni · nv`` shadow rays and shading
    evaluations; 64² texels, 81 × 81 directions, supersample 2 take ~10-20 s on two
    CPU cores (LLVM variant).  Memory: the output plus one view's lanes.
    """
    recipe = get_recipe(name)
    if int(size) < 1 or int(supersample) < 1:
        raise ValueError(f"size and supersample must be >= 1, got {size} and {supersample}")
    res = grid_resolution(size, supersample)
    surface = recipe.surface(res, _rng(name, seed))
    prov = {"recipe": name, "echoes": recipe.echoes, "seed": int(seed),
            "params": _jsonable(dataclasses.asdict(recipe))}
    return synthesize_surface(surface, size, lights, views, supersample, progress, prov, desc=name,
                              out=out)


def _jsonable(d):
    if isinstance(d, dict):
        return {k: _jsonable(v) for k, v in d.items()}
    if isinstance(d, (list, tuple)):
        return [_jsonable(v) for v in d]
    if isinstance(d, (np.floating, np.integer)):
        return d.item()
    return d
