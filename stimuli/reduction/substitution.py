"""The substitution index I of BTF subset selection (Filip et al. 2008, Table 2).

Given the similarity matrix A (:mod:`stimuli.reduction.similarity`), a luminance
threshold ε and a view-distance limit η, every image ``n`` that is closer than
ε to a *preserved* image ``m`` whose view lies within η of its own is replaced
by the closest such ``m``.  The project's canonical reading of Table 2
(docs/architecture.md, "Similarity and substitution")::

    I[:] = -1                              # flat, m = v*ni + i
    for i1 in 0 .. ni-1:                   # illumination outer,
        for v1 in 0 .. nv-1:               # view inner
            m = v1*ni + i1
            if I[m] != -1: continue        # only preserved images substitute
            for every n != m:
                if A[m,n] < eps and hemiDist(view(m), view(n)) < eta:
                    if I[n] == -1 or A[m,n] < A[I[n], n]:
                        I[n] = m

What follows from it, with A and hemiDist exactly symmetric (and what
:func:`check_index` verifies):

* targets stay preserved: every ``I[n] >= 0`` points to an image with
  ``I[I[n]] == -1`` (an image close to a preserved source was substituted at
  that source's turn, so it never acts as a source itself, and no later source
  is close to an earlier one);
* the preserved set is the greedy independent set in loop order: no two
  preserved images are neighbours (``A < ε`` and ``hemiDist < η``), and every
  substituted image has a preserved neighbour earlier in the loop order;
* ``I[n]`` is the preserved neighbour with the smallest ``A[m, n]``, the earliest
  in loop order among equals (the comparison is strict).

A skipped pair of the fast similarity kernel holds ``+inf`` and so is never
below ε.  ε = 0 substitutes nothing (``A < 0`` never holds), nor does η = 0.

:func:`substitution_index_reference` is the plain loop above; the numba
version :func:`substitution_index` produces the identical array (tests prove it
on many random and real-like inputs).  Both compare the float32 entries of A
with ε and η in float64, so neither rounds the thresholds.
"""
from __future__ import annotations

import numpy as np
from numba import njit, prange

from stimuli.materials.directions import Directions, hemi_dist_matrix
from stimuli.reduction.similarity import is_symmetric

INDEX_DTYPE = np.int32


def _hemi(views, nv: int) -> np.ndarray:
    """(nv, nv) hemiDist matrix from Directions, or a given matrix checked."""
    if isinstance(views, Directions):
        if len(views) != nv:
            raise ValueError(f"{len(views)} view directions given for nv = {nv}")
        return hemi_dist_matrix(views)
    hd = np.asarray(views, dtype=np.float64)
    if hd.shape != (nv, nv):
        raise ValueError(f"views must be Directions or an ({nv}, {nv}) hemiDist matrix, "
                         f"got shape {hd.shape}")
    return hd


def _check_A(A, ni: int, nv: int, check_symmetry: bool = True) -> np.ndarray:
    A = np.asarray(A)
    N = ni * nv
    if A.shape != (N, N):
        raise ValueError(f"A has shape {A.shape}, expected ({N}, {N}) for ni={ni}, nv={nv}")
    if check_symmetry and not is_symmetric(A):
        # Table 2's "targets stay preserved" rests on A(m, n) == A(n, m).
        raise ValueError("A is not exactly symmetric")
    return A


