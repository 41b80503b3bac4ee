"""Where the perceptually important directions lie (Filip et al. 2008, Section 9.2, Figure 15).

Section 9.2 reads the substitution maps of the reduced BTFs (preserved (i, v)
pairs in black) as a perceptually optimal sampling of the material: "a
characteristic increase of sampling density in illumination directions
opposite to the viewing direction (diagonal stripes)", i.e. near the specular
reflection, for glossy samples, and "more uniform" sampling for rough ones.
This module turns that reading into numbers.

Definitions (tangent frame of docs/architecture.md, "Orientation": θ from the normal,
φ from s to t):

* the **specular angle** of (i, v) is the angle between the view direction and
  the light direction mirrored about the normal, ``r = (−lx, −ly, lz)``
  (0° at the mirror configuration);
* a pair is **near specular** when that angle is below ``near_deg`` (30° by
  default, a little wider than one step of the 15° θ rings in both
  directions);
* the **uniform expectation** is what a choice of k pairs uniformly at random
  among all ni·nv would give: the fraction of all pairs that are near specular;
* **enrichment** = (fraction of preserved pairs near specular) / (uniform
  expectation); 1 is uniform, above 1 concentrates on the highlight.  Its
  one-sided p-value is the hypergeometric tail: the chance that k pairs drawn
  without replacement contain at least as many near-specular ones;
* per θ ring of the view and of the light: the density of preserved pairs
  ``k_ring / n_ring`` and its ratio to the overall density ``k / N``.

The label is "specular" when enrichment ≥ :data:`SPECULAR_ENRICHMENT` and the
p-value < 0.01, else "uniform" — a summary of the numbers, not a replacement.

Pure numpy/scipy; figures in :func:`plot_sampling`.
"""
from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np

from stimuli.materials.directions import Directions
from stimuli.reduction.figures import map_image, new_figure, save_figure

#: Near-specular half-angle, degrees.
NEAR_DEG = 30.0
#: Enrichment at or above which (with p < 0.01) a material is called "specular".
SPECULAR_ENRICHMENT = 1.5


def specular_angle(lights: Directions, views: Directions) -> np.ndarray:
    """Angle in degrees between view v and mirrored light i, shape (ni, nv)."""
    lv = lights.vectors * np.array([-1.0, -1.0, 1.0])
    cos = np.clip(lv @ views.vectors.T, -1.0, 1.0)
    return np.degrees(np.arccos(cos))


def preserved_grid(index, ni: int, nv: int) -> np.ndarray:
    """Boolean (ni, nv): True where image (i, v) is preserved (flat m = v*ni + i, I < 0)."""
    index = np.asarray(index)
    if index.shape != (ni * nv,):
        raise ValueError(f"index has shape {index.shape}, expected ({ni * nv},)")
    return (index < 0).reshape(nv, ni).T


def _hypergeom_sf(hits: int, total: int, good: int, draws: int) -> float:
    """P(X ≥ hits) for X ~ Hypergeometric(total, good, draws)."""
    from scipy.stats import hypergeom
    return float(hypergeom.sf(hits - 1, total, good, draws))


def _rings(theta: np.ndarray, counts_preserved: np.ndarray, n_other: int, density: float) -> list[dict]:
    """Per θ ring: pairs with that direction in the ring (× every direction of the other
    axis), how many are preserved, the density and its ratio to the overall density."""
    out = []
    for t in np.unique(np.round(theta, 6)):
        sel = np.isclose(theta, t)
        n = int(sel.sum()) * n_other
        kk = int(counts_preserved[sel].sum())
        out.append({"theta": float(t), "n_pairs": n, "k_pairs": kk,
                    "density": kk / n if n else float("nan"),
                    "relative": (kk / n) / density if n and density > 0 else float("nan")})
    return out


def sampling_summary(index, lights: Directions, views: Directions, near_deg: float = NEAR_DEG) -> dict:
    """Where the preserved pairs of one index lie (see the module docstring).

    Returns a dict: ``k``, ``n_images``, ``near_deg``, ``near_preserved`` (count),
    ``frac_near_preserved``, ``frac_near_uniform``, ``enrichment``, ``p_value``,
    ``mean_angle_preserved``, ``mean_angle_all``, ``label``, and ``rings``:
    ``{"view": [...], "light": [...]}`` of per-θ-ring rows.
    """
    ni, nv = len(lights), len(views)
    keep = preserved_grid(index, ni, nv)
    ang = specular_angle(lights, views)
    near = ang < near_deg
    N, k = ni * nv, int(keep.sum())
    n_near = int(near.sum())
    hits = int((keep & near).sum())
    f_pres = hits / k if k else float("nan")
    f_uni = n_near / N
    enrich = f_pres / f_uni if f_uni > 0 and k else float("nan")
    p = _hypergeom_sf(hits, N, n_near, k) if k else float("nan")
    density = k / N
    label = "specular" if (np.isfinite(enrich) and enrich >= SPECULAR_ENRICHMENT and p < 0.01) else "uniform"
    return {
        "k": k, "n_images": N, "near_deg": float(near_deg), "near_preserved": hits,
        "frac_near_preserved": f_pres, "frac_near_uniform": f_uni, "enrichment": enrich,
        "p_value": p, "mean_angle_preserved": float(ang[keep].mean()) if k else float("nan"),
        "mean_angle_all": float(ang.mean()), "label": label,
        "rings": {"view": _rings(views.theta, keep.sum(axis=0), ni, density),
                  "light": _rings(lights.theta, keep.sum(axis=1), nv, density)},
    }


