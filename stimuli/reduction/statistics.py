"""BTF variance metrics σ1, σ2, σ3 and the per-channel CIE LAB variances (Section 4, Table 1).

On the luminance channel L* of CIE LAB (Filip et al. 2008, eq. 1):

* σ1 = Var_{x,y,i,v} L*(x, y, i, v)                 — total variance;
* σ2 = 1/(MN) Σ_{x,y} Var_{i,v} L*(x, y, i, v)       — mean variance of the per-texel
  apparent BRDFs (ni × nv images of one texel);
* σ3 = 1/(ni nv) Σ_{i,v} Var_{x,y} L*(x, y, i, v)    — mean spatial variance of the
  individual BTF images (the paper's winning metric).

All are population variances in L*² (docs/architecture.md, "Statistics units and the
sd/variance reading": the paper's values are printed as if they were standard
deviations; we report both).

:func:`btf_statistics` makes one streaming pass over chunks of images, never
holding more than one chunk in float64, and merges partial moments with Chan
et al.'s pairwise update, which is exact up to rounding and avoids the
catastrophic cancellation of the textbook ``E[x²] − E[x]²``.
:func:`btf_statistics_reference` is the plain float64 brute force.

References
----------
Chan, Golub and LeVeque (1983), "Algorithms for computing the sample variance:
analysis and recommendations", The American Statistician 37(3).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from stimuli import colour
from stimuli.progress import bar as progress_bar

#: Column order of the statistics table (Table 1 of the paper, variances first).
FIELDS = ("var_L", "var_a", "var_b", "sigma1", "sigma2", "sigma3")


@dataclass(frozen=True)
class BTFStatistics:
    """Table 1 of the paper for one material; every value a variance in (L*a*b*)²."""

    var_L: float
    var_a: float
    var_b: float
    sigma1: float
    sigma2: float
    sigma3: float

    def sd(self) -> dict:
        """The same quantities as standard deviations (L* units)."""
        return {k: float(np.sqrt(v)) for k, v in asdict(self).items()}

    def as_row(self) -> dict:
        row = {k: float(v) for k, v in asdict(self).items()}
        row.update({f"sd_{k}": v for k, v in self.sd().items()})
        return row


def _to_lab(chunk: np.ndarray) -> np.ndarray:
    """Linear float (or 8-bit sRGB) images → float64 L*a*b*, rejecting non-finite values."""
    if chunk.dtype == np.uint8:
        lin = colour.srgb_to_linear(chunk)
    else:
        lin = np.asarray(chunk, dtype=np.float64)
    return colour.linear_to_lab(lin)


@dataclass
class _Moments:
    """Count, mean and sum of squared deviations (M2), elementwise, for Chan's merge."""

    n: float = 0.0
    mean: np.ndarray | float = 0.0
    m2: np.ndarray | float = 0.0

    def merge(self, n_b, mean_b, m2_b):
        n = self.n + n_b
        delta = mean_b - self.mean
        self.mean = self.mean + delta * (n_b / n)
        self.m2 = self.m2 + m2_b + delta ** 2 * (self.n * n_b / n)
        self.n = n

    @property
    def var(self):
        return self.m2 / self.n


def btf_statistics(images: np.ndarray, chunk_images: int = 256, progress: bool = False,
                   label: str = "statistics") -> BTFStatistics:
    """σ1, σ2, σ3 and the L, a, b variances of a BTF in one streaming pass.

    Parameters
    ----------
    images : ndarray, shape (nv, ni, H, W, 3) or (n_images, H, W, 3)
        Linear RGB apparent reflectance (float16/32/64) or 8-bit sRGB (uint8).
        May be a memory map: only ``chunk_images`` images are read at a time.
    chunk_images : int
        Images per chunk; the float64 working set is about
        ``chunk_images * H * W * 3 * 8`` bytes, times a small constant.
    progress : bool
        Show a tqdm progress bar.

    Returns
    -------
    BTFStatistics

    Raises
    ------
    ValueError
        If an image holds NaN or infinity (the message gives its flat index).
    """
    flat = images.reshape((-1,) + images.shape[-3:])
    n_img, H, W, _ = flat.shape
    if n_img == 0 or H * W == 0:
        raise ValueError("statistics of an empty BTF are undefined")
    total = _Moments()                                       # σ1 and channel variances
    texel = _Moments(mean=np.zeros((H, W)), m2=np.zeros((H, W)))  # σ2: per texel over images
    sum_spatial_var = 0.0                                    # σ3

    starts = range(0, n_img, chunk_images)
    if progress:
        starts = progress_bar(starts, desc=label, unit="chunk", leave=False)
    for s in starts:
        lab = _to_lab(flat[s:s + chunk_images])              # (c, H, W, 3) float64
        if not np.all(np.isfinite(lab)):
            bad = s + int(np.flatnonzero(~np.isfinite(lab).reshape(len(lab), -1).all(1))[0])
            raise ValueError(f"image m={bad} contains NaN or infinite values")
        c = lab.shape[0]
        pix = lab.reshape(-1, 3)
        mean_c = pix.mean(axis=0)
        total.merge(pix.shape[0], mean_c, ((pix - mean_c) ** 2).sum(axis=0))

        L = lab[..., 0]
        mean_t = L.mean(axis=0)
        texel.merge(c, mean_t, ((L - mean_t) ** 2).sum(axis=0))
        sum_spatial_var += L.reshape(c, -1).var(axis=1).sum()

    var_lab = total.var
    return BTFStatistics(var_L=float(var_lab[0]), var_a=float(var_lab[1]), var_b=float(var_lab[2]),
                         sigma1=float(var_lab[0]), sigma2=float(texel.var.mean()),
                         sigma3=float(sum_spatial_var / n_img))


def btf_statistics_reference(images: np.ndarray) -> BTFStatistics:
    """Float64 brute force of :func:`btf_statistics`: the whole BTF in memory, ``np.var``."""
    flat = images.reshape((-1,) + images.shape[-3:])
    lab = _to_lab(flat)
    L = lab[..., 0]
    v = lab.reshape(-1, 3).var(axis=0)
    return BTFStatistics(var_L=float(v[0]), var_a=float(v[1]), var_b=float(v[2]),
                         sigma1=float(L.var()), sigma2=float(L.var(axis=0).mean()),
                         sigma3=float(L.reshape(L.shape[0], -1).var(axis=1).mean()))
