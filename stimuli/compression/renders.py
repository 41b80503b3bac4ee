"""Renders of the compression study (Filip et al. 2008, Section 9.1, Figures 13 and 14).

For every scene × material three images on one geometry pass, at the scene's one
exposure (from the full-data renders of all its materials, as for every stimulus:
:func:`stimuli.render.pipeline.exposure_of_scene`):

* ``full``      — the BTF itself;
* ``lpca``      — the LPCA reconstruction of all ni·nv images (Müller et al. 2003);
* ``lpca_plus`` — the LPCA+ reconstruction: the local PCA of the k preserved
  images, the others restored through the substitution index (eq. 2).

A reconstruction is rendered as a BTF of its own (the reconstructed images,
float32, negative values clipped to 0 like the ΔE of :mod:`stimuli.compression.lpca_plus`).
Each (scene, material) folder ends with ``render.json`` holding the key of each
image (renderer source, scene, BTF hash, and the compression's cache key), the
SHA-256 of each file, the shared exposure and the ΔE76 of the displayed images
(8-bit sRGB decoded to CIE LAB, D65) over the pixels fully covered by the
object: LPCA and LPCA+ against the full render, and LPCA+ against LPCA (the
pair the Figure 13 experiment shows).  A group whose keys and files match is
skipped without tracing or shading (see :mod:`stimuli.render.pipeline`).

:func:`manifest_rows` turns the groups into ``pair_kind = "compression"``
rows: reference = LPCA, test = LPCA+, because the paper's Figure 13 question
is whether LPCA+ (the greater compression) looks different from LPCA, the
baseline; the full-data render is kept beside them for Figure 14.
:func:`figure14` draws full / LPCA / LPCA+ side by side, one row per material.
"""
from __future__ import annotations

import json
import logging
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from stimuli.files import atomic_path, atomic_write_text, source_hash
from stimuli.materials.btf import BTF
from stimuli.render.pipeline import (RENDER_VERSION, Group, exposure_of_scene, key_hash, state_path,
                                     write_images, index_hash, render_code_hash, traced, up_to_date)
from stimuli.colour import srgb_to_linear
from stimuli.render.shade import shade
from stimuli.render.tonemap import displayed_delta_e, to_srgb8

log = logging.getLogger("stimuli.render")

#: Image names of a group, in drawing order, and their labels.
VERSIONS = ("full", "lpca", "lpca_plus")
LABELS = {"full": "original BTF", "lpca": "LPCA", "lpca_plus": "LPCA+"}


@dataclass
class CompressedMaterial:
    """One material with its two compressions, as the rendering needs it."""

    label: str
    btf_hash: str
    sigma: tuple              # σ1, σ2, σ3 (variances, L*²)
    eps: float
    index: np.ndarray         # substitution index of LPCA+
    n_images: int
    lpca: object              # stimuli.compression.lpca_plus.CompressionResult
    lpca_key: str             # its cache key (stimuli.compression.cache)
    plus: object
    plus_key: str
    directions_key: str

    @property
    def k(self) -> int:
        return int(np.count_nonzero(self.index < 0))


def reconstructed_btf(btf: BTF, res) -> BTF:
    """The reconstruction of ``res`` as a BTF on ``btf``'s directions (float32, clipped at 0)."""
    nv, ni = btf.nv, btf.ni
    H, W = btf.shape_xy
    imgs = np.empty((nv, ni, H, W, 3), np.float32)
    for v in range(nv):
        imgs[v] = np.maximum(res.reconstruct_view(v), 0.0)
    return BTF(imgs, btf.lights, btf.views, {"source": f"{res.method} reconstruction", "k": res.k,
                                             "r": res.model.r, "c": res.model.c})


