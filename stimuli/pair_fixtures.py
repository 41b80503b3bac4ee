"""Render-free stimulus pairs: a textured, shaded disc on a dark-grey ground, and controlled degradations.

For the tests and benchmarks of the computational observer and for checking its
calibration before the real renders exist.  Nothing here imports a renderer.
Images are display values in [0, 1] (a gamma-2.2 encoding of a linear
"rendering"), quantised to 8 bits by :func:`to_png_array` exactly as stimuli
are stored, so the background is one exact 8-bit colour and the object mask of
:mod:`stimuli.image_difference` finds the disc.

:func:`write_synthetic_manifest` writes PNG pairs and a ``manifest.csv`` in the
schema of :mod:`stimuli.manifest`: "materials" with their own texture contrast
and sensitivity to degradation, "objects" that differ in how much of the disc a
degradation reaches (all of it, a band, a small patch), ε levels whose
degradation grows with ε, and catch pairs (identical images, ε = 0).
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy import ndimage

from .atomic import atomic_path
from .colour import to_uint8
from .manifest import write_manifest

BACKGROUND = 0.2                    # display value of the ground (51/255, "dark grey")
GAMMA = 2.2


def band_noise(size: int, grain_px: float, seed: int) -> np.ndarray:
    """Gaussian-filtered white noise with unit standard deviation (a periodic texture stand-in)."""
    n = ndimage.gaussian_filter(np.random.default_rng(seed).standard_normal((size, size)), grain_px, mode="wrap")
    return (n - n.mean()) / n.std()


def _disc_coords(size: int, radius_frac: float = 0.4):
    c = (size - 1) / 2.0
    y, x = np.mgrid[0:size, 0:size].astype(np.float64)
    r = radius_frac * size
    u, v = (x - c) / r, (y - c) / r
    return u, v, u * u + v * v < 1.0


def render_disc(size: int = 64, *, seed: int = 0, contrast: float = 0.25, grain_px: float = 1.5,
                tint=(1.0, 0.85, 0.7), highlight=(-0.35, -0.35), highlight_sigma: float = 0.12,
                highlight_gain: float = 0.8, light=(-0.3, -0.4, 1.0), texture_offset=None,
                radius_frac: float = 0.4) -> np.ndarray:
    """A Lambert-shaded textured disc with a Gaussian highlight, ``(size, size, 3)`` display values in [0, 1].

    ``texture_offset`` (array ``(size, size)``, in texture-sd units) is added to the
    texture: the degradations below perturb the material that way.
    """
    u, v, inside = _disc_coords(size, radius_frac)
    w = np.sqrt(np.clip(1.0 - u * u - v * v, 0.0, None))
    l = np.asarray(light, float) / np.linalg.norm(light)
    shade = np.clip(u * l[0] + v * l[1] + w * l[2], 0.0, None)
    tex = band_noise(size, grain_px, seed)
    if texture_offset is not None:
        tex = tex + texture_offset
    albedo = 0.45 * np.exp(contrast * tex)[..., None] * np.asarray(tint, float)
    spec = highlight_gain * np.exp(-((u - highlight[0]) ** 2 + (v - highlight[1]) ** 2) / highlight_sigma ** 2)
    lin = albedo * (0.15 + 0.85 * shade)[..., None] + spec[..., None]
    disp = np.clip(lin, 0.0, 1.0) ** (1.0 / GAMMA)
    out = np.full((size, size, 3), BACKGROUND)
    out[inside] = disp[inside]
    return out


def to_png_array(img) -> np.ndarray:
    """Display values → the 8-bit image a PNG stores."""
    return to_uint8(img)


def add_noise(img, sigma: float, seed: int = 1) -> np.ndarray:
    """Gaussian noise of ``sigma`` (display units) on the object only (the ground stays exact)."""
    img = np.asarray(img, float)
    inside = np.any(to_png_array(img) != to_png_array(np.full(3, BACKGROUND)), axis=-1)
    n = np.random.default_rng(seed).standard_normal(img.shape)
    out = img.copy()
    out[inside] = np.clip(img[inside] + sigma * n[inside], 0.0, 1.0)
    return out


def blur(img, sigma_px: float) -> np.ndarray:
    """Gaussian blur of the object's appearance inside its silhouette (the ground stays exact)."""
    img = np.asarray(img, float)
    if sigma_px <= 0:
        return img.copy()
    inside = np.any(to_png_array(img) != to_png_array(np.full(3, BACKGROUND)), axis=-1)
    b = np.stack([ndimage.gaussian_filter(img[..., c], sigma_px, mode="nearest") for c in range(3)], -1)
    out = img.copy()
    out[inside] = b[inside]
    return out


