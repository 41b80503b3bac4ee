"""The similarity matrix A of a BTF (Filip et al. 2008, Section 5).

``A(m, n)`` is the mean absolute CIE L* difference of BTF images m and n, over
all texels; images are addressed by the flat index ``m = v * ni + i`` of the
paper's Table 2.  For 6561 images of 256×256 texels that is 21.5 million pairs
of 65 536 texels each (1.4·10¹² absolute differences), so this module offers
three implementations that share one definition:

* :func:`similarity_bruteforce` — float64 throughout, for tests (small inputs).
* :func:`similarity_naive` — blocked NumPy broadcasting, the baseline of
  ``bench/similarity.py``; every one of the N² entries is computed.
* :func:`similarity_matrix` — the fast numba kernel.  It computes each pair
  once and stores it twice (A is exactly symmetric, which the substitution of
  Table 2 relies on), and skips pairs that the substitution can never use:

  1. pairs whose view directions fail ``hemi_dist < eta`` (Table 2, line 7),
     when ``eta`` is given;
  2. pairs whose *lower bound* is already ``>= eps_max + BOUND_MARGIN``, when
     ``eps_max`` is given.  The bound is the L1 distance of block means
     (weighted by block size) on a coarse-to-fine pyramid: by the triangle
     inequality ``Σ_B |B|·|mean_B(a) − mean_B(b)| ≤ Σ_t |a_t − b_t|``, so it
     never exceeds the full-resolution value.  The margin (1e-3 L*) absorbs
     float32 rounding of the bound, so a skipped pair is certain to satisfy
     ``A ≥ eps_max`` exactly.

Stored pairs and skipped pairs
------------------------------
Every pair the kernel evaluates holds its exact value (within 1e-4 L* of the
float64 brute force).  A skipped pair holds ``+inf`` in both triangles: "not
computed; certainly not below any ε ≤ eps_max, or its views are ≥ eta apart".
``+inf < ε`` is false for every finite ε, so the substitution treats a skipped
pair as "never below ε", which is exactly what it would have concluded from
the true value for any ``ε ≤ eps_max`` and ``η ≤ eta``
(:meth:`Similarity.covers` checks this before use).  The diagonal is 0.

Accuracy
--------
L* is computed in float64 and stored in float32 (error ≲ 1e-5 L*).  Sums run
in float32 over 128 independent lanes within chunks of at most 2048 texels
(≤ 16 terms per lane), are reduced pairwise, and the chunk sums are
accumulated in float64; a sequential float32 sum over 65 536 texels would
drift by ~1e-4 L*, this stays near 1e-6.

A float16 L* stack (half the memory, e.g. memory-mapped on disk for a real-scale BTF)
rounds each value by up to half a float16 step, 0.031 L* near 100; an entry of A,
which compares two rounded images, moves by up to 0.0625 (:func:`float16_margin`: the
stated bound, tested).  Entries are then within that of the float32 stack's, not within
1e-4, and the skip test adds the bound to its margin (``bound >= eps_max + 1e-3 +
0.0625``), so a skipped pair is ``≥ eps_max`` in the float32 reading too.

Cost model
----------
Work is ``N_eval · H·W`` absolute differences for the ``N_eval`` evaluated pairs
(measured ≈ 6·10⁹ per second per core on this 2-core Xeon, with fastmath off)
plus the pyramid bounds of the view-masked candidates.  With η = 0.8 the view
mask alone removes 69 % of the 81×81 pairs; tiles hold whole views, so a
masked view pair costs nothing.  Memory: the float32 L* stack (N·H·W·4 bytes,
1.7 GB for 6561×256×256), A (N²·4 bytes, 172 MB for 6561), the pyramid
(≤ 1088·N·4 bytes, twice) and, per thread, one tile of pair bookkeeping
(< 1 MB).  The texel loop runs in chunks of 2048 outside the pair loop, so
each chunk of a tile's images stays in the L2 cache while all its pairs use
it.  ``bench/similarity.py`` prints the measured times.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numba
import numpy as np
from numba import njit, prange

from stimuli.colour import linear_to_lstar
from stimuli.materials.directions import Directions, hemi_dist_matrix

#: A lower-bound skip needs ``bound >= eps_max + BOUND_MARGIN`` (docs/architecture.md,
#: "Similarity and substitution").
BOUND_MARGIN = 1e-3
#: The float16 L* stack: bits → float32 value, for the kernel (numba has no float16).
FLOAT16_LUT = np.arange(1 << 16, dtype=np.uint32).astype(np.uint16).view(np.float16).astype(np.float32)


def float16_margin(lmax: float) -> float:
    """How far an entry of A computed from a float16 L* stack can lie from the float32 one.

    float16 stores L* < 2^(e+1) with a step of 2^(e−10); rounding to nearest errs by up to
    half a step, 2^(e−11): 0.03125 L* near 100 (64 ≤ L* < 128).  An entry of A compares
    two rounded images, ``|a' − b'| − |a − b| ≤ |a' − a| + |b' − b|``, so it is off by at
    most two half steps, 2^(e−10): 0.0625 for a stack whose largest L* is below 128.
    :func:`similarity_matrix` adds this to the skip test's margin, so that a pair skipped
    on the float16 bound is ≥ eps_max in the float32 reading too.  Returns 0 for lmax ≤ 0.
    """
    if not lmax > 0:
        return 0.0
    e = math.floor(math.log2(float(lmax)))
    return float(2.0 ** (max(e, -14) - 10))


#: float32 lanes of the inner sum: 128 independent accumulators let LLVM
#: vectorise the loop without reassociating (fastmath stays off).
LANES = 128
#: Texels per float32 partial sum before it is added into float64.
CHUNK = 2048
#: Images per side of a tile of pairs, at least: a tile holds whole views
#: (ceil(TILE / ni) of them), so one view pair is masked or computed whole.
TILE = 64


# --- L* stack ---------------------------------------------------------------

def lstar_stack(btf, dtype=np.float32, chunk_images: int = 256, out=None) -> np.ndarray:
    """CIE L* of every image of a BTF as a ``(ni*nv, H*W)`` array.

    Row ``m = v*ni + i`` holds image (i, v) (Table 2's flat index).  L* is
    computed in float64 by :func:`stimuli.colour.linear_to_lstar`, a chunk of
    images at a time (so a memory-mapped BTF is read once and never held in
    float64 whole), then stored as ``dtype``.

    Parameters
    ----------
    btf : stimuli.materials.btf.BTF
    dtype : numpy dtype, optional
        float32 (default, what the kernels take), float16 (half the bytes: see
        :func:`float16_margin`) or float64 (for brute force).
    chunk_images : int, optional
        Images converted at a time; bounds the float64 working memory to
        ``chunk_images · H·W · 3 · 8`` bytes.
    out : ndarray, optional
        A preallocated ``(ni*nv, H*W)`` array (for example a memmap).
    """
    flat = btf.flat_images()
    n = flat.shape[0]
    P = flat.shape[1] * flat.shape[2]
    if out is None:
        out = np.empty((n, P), dtype=dtype)
    elif out.shape != (n, P):
        raise ValueError(f"out has shape {out.shape}, expected {(n, P)}")
    for a in range(0, n, chunk_images):
        b = min(n, a + chunk_images)
        out[a:b] = linear_to_lstar(np.asarray(flat[a:b]), np.float64).reshape(b - a, P)
    return out


# --- references -------------------------------------------------------------

def similarity_bruteforce(L) -> np.ndarray:
    """A(m, n) in float64, one row at a time (Section 5); for tests.

    Parameters
    ----------
    L : array_like, shape (N, P)
        L* of N images of P texels (float64 recommended: see :func:`lstar_stack`).
    """
    L = np.asarray(L, dtype=np.float64)
    N = L.shape[0]
    A = np.empty((N, N))
    for m in range(N):
        A[m] = np.abs(L - L[m]).mean(axis=1)
    return np.minimum(A, A.T)  # the row sums of |a-b| and |b-a| may round differently


def similarity_naive(L, block: int = 32) -> np.ndarray:
    """A(m, n) by blocked NumPy broadcasting: the benchmark baseline.

    Every one of the N² entries is computed (no symmetry, no skipping), block
    by block so that the ``block² · P`` temporary stays bounded.  float32 in,
    float32 out, NumPy's own pairwise summation inside ``mean``.
    """
    L = np.asarray(L)
    N = L.shape[0]
    A = np.empty((N, N), dtype=np.float32)
    for a in range(0, N, block):
        La = L[a:a + block, None, :]
        for b in range(0, N, block):
            A[a:a + block, b:b + block] = np.abs(La - L[None, b:b + block, :]).mean(axis=-1)
    return A


# --- the fast kernel --------------------------------------------------------

@njit(cache=True, fastmath=False)
def _absdiff_sum(a, b, t0, t1, buf):
    """Σ_{t0 ≤ t < t1} |a_t − b_t| in float64, for ``t1 - t0 ≤ CHUNK``.

    The float32 partial sums live in ``buf.size`` (a power of two) independent accumulators (an
    elementwise update, which LLVM vectorises without reassociation), then are
    added pairwise, so no float32 sum grows beyond ``CHUNK / LANES`` terms.
    """
    W = buf.size
    for k in range(W):
        buf[k] = 0.0
    t = t0
    while t + W <= t1:
        aa = a[t:t + W]
        bb = b[t:t + W]
        for k in range(W):
            buf[k] += abs(aa[k] - bb[k])
        t += W
    h = W // 2
    while h >= 1:
        for k in range(h):
            buf[k] += buf[k + h]
        h //= 2
    s = np.float64(buf[0])
    while t < t1:
        s += abs(a[t] - b[t])
        t += 1
    return s


@njit(cache=True, fastmath=False)
def _tile_list(ngroups):
    ta = np.empty(ngroups * (ngroups + 1) // 2, np.int64)
    tb = np.empty_like(ta)
    k = 0
    for i in range(ngroups):
        for j in range(i, ngroups):
            ta[k] = i
            tb[k] = j
            k += 1
    return ta, tb


@njit(parallel=True, cache=True, fastmath=False)
def _similarity_kernel(L, L16, lut, C, CT0, coff, ni, nv, G, view_ok, thr, ta, tb, order, T, A, counts):
    """Fill A for the tiles ``order`` of the upper triangle.

    ``L`` float32 (N, P), or, where ``L16`` has N rows, the float16 stack as its bits
    (uint16, N × P) with ``lut`` the float32 value of every bit pattern: then each
    texel chunk of a tile's images is decoded once into float32 scratch (exact), and
    the sums are those the float32 path computes on ``L16.astype(float32)``.

    A tile is a pair of view groups (G views each, so ``G*ni`` images); within
    it, view pairs failing ``view_ok`` are never touched.  For one image m and
    the ni images n of one view, the coarsest bound is computed for all n
    together from the transposed block sums ``CT0`` (a vectorised loop over n,
    no per-pair call, float64); finer levels ``C`` pair by pair for survivors.  ``counts[tile, l]`` = pairs skipped at pyramid level l,
    ``counts[tile, -1]`` = pairs evaluated exactly.
    """
    half = L16.shape[0] > 0
    N = L16.shape[0] if half else L.shape[0]
    P = L16.shape[1] if half else L.shape[1]
    nlev = coff.size - 1
    for q in prange(order.size):
        k = order[q]
        va0 = ta[k] * G
        va1 = min(nv, va0 + G)
        vb0 = tb[k] * G
        vb1 = min(nv, vb0 + G)
        cap = (va1 - va0) * (vb1 - vb0) * ni * ni
        pm = np.empty(cap, np.int64)
        pn = np.empty(cap, np.int64)
        bnd = np.empty(ni, np.float64)
        alive = np.empty(ni, np.bool_)
        buf = np.empty(LANES, np.float32)
        cnt = 0
        for v1 in range(va0, va1):
            for v2 in range(max(vb0, v1), vb1):
                if not view_ok[v1, v2]:
                    continue
                base2 = v2 * ni
                for i1 in range(ni):
                    m = v1 * ni + i1
                    jlo = i1 + 1 if v1 == v2 else 0
                    nalive = ni - jlo
                    for j in range(jlo, ni):
                        alive[j] = True
                    if nlev > 0:
                        # coarsest level for all ni partners at once (vectorised over n)
                        for j in range(jlo, ni):
                            bnd[j] = 0.0
                        for t in range(CT0.shape[0]):
                            x = CT0[t, m]
                            row = CT0[t, base2:base2 + ni]
                            for j in range(jlo, ni):
                                bnd[j] += abs(x - row[j])
                        for j in range(jlo, ni):
                            if bnd[j] >= thr:
                                alive[j] = False
                                nalive -= 1
                                counts[k, 0] += 1
                    # finer levels pair by pair, for the survivors only
                    for lev in range(1, nlev):
                        if nalive == 0:
                            break
                        c0 = coff[lev]
                        c1 = coff[lev + 1]
                        for j in range(jlo, ni):
                            if not alive[j]:
                                continue
                            b = 0.0
                            for t0 in range(c0, c1, CHUNK):
                                b += _absdiff_sum(C[m], C[base2 + j], t0, min(c1, t0 + CHUNK), buf)
                            if b >= thr:
                                alive[j] = False
                                nalive -= 1
                                counts[k, lev] += 1
                    for j in range(jlo, ni):
                        if alive[j]:
                            pm[cnt] = m
                            pn[cnt] = base2 + j
                            cnt += 1
        counts[k, nlev] += cnt
        acc = np.zeros(cnt, np.float64)
        # Texel chunks outside the pair loop: a chunk of the tile's images stays
        # in cache while every surviving pair of the tile uses it.
        if half:
            ra0 = va0 * ni
            nra = (va1 - va0) * ni
            rb0 = vb0 * ni
            nrb = (vb1 - vb0) * ni
            scratch = np.empty((nra + nrb, T), np.float32)
            for t0 in range(0, P, T):
                t1 = min(P, t0 + T)
                if cnt == 0:
                    break
                for r in range(nra):
                    for t in range(t1 - t0):
                        scratch[r, t] = lut[L16[ra0 + r, t0 + t]]
                for r in range(nrb):
                    for t in range(t1 - t0):
                        scratch[nra + r, t] = lut[L16[rb0 + r, t0 + t]]
                for p in range(cnt):
                    acc[p] += _absdiff_sum(scratch[pm[p] - ra0], scratch[nra + pn[p] - rb0], 0, t1 - t0, buf)
        else:
            for t0 in range(0, P, T):
                t1 = min(P, t0 + T)
                for p in range(cnt):
                    acc[p] += _absdiff_sum(L[pm[p]], L[pn[p]], t0, t1, buf)
        for p in range(cnt):
            val = np.float32(acc[p] / P)
            A[pm[p], pn[p]] = val
            A[pn[p], pm[p]] = val


@njit(parallel=True, cache=True, fastmath=False)
def _is_symmetric(A):
    N = A.shape[0]
    bad = 0
    for m in prange(N):
        for n in range(m + 1, N):
            x = A[m, n]
            y = A[n, m]
            if not (x == y or (x != x and y != y)):
                bad += 1
    return bad == 0


def is_symmetric(A) -> bool:
    """True when ``A[m, n]`` and ``A[n, m]`` are the same value for every pair
    (NaN counts as equal to NaN); no N×N temporaries."""
    A = np.asarray(A)
    if A.ndim != 2 or A.shape[0] != A.shape[1]:
        return False
    if A.shape[0] <= 1024:  # small: a thread launch costs more than the check
        return bool(np.array_equal(A, A.T, equal_nan=True))
    return bool(_is_symmetric(A))


def pyramid(L, shape_xy, grids=None, chunk_images: int = 256) -> tuple[np.ndarray, np.ndarray]:
    """Coarse block sums for the lower bound, coarse level first.

    For each grid side g the image is cut into ``g × g`` blocks (the last
    row/column of blocks may be smaller); a block stores ``Σ_B L / P``, so the
    L1 distance of two images' block vectors is a lower bound of their A.

    Returns
    -------
    C : ndarray, shape (N, Σ g_l²), float32
        The levels side by side.
    offsets : ndarray, shape (n_levels + 1,), int64
        Level l occupies ``C[:, offsets[l]:offsets[l+1]]``.
    """
    H, W = shape_xy
    N, P = L.shape
    if grids is None:
        grids = default_grids(H, W)
    grids = [int(g) for g in grids if 1 <= g and g * g < P]
    sizes = [min(g, H) * min(g, W) for g in grids]
    offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    C = np.empty((N, int(offsets[-1])), np.float32)
    for lev, g in enumerate(grids):
        ys = np.unique(np.linspace(0, H, min(g, H) + 1).astype(np.int64)[:-1])
        xs = np.unique(np.linspace(0, W, min(g, W) + 1).astype(np.int64)[:-1])
        for a in range(0, N, chunk_images):
            b = min(N, a + chunk_images)
            img = np.asarray(L[a:b], dtype=np.float64).reshape(b - a, H, W)
            s = np.add.reduceat(np.add.reduceat(img, ys, axis=1), xs, axis=2)
            C[a:b, offsets[lev]:offsets[lev + 1]] = (s / P).reshape(b - a, -1)
    return C, offsets


def default_grids(H: int, W: int) -> tuple[int, ...]:
    """Pyramid grid sides, coarse first, as measured best on real-like data
    (``bench/similarity.py``; single thread, 81 lights).

    The coarsest level is evaluated for a whole view at once and costs little;
    a finer level pays off only where the full evaluation it may save costs
    ≳ 16× more.
    """
    side = min(H, W)
    if side >= 128:
        return (8, 32)
    if side >= 64:
        return (4, 16)
    if side >= 32:
        return (4,)
    if side >= 4:
        return (2,)
    return ()


@dataclass
class Similarity:
    """A similarity matrix together with what was skipped while computing it.

    Attributes
    ----------
    A : ndarray, shape (N, N), float32
        Mean absolute L* difference, ``+inf`` for skipped pairs, 0 on the diagonal.
    ni, nv : int
        Light and view counts (``N = ni * nv``, row ``m = v*ni + i``).
    eta : float or None
        Pairs with ``hemi_dist >= eta`` were skipped (None: no view mask).
    eps_max : float or None
        Pairs with a lower bound ``>= eps_max + BOUND_MARGIN`` were skipped
        (None: no bound skipping).
    stats : dict
        ``pairs`` (N(N−1)/2), ``masked_view``, ``skipped_bound`` (per level),
        ``evaluated``, ``grids``, ``seconds``.
    """

    A: np.ndarray
    ni: int
    nv: int
    eta: float | None = None
    eps_max: float | None = None
    stats: dict = field(default_factory=dict)

    def covers(self, eps, eta) -> bool:
        """True when the skipped pairs cannot change a substitution with
        thresholds ``eps`` (a number or a list) and ``eta``."""
        e = float(np.max(np.atleast_1d(np.asarray(eps, dtype=np.float64))))
        ok_eps = self.eps_max is None or e <= self.eps_max
        ok_eta = self.eta is None or float(eta) <= self.eta
        return ok_eps and ok_eta

    @property
    def skipped(self) -> int:
        return int(self.stats.get("masked_view", 0) + sum(self.stats.get("skipped_bound", [])))


def similarity_matrix(L, ni: int, nv: int, views: Directions | None = None, eta: float | None = None,
                      eps_max: float | None = None, shape_xy=None, grids=None,
                      tile: int = TILE, chunk: int = CHUNK) -> Similarity:
    """The fast similarity matrix A of Section 5 (see the module notes).

    Parameters
    ----------
    L : ndarray, shape (ni*nv, P), float32 or float16
        L* stack from :func:`lstar_stack` (row ``m = v*ni + i``).  A float16 stack (a
        memory map on disk, half the bytes) is read where it lies, chunk by chunk; its
        entries of A are within :func:`float16_margin` (0.0625 for L* < 128) of the
        float32 stack's, and the skip test's margin grows by that bound.
    ni, nv : int
        Light and view counts.
    views : Directions, optional
        The nv view directions; needed with ``eta``.
    eta : float, optional
        Skip pairs with ``hemi_dist(view(m), view(n)) >= eta`` (Table 2, line 7).
    eps_max : float, optional
        Skip pairs whose pyramid bound is ``>= eps_max + BOUND_MARGIN``: the
        largest ε the result will be used with.
    shape_xy : (H, W), optional
        Image size, for the pyramid (default: square ``sqrt(P)``).
    grids : sequence of int, optional
        Pyramid grid sides, coarse first (default :func:`default_grids`).
    tile : int, optional
        Least images per tile side; a tile holds ``ceil(tile / ni)`` whole views.
    chunk : int, optional
        Texels per float32 partial sum (≤ ``CHUNK``).

    Returns
    -------
    Similarity
        ``A`` exactly symmetric (asserted), ``+inf`` where skipped.
    """
    t_start = time.perf_counter()
    half = np.asarray(L[:0]).dtype == np.float16
    if half:
        # read where it lies (a memory map stays on disk), decoded by the kernel per chunk
        L16 = np.asarray(L).view(np.uint16)
        if not L16.flags.c_contiguous:
            L16 = np.ascontiguousarray(L16)
        L = L16        # for the shape and the pyramid below
        Lk = np.zeros((0, 0), np.float32)
    else:
        L = np.ascontiguousarray(L, dtype=np.float32)
        Lk, L16 = L, np.zeros((0, 0), np.uint16)
    N, P = L.shape
    if N != ni * nv:
        raise ValueError(f"L has {N} rows but ni*nv = {ni}*{nv} = {ni * nv}")
    if chunk < 1 or chunk > CHUNK:
        raise ValueError(f"chunk must lie in 1..{CHUNK}")
    if eta is not None:
        if views is None:
            raise ValueError("eta needs the view directions")
        if len(views) != nv:
            raise ValueError(f"{len(views)} view directions given for nv = {nv}")
        view_ok = hemi_dist_matrix(views) < float(eta)
    else:
        view_ok = np.ones((nv, nv), dtype=np.bool_)
    if eps_max is not None:
        if shape_xy is None:
            side = math.isqrt(P)
            if side * side != P:
                raise ValueError("pass shape_xy for non-square images")
            shape_xy = (side, side)
        C, coff = pyramid(L16.view(np.float16) if half else L, shape_xy, grids)
        margin = BOUND_MARGIN + (float16_margin(_max_chunked(L16.view(np.float16))) if half else 0.0)
        thr = float(eps_max) + margin
    else:
        C, coff = np.zeros((N, 0), np.float32), np.zeros(1, np.int64)
        thr = math.inf
        margin = None
    nlev = coff.size - 1
    # coarsest level transposed: one view's ni images are contiguous
    CT0 = np.ascontiguousarray(C[:, coff[0]:coff[1]].T) if nlev else np.zeros((0, N), np.float32)
    A = np.full((N, N), np.inf, dtype=np.float32)
    np.fill_diagonal(A, 0.0)
    G = max(1, -(-int(tile) // int(ni)))  # views per tile side
    ta, tb = _tile_list(-(-nv // G))
    # A fixed shuffle spreads cheap (mostly skipped) and dear tiles evenly
    # over the threads; deterministic, so runs are reproducible.
    order = np.random.default_rng(0).permutation(ta.size).astype(np.int64)
    counts = np.zeros((ta.size, nlev + 1), np.int64)
    with numba.parallel_chunksize(1):
        _similarity_kernel(Lk, L16, FLOAT16_LUT, C, CT0, coff, int(ni), int(nv), G, view_ok, thr, ta,
                           tb, order, int(chunk), A, counts)
    assert is_symmetric(A), "similarity matrix is not exactly symmetric"
    tot = counts.sum(axis=0)
    # masked pairs: ni² per masked view pair v1 < v2, ni(ni-1)/2 per masked v1 = v2
    off = np.triu(~view_ok, 1).sum()
    diag = np.count_nonzero(~np.diag(view_ok))
    masked = int(off) * ni * ni + int(diag) * ni * (ni - 1) // 2
    stats = {"pairs": N * (N - 1) // 2, "masked_view": masked,
             "skipped_bound": [int(x) for x in tot[:nlev]],
             "evaluated": int(tot[-1]),
             "grids": [int(math.isqrt(int(coff[l + 1] - coff[l]))) for l in range(nlev)],
             "lstar_dtype": "float16" if half else "float32", "bound_margin": margin,
             "seconds": time.perf_counter() - t_start}
    return Similarity(A, int(ni), int(nv), None if eta is None else float(eta),
                      None if eps_max is None else float(eps_max), stats)


def _max_chunked(L, rows: int = 256) -> float:
    """Largest value of a (possibly memory-mapped) stack, a chunk of rows at a time."""
    return max((float(np.max(L[a:a + rows])) for a in range(0, L.shape[0], rows)), default=0.0)


def similarity_from_btf(btf, eta: float | None = None, eps_max: float | None = None,
                        **kw) -> Similarity:
    """:func:`similarity_matrix` of a BTF (its float32 L* stack is built here)."""
    L = lstar_stack(btf)
    return similarity_matrix(L, btf.ni, btf.nv, btf.views, eta=eta, eps_max=eps_max,
                             shape_xy=btf.shape_xy, **kw)
