"""A fixed triangulation of the measured directions: barycentric direction weights.

The direction half of the continuous BTF lookup (docs/architecture.md, "Rendering"):
a query direction maps to the 3 measured directions of the triangle that contains
it in one fixed triangulation, with barycentric weights; beyond the outermost ring
it is clamped to the hull boundary.  That is continuous by construction, where
"the 3 nearest directions" is not.

:class:`DirectionTriangulation` projects a direction set onto the unit disk
and triangulates it once (scipy's Delaunay, then a canonical ordering of the
triangles, so the table does not depend on Qhull's output order).  A query
direction maps to the 3 vertices of the triangle containing its projection
and their barycentric weights (≥ 0, summing to 1).  Outside the convex hull
of the outermost ring the query is moved to the nearest point of the hull
boundary and interpolated along that edge (2 nonzero weights).  Both maps
are continuous, and they agree on the hull boundary, so the weights are
continuous on the whole hemisphere.

The default projection is the azimuthal *equidistant* map
``(x, y) = (θ / 90°) (cos φ, sin φ)``: the UBO/UTIA rings are equally spaced
in θ, so they become equally spaced circles and the Delaunay triangles are
nearly equilateral (arc spacing 0.17–0.22 against a radial spacing of 0.17).
The orthographic map ``sin θ (cos φ, sin φ)`` squeezes the 60° and 75° rings
together (0.87 and 0.97), giving flat triangles exactly where grazing views
change fastest; the equal-area map lies between the two.  Both are available
(``projection=``); the weights are piecewise linear in the chosen (x, y).

Vectors are in the tangent frame (s, t, n) of :mod:`stimuli.materials.directions`,
θ from n, φ from s towards t; a query with z < 0 is clamped to the horizon (its
azimuth kept).  Weights below ``WEIGHT_TOL`` are dropped (and the rest
renormalised) so that a measured direction returns its image exactly.
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np

from stimuli.materials.directions import Directions

#: Barycentric tolerance (in disk units, radius 1) for "inside a triangle", and
#: the weight below which a weight is dropped.
WEIGHT_TOL = 1e-12

PROJECTIONS = ("equidistant", "equal_area", "orthographic")

#: Upper bound on the temporaries of one vectorised chunk (elements, not bytes).
_CHUNK_ELEMS = 1 << 21


# --------------------------------------------------------------------------
# projection onto the unit disk
# --------------------------------------------------------------------------
def _radius(theta: np.ndarray, projection: str) -> np.ndarray:
    """Disk radius of elevation θ (radians, in [0, π/2]); 1 at the horizon."""
    if projection == "equidistant":
        return theta / (np.pi / 2)
    if projection == "equal_area":
        return np.sqrt(2.0) * np.sin(theta / 2)
    if projection == "orthographic":
        return np.sin(theta)
    raise ValueError(f"unknown projection {projection!r}; expected one of {PROJECTIONS}")


def _theta_of_radius(r: np.ndarray, projection: str) -> np.ndarray:
    r = np.clip(r, 0.0, 1.0)
    if projection == "equidistant":
        return r * (np.pi / 2)
    if projection == "equal_area":
        return 2 * np.arcsin(r / np.sqrt(2.0))
    if projection == "orthographic":
        return np.arcsin(r)
    raise ValueError(f"unknown projection {projection!r}; expected one of {PROJECTIONS}")


def project(vectors, projection: str = "equidistant") -> np.ndarray:
    """Project directions onto the unit disk.

    Parameters
    ----------
    vectors : array_like, shape (..., 3)
        Nonzero vectors in the tangent frame (need not be normalised).  A vector
        below the horizon (z < 0) is clamped to it: θ = 90°, φ kept.
    projection : {"equidistant", "equal_area", "orthographic"}
        Radius as a function of θ: θ/90°, √2 sin(θ/2) or sin θ.

    Returns
    -------
    ndarray, shape (..., 2)
        ``r(θ) (cos φ, sin φ)``.
    """
    v = np.asarray(vectors, dtype=np.float64)
    s = np.hypot(v[..., 0], v[..., 1])
    # atan2 keeps θ accurate near the pole, where arccos(z) loses half the digits.
    theta = np.minimum(np.arctan2(s, v[..., 2]), np.pi / 2)
    r = _radius(theta, projection)
    with np.errstate(invalid="ignore", divide="ignore"):
        scale = np.where(s > 0, r / np.where(s > 0, s, 1.0), 0.0)
    return v[..., :2] * scale[..., None]


def unproject(xy, projection: str = "equidistant") -> np.ndarray:
    """Inverse of :func:`project` on the closed unit disk: unit vectors ``(..., 3)``."""
    xy = np.asarray(xy, dtype=np.float64)
    r = np.hypot(xy[..., 0], xy[..., 1])
    theta = _theta_of_radius(r, projection)
    phi = np.arctan2(xy[..., 1], xy[..., 0])
    st = np.sin(theta)
    return np.stack([st * np.cos(phi), st * np.sin(phi), np.cos(theta)], axis=-1)


# --------------------------------------------------------------------------
# the triangulation
# --------------------------------------------------------------------------
class DirectionTriangulation:
    """One fixed triangulation of a direction set, projected onto the unit disk.

    Parameters
    ----------
    dirs : Directions
        The measured directions (any set: UBO's 81, a :func:`ring_subset`, …).
    projection : {"equidistant", "equal_area", "orthographic"}
        See :func:`project`; equidistant (θ-linear) by default.

    Attributes
    ----------
    points : ndarray, shape (n, 2)
        Projected directions, computed from (θ, φ) in degrees.
    simplices : ndarray, shape (T, 3), int64
        Vertex indices of the triangles; rows sorted ascending, then the rows
        lexicographically (deterministic, independent of Qhull's order).  For a
        collinear set (``dim == 1``) the rows are segments ``(a, b, b)``; for a
        single distinct direction (``dim == 0``) one row ``(k, k, k)``.
    hull_edges : ndarray, shape (E, 2), int64
        Boundary edges of the triangulation (edges of exactly one triangle),
        where the clamp lands; for a collinear set the two end points, each as
        ``(k, k)``.
    hull_simplex : ndarray, shape (E,), int64
        The triangle each boundary edge belongs to.

    A port (drjit renderer, Mitsuba plugin) needs only :attr:`points`,
    :attr:`simplices`, :attr:`hull_edges`, :attr:`hull_simplex` and, for a
    walk-free location, :meth:`grid_table`.
    dim : int
        2 for a proper triangulation, 1 for collinear directions, 0 for one point.

    Notes
    -----
    Points that coincide after projection (e.g. the pole listed twice) are kept
    by index but only the first of them ever gets weight.  Degenerate (zero-area)
    triangles that Qhull may emit for co-circular points are dropped; they cover
    no area, so nothing is lost.
    """

    def __init__(self, dirs: Directions, projection: str = "equidistant"):
        if projection not in PROJECTIONS:
            raise ValueError(f"unknown projection {projection!r}; expected one of {PROJECTIONS}")
        self.dirs = dirs
        self.projection = projection
        th = np.radians(dirs.theta)
        ph = np.radians(dirs.phi)
        r = _radius(th, projection)
        self.points = np.stack([r * np.cos(ph), r * np.sin(ph)], axis=-1)
        self.n = len(dirs)
        self._qhull = None
        self._grid = None
        self._setup()

    # --- construction ----------------------------------------------------
    def _setup(self):
        P = self.points
        # Distinct points in index order: a duplicate direction would make a
        # zero-length segment or a Qhull "coplanar" point.
        _, first = np.unique(np.round(P, 12), axis=0, return_index=True)
        uniq = np.sort(first)
        self._uniq = uniq
        centred = P[uniq] - P[uniq].mean(axis=0)
        sv = np.linalg.svd(centred, compute_uv=False) if len(uniq) > 1 else np.zeros(2)
        if len(uniq) == 1:
            self.dim = 0
        elif len(uniq) == 2 or sv[1] <= 1e-9 * sv[0]:
            self.dim = 1
        else:
            self.dim = 2
        if self.dim == 0:
            k = int(uniq[0])
            self.simplices = np.array([[k, k, k]], dtype=np.int64)
            self.hull_edges = np.zeros((0, 2), np.int64)
            self.hull_simplex = np.zeros(0, np.int64)
        elif self.dim == 1:
            self._setup_line(uniq)
        else:
            self._setup_delaunay(uniq)

    def _setup_line(self, uniq):
        P = self.points
        d = P[uniq[-1]] - P[uniq[0]]
        # the direction of largest spread, so the parameter is well conditioned
        _, _, vt = np.linalg.svd(P[uniq] - P[uniq].mean(axis=0))
        d = vt[0] if np.dot(vt[0], d) >= 0 else -vt[0]
        t = (P[uniq] - P[uniq[0]]) @ d
        order = np.argsort(t, kind="stable")
        self._line_origin = P[uniq[0]].copy()
        self._line_dir = d
        self._line_t = t[order]
        self._line_idx = uniq[order].astype(np.int64)
        a, b = self._line_idx[:-1], self._line_idx[1:]
        self.simplices = np.stack([a, b, b], axis=1)
        ends = self._line_idx[[0, -1]]
        self.hull_edges = np.stack([ends, ends], axis=1)
        self.hull_simplex = np.array([0, len(a) - 1], np.int64)

    def _setup_delaunay(self, uniq):
        from scipy.spatial import Delaunay  # scipy only where a triangulation is built

        P = self.points
        tri = Delaunay(P[uniq])
        # scipy computes find_simplex's affine maps lazily through LAPACK, one
        # tiny call per triangle; with OpenBLAS threads on a busy machine that
        # took ~1 s for 136 triangles.  The same maps in closed form (scipy's
        # layout: T⁻¹ with T's columns r_j − r_2, then r_2).  Were the layout
        # ever to change, _find_fast's check of every λ would send the points
        # to the exhaustive search: slower, never wrong.
        qs = tri.points[tri.simplices]
        tri._transform = np.concatenate(
            [_inv2(np.stack([qs[:, 0] - qs[:, 2], qs[:, 1] - qs[:, 2]], axis=-1)),
             qs[:, 2][:, None, :]], axis=1)
        simp = uniq[tri.simplices]
        A, B, C = P[simp[:, 0]], P[simp[:, 1]], P[simp[:, 2]]
        area2 = np.abs(_cross(B - A, C - A))
        keep = area2 > 1e-12 * area2.max()
        # Canonical order: Qhull's output order (and vertex order) is an accident.
        srt = np.sort(simp, axis=1)
        order = np.lexsort(srt[:, ::-1].T)
        order = order[keep[order]]
        self.simplices = srt[order].astype(np.int64)
        qhull_to_ours = np.full(len(simp) + 1, -1, np.int64)  # last slot: Qhull's -1
        qhull_to_ours[order] = np.arange(len(order))
        self._qhull = tri
        self._qhull_map = qhull_to_ours

        # Affine map (x, y) -> (λ1, λ2) per triangle: λ = M⁻¹ (q − A).
        S = self.simplices
        A, B, C = P[S[:, 0]], P[S[:, 1]], P[S[:, 2]]
        M = np.stack([B - A, C - A], axis=-1)         # (T, 2, 2), columns B−A, C−A
        self._tri_origin = A
        self._tri_minv = _inv2(M)

        # Boundary edges: those of exactly one triangle.
        e = np.concatenate([S[:, [0, 1]], S[:, [1, 2]], S[:, [0, 2]]])
        owner = np.tile(np.arange(len(S)), 3)
        key = e[:, 0] * self.n + e[:, 1]
        _, inv, cnt = np.unique(key, return_inverse=True, return_counts=True)
        bnd = cnt[inv] == 1
        self.hull_edges = e[bnd]
        self.hull_simplex = owner[bnd]
        # Inward normals of the hull edges (the hull is convex, so the mean of
        # the points lies inside): for the inside test of the clamp.
        pa, pb = P[self.hull_edges[:, 0]], P[self.hull_edges[:, 1]]
        tangent = pb - pa
        normal = np.stack([-tangent[:, 1], tangent[:, 0]], axis=-1)
        normal /= np.linalg.norm(normal, axis=-1, keepdims=True)
        centre = P[uniq].mean(axis=0)
        flip = np.einsum("ij,ij->i", centre - pa, normal) < 0
        normal[flip] *= -1
        self._hull_normal = normal

    # --- public API ------------------------------------------------------
    def project(self, vectors) -> np.ndarray:
        """:func:`project` with this triangulation's projection."""
        return project(vectors, self.projection)

    def unproject(self, xy) -> np.ndarray:
        """:func:`unproject` with this triangulation's projection."""
        return unproject(xy, self.projection)

    def locate(self, vectors, method: str = "fast") -> tuple[np.ndarray, np.ndarray]:
        """Vertices and barycentric weights of query directions.

        Parameters
        ----------
        vectors : array_like, shape (N, 3)
            Query directions in the tangent frame.
        method : {"fast", "grid", "reference"}
            ``"fast"``: scipy's ``find_simplex`` plus precomputed affine maps,
            verified; ``"grid"``: a precomputed grid of candidate triangles over
            the disk, verified (no Qhull walk: the layout a GPU port can use);
            ``"reference"``: a per-query loop over all triangles.  All three give
            the same weights (tests prove it).

        Returns
        -------
        index : ndarray, shape (N, 3), int64
            Vertex (direction) indices, a row of :attr:`simplices`.
        weight : ndarray, shape (N, 3), float64
            Barycentric weights, ≥ 0, summing to 1; outside the hull two are
            nonzero (a point of the boundary edge), at a vertex one.
        """
        xy = self.project(np.asarray(vectors, dtype=np.float64).reshape(-1, 3))
        return self.locate_xy(xy, method)

    def locate_xy(self, xy, method: str = "fast") -> tuple[np.ndarray, np.ndarray]:
        """:meth:`locate` for points already projected onto the disk, shape (N, 2)."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        if method == "reference":
            return self._locate_reference(xy)
        if method not in ("fast", "grid"):
            raise ValueError(f"unknown method {method!r}; expected 'fast', 'grid' or 'reference'")
        if self.dim < 2:
            return self._locate_line(xy)
        N = len(xy)
        idx = np.empty((N, 3), np.int64)
        w = np.empty((N, 3), np.float64)
        step = max(1, _CHUNK_ELEMS // (3 * max(1, self._grid_k() if method == "grid" else 1)))
        for c0 in range(0, N, step):
            sl = slice(c0, min(N, c0 + step))
            if method == "fast":
                s, lam = self._find_fast(xy[sl])
            else:
                s, lam = self._find_grid(xy[sl])
            idx[sl], w[sl] = self._finish(xy[sl], s, lam)
        return idx, w

    def dense_weights(self, vectors, method: str = "fast") -> np.ndarray:
        """Weights as a dense ``(N, n)`` matrix (row k: weight of every direction)."""
        idx, w = self.locate(vectors, method)
        out = np.zeros((len(idx), self.n))
        r = np.arange(len(idx))
        for k in range(3):  # one column at a time: (row, vertex) pairs are then unique
            out[r, idx[:, k]] += w[:, k]
        return out

    def interpolate(self, values, vectors, method: str = "fast") -> np.ndarray:
        """Interpolate per-direction ``values`` (shape (n, ...)) at query directions."""
        values = np.asarray(values)
        idx, w = self.locate(vectors, method)
        return np.einsum("nk,nk...->n...", w, values[idx])

    def grid_table(self, res: int | None = None) -> tuple[np.ndarray, float]:
        """The candidate table of ``method="grid"``.

        Returns
        -------
        table : ndarray, shape (res, res, K), int64
            Cell ``[row, col]`` covers ``x ∈ [-1 + 2 col/res, -1 + 2 (col+1)/res)``
            and likewise y by row; it lists every triangle whose bounding box
            meets the cell (a superset of the triangles meeting it), padded
            with -1.
        cell : float
            The cell size ``2 / res``.
        """
        if self.dim < 2:
            raise ValueError("a grid table needs a 2-D triangulation")
        if self._grid is None or (res is not None and self._grid[0].shape[0] != res):
            self._grid = self._build_grid(res or self._default_grid_res())
        return self._grid

    # --- fast path pieces ------------------------------------------------
    def _bary(self, xy, s):
        """(λ0, λ1, λ2) of points in triangles ``s`` (broadcast: xy (..., 2), s (...))."""
        d = xy - self._tri_origin[s]
        lam = np.einsum("...ij,...j->...i", self._tri_minv[s], d)
        return np.concatenate([1 - lam.sum(axis=-1, keepdims=True), lam], axis=-1)

    def _find_fast(self, xy):
        s = self._qhull_map[self._qhull.find_simplex(xy)]
        lam = np.zeros((len(xy), 3))
        ok = s >= 0
        lam[ok] = self._bary(xy[ok], s[ok])
        # Qhull's own tolerance, or a dropped zero-area triangle: re-check
        # those with the exhaustive search rather than trust the walk.
        bad = ok & (lam.min(axis=1) < -WEIGHT_TOL)
        s[bad] = -2
        return s, lam

    def _default_grid_res(self) -> int:
        # About 4 cells per triangle keeps the candidate lists short.
        return int(max(8, min(256, np.ceil(np.sqrt(4 * len(self.simplices)) * 2))))

    def _build_grid(self, res):
        P = self.points
        S = self.simplices
        lo = P[S].min(axis=1) - 1e-9
        hi = P[S].max(axis=1) + 1e-9
        c_lo = np.clip(np.floor((lo + 1) / 2 * res), 0, res - 1).astype(int)
        c_hi = np.clip(np.floor((hi + 1) / 2 * res), 0, res - 1).astype(int)
        cells = [[[] for _ in range(res)] for _ in range(res)]
        for t in range(len(S)):
            for row in range(c_lo[t, 1], c_hi[t, 1] + 1):
                for col in range(c_lo[t, 0], c_hi[t, 0] + 1):
                    cells[row][col].append(t)
        K = max(1, max(len(c) for rowc in cells for c in rowc))
        table = np.full((res, res, K), -1, np.int64)
        for row in range(res):
            for col in range(res):
                c = cells[row][col]
                table[row, col, :len(c)] = c
        return table, 2.0 / res

    def _grid_k(self):
        return self.grid_table()[0].shape[2]

    def _find_grid(self, xy):
        table, cell = self.grid_table()
        res = table.shape[0]
        col = np.clip(np.floor((xy[:, 0] + 1) / cell), 0, res - 1).astype(np.int64)
        row = np.clip(np.floor((xy[:, 1] + 1) / cell), 0, res - 1).astype(np.int64)
        cand = table[row, col]                                      # (N, K)
        valid = cand >= 0
        lam = self._bary(xy[:, None, :], np.where(valid, cand, 0))   # (N, K, 3)
        score = np.where(valid, lam.min(axis=-1), -np.inf)
        best = np.argmax(score, axis=1)
        r = np.arange(len(xy))
        s = cand[r, best]
        lam = lam[r, best]
        s = np.where(score[r, best] >= -WEIGHT_TOL, s, -1)
        return s, lam

    def _search_all(self, xy):
        """Exhaustive vectorised search: best triangle of each point and its λ."""
        T = len(self.simplices)
        s = np.empty(len(xy), np.int64)
        lam = np.empty((len(xy), 3))
        score = np.empty(len(xy))
        step = max(1, _CHUNK_ELEMS // (3 * T))
        allt = np.arange(T)
        for c0 in range(0, len(xy), step):
            sl = slice(c0, c0 + step)
            l_all = self._bary(xy[sl, None, :], allt[None, :])       # (k, T, 3)
            sc = l_all.min(axis=-1)
            b = np.argmax(sc, axis=1)
            r = np.arange(len(b))
            s[sl], lam[sl], score[sl] = b, l_all[r, b], sc[r, b]
        return s, lam, score

    def _clamp(self, xy):
        """Nearest point of the hull boundary: (triangle, λ) with 2 nonzero weights,
        and whether the point actually lies inside the hull."""
        P = self.points
        E = self.hull_edges
        ax, ay = P[E[:, 0], 0], P[E[:, 0], 1]
        dx, dy = P[E[:, 1], 0] - ax, P[E[:, 1], 1] - ay
        inv_len2 = 1.0 / (dx * dx + dy * dy)
        nx, ny = self._hull_normal[:, 0], self._hull_normal[:, 1]
        inside = np.ones(len(xy), bool)
        best_e = np.empty(len(xy), np.int64)
        best_t = np.empty(len(xy))
        step = max(1, _CHUNK_ELEMS // (4 * len(E)))
        for c0 in range(0, len(xy), step):
            # component-wise on (k, E) arrays: 2x faster than einsum on (k, E, 2)
            rx = xy[c0:c0 + step, 0:1] - ax
            ry = xy[c0:c0 + step, 1:2] - ay
            t = np.clip((rx * dx + ry * dy) * inv_len2, 0.0, 1.0)
            dist2 = (rx - t * dx) ** 2 + (ry - t * dy) ** 2
            e = np.argmin(dist2, axis=1)
            r = np.arange(len(e))
            best_e[c0:c0 + step], best_t[c0:c0 + step] = e, t[r, e]
            inside[c0:c0 + step] = (rx * nx + ry * ny).min(axis=1) >= -WEIGHT_TOL
        s = self.hull_simplex[best_e]
        lam = np.zeros((len(xy), 3))
        simp = self.simplices[s]
        r = np.arange(len(xy))
        # put (1 − t, t) on the edge's two vertices inside the triangle's row
        pos_a = np.argmax(simp == E[best_e, 0][:, None], axis=1)
        pos_b = np.argmax(simp == E[best_e, 1][:, None], axis=1)
        lam[r, pos_a] = 1 - best_t
        lam[r, pos_b] += best_t
        return s, lam, inside

    def _finish(self, xy, s, lam):
        """Clamp the points outside, re-search the doubtful ones, snap weights."""
        s = s.copy()
        lam = lam.copy()
        out = s == -1
        if out.any():
            so, lo, inside = self._clamp(xy[out])
            oi = np.flatnonzero(out)
            s[oi[~inside]] = so[~inside]
            lam[oi[~inside]] = lo[~inside]
            s[oi[inside]] = -2   # inside after all: search exhaustively
        doubt = s == -2
        if doubt.any():
            di = np.flatnonzero(doubt)
            sd, ld, score = self._search_all(xy[di])
            hit = score >= -WEIGHT_TOL
            s[di[hit]], lam[di[hit]] = sd[hit], ld[hit]
            if (~hit).any():
                so, lo, _ = self._clamp(xy[di[~hit]])
                s[di[~hit]], lam[di[~hit]] = so, lo
        return self.simplices[s], _snap(lam)

    # --- collinear sets --------------------------------------------------
    def _locate_line(self, xy):
        N = len(xy)
        if self.dim == 0:
            return (np.broadcast_to(self.simplices[0], (N, 3)).copy(),
                    np.tile([1.0, 0.0, 0.0], (N, 1)))
        t = np.clip((xy - self._line_origin) @ self._line_dir, self._line_t[0], self._line_t[-1])
        seg = np.clip(np.searchsorted(self._line_t, t, side="right") - 1, 0, len(self._line_t) - 2)
        t0, t1 = self._line_t[seg], self._line_t[seg + 1]
        f = (t - t0) / (t1 - t0)
        lam = np.stack([1 - f, f, np.zeros(N)], axis=-1)
        return self.simplices[seg], _snap(lam)

    # --- the plain reference --------------------------------------------
    def _locate_reference(self, xy):
        """Per-query loop: test every triangle (areas by Cramer's rule, not the
        precomputed maps); outside, walk every boundary edge for the nearest
        point.  Slow; the definition the fast paths are tested against."""
        N = len(xy)
        idx = np.empty((N, 3), np.int64)
        w = np.empty((N, 3))
        P = self.points
        S = self.simplices
        if self.dim == 0:
            return self._locate_line(xy)
        if self.dim == 1:
            # The hull is the segment between the two extreme points; along a
            # line the nearest point of the polyline is the clamped projection.
            for k in range(N):
                best = None
                for j, (a, b, _) in enumerate(S):
                    pa, pb = P[a], P[b]
                    d = pb - pa
                    f = min(1.0, max(0.0, float(np.dot(xy[k] - pa, d) / np.dot(d, d))))
                    dist = float(np.sum((pa + f * d - xy[k]) ** 2))
                    if best is None or dist < best[0]:
                        best = (dist, j, f)
                _, j, f = best
                idx[k] = S[j]
                w[k] = _snap(np.array([[1 - f, f, 0.0]]))[0]
            return idx, w
        A, B, C = P[S[:, 0]], P[S[:, 1]], P[S[:, 2]]
        area = _cross(B - A, C - A)
        for k in range(N):
            q = xy[k]
            lam = np.stack([_cross(B - q, C - q), _cross(C - q, A - q), _cross(A - q, B - q)],
                           axis=-1) / area[:, None]
            sc = lam.min(axis=1)
            j = int(np.argmax(sc))
            if sc[j] >= -WEIGHT_TOL:
                idx[k] = S[j]
                w[k] = _snap(lam[j][None])[0]
                continue
            best = None
            for e, (a, b) in enumerate(self.hull_edges):
                pa, pb = P[a], P[b]
                d = pb - pa
                f = min(1.0, max(0.0, float(np.dot(q - pa, d) / np.dot(d, d))))
                dist = float(np.sum((pa + f * d - q) ** 2))
                if best is None or dist < best[0]:
                    best = (dist, e, f)
            _, e, f = best
            a, b = self.hull_edges[e]
            row = S[self.hull_simplex[e]]
            lam = np.where(row == a, 1 - f, 0.0) + np.where(row == b, f, 0.0)
            idx[k] = row
            w[k] = _snap(lam[None])[0]
        return idx, w


def _inv2(M):
    """Inverses of 2×2 matrices ``(..., 2, 2)`` in closed form (NaN where singular,
    as scipy marks degenerate simplices)."""
    a, b, c, d = M[..., 0, 0], M[..., 0, 1], M[..., 1, 0], M[..., 1, 1]
    det = a * d - b * c
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = np.stack([np.stack([d, -b], -1), np.stack([-c, a], -1)], -2) / det[..., None, None]
    inv[det == 0] = np.nan
    return inv


def _cross(a, b):
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def _snap(lam):
    """Clip rounding-level negatives and drop weights below WEIGHT_TOL, so that a
    measured direction gets weight exactly 1; renormalise to sum 1."""
    lam = np.where(lam < WEIGHT_TOL, 0.0, lam)
    return lam / lam.sum(axis=-1, keepdims=True)


@lru_cache(maxsize=32)
def triangulation(dirs: Directions, projection: str = "equidistant") -> DirectionTriangulation:
    """The :class:`DirectionTriangulation` of ``dirs``, built once per set."""
    return DirectionTriangulation(dirs, projection)