# ----------------------------------------------------------------------------- a synthetic experiment


@dataclass(frozen=True)
class SynthMaterial:
    contrast: float         # texture contrast of the material
    sensitivity: float      # how strongly a unit of ε perturbs it
    tint: tuple = (1.0, 0.85, 0.7)
    grain_px: float = 1.5


#: Three stand-in materials spanning robust to fragile.
SYNTH_MATERIALS = {
    "rough": SynthMaterial(0.45, 0.3, (0.9, 0.9, 0.95), 1.2),
    "cloth": SynthMaterial(0.30, 0.8, (1.0, 0.8, 0.6), 2.0),
    "leather": SynthMaterial(0.15, 2.4, (0.8, 0.55, 0.4), 3.0),
}

#: Region of the disc a degradation reaches, as a function of (u, v) disc coordinates.
SYNTH_OBJECTS = {
    "sphere": lambda u, v: np.ones_like(u, bool),                 # everywhere
    "tablecloth": lambda u, v: np.abs(v - 0.2) < 0.25,            # a band
    "bunny": lambda u, v: (u - 0.2) ** 2 + (v + 0.1) ** 2 < 0.09,  # a small patch
}

#: Lighting variants: keyword arguments of :func:`render_disc`.
SYNTH_ILLUMINATIONS = {
    "point": dict(highlight_gain=0.8, light=(-0.3, -0.4, 1.0)),
    "grace": dict(highlight_gain=0.25, highlight_sigma=0.3, light=(0.2, -0.1, 1.0)),
}


def degradation(size: int, material: str, obj: str, eps: float, seed: int = 0,
                radius_frac: float = 0.4, eps_max: float = 18.0) -> np.ndarray:
    """The texture offset of a pair at ε: a fixed noise pattern, amplitude ∝ (ε/ε_max)^1.3, on the object's region."""
    m = SYNTH_MATERIALS[material]
    u, v, _ = _disc_coords(size, radius_frac)
    region = SYNTH_OBJECTS[obj](u, v)
    pattern = band_noise(size, m.grain_px, seed + 1000)
    return m.sensitivity * (eps / eps_max) ** 1.3 * pattern * region


def write_png(path: Path, img8: np.ndarray) -> str:
    """Write an 8-bit PNG atomically; its SHA-256 (as the manifest records it)."""
    from PIL import Image
    with atomic_path(path) as tmp:
        Image.fromarray(img8).save(tmp, format="PNG", optimize=False)
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def write_synthetic_manifest(out_dir, size: int = 64, eps=(3.0, 6.0, 9.0, 12.0, 15.0, 18.0),
                             materials=None, objects=None, illuminations=("point",), catch: bool = True,
                             seed: int = 0) -> Path:
    """PNG pairs and ``out_dir/manifest.csv`` for every material × object × illumination × ε (+ catch pairs)."""
    out_dir = Path(out_dir)
    materials = list(materials or SYNTH_MATERIALS)
    objects = list(objects or SYNTH_OBJECTS)
    rows = []
    for mat in materials:
        m = SYNTH_MATERIALS[mat]
        for ill in illuminations:
            look = SYNTH_ILLUMINATIONS[ill]
            kw = dict(seed=seed, contrast=m.contrast, grain_px=m.grain_px, tint=m.tint, **look)
            ref = to_png_array(render_disc(size, **kw))
            ref_rel = f"{mat}/{ill}/reference.png"
            ref_sha = write_png(out_dir / ref_rel, ref)
            for obj in objects:
                levels = ([0.0] if catch else []) + [float(e) for e in eps]
                for e in levels:
                    sid = f"{obj}-{ill}-{mat}-eps{e:04.1f}"
                    if e == 0.0:
                        test_rel, test_sha, kind = ref_rel, ref_sha, "identical"
                    else:
                        off = degradation(size, mat, obj, e, seed)
                        test_rel = f"{mat}/{ill}/{obj}_eps{e:04.1f}.png"
                        test_sha = write_png(out_dir / test_rel, to_png_array(render_disc(size, texture_offset=off, **kw)))
                        kind = "reduction"
                    rows.append(dict(stimulus_id=sid, pair_kind=kind, material=mat, object=obj, illumination=ill,
                                     eps=e, reference_png=ref_rel, test_png=test_rel, width=size, height=size,
                                     k=0, n_images=0, sigma1=0.0, sigma2=0.0, sigma3=0.0, exposure=1.0,
                                     btf_hash="synthetic", index_hash="", scene_hash=f"synthetic-{obj}-{ill}",
                                     reference_sha256=ref_sha, test_sha256=test_sha))
    return write_manifest(out_dir / "manifest.csv", rows)
