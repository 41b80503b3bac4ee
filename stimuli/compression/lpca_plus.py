"""LPCA and LPCA+ compression of a BTF (Filip et al. 2008, Section 9.1, Table 4).

* **LPCA**: the local PCA of Müller et al. 2003 (:mod:`stimuli.compression.lpca`) on every
  texel's apparent BRDF over all ``ni·nv`` images (RGB), eigen-BRDF
  representation (eq. 6).
* **LPCA+**: the same on the ``k`` preserved images of a substitution index I
  only; every substituted image is restored through I (eq. 2), so the index is
  part of what is stored.

Storage, both ways (docs/architecture.md, "Storage accounting"):

* the paper's formula ``M·N + 3·r·k·(1+4c)`` bytes (one index byte per texel;
  per cluster a mean of 3k one-byte values and c eigenvectors of 3k float32).
  It leaves out the per-texel weights; with it, LPCA gives the paper's 1:48 for
  100×100 texels, k = 6561, r = 5, c = 10.  The paper's LPCA+ ratios in
  Table 4 only come out with ``4·c·M·N`` bytes of weights added (and agree
  within about 1 % once a 2-byte substitution index is added too), so the
  paper's LPCA and LPCA+ columns cannot both follow from one accounting;
* actual bytes: cluster labels (1 byte), weights (float32 or float16), means
  and eigenvectors (float32), and for LPCA+ the substitution index at the
  smallest signed integer type that holds it (int16 for 6561 images).

Ratios are against the raw data as the paper counts it, 8-bit RGB:
``3·M·N·ni·nv`` bytes.  The model's eigenvectors do not shrink with the
texel count, so at the project's 64×64 texels the same formula gives LPCA
1:20, not 1:48 (raw 80.6 MB against 4.04 MB of model).

ΔE is CIE 1976 ΔE*ab of the reconstructed against the full BTF, per texel and
image, computed one view at a time (so the full reconstruction is never held);
the 95th percentile comes from a histogram of bin width :data:`DE_BIN`.
Reconstructed values below 0 are clipped (no reflectance is negative; a
renderer would clamp them too).
"""
from __future__ import annotations

import time
import tracemalloc
from dataclasses import dataclass, field

import numpy as np

from stimuli.materials.btf import BTF
from stimuli.colour import linear_to_lab
from stimuli.compression.lpca import LPCAModel, lpca_fit
from stimuli.reduction.reconstruction import checked_index

#: Histogram bin width (ΔE units) of the streaming percentile, and its range.
DE_BIN = 1.0 / 256
DE_MAX = 256.0


def index_dtype(n_images: int):
    """Smallest signed integer type holding -1 … n_images-1."""
    for t in (np.int8, np.int16, np.int32):
        if n_images - 1 <= np.iinfo(t).max:
            return t
    return np.int64


def raw_bytes(btf: BTF) -> int:
    """The uncompressed BTF as the paper counts it: 8-bit RGB, ``3·M·N·ni·nv``."""
    H, W = btf.shape_xy
    return 3 * H * W * btf.n_images


def paper_storage(n_texels: int, r: int, k: int, c: int) -> int:
    """``M·N + 3·r·k·(1 + 4c)`` bytes (Section 9.1); k = images compressed."""
    return int(n_texels + 3 * r * k * (1 + 4 * c))


def data_matrix(btf: BTF, images=None) -> np.ndarray:
    """Apparent BRDFs as rows: ``(H·W, 3·k)`` float32, column ``3p + ch`` = kept image p, channel ch.

    ``images`` lists the flat indices ``m = v*ni + i`` to keep (all by default).
    """
    H, W = btf.shape_xy
    flat = btf.flat_images()
    idx = np.arange(btf.n_images) if images is None else np.asarray(images, dtype=np.int64)
    X = np.empty((H * W, idx.size, 3), dtype=np.float32)
    step = 256  # bounded temporaries with a memmapped source
    for s in range(0, idx.size, step):
        blk = np.asarray(flat[idx[s:s + step]], dtype=np.float32)  # (b, H, W, 3)
        X[:, s:s + blk.shape[0]] = blk.reshape(blk.shape[0], H * W, 3).transpose(1, 0, 2)
    return X.reshape(H * W, idx.size * 3)