SUMMARY_FIELDS = ("material", "eps", "k", "n_images", "near_deg", "near_preserved", "frac_near_preserved",
                  "frac_near_uniform", "enrichment", "p_value", "mean_angle_preserved", "mean_angle_all",
                  "label")
RING_FIELDS = ("material", "eps", "axis", "theta", "n_pairs", "k_pairs", "density", "relative")


def _fmt(v):
    return f"{v:.6g}" if isinstance(v, float) else v


def summary_csv(summaries: dict, eps: dict) -> tuple[str, str]:
    """(per-material CSV text, per-ring CSV text) of ``{material: sampling_summary(...)}``."""
    a, b = io.StringIO(), io.StringIO()
    wa = csv.DictWriter(a, fieldnames=SUMMARY_FIELDS, lineterminator="\n")
    wb = csv.DictWriter(b, fieldnames=RING_FIELDS, lineterminator="\n")
    wa.writeheader()
    wb.writeheader()
    for name, s in summaries.items():
        wa.writerow({"material": name, "eps": _fmt(float(eps[name])),
                     **{f: _fmt(s[f]) for f in SUMMARY_FIELDS[2:]}})
        for axis in ("view", "light"):
            for r in s["rings"][axis]:
                wb.writerow({"material": name, "eps": _fmt(float(eps[name])), "axis": axis,
                             **{f: _fmt(r[f]) for f in RING_FIELDS[3:]}})
    return a.getvalue(), b.getvalue()


def format_summary(summaries: dict, eps: dict) -> str:
    """A plain-text table: one line per material."""
    lines = [f"{'material':16s}{'eps':>7s}{'k':>7s}{'near spec.':>12s}{'uniform':>9s}{'enrich.':>9s}"
             f"{'p':>10s}  label    preserved density by view ring (theta 0..75, relative)"]
    for name, s in summaries.items():
        rings = " ".join(f"{r['relative']:.2f}" for r in s["rings"]["view"])
        lines.append(f"{name:16s}{float(eps[name]):7.2f}{s['k']:7d}{s['frac_near_preserved']:12.3f}"
                     f"{s['frac_near_uniform']:9.3f}{s['enrichment']:9.2f}{s['p_value']:10.2g}  "
                     f"{s['label']:9s}{rings}")
    return "\n".join(lines)


def plot_sampling(indices: dict, summaries: dict, eps: dict, ni: int, nv: int, maps_png, summary_png):
    """Figure 15 (substitution maps of every material at its ε) and a summary figure.

    ``maps_png``: one map per material, rows illumination i, columns view v,
    preserved black.  ``summary_png``: left, preserved fraction near the
    specular direction against the uniform expectation per material; right,
    relative density of preserved pairs per θ ring of the view (solid) and of
    the light (dashed).
    """
    names = list(indices)
    n = len(names)
    cols = min(n, 4)
    rows = -(-n // cols)
    fig = new_figure((2.6 * cols + 0.3, 2.6 * rows * max(ni / nv, 0.3) + 0.6))
    for j, name in enumerate(names):
        ax = fig.add_subplot(rows, cols, j + 1)
        ax.imshow(map_image(indices[name], ni, nv), interpolation="nearest",
                  extent=(-0.5, nv - 0.5, ni - 0.5, -0.5))
        ax.set_title(f"{name}\nε = {float(eps[name]):.2g}, k = {summaries[name]['k']}", fontsize=8)
        ax.set_xlabel("view v" if j >= n - cols else "", fontsize=7)
        ax.set_ylabel("illumination i" if j % cols == 0 else "", fontsize=7)
        ax.tick_params(labelsize=6)
    fig.suptitle("Preserved (i, v) pairs (black) at each material's threshold (Figure 15)", fontsize=9)
    fig.tight_layout()
    save_figure(fig, maps_png)

    fig = new_figure((10.0, 3.8))
    ax = fig.add_subplot(1, 2, 1)
    x = np.arange(n)
    ax.bar(x - 0.2, [summaries[m]["frac_near_preserved"] for m in names], 0.4, label="preserved", color="0.15")
    ax.bar(x + 0.2, [summaries[m]["frac_near_uniform"] for m in names], 0.4, label="uniform choice",
           color="0.7")
    ax.set_xticks(x)
    ax.set_xticklabels(names, rotation=40, ha="right", fontsize=7)
    near = summaries[names[0]]["near_deg"] if names else NEAR_DEG
    ax.set_ylabel(f"fraction within {near:g}° of specular")
    ax.legend(fontsize=7)
    ax = fig.add_subplot(1, 2, 2)
    for j, m in enumerate(names):
        c = f"C{j % 10}"
        for axis, ls in (("view", "-"), ("light", "--")):
            r = summaries[m]["rings"][axis]
            ax.plot([q["theta"] for q in r], [q["relative"] for q in r], ls, color=c, marker="o", ms=2,
                    label=m if axis == "view" else None)
    ax.axhline(1.0, color="0.5", lw=0.8)
    ax.set_xlabel("θ of the ring [°] (solid: view, dashed: light)")
    ax.set_ylabel("preserved density / overall")
    ax.legend(fontsize=6, ncol=2)
    fig.tight_layout()
    save_figure(fig, summary_png)
    return Path(maps_png), Path(summary_png)
