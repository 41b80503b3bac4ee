"""From linear radiance to the displayed stimulus: one exposure per scene, sRGB, 8 bits.

(docs/architecture.md, "Rendering"): *every image of a scene shares one exposure and tone
curve, taken from the full-data renders of all its materials; stimuli are stored as 8-bit
sRGB PNG for a gamma-2.2 display, and the linear render as EXR beside it.*

Why one exposure per scene: the environment seen behind the object is part of the
render, so an exposure chosen per material would show the observer another background
(and adapt them differently) with every material of a scene, a confound in a threshold
experiment.  With one exposure the background of a scene is the same radiance times the
same number in every stimulus, and a dark material looks dark beside a light one.

Exposure (:func:`scene_exposure`), from the full-data render of every material of the
scene, over the pixels entirely on the object:

* key: the materials' mean luminance Y (each material weighted alike) maps to ``key``;
* clamp: unless that pushes the ``percentile``-th percentile of some material's
  brightest channel above ``white``; then the smallest such exposure is taken, so no
  full-data render clips more than ``100 − percentile`` % of its object's pixels.

:func:`clipped_share` is the share of an image's object pixels with a channel that the
exposure pushes above ``white`` (what the 8-bit image cannot show); the renderer writes it
per stimulus and refuses a stimulus above ``[render] max_clipped``.

Tone curve: linear scale, clip to [0, 1], the sRGB transfer function, round to
8 bits (no dithering: the pair must differ only where the renders do).  The
point-light background is a fixed display grey; it is stored in the EXR as the
radiance that the exposure turns into that grey, so ``PNG = sRGB(exposure·EXR)``
holds for every pixel.
"""
from __future__ import annotations

import numpy as np

from stimuli.files import atomic_path
from stimuli.colour import linear_to_srgb, luminance_y, srgb_to_lab, srgb_to_linear

KEY = 0.30
WHITE = 1.0
PERCENTILE = 97.0


def scene_exposure(objects, key: float = KEY, white: float = WHITE,
                   percentile: float = PERCENTILE) -> float:
    """The exposure of a scene from the full-data renders of its materials (module docstring).

    Parameters
    ----------
    objects : sequence of (object_radiance, full_cover)
        Per material: (H, W, 3) mean radiance of the object's samples per pixel, and the
        (H, W) bool mask of the pixels entirely on the object.
    key, white, percentile : float

    Returns
    -------
    float
        1.0 when every object is black or absent (nothing to expose for).
    """
    means, clamps = [], []
    for radiance, cover in objects:
        x = np.asarray(radiance, np.float64)[np.asarray(cover, bool)]
        x = x[np.isfinite(x).all(axis=-1)]
        y = luminance_y(x)
        if y.size == 0 or not np.any(y > 0):
            continue
        means.append(float(y.mean()))
        top = float(np.percentile(x.max(axis=-1), percentile))
        if top > 0:
            clamps.append(white / top)
    if not means:
        return 1.0
    e = key / float(np.mean(means))
    return float(min([e] + clamps))


def exposure_of(object_radiance: np.ndarray, full_cover: np.ndarray, key: float = KEY,
                white: float = WHITE, percentile: float = PERCENTILE) -> float:
    """:func:`scene_exposure` of a scene with one material."""
    return scene_exposure([(object_radiance, full_cover)], key, white, percentile)


def clipped_share(linear: np.ndarray, exposure: float, full_cover: np.ndarray,
                  white: float = WHITE) -> float:
    """Share of the pixels in ``full_cover`` where ``exposure · linear`` exceeds ``white`` in
    some channel (0 when the mask is empty)."""
    cover = np.asarray(full_cover, bool)
    n = int(cover.sum())
    if n == 0:
        return 0.0
    over = (np.asarray(linear)[cover] * exposure > white).any(axis=-1)
    return float(over.sum() / n)


def displayed_lab(rgb8: np.ndarray) -> np.ndarray:
    """CIE LAB (D65) of 8-bit sRGB pixels, decoded as the display shows them."""
    return srgb_to_lab(np.asarray(rgb8, np.float64) / 255.0)


def displayed_delta_e(a8: np.ndarray, b8: np.ndarray, mask: np.ndarray) -> dict:
    """ΔE*ab (CIE 1976) of two 8-bit sRGB images over ``mask``: mean, p95, max (NaN when empty).

    The realised difference of a displayed pair, in ``stimuli``; the observers'
    S-CIELAB difference is the image observer's (``experiment``).
    """
    de = np.linalg.norm(displayed_lab(a8[mask]) - displayed_lab(b8[mask]), axis=-1)
    if de.size == 0:
        return {"mean": float("nan"), "p95": float("nan"), "max": float("nan")}
    return {"mean": float(de.mean()), "p95": float(np.percentile(de, 95)), "max": float(de.max())}


def add_grey_background(img: np.ndarray, miss_fraction: np.ndarray, grey_srgb: float,
                        exposure: float) -> np.ndarray:
    """Fill the uncovered part of each pixel with the display grey ``grey_srgb``,
    stored as the radiance that ``exposure`` maps onto it (module docstring)."""
    grey = float(srgb_to_linear(grey_srgb)) / exposure
    return img + np.asarray(miss_fraction)[..., None] * grey


def to_srgb8(linear: np.ndarray, exposure: float) -> np.ndarray:
    """``uint8`` sRGB of ``exposure · linear`` (clipped; NaN → 0)."""
    x = np.nan_to_num(np.asarray(linear, np.float64) * exposure, nan=0.0, posinf=1.0, neginf=0.0)
    s = linear_to_srgb(np.clip(x, 0.0, 1.0))
    return np.clip(np.rint(s * 255.0), 0, 255).astype(np.uint8)


def write_png(path, rgb8: np.ndarray):
    from PIL import Image
    with atomic_path(path) as tmp:
        Image.fromarray(np.ascontiguousarray(rgb8, np.uint8)).save(tmp, format="PNG")
    return path


def write_exr(path, linear: np.ndarray):
    import OpenEXR
    img = np.ascontiguousarray(linear, dtype=np.float32)
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    with atomic_path(path) as tmp:
        with OpenEXR.File(header, {"RGB": img}) as f:
            f.write(str(tmp))
    return path
