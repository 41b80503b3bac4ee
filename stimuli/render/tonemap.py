"""From linear radiance to the displayed stimulus: one exposure per pair, sRGB, 8 bits.

(docs/architecture.md, "Rendering"): *both images of a pair share one exposure and tone curve,
taken from the full-data render; stimuli are stored as 8-bit sRGB PNG for a
gamma-2.2 display, and the linear render as EXR beside it.*

Exposure (:func:`exposure_of`): the object's pixels of the full-data render
(those fully covered), luminance Y; the scale maps their mean to ``key`` unless
that would push the ``percentile``-th luminance above ``white``, in which case
that percentile maps to ``white``: matte materials sit at a comfortable mid
level, glossy ones keep most of their highlight below clipping.

Tone curve: linear scale, clip to [0, 1], the sRGB transfer function, round to
8 bits (no dithering: the pair must differ only where the renders do).  The
point-light background is a fixed display grey; it is stored in the EXR as the
radiance that the exposure turns into that grey, so ``PNG = sRGB(exposure·EXR)``
holds for every pixel.
"""
from __future__ import annotations

import numpy as np

from stimuli.files import atomic_path
from stimuli.colour import linear_to_srgb, luminance_y, srgb_to_linear

KEY = 0.30
WHITE = 1.0
PERCENTILE = 99.0


def exposure_of(object_radiance: np.ndarray, full_cover: np.ndarray, key: float = KEY,
                white: float = WHITE, percentile: float = PERCENTILE) -> float:
    """The exposure of a pair from its full-data render (see module docstring).

    ``object_radiance``: (H, W, 3) mean radiance of the object's samples per
    pixel; ``full_cover``: (H, W) bool, pixels entirely on the object.  Returns
    1.0 when the object is black or absent (nothing to expose for).
    """
    y = luminance_y(object_radiance[full_cover])
    y = y[np.isfinite(y)]
    if y.size == 0 or not np.any(y > 0):
        return 1.0
    mean = float(y.mean())
    top = float(np.percentile(y, percentile))
    e = key / mean
    if top * e > white:
        e = white / top
    return float(e)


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