@dataclass
class CompressionResult:
    """One compressed BTF (LPCA, or LPCA+ when ``index`` is given)."""

    method: str
    model: LPCAModel
    shape: tuple            # (nv, ni, H, W)
    kept: np.ndarray        # flat indices of the compressed images (all for LPCA)
    index: np.ndarray | None
    seconds: float
    peak_bytes: int
    raw_bytes: int
    storage: dict = field(default_factory=dict)
    paper_bytes: int = 0

    @property
    def k(self) -> int:
        return int(self.kept.size)

    @property
    def ratio_paper(self) -> float:
        """Raw / the paper's formula (the ``1:x`` of Section 9.1)."""
        return self.raw_bytes / self.paper_bytes

    @property
    def ratio_paper_weights(self) -> float:
        """Raw / (formula + 4·c·M·N bytes of weights): the accounting Table 4's LPCA+ matches."""
        return self.raw_bytes / (self.paper_bytes + 4 * self.model.c * self.model.n)

    @property
    def ratio_bytes(self) -> float:
        """Raw / every stored byte."""
        return self.raw_bytes / self.storage["total"]

    def _column_of(self) -> np.ndarray:
        """For every flat image m, its position among the kept images (after eq. 2)."""
        nv, ni = self.shape[:2]
        pos = np.full(nv * ni, -1, np.int64)
        pos[self.kept] = np.arange(self.kept.size)
        src = np.arange(nv * ni) if self.index is None else np.where(self.index < 0, np.arange(nv * ni),
                                                                     self.index)
        col = pos[src]
        assert np.all(col >= 0)
        return col

    def reconstruct_view(self, v: int) -> np.ndarray:
        """All images of view v, ``(ni, H, W, 3)`` float32."""
        nv, ni, H, W = self.shape
        col = self._column_of()[v * ni:(v + 1) * ni]
        cols = (3 * col[:, None] + np.arange(3)).ravel()
        rec = self.model.reconstruct_cols(cols)  # (HW, ni*3)
        return rec.reshape(H, W, ni, 3).transpose(2, 0, 1, 3)

    def reconstruct_image(self, i: int, v: int) -> np.ndarray:
        """Image (i, v), ``(H, W, 3)`` float32 (through I for LPCA+)."""
        nv, ni, H, W = self.shape
        p = int(self._column_of()[v * ni + i])
        return self.model.reconstruct_image(p).reshape(H, W, 3)


def compress_btf(btf: BTF, r: int = 5, c: int = 10, index=None, max_iter: int = 50,
                 seed: int = 0, weight_dtype=np.float32) -> CompressionResult:
    """LPCA of a BTF (Müller et al. 2003), or LPCA+ on its preserved images (Section 9.1).

    Parameters
    ----------
    btf : BTF
    r, c : int
        Clusters and components per cluster (the paper: 5 and 10).
    index : ndarray (ni*nv,), optional
        Substitution index I (-1 = preserved).  Given, only the preserved images
        are compressed (LPCA+) and the rest are restored through I.
    max_iter, seed, weight_dtype
        Passed to :func:`stimuli.compression.lpca.lpca_fit`.

    Returns
    -------
    CompressionResult
        With the compression time and the tracemalloc peak (building the data
        matrix and the fit; the memory-mapped BTF itself is not counted).
    """
    if index is not None:
        index = checked_index(btf, np.asarray(index))
        kept = np.flatnonzero(index < 0)
    else:
        kept = np.arange(btf.n_images)
    was_tracing = tracemalloc.is_tracing()
    if not was_tracing:
        tracemalloc.start()
    tracemalloc.reset_peak()
    base = tracemalloc.get_traced_memory()[0]
    t0 = time.perf_counter()
    X = data_matrix(btf, kept)
    model = lpca_fit(X, r=r, c=c, max_iter=max_iter, seed=seed, weight_dtype=weight_dtype)
    del X
    seconds = time.perf_counter() - t0
    peak = tracemalloc.get_traced_memory()[1] - base
    if not was_tracing:
        tracemalloc.stop()
    return assemble(btf, model, index, seconds, int(peak))


def assemble(btf: BTF, model: LPCAModel, index=None, seconds: float = 0.0, peak_bytes: int = 0
             ) -> CompressionResult:
    """A :class:`CompressionResult` of a fitted model, with its storage counted both ways.

    ``index`` None: LPCA of all images; else LPCA+ of the images with ``index < 0``.
    """
    H, W = btf.shape_xy
    kept = np.arange(btf.n_images) if index is None else np.flatnonzero(np.asarray(index) < 0)
    if model.d != 3 * kept.size or model.n != H * W:
        raise ValueError(f"model of {model.n} rows x {model.d} dims does not fit {H * W} texels x "
                         f"{kept.size} images x 3")
    storage = dict(model.storage_bytes())
    if index is not None:
        storage["substitution_index"] = int(index.size * np.dtype(index_dtype(index.size)).itemsize)
        storage["total"] += storage["substitution_index"]
    return CompressionResult("LPCA+" if index is not None else "LPCA", model, (btf.nv, btf.ni, H, W), kept,
                             None if index is None else np.array(index), seconds, int(peak_bytes),
                             raw_bytes(btf), storage, paper_storage(H * W, model.r, kept.size, model.c))