def plan(cfg, specs, materials: list[CompressedMaterial], out: Path) -> list[Group]:
    """Every (scene, material) group with the key of each of its three images."""
    r = cfg.render
    look = (r.background, r.exposure_key, r.exposure_percentile, r.exr)
    # this module's own source too: a change here (e.g. to the ΔE kept in render.json) re-renders
    code = render_code_hash() + source_hash(__name__)
    together = key_hash(*sorted(m.btf_hash for m in materials))     # the scene's exposure
    groups = []
    for spec in specs:
        for m in materials:
            g = Group(spec, m, out / "stimuli" / spec.name / m.label)
            full = key_hash(RENDER_VERSION, code, spec.key(), m.btf_hash, "full", look, together)
            g.keys = {"full": full, "lpca": key_hash(full, "lpca", m.lpca_key),
                      "lpca_plus": key_hash(full, "lpca_plus", m.plus_key)}
            groups.append(g)
    return groups


def render_group(g: Group, geom, btf: BTF, cfg, writer: ThreadPoolExecutor, exposure: float,
                 full_img=None) -> dict:
    """Shade full / LPCA / LPCA+ of one material on one traced scene at the scene's ``exposure``
    (``full_img``: the full-data render, if already shaded)."""

    r = cfg.render
    m: CompressedMaterial = g.material
    g.folder.mkdir(parents=True, exist_ok=True)
    state = {"keys": g.keys, "scene": g.scene.name, "material": m.label, "sha256": {}, "eps": m.eps,
             "k": m.k, "index_hash": index_hash(m.index)}
    full_cover = geom.hits == geom.spp
    shown, futures = {}, []
    state["exposure"] = exposure
    for name in VERSIONS:
        if name == "full" and full_img is not None:
            img = full_img
        else:
            src = btf if name == "full" else reconstructed_btf(btf, m.lpca if name == "lpca" else m.plus)
            img, _ = shade(geom, src, None)
            del src
        if g.scene.illumination == "point" or g.scene.envmap is None:
            # the display grey, as the radiance the exposure maps onto it (as in pipeline.render_group)
            grey = float(srgb_to_linear(r.background)) / exposure
            img = img + (geom.misses / geom.spp)[..., None] * grey
        shown[name] = to_srgb8(img, exposure)
        futures.append(writer.submit(write_images, g, name, img, shown[name], r.exr))
    state["dE"] = {"LPCA": displayed_delta_e(shown["lpca"], shown["full"], full_cover),
                   "LPCA+": displayed_delta_e(shown["lpca_plus"], shown["full"], full_cover),
                   "LPCA+ vs LPCA": displayed_delta_e(shown["lpca_plus"], shown["lpca"], full_cover)}
    for f in futures:
        state["sha256"].update(f.result())
    atomic_write_text(state_path(g), json.dumps(state, indent=1, sort_keys=True))
    return state


def render_all(cfg, specs, materials: list[CompressedMaterial], out: Path, load_btf, bar=None) -> list[Group]:
    """Render every group that is not up to date (one geometry pass per scene); returns all groups.

    ``load_btf(material)`` returns the full BTF of a :class:`CompressedMaterial`.
    """
    groups = plan(cfg, specs, materials, out)
    todo = [g for g in groups if up_to_date(g, cfg.render.exr) is None]
    log.info("compress: %d of %d (scene, material) groups to render", len(todo), len(groups))
    if bar is not None:
        bar.update(len(groups) - len(todo))
    label = None if bar is None else (lambda spec: bar.set_postfix_str(f"{spec.name}: geometry"))
    todo_ids = {id(g) for g in todo}
    with ThreadPoolExecutor(max_workers=1) as writer:
        for spec in dict.fromkeys(g.scene for g in todo):
            # the scene's exposure needs every material's full-data render, also up-to-date ones
            sets = list(traced([g for g in groups if g.scene == spec], load_btf, label))
            exposure, fulls = exposure_of_scene(sets, load_btf, cfg, None if bar is None else bar.set_postfix_str)
            for geom, gs in sets:
                for g in gs:
                    if id(g) not in todo_ids:
                        continue
                    if bar is not None:
                        bar.set_postfix_str(f"{g.scene.name}: {g.material.label}")
                    render_group(g, geom, load_btf(g.material), cfg, writer, exposure, fulls.pop(g.folder))
                    if bar is not None:
                        bar.update(1)
            del sets, fulls
    return groups


