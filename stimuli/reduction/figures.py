"""Figures of the vector quantisation (Filip et al. 2008, Figures 4, 5 and 15).

* :func:`plot_k_vs_eps` — preserved images k against the luminance threshold ε,
  one line per material (Figure 4).
* :func:`plot_substitution_map` / :func:`plot_substitution_maps` — the index as
  an ``ni × nv`` grid, rows illumination, columns view, top-left the pole of
  both hemispheres; preserved black, substituted green (Figures 5 and 15).

matplotlib is imported only when a figure is drawn, through its object API
and the Agg canvas (no pyplot, no global backend switch), and every PNG is
written under a temporary name and renamed, so a figure on disk is complete.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from stimuli.files import atomic_path

#: Map colours: preserved, substituted (Figure 5: black and green).
PRESERVED_RGB = (0.0, 0.0, 0.0)
SUBSTITUTED_RGB = (0.0, 0.75, 0.0)


def new_figure(figsize):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    fig = Figure(figsize=figsize, dpi=100)
    FigureCanvasAgg(fig)
    return fig


def save_figure(fig, path) -> Path:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    return Path(path)


def map_image(index, ni: int, nv: int) -> np.ndarray:
    """The index as an RGB grid ``(ni, nv, 3)``: row = illumination, column = view."""
    index = np.asarray(index)
    if index.shape != (ni * nv,):
        raise ValueError(f"index has shape {index.shape}, expected ({ni * nv},)")
    sub = (index >= 0).reshape(nv, ni).T  # flat m = v*ni + i → [i, v]
    rgb = np.empty((ni, nv, 3))
    rgb[~sub] = PRESERVED_RGB
    rgb[sub] = SUBSTITUTED_RGB
    return rgb


def _draw_map(ax, index, ni, nv, title):
    ax.imshow(map_image(index, ni, nv), interpolation="nearest", origin="upper",
              extent=(-0.5, nv - 0.5, ni - 0.5, -0.5))
    ax.set_xlabel("view v")
    ax.set_ylabel("illumination i")
    if title:
        ax.set_title(title, fontsize=9)


def plot_substitution_map(index, ni: int, nv: int, path, title: str | None = None) -> Path:
    """One substitution map (Figure 15) as PNG; returns the path."""
    fig = new_figure((4.2, 4.2 * max(ni / nv, 0.3) + 0.6))
    ax = fig.add_subplot(1, 1, 1)
    k = int(np.count_nonzero(np.asarray(index) < 0))
    _draw_map(ax, index, ni, nv, title if title is not None else f"k = {k} of {ni * nv}")
    fig.tight_layout()
    return save_figure(fig, path)


def plot_substitution_maps(indices, eps_list, ni: int, nv: int, path,
                           title: str | None = None) -> Path:
    """Maps for several ε side by side (Figure 5, bottom row) as PNG."""
    indices = np.asarray(indices)
    n = len(eps_list)
    fig = new_figure((2.4 * n + 0.4, 2.4 * max(ni / nv, 0.3) + 0.9))
    for c, (e, I) in enumerate(zip(eps_list, indices)):
        ax = fig.add_subplot(1, n, c + 1)
        k = int(np.count_nonzero(I < 0))
        _draw_map(ax, I, ni, nv, f"ε = {float(e):g}\nk = {k}")
        if c:
            ax.set_ylabel("")
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return save_figure(fig, path)


def plot_k_vs_eps(curves, path, n_images: int | None = None, log: bool = False) -> Path:
    """Preserved images k against ε (Figure 4) as PNG.

    Parameters
    ----------
    curves : dict
        ``{material: (eps_list, k_list)}``; one line each.
    n_images : int, optional
        The full count (drawn as a dashed line; 6561 for the 81×81 sampling).
    log : bool
        Logarithmic k axis.
    """
    fig = new_figure((5.0, 3.6))
    ax = fig.add_subplot(1, 1, 1)
    for name, (eps, k) in curves.items():
        order = np.argsort(np.asarray(eps, dtype=float))
        ax.plot(np.asarray(eps, float)[order], np.asarray(k)[order], marker="o", ms=3, label=name)
    if n_images:
        ax.axhline(n_images, color="0.5", ls="--", lw=0.8)
    if log:
        ax.set_yscale("log")
    ax.set_xlabel("luminance threshold ε [L*]")
    ax.set_ylabel("preserved images k")
    ax.set_ylim(bottom=0 if not log else None)
    ax.grid(alpha=0.3)
    if curves:
        ax.legend(fontsize=8)
    fig.tight_layout()
    return save_figure(fig, path)
