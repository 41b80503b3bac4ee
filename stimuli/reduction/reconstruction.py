"""Reconstruction of a BTF from its preserved subset (Filip et al. 2008, eq. 2).

With the substitution index I of Table 2 (flat, ``m = v*ni + i``), image
(i_a, v_a) of the reduced BTF is

    BTF(i_a, v_a)                 if I(i_a, v_a) < 0        (preserved)
    BTF(I mod ni, I div ni)       otherwise                 (its substitute)

that is, ``i = I mod ni`` and ``v = (I − i) / ni``.  Because every substitute
is itself preserved (Table 2, "targets stay preserved"), one lookup suffices;
the functions below check that instead of following chains.

The realised difference of a reduction, what a given ε actually did to the data, is the
mean L* error of the reconstruction: ``mean |L*(BTF) − L*(reduced BTF)|`` over all images
and texels.  Since image n of the reduced BTF is image ``I[n]``, that is the mean over
images of ``A(I[n], n)`` (0 for a preserved one): :func:`lstar_errors` computes it from the
L* stack, :func:`lstar_error_reference` by reconstructing the BTF.
"""
from __future__ import annotations

import numpy as np

from stimuli.colour import linear_to_lstar
from stimuli.materials.btf import BTF, derived_provenance


def _source(index, i: int, v: int, ni: int, nv: int) -> tuple[int, int]:
    if not (0 <= i < ni and 0 <= v < nv):
        raise IndexError(f"image (i={i}, v={v}) is outside {ni} lights x {nv} views")
    s = int(index[v * ni + i])
    if s < 0:
        return i, v
    if s >= ni * nv:
        raise ValueError(f"substitution index {s} at (i={i}, v={v}) is outside 0..{ni * nv - 1}")
    return s % ni, s // ni


def checked_index(btf: BTF, index) -> np.ndarray:
    index = np.asarray(index)
    if index.shape != (btf.n_images,):
        raise ValueError(f"index has shape {index.shape}, expected ({btf.n_images},) "
                         f"for {btf.ni} lights x {btf.nv} views")
    sub = index[index >= 0]
    if sub.size and (sub.max() >= btf.n_images or np.any(index[sub] >= 0)):
        raise ValueError("index is not a substitution index: some substitute is itself "
                         "substituted or out of range")
    return index


def reconstruct_image(btf: BTF, index, i: int, v: int) -> np.ndarray:
    """Image (i, v) of the reduced BTF by eq. 2, shape ``(H, W, 3)``.

    Returns the stored image itself (a view, not a copy) where ``I < 0``, else
    the stored image of its substitute.
    """
    si, sv = _source(np.asarray(index), int(i), int(v), btf.ni, btf.nv)
    return btf.image(si, sv)


def reconstruct_btf(btf: BTF, index, out=None) -> BTF:
    """The whole reduced BTF by eq. 2: every image replaced by its substitute.

    Parameters
    ----------
    btf : BTF
        The full data.
    index : ndarray, shape (ni*nv,)
        Substitution index (``-1`` = preserved).
    out : ndarray, optional
        Array of the BTF's shape to fill (for example a memmap, since a full
        81×81×256×256 BTF is 5 GB); by default a new array of its dtype.

    Returns
    -------
    BTF
        Same directions; provenance records the source and the number of
        preserved images.
    """
    index = checked_index(btf, index)
    if out is None:
        out = np.empty(btf.images.shape, dtype=btf.images.dtype)
    elif out.shape != btf.images.shape:
        raise ValueError(f"out has shape {out.shape}, expected {btf.images.shape}")
    ni = btf.ni
    src = np.where(index < 0, np.arange(btf.n_images), index)
    for v in range(btf.nv):  # one view at a time keeps a memmapped source streaming
        s = src[v * ni:(v + 1) * ni]
        out[v] = btf.images[s // ni, s % ni]
    prov = dict(derived_provenance(btf.provenance),
                reconstructed={"preserved": int(np.count_nonzero(index < 0)),
                               "of": int(btf.n_images)})
    return BTF(out, btf.lights, btf.views, prov)


def lstar_errors(L: np.ndarray, indices, chunk: int = 256) -> np.ndarray:
    """Mean L* error of the reduced BTF (eq. 2) for each substitution index.

    Parameters
    ----------
    L : ndarray, shape (ni*nv, P)
        L* of every image (:func:`stimuli.reduction.similarity.lstar_stack`).
    indices : ndarray, shape (n, ni*nv) or (ni*nv,)
        Substitution indices (``-1`` = preserved).
    chunk : int
        Images differenced at a time (bounds the temporaries).

    Returns
    -------
    ndarray, shape (n,)
        ``mean over images and texels of |L*(full) − L*(reduced)|``, float64.
    """
    L = np.asarray(L)
    idx = np.atleast_2d(np.asarray(indices))
    N, P = L.shape
    if idx.shape[1] != N:
        raise ValueError(f"indices have {idx.shape[1]} entries, the L* stack has {N} images")
    out = np.zeros(idx.shape[0])
    for e, I in enumerate(idx):
        sub = np.flatnonzero(I >= 0)
        total = 0.0
        for a in range(0, sub.size, chunk):
            n = sub[a:a + chunk]
            d = np.abs(L[n].astype(np.float64) - L[I[n]].astype(np.float64))
            total += float(d.sum())
        out[e] = total / (N * P)
    return out


def lstar_error_reference(btf: BTF, index) -> float:
    """:func:`lstar_errors` the plain way: reconstruct the BTF and compare L* texel by texel."""
    reduced = reconstruct_btf(btf, index)
    a = linear_to_lstar(np.asarray(btf.images, np.float64))
    b = linear_to_lstar(np.asarray(reduced.images, np.float64))
    return float(np.abs(a - b).mean())