def state_of(g: Group) -> dict:
    return json.loads(state_path(g).read_text())


def manifest_rows(groups: list[Group], out: Path, exr: bool) -> list[dict]:
    """One ``pair_kind = "compression"`` row per (scene, material): LPCA (reference) vs LPCA+ (test)."""
    rows = []
    for g in groups:
        st, m = state_of(g), g.material
        rel = g.folder.relative_to(out)
        rows.append({
            "stimulus_id": f"{g.scene.object}-{g.scene.illumination}-{m.label}-lpca-vs-lpcaplus",
            "pair_kind": "compression", "material": m.label, "object": g.scene.object,
            "illumination": g.scene.illumination, "eps": float(m.eps),
            "reference_png": str(rel / "lpca.png"), "test_png": str(rel / "lpca_plus.png"),
            "reference_exr": str(rel / "lpca.exr") if exr else "",
            "test_exr": str(rel / "lpca_plus.exr") if exr else "",
            "width": g.scene.width, "height": g.scene.height, "k": m.k, "n_images": m.n_images,
            "sigma1": m.sigma[0], "sigma2": m.sigma[1], "sigma3": m.sigma[2],
            "exposure": st["exposure"], "btf_hash": m.btf_hash, "index_hash": st["index_hash"],
            "scene_hash": g.scene.key(), "reference_sha256": st["sha256"]["lpca.png"],
            "test_sha256": st["sha256"]["lpca_plus.png"],
            "delta_e": st["dE"]["LPCA+ vs LPCA"]["mean"],
        })
    return rows


def figure14(groups: list[Group], path, thumb: int = 320) -> Path | None:
    """Full / LPCA / LPCA+ side by side, one row per material (the paper's Figure 14), as PNG.

    Each LPCA column is labelled with its compression ratio by the paper's
    formula and by actual bytes, and the displayed ΔE76 against the full render.
    """
    from PIL import Image, ImageDraw

    if not groups:
        return None
    pad, head, label_h = 4, 18, 30
    W = len(VERSIONS) * (thumb + pad) + pad
    Hh = head + len(groups) * (thumb + label_h + pad)
    sheet = Image.new("RGB", (W, Hh), (255, 255, 255))
    draw = ImageDraw.Draw(sheet)
    draw.text((pad, 3), f"{groups[0].scene.name}: original BTF | LPCA | LPCA+ (Figure 14)", fill=(0, 0, 0))
    for j, g in enumerate(groups):
        st, m = state_of(g), g.material
        y = head + j * (thumb + label_h + pad)
        for c, name in enumerate(VERSIONS):
            x = pad + c * (thumb + pad)
            with Image.open(g.folder / f"{name}.png") as im:
                sheet.paste(im.convert("RGB").resize((thumb, thumb), Image.Resampling.LANCZOS), (x, y))
            if name == "full":
                text = f"{m.label}: {LABELS[name]}\neps {m.eps:.3g}, k = {m.k} of {m.n_images}"
            else:
                res = m.lpca if name == "lpca" else m.plus
                de = st["dE"]["LPCA" if name == "lpca" else "LPCA+"]["mean"]
                text = (f"{LABELS[name]} c.r. 1:{res.ratio_paper:.0f} (formula), 1:{res.ratio_bytes:.0f} "
                        f"(bytes)\ndE76 vs original {de:.2f}")
            draw.text((x + 2, y + thumb + 2), text, fill=(0, 0, 0))
    with atomic_path(path) as tmp:
        sheet.save(tmp, format="PNG")
    return Path(path)