def substitution_index_reference(A, ni: int, nv: int, views, eps: float, eta: float) -> np.ndarray:
    """Table 2 as a plain Python loop (slow: use for small inputs and tests).

    Parameters
    ----------
    A : ndarray, shape (ni*nv, ni*nv)
        Similarity matrix, exactly symmetric; ``+inf`` for skipped pairs.
    ni, nv : int
        Light and view counts; image (i, v) has flat index ``m = v*ni + i``.
    views : Directions or ndarray
        The nv view directions, or their ``(nv, nv)`` hemiDist matrix.
    eps, eta : float
        Luminance threshold ε (L*) and view-distance limit η.

    Returns
    -------
    ndarray, shape (ni*nv,), int32
        ``-1`` where the image is preserved, else the flat index of its substitute.
    """
    A = _check_A(A, ni, nv)
    hd = _hemi(views, nv)
    eps = float(eps)
    eta = float(eta)
    N = ni * nv
    I = [-1] * N
    for i1 in range(ni):
        for v1 in range(nv):
            m = v1 * ni + i1
            if I[m] != -1:
                continue
            row = A[m]
            for n in range(N):
                if n == m:
                    continue
                v2 = n // ni
                if float(row[n]) < eps and float(hd[v1, v2]) < eta:
                    if I[n] == -1 or float(row[n]) < float(A[I[n], n]):
                        I[n] = m
    return np.asarray(I, dtype=INDEX_DTYPE)


@njit(cache=True, fastmath=False)
def _substitute(A, ni, nv, near, eps, I):
    """Table 2 for one ε.  ``near[v1, v2]`` is ``hemiDist(v1, v2) < η``.

    n runs view block by view block instead of in flat order: within one
    source's turn every n is updated independently of the others (and I[m]
    itself never changes), so the order of n does not matter.
    """
    for k in range(I.size):
        I[k] = -1
    for i1 in range(ni):
        for v1 in range(nv):
            m = v1 * ni + i1
            if I[m] != -1:
                continue
            for v2 in range(nv):
                if not near[v1, v2]:
                    continue
                base = v2 * ni
                for i2 in range(ni):
                    n = base + i2
                    a = A[m, n]
                    if a < eps and n != m:
                        j = I[n]
                        if j == -1 or a < A[j, n]:
                            I[n] = m


@njit(parallel=True, cache=True, fastmath=False)
def _substitute_many(A, ni, nv, near, eps_list, out):
    for e in prange(eps_list.size):
        _substitute(A, ni, nv, near, eps_list[e], out[e])


def substitution_indices(A, ni: int, nv: int, views, eps_list, eta: float,
                         check_symmetry: bool = True) -> np.ndarray:
    """Table 2 for several ε in one run over the same A (numba, parallel over ε).

    Returns
    -------
    ndarray, shape (len(eps_list), ni*nv), int32
        Row e is the index for ``eps_list[e]``; identical to
        :func:`substitution_index_reference` for each.
    """
    A = _check_A(A, ni, nv, check_symmetry)
    hd = _hemi(views, nv)
    eps_arr = np.asarray(np.atleast_1d(eps_list), dtype=np.float64)
    if eps_arr.ndim != 1 or np.isnan(eps_arr).any():
        raise ValueError(f"eps must be a list of numbers, got {eps_list!r}")
    near = hd < float(eta)
    out = np.empty((eps_arr.size, ni * nv), dtype=INDEX_DTYPE)
    if not A.flags.c_contiguous:
        A = np.ascontiguousarray(A)
    if eps_arr.size == 1:  # no thread launch for a single ε
        _substitute(A, int(ni), int(nv), near, eps_arr[0], out[0])
    else:
        _substitute_many(A, int(ni), int(nv), near, eps_arr, out)
    return out


def substitution_index(A, ni: int, nv: int, views, eps: float, eta: float,
                       check_symmetry: bool = True) -> np.ndarray:
    """Table 2 for one ε (numba); identical to :func:`substitution_index_reference`."""
    return substitution_indices(A, ni, nv, views, [eps], eta, check_symmetry)[0]


# --------------------------------------------------------------------------- nested option
#
# Table 2 runs from scratch for every ε, so the preserved set at one ε need not contain the
# one at the next: the reduction at a larger ε can keep other images, and its error can be
# smaller than at a smaller ε.  The nested option keeps the sets nested: at the smallest ε
# it is Table 2; at each larger ε Table 2's loop runs over the images preserved at the next
# smaller ε only, in the same order with the same rule, so that only they can stay
# preserved.  An image whose substitute of the previous ε is dropped may then have no
# preserved image within ε; its previous substitute (within the smaller ε, so within this
# one) is kept preserved for it and offered to the others as in Table 2.  Every substitute
# is preserved and satisfies A < ε and hemiDist < η; the preserved sets shrink with ε.

