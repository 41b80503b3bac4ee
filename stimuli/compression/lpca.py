"""Local PCA (clustered PCA) of a data matrix, after Müller et al. 2003.

Filip et al. 2008, Section 9.1, compress a BTF with the local PCA of
Müller, Meseth and Klein (2003) in the eigen-BRDF representation (eq. 6)::

    BTF(x, y, i, v) ≈ Σ_j α_l(j, [x, y]) E_l(m, j) + μ_l(m),   l = cluster of (x, y)

Here the method works on a plain data matrix ``X`` of shape ``(n, d)``: one row
per texel (its apparent BRDF, the values over the kept images and RGB), one
cluster label per row, and per cluster a mean and ``c`` orthonormal
eigenvectors of length ``d``.  The fit alternates

1. PCA of every cluster (mean and the ``c`` leading eigenvectors of its
   covariance), which minimises that cluster's squared reconstruction error
   over all affine ``c``-dimensional subspaces;
2. reassignment of every row to the cluster that reconstructs it best (the
   squared PCA reconstruction error is the distance, as in Müller et al.),

until no row changes cluster or ``max_iter`` is reached.

Monotonicity, made exact rather than hoped for: a refitted cluster model
replaces the old one only if the exact sum (``math.fsum`` of the new errors
minus the old ones) over that cluster's rows is not positive, and a row moves
only if its new error is strictly smaller.  So the exact total error cannot
rise, and the recorded totals (``math.fsum``, correctly rounded, and rounding
is monotone) are non-increasing.

Cost model (n rows, d dims, r clusters, c components, T iterations):

* ``d <= n`` ("covariance" path): each iteration forms every cluster's
  ``d × d`` covariance, ``O(n d²)``, its eigendecomposition ``O(r d³)``, and
  the errors of all rows under all clusters, ``O(r n d c)``.
* ``d > n`` ("gram" path, the BTF case: 4096 texels × 19683 dims): the
  ``n × n`` Gram matrix ``X Xᵀ`` in float64 once, ``O(n² d)``; then every
  quantity of an iteration is a Gram-space expression (means and
  eigenvectors are combinations of the cluster's rows), ``O(r n² c)`` plus the
  leading ``c`` eigenpairs of each cluster's centred Gram matrix
  (``O(n_l³)`` dense for small clusters, Lanczos ``O(n_l² · iterations)``
  above :data:`DENSE_EIGH_MAX`).  Eigenvectors in data space are made once at
  the end, ``O(n d c)``.  Memory: X (float32) + ``8 n²`` bytes.

A cluster whose rows did not change since its last fit is not refitted (the
fit is deterministic, so the result would be the same).  For clusters with
fewer rows than dims the covariance path, too, takes the eigenvectors from the
cluster's small Gram matrix.

Everything that can cancel (errors, Gram entries) is accumulated in float64;
the stored model is float32 (weights optionally float16).

:func:`lpca_fit_reference` is the same algorithm with plain loops over rows
and clusters in data space; tests prove :func:`lpca_fit` equal to it.

References
----------
G. Müller, J. Meseth, R. Klein (2003), "Compression and real-time rendering
of measured BTFs using local PCA", Vision, Modeling and Visualization.
J. Filip, M. J. Chantler, P. R. Green, M. Haindl (2008), "A psychophysically
validated metric for bidirectional texture data reduction", ACM TOG 27(5),
Section 9.1 and Table 4.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla
from scipy.linalg.blas import dsyrk
from scipy.sparse.linalg import eigsh

#: Clusters up to this many rows take a dense eigendecomposition; larger ones Lanczos.
#: Only c = 10 eigenpairs are needed, and the dense route pays a full tridiagonal
#: reduction: measured on the LPCA+ of a 64×64-texel material (4096 × 1656, clusters
#: of 500–1500 rows, 2 loaded cores) 0.77 s per dense solve against ~0.15 s Lanczos,
#: 77 s → 25 s for the whole fit, with identical labels (it was 1000 before).
DENSE_EIGH_MAX = 64
#: Eigenvalues below this fraction of the largest are treated as zero (rank deficiency).
RANK_TOL = 1e-10
#: Blocks of columns (dims) when X is converted to float64 piecewise.
COL_BLOCK = 2048


@dataclass
class LPCAModel:
    """A fitted local PCA model.

    Attributes
    ----------
    labels : ndarray (n,), int
        Cluster of every row (texel).
    weights : ndarray (n, c)
        PCA weights α of every row in its cluster (float32, or float16 if asked).
    means : ndarray (r, d), float32
        Cluster means μ_l.
    eigvecs : ndarray (r, c, d), float32
        Orthonormal eigenvectors E_l (rows); zero rows where a cluster has rank < c.
    n_components : ndarray (r,), int
        Non-zero eigenvectors per cluster.
    errors : list of float
        Total squared reconstruction error (float64 model) after the initial fit and
        after every iteration; non-increasing.
    n_iter : int
        Iterations run; ``converged`` is True when the last changed no label.
    """

    labels: np.ndarray
    weights: np.ndarray
    means: np.ndarray
    eigvecs: np.ndarray
    n_components: np.ndarray
    errors: list = field(default_factory=list)
    n_iter: int = 0
    converged: bool = False
    path: str = ""

    @property
    def n(self) -> int:
        return self.labels.shape[0]

    @property
    def r(self) -> int:
        return self.means.shape[0]

    @property
    def c(self) -> int:
        return self.eigvecs.shape[1]

    @property
    def d(self) -> int:
        return self.means.shape[1]

    def reconstruct_cols(self, cols) -> np.ndarray:
        """Reconstructed columns ``cols`` of X for every row, shape (n, len(cols)), float32."""
        cols = np.asarray(cols, dtype=np.int64)
        out = np.empty((self.n, cols.size), dtype=np.float32)
        w = self.weights.astype(np.float32)
        for l in range(self.r):
            rows = np.flatnonzero(self.labels == l)
            if rows.size:
                out[rows] = w[rows] @ self.eigvecs[l][:, cols] + self.means[l, cols]
        return out

    def reconstruct(self) -> np.ndarray:
        """The whole reconstructed data matrix, (n, d) float32."""
        return self.reconstruct_cols(np.arange(self.d))

    def reconstruct_image(self, m: int, channels: int = 3) -> np.ndarray:
        """Columns ``m*channels … m*channels+channels-1`` (image m, all channels): (n, channels)."""
        return self.reconstruct_cols(np.arange(m * channels, (m + 1) * channels))

    def storage_bytes(self) -> dict:
        """Every stored byte: label index, weights, means, eigenvectors (as held)."""
        label_bytes = 1 if self.r <= 256 else (2 if self.r <= 65536 else 4)
        parts = {"labels": self.n * label_bytes,
                 "weights": int(self.weights.size * self.weights.dtype.itemsize),
                 "means": int(self.means.size * self.means.dtype.itemsize),
                 "eigvecs": int(self.eigvecs.size * self.eigvecs.dtype.itemsize)}
        parts["total"] = sum(parts.values())
        return parts

    def paper_storage_bytes(self) -> int:
        """Filip et al. 2008, Section 9.1: ``M·N + 3·r·k·(1 + 4c)`` bytes.

        Read as: one byte of cluster index per texel (M·N), and per cluster a
        mean of 3k one-byte values plus c eigenvectors of 3k float32 values.
        Here ``3k = d``.  The per-texel weights (``4·c·M·N`` bytes) are left
        out, which is what makes the paper's LPCA 1:48 come out (r = 5, c = 10,
        100×100 texels, k = 6561: 196 830 000 / 4 045 015 = 48.7).
        """
        return int(self.n + self.r * self.d * (1 + 4 * self.c))


# --------------------------------------------------------------------------- helpers
def _leading_eig(S: np.ndarray, c: int, seed: int):
    """The ``c`` largest eigenpairs of a symmetric PSD matrix, descending; zero ones dropped."""
    n = S.shape[0]
    c = min(c, n)
    if c == 0:
        return np.zeros(0), np.zeros((n, 0))
    if n <= DENSE_EIGH_MAX or c >= n - 1:
        w, u = sla.eigh(S, subset_by_index=[n - c, n - 1], driver="evx")  # evr: 10x slower here
    else:
        v0 = np.random.default_rng(seed).standard_normal(n)
        w, u = eigsh(S, k=c, which="LA", v0=v0, tol=0.0)
    order = np.argsort(w)[::-1]
    w, u = w[order], u[:, order]
    keep = w > RANK_TOL * max(float(w[0]), 0.0) if w.size and w[0] > 0 else np.zeros(w.size, bool)
    return w[keep], u[:, keep]


def _accept(new_err, old_err) -> bool:
    """Exactly ``Σ new <= Σ old`` (fsum of the differences: its sign is exact)."""
    return math.fsum(np.concatenate([new_err, -old_err]).tolist()) <= 0.0


def _total(err) -> float:
    return math.fsum(err.tolist())


def _kmeanspp(sqdist_to, n: int, r: int, rng) -> np.ndarray:
    """Seeded k-means++ (Arthur and Vassilvitskii 2007): r seed rows, D²-weighted."""
    seeds = [int(rng.integers(n))]
    d2 = sqdist_to(seeds[0])
    for _ in range(1, r):
        tot = d2.sum()
        if tot <= 0:
            cand = np.setdiff1d(np.arange(n), seeds)
            seeds.append(int(cand[rng.integers(cand.size)]) if cand.size else seeds[0])
        else:
            u = rng.random() * tot
            s = int(np.searchsorted(np.cumsum(d2), u, side="right"))
            seeds.append(min(s, n - 1))
        d2 = np.minimum(d2, sqdist_to(seeds[-1]))
    return np.asarray(seeds)


def _initial_labels(sqdist_to, n, r, rng):
    seeds = _kmeanspp(sqdist_to, n, r, rng)
    D = np.stack([sqdist_to(s) for s in seeds], axis=1)
    labels = np.argmin(D, axis=1)
    labels[seeds] = np.arange(r)  # every cluster starts non-empty
    return labels


def _check(X, r, c):
    X = np.asarray(X)
    if X.ndim != 2 or X.shape[0] < 1 or X.shape[1] < 1:
        raise ValueError(f"X must be a non-empty (rows, dims) matrix, got shape {X.shape}")
    if not (1 <= r <= X.shape[0]):
        raise ValueError(f"r must be in 1..{X.shape[0]} (rows), got {r}")
    if c < 0:
        raise ValueError(f"c must be >= 0, got {c}")
    return X


# --------------------------------------------------------------------------- backends
class _CovBackend:
    """Data-space quantities (d small): X in float64."""

    def __init__(self, X):
        self.X = np.asarray(X, dtype=np.float64)
        self.sq = np.einsum("ij,ij->i", self.X, self.X)

    def sqdist_to(self, s):
        diff = self.X - self.X[s]
        return np.einsum("ij,ij->i", diff, diff)

    def fit(self, rows, c, seed):
        Xs = self.X[rows]
        mu = Xs.mean(axis=0)
        Xc = Xs - mu
        if rows.size < Xc.shape[1]:
            # fewer rows than dims: eigenvectors from the cluster's small Gram matrix,
            # re-orthonormalised (QR keeps their span) against rounding at small λ
            w, u = _leading_eig(Xc @ Xc.T, c, seed)
            if w.size == 0:
                return mu, np.zeros((0, Xc.shape[1]))
            q, _ = np.linalg.qr(Xc.T @ (u / np.sqrt(w)))
            return mu, q.T
        w, u = _leading_eig(Xc.T @ Xc, c, seed)
        return mu, u.T  # (k, d) orthonormal rows

    def errors(self, model):
        # ||x − μ||² − ||E(x − μ)||² by expansion: one (n × d) product instead of a
        # centred copy; the float64 cancellation costs a few digits of 16
        mu, E = model
        M = self.X @ np.concatenate([mu[None, :], E]).T
        xmu, P = M[:, 0], M[:, 1:] - E @ mu
        xc2 = self.sq - 2.0 * xmu + mu @ mu
        return np.maximum(xc2 - np.einsum("ij,ij->i", P, P), 0.0)

    def materialise(self, model, d):
        return model


class _GramBackend:
    """Gram-space quantities (d large): a model is (rows S, coefficients B) with
    μ = X_Sᵀ 1/|S| and E = X_Sᵀ B."""

    def __init__(self, X):
        self.X = X
        n, d = X.shape
        G = np.zeros((n, n), order="F")
        for j in range(0, d, COL_BLOCK):
            blk = np.asarray(X[:, j:j + COL_BLOCK], dtype=np.float64)
            # syrk fills one triangle at about half the flops of a general product
            G = dsyrk(1.0, blk, beta=1.0, c=G, overwrite_c=True)
        G = np.ascontiguousarray(G)
        for s in range(0, n, 512):  # mirror the upper triangle in place, block-wise
            e = min(s + 512, n)
            G[s:e, :s] = G[:s, s:e].T
            blk = G[s:e, s:e]
            blk[...] = np.triu(blk) + np.triu(blk, 1).T
        self.G = G
        self.diag = np.diag(G).copy()

    def sqdist_to(self, s):
        return np.maximum(self.diag + self.diag[s] - 2.0 * self.G[s], 0.0)  # G symmetric: row s

    def fit(self, rows, c, seed):
        G_SS = self.G[rows][:, rows]
        rm = G_SS.mean(axis=0)
        Gc = G_SS - rm[None, :] - rm[:, None] + rm.mean()
        Gc = 0.5 * (Gc + Gc.T)
        w, u = _leading_eig(Gc, c, seed)
        B = u / np.sqrt(w)  # E_j = Xc_Sᵀ u_j / sqrt(λ_j), and u_j ⊥ 1
        B = B - B.mean(axis=0)  # re-centre against rounding: E lies in the centred span
        return rows, B

    def errors(self, model):
        rows, B = model
        # G is exactly symmetric, so X X_Sᵀ = G[:, S] = G[S]ᵀ; gathering whole rows
        # is a memcpy per row, the column gather was the fit's largest cost (0.19 s a call)
        hT = self.G[rows]                       # (X X_Sᵀ)ᵀ
        xmu = hT.mean(axis=0)                   # X μ
        mumu = xmu[rows].mean()                 # μ·μ
        P = hT.T @ B                            # X E
        muE = P[rows].mean(axis=0)              # μᵀ E
        P -= muE
        xc2 = self.diag - 2.0 * xmu + mumu
        return np.maximum(xc2 - np.einsum("ij,ij->i", P, P), 0.0)

    def materialise(self, model, d):
        rows, B = model
        mu = np.zeros(d)
        E = np.zeros((B.shape[1], d))
        for j in range(0, d, COL_BLOCK):
            blk = np.asarray(self.X[rows, j:j + COL_BLOCK], dtype=np.float64)
            mu[j:j + blk.shape[1]] = blk.mean(axis=0)
            E[:, j:j + blk.shape[1]] = B.T @ blk
        return mu, E


# --------------------------------------------------------------------------- fit
def _finish(X, labels, models, r, c, weight_dtype):
    n, d = X.shape
    means = np.zeros((r, d), np.float32)
    eig = np.zeros((r, c, d), np.float32)
    ncomp = np.zeros(r, np.int64)
    weights = np.zeros((n, c), np.float64)
    for l, (mu, E) in enumerate(models):
        means[l] = mu
        k = E.shape[0]
        eig[l, :k] = E
        ncomp[l] = k
        rows = np.flatnonzero(labels == l)
        if rows.size and k:
            # weights for the stored (float32) basis, so reconstruction uses what is kept;
            # row blocks bound the float64 temporaries
            Et = eig[l, :k].T.astype(np.float64)
            for s in range(0, rows.size, 256):
                rb = rows[s:s + 256]
                weights[rb, :k] = (np.asarray(X[rb], dtype=np.float64)
                                   - means[l].astype(np.float64)) @ Et
    lab_dtype = np.uint8 if r <= 256 else np.int32
    return labels.astype(lab_dtype), weights.astype(weight_dtype), means, eig, ncomp


def choose_path(n: int, d: int, r: int, c: int) -> str:
    """``"cov"`` when ``d <= n``, else ``"gram"``.

    By the operation counts of the module docstring the Gram path would already
    pay off for ``d`` above a few hundred (its ``n² d`` is paid once), but
    measured on the 64×64-texel materials (2 cores) its per-iteration gathers
    of ``G[:, S]`` and eigenproblems of size ``n_l`` cost more than assumed:
    LPCA+ with k = 426 images (d = 1278) took 11.3 s and 103 MB on the
    covariance path against 13.7 s and 316 MB on the Gram path.  So the Gram
    path is kept for ``d > n``, where the covariance path cannot work at all
    (``d × d`` matrices of 19683²).
    """
    return "cov" if d <= n else "gram"


def lpca_fit(X, r: int = 5, c: int = 10, max_iter: int = 50, seed: int = 0,
             weight_dtype=np.float32, path: str = "auto") -> LPCAModel:
    """Local PCA of the rows of X (Müller et al. 2003; Filip et al. 2008, Section 9.1).

    Parameters
    ----------
    X : ndarray (n, d)
        One row per texel (float32 is enough; sums are float64).
    r, c : int
        Clusters and principal components per cluster (the paper: 5 and 10).
    max_iter : int
        Upper bound on refit-and-reassign iterations.
    seed : int
        Seeds the k-means++ initialisation and the Lanczos start vectors.
    weight_dtype : dtype
        Storage type of the weights (float32 or float16).
    path : {"auto", "cov", "gram"}
        Data-space covariance or Gram-space formulation; "auto" takes the
        cheaper one by :func:`choose_path`.

    Returns
    -------
    LPCAModel
    """
    X = _check(X, r, c)
    n, d = X.shape
    if path == "auto":
        path = choose_path(n, d, r, c)
    be = {"cov": _CovBackend, "gram": _GramBackend}[path](X)
    rng = np.random.default_rng(seed)
    labels = _initial_labels(be.sqdist_to, n, r, rng)
    models, E = [None] * r, np.zeros((n, r))
    fitted = [np.flatnonzero(labels == l) for l in range(r)]
    for l in range(r):
        models[l] = be.fit(fitted[l], c, seed + l)
        E[:, l] = be.errors(models[l])
    cur = E[np.arange(n), labels]
    errors = [_total(cur)]
    converged, it = False, 0
    while it < max_iter:
        it += 1
        for l in range(r):
            rows = np.flatnonzero(labels == l)
            if rows.size == 0:
                continue  # an empty cluster keeps its last model
            if np.array_equal(rows, fitted[l]):
                continue  # same rows, same (deterministic) fit: nothing to gain
            fitted[l] = rows
            cand = be.fit(rows, c, seed + l)
            e_new = be.errors(cand)
            if _accept(e_new[rows], E[rows, l]):
                models[l], E[:, l] = cand, e_new
        cur = E[np.arange(n), labels]
        best = np.argmin(E, axis=1)
        move = E[np.arange(n), best] < cur
        labels = np.where(move, best, labels)
        cur = E[np.arange(n), labels]
        errors.append(_total(cur))
        if not move.any():
            converged = True
            break
    final = [be.materialise(m, d) for m in models]
    lab, w, means, eig, ncomp = _finish(X, labels, final, r, c, weight_dtype)
    return LPCAModel(lab, w, means, eig, ncomp, errors, it, converged, path)


def lpca_fit_reference(X, r: int = 5, c: int = 10, max_iter: int = 50, seed: int = 0,
                       weight_dtype=np.float32) -> LPCAModel:
    """:func:`lpca_fit` with plain loops over rows and clusters in data space (small inputs).

    Same initialisation (k-means++ with the same random stream), PCA by the
    eigendecomposition of each cluster's covariance, the error of every row
    under every cluster as ``||x − μ − E Eᵀ(x − μ)||²`` one row at a time.
    """
    X = _check(X, r, c)
    n, d = X.shape
    X64 = np.asarray(X, dtype=np.float64)

    def sqdist_to(s):
        return np.array([float(np.sum((X64[x] - X64[s]) ** 2)) for x in range(n)])

    def fit(rows):
        Xs = X64[rows]
        mu = Xs.mean(axis=0)
        C = (Xs - mu).T @ (Xs - mu)
        w, u = np.linalg.eigh(C)
        order = np.argsort(w)[::-1][:min(c, d)]
        w, u = w[order], u[:, order]
        keep = w > RANK_TOL * w[0] if w.size and w[0] > 0 else np.zeros(w.size, bool)
        return mu, u[:, keep].T

    def err(x, model):
        mu, Ev = model
        y = X64[x] - mu
        res = y - Ev.T @ (Ev @ y)
        return float(res @ res)

    rng = np.random.default_rng(seed)
    labels = _initial_labels(sqdist_to, n, r, rng)
    models = [fit(np.flatnonzero(labels == l)) for l in range(r)]
    E = np.array([[err(x, models[l]) for l in range(r)] for x in range(n)])
    errors = [math.fsum(E[x, labels[x]] for x in range(n))]
    converged, it = False, 0
    while it < max_iter:
        it += 1
        for l in range(r):
            rows = [x for x in range(n) if labels[x] == l]
            if not rows:
                continue
            cand = fit(np.array(rows))
            new = [err(x, cand) for x in range(n)]
            if math.fsum([new[x] - 0.0 for x in rows] + [-E[x, l] for x in rows]) <= 0.0:
                models[l] = cand
                E[:, l] = new
        moved = False
        for x in range(n):
            b = int(np.argmin(E[x]))
            if E[x, b] < E[x, labels[x]]:
                labels[x] = b
                moved = True
        errors.append(math.fsum(E[x, labels[x]] for x in range(n)))
        if not moved:
            converged = True
            break
    lab, w, means, eig, ncomp = _finish(X, np.asarray(labels), models, r, c, weight_dtype)
    return LPCAModel(lab, w, means, eig, ncomp, errors, it, converged, "reference")