def delta_e(btf: BTF, results, clip: bool = True) -> list[dict]:
    """ΔE*ab (CIE 1976) of each result against the full BTF: mean, p95, max.

    One pass over the views; the Lab of the full data is computed once per view
    for all results.
    """
    results = list(results)
    nbins = int(DE_MAX / DE_BIN)
    hists = [np.zeros(nbins + 1, np.int64) for _ in results]
    sums = [0.0] * len(results)
    maxs = [0.0] * len(results)
    count = 0
    for v in range(btf.nv):
        ref = linear_to_lab(np.asarray(btf.images[v], dtype=np.float32))
        count += ref.size // 3
        for j, res in enumerate(results):
            rec = res.reconstruct_view(v)
            if clip:
                np.maximum(rec, 0.0, out=rec)
            de = np.sqrt(np.sum((linear_to_lab(rec) - ref) ** 2, axis=-1)).ravel()
            sums[j] += float(de.sum())
            maxs[j] = max(maxs[j], float(de.max()))
            b = np.minimum((de / DE_BIN).astype(np.int64), nbins)
            hists[j] += np.bincount(b, minlength=nbins + 1)
    out = []
    for j in range(len(results)):
        cdf = np.cumsum(hists[j])
        b = int(np.searchsorted(cdf, 0.95 * count))
        p95 = maxs[j] if b >= nbins else (b + 1) * DE_BIN  # upper edge: conservative
        out.append({"mean": sums[j] / count, "p95": p95, "max": maxs[j]})
    return out


def result_row(res: CompressionResult, de: dict) -> dict:
    """The Table 4 numbers of one result (plus time, memory, bytes) as a flat dict."""
    return {"k": res.k, "seconds": res.seconds, "peak_MB": res.peak_bytes / 2**20,
            "iters": res.model.n_iter, "ratio_paper": res.ratio_paper,
            "ratio_paper_weights": res.ratio_paper_weights,
            "ratio_bytes": res.ratio_bytes, "bytes": res.storage["total"],
            "paper_bytes": res.paper_bytes, "dE_mean": de["mean"], "dE_p95": de["p95"]}


def side_by_side(a: dict, b: dict, extra_lines=()) -> tuple[str, dict]:
    """LPCA row ``a`` and LPCA+ row ``b`` (:func:`result_row`) as a table, plus their ratios."""
    ratio = {"time": a["seconds"] / b["seconds"] if b["seconds"] > 0 else float("nan"),
             "memory": a["peak_MB"] / b["peak_MB"] if b["peak_MB"] > 0 else float("nan"),
             "compression_bytes": b["ratio_bytes"] / a["ratio_bytes"]}
    lines = [f"{'':24s}{'LPCA':>14s}{'LPCA+':>14s}",
             f"{'images k':24s}{a['k']:14d}{b['k']:14d}",
             f"{'iterations':24s}{a['iters']:14d}{b['iters']:14d}",
             f"{'time [s]':24s}{a['seconds']:14.2f}{b['seconds']:14.2f}",
             f"{'peak memory [MB]':24s}{a['peak_MB']:14.1f}{b['peak_MB']:14.1f}",
             f"{'C.R. paper formula':24s}{'1:%.0f' % a['ratio_paper']:>14s}{'1:%.0f' % b['ratio_paper']:>14s}",
             f"{'C.R. formula+weights':24s}{'1:%.0f' % a['ratio_paper_weights']:>14s}"
             f"{'1:%.0f' % b['ratio_paper_weights']:>14s}",
             f"{'C.R. actual bytes':24s}{'1:%.0f' % a['ratio_bytes']:>14s}{'1:%.0f' % b['ratio_bytes']:>14s}",
             f"{'stored bytes':24s}{a['bytes']:14d}{b['bytes']:14d}",
             f"{'paper formula bytes':24s}{a['paper_bytes']:14d}{b['paper_bytes']:14d}",
             f"{'dE76 mean (BTF)':24s}{a['dE_mean']:14.2f}{b['dE_mean']:14.2f}",
             f"{'dE76 p95 (BTF)':24s}{a['dE_p95']:14.2f}{b['dE_p95']:14.2f}",
             *extra_lines,
             f"LPCA/LPCA+: time x{ratio['time']:.2f}, memory x{ratio['memory']:.2f}, "
             f"LPCA+/LPCA compression (bytes) x{ratio['compression_bytes']:.2f}"]
    return "\n".join(lines), ratio


def compare(btf: BTF, index, r: int = 5, c: int = 10, seed: int = 0, weight_dtype=np.float32,
            max_iter: int = 50):
    """LPCA and LPCA+ side by side (Table 4 columns plus time and memory).

    Returns
    -------
    (text, rows) : str, dict
        A table and the numbers behind it (``rows["LPCA"]``, ``rows["LPCA+"]``, ``rows["ratio"]``).
    """
    full = compress_btf(btf, r, c, None, max_iter, seed, weight_dtype)
    plus = compress_btf(btf, r, c, index, max_iter, seed, weight_dtype)
    des = delta_e(btf, [full, plus])
    rows = {res.method: result_row(res, de) for res, de in zip((full, plus), des)}
    text, rows["ratio"] = side_by_side(rows["LPCA"], rows["LPCA+"])
    return text, rows