def nested_step_reference(A, ni: int, nv: int, views, eps: float, eta: float, previous) -> np.ndarray:
    """One step of the nested option as a plain loop (see the notes above).

    ``previous`` is the index at the next smaller ε; the result's preserved images are a
    subset of its preserved images.
    """
    A = _check_A(A, ni, nv)
    hd = _hemi(views, nv)
    eps, eta = float(eps), float(eta)
    prev = np.asarray(previous)
    N = ni * nv
    I = [-1] * N
    kept = [False] * N

    def offer(m):
        kept[m] = True
        I[m] = -1
        for n in range(N):
            if n == m or kept[n]:
                continue
            if float(A[m, n]) < eps and float(hd[m // ni, n // ni]) < eta:
                if I[n] == -1 or float(A[m, n]) < float(A[I[n], n]):
                    I[n] = m

    for i1 in range(ni):
        for v1 in range(nv):
            m = v1 * ni + i1
            if prev[m] == -1 and I[m] == -1:
                offer(m)
    for i1 in range(ni):
        for v1 in range(nv):
            n = v1 * ni + i1
            if I[n] == -1 and not kept[n]:
                offer(int(prev[n]))
    return np.asarray(I, dtype=INDEX_DTYPE)


@njit(cache=True, fastmath=False)
def _offer(A, ni, near, eps, m, I, kept):
    kept[m] = True
    I[m] = -1
    vm = m // ni
    for n in range(I.size):
        if n == m or kept[n]:
            continue
        if not near[vm, n // ni]:
            continue
        a = A[m, n]
        if a < eps:
            j = I[n]
            if j == -1 or a < A[j, n]:
                I[n] = m


@njit(cache=True, fastmath=False)
def _nested_step(A, ni, nv, near, eps, prev, I):
    """:func:`nested_step_reference` in numba (identical result)."""
    kept = np.zeros(I.size, dtype=np.bool_)
    for k in range(I.size):
        I[k] = -1
    for i1 in range(ni):
        for v1 in range(nv):
            m = v1 * ni + i1
            if prev[m] == -1 and I[m] == -1:
                _offer(A, ni, near, eps, m, I, kept)
    for i1 in range(ni):
        for v1 in range(nv):
            n = v1 * ni + i1
            if I[n] == -1 and not kept[n]:
                _offer(A, ni, near, eps, prev[n], I, kept)


def nested_indices(A, ni: int, nv: int, views, eps_list, eta: float,
                   check_symmetry: bool = True) -> np.ndarray:
    """The nested option for ascending ``eps_list`` (see the notes above).

    Returns
    -------
    ndarray, shape (len(eps_list), ni*nv), int32
        Row 0 is Table 2's index (:func:`substitution_index`) at the smallest ε; each
        further row's preserved images are a subset of the row before's.
    """
    A = _check_A(A, ni, nv, check_symmetry)
    eps_arr = np.asarray(np.atleast_1d(eps_list), dtype=np.float64)
    if eps_arr.ndim != 1 or np.isnan(eps_arr).any() or np.any(np.diff(eps_arr) < 0):
        raise ValueError(f"eps must be an ascending list of numbers, got {eps_list!r}")
    near = _hemi(views, nv) < float(eta)
    if not A.flags.c_contiguous:
        A = np.ascontiguousarray(A)
    out = np.empty((eps_arr.size, ni * nv), dtype=INDEX_DTYPE)
    out[0] = substitution_index(A, ni, nv, views, eps_arr[0], eta, check_symmetry=False)
    for e in range(1, eps_arr.size):
        _nested_step(A, int(ni), int(nv), near, eps_arr[e], out[e - 1], out[e])
    return out


def check_nested(indices, A, ni: int, nv: int, views, eps_list, eta: float, full: bool = True) -> None:
    """Raise ``AssertionError`` unless ``indices`` are a nested reduction of (A, ε, η):
    every row is a valid index (substitutes preserved, A < ε, hemiDist < η), the preserved
    sets are nested, and (with ``full``) row 0 is Table 2's index by the oracle of
    :func:`check_index`."""
    indices = np.asarray(indices)
    for e, (eps, I) in enumerate(zip(eps_list, indices)):
        check_index(I, A, ni, nv, views, eps, eta, full=full and e == 0)
        if e:
            assert not np.any((I < 0) & (indices[e - 1] >= 0)), \
                f"eps {eps:g} preserves an image that eps {eps_list[e - 1]:g} substitutes"


def preserved_count(I) -> int:
    """k(ε): the number of preserved images, ``I < 0`` (Figure 4)."""
    return int(np.count_nonzero(np.asarray(I) < 0))


def check_index(I, A, ni: int, nv: int, views, eps: float, eta: float, full: bool = True) -> None:
    """Raise ``AssertionError`` unless I is the substitution index of (A, ε, η).

    Always: valid range, no self-reference, every substituted image points to
    a preserved one ("targets stay preserved") with ``A < ε`` and
    ``hemiDist < η``.  With ``full`` also the characterisation of Table 2's
    result (module notes): preserved images are pairwise not neighbours, every
    substituted image has a preserved neighbour earlier in loop order, and its
    substitute is the nearest preserved neighbour, earliest among equals.
    Together these determine I uniquely, so ``full`` is an independent oracle.
    ``full`` builds N×N boolean temporaries.
    """
    I = np.asarray(I)
    A = np.asarray(A)
    hd = _hemi(views, nv)
    N = ni * nv
    eps = float(eps)
    eta = float(eta)
    assert I.shape == (N,), f"index has shape {I.shape}, expected ({N},)"
    assert np.all((I == -1) | ((I >= 0) & (I < N))), "index values outside -1 .. N-1"
    n_sub = np.flatnonzero(I >= 0)
    src = I[n_sub].astype(np.int64)
    assert np.all(src != n_sub), "an image substitutes itself"
    assert np.all(I[src] == -1), "a substituted image points to another substituted one"
    a = A[src, n_sub].astype(np.float64)
    assert np.all(a < eps), "a substitute differs by A >= eps"
    vv = n_sub // ni
    assert np.all(hd[src // ni, vv] < eta), "a substitute's view is hemiDist >= eta away"
    if not full:
        return
    view_of = np.arange(N) // ni
    # Loop order of Table 2: illumination outer, view inner.
    rank = (np.arange(N) % ni) * nv + view_of
    pres = np.flatnonzero(I == -1)
    nb = (A[np.ix_(pres, np.arange(N))].astype(np.float64) < eps) & \
         (hd[view_of[pres]][:, view_of] < eta)
    nb[np.arange(pres.size), pres] = False
    assert not nb[:, pres].any(), "two preserved images are neighbours"
    sub_nb = nb[:, n_sub]
    has_earlier = (sub_nb & (rank[pres][:, None] < rank[n_sub][None, :])).any(axis=0)
    assert np.all(has_earlier), "a substituted image has no preserved neighbour before it"
    vals = np.where(sub_nb, A[np.ix_(pres, n_sub)].astype(np.float64), np.inf)
    best = vals.min(axis=0) if pres.size else np.full(n_sub.size, np.inf)
    assert np.all(a == best), "a substitute is not the nearest preserved neighbour"
    key = np.where(vals == best[None, :], rank[pres][:, None], np.iinfo(np.int64).max)
    first = pres[np.argmin(key, axis=0)] if pres.size else src
    assert np.all(first == src), "among equally near substitutes, not the earliest in loop order"
