"""Tests of stimuli.materials.interp: triangulated direction weights, periodic bilinear texels,
and the full BTF lookup through a substitution index."""
import numpy as np
import pytest

from stimuli.materials.btf import BTF
from stimuli.materials.directions import Directions, angles_to_vector, ring_subset, ubo81
from stimuli.materials.interp import bilinear_weights, btf_lookup
from stimuli.materials.triangulation import PROJECTIONS, DirectionTriangulation, project, triangulation, unproject
from stimuli.reduction.reconstruction import reconstruct_btf

SETS = {
    "ubo81": ubo81(),
    "ring1": ring_subset(ubo81(), 1),    # collinear (all φ = 0)
    "ring2": ring_subset(ubo81(), 2),    # collinear (φ = 0, 180)
    "ring3": ring_subset(ubo81(), 3),
    "ring4": ring_subset(ubo81(), 4),    # covers only part of the hemisphere
    "ring6": ring_subset(ubo81(), 6),
}

DELTA = 1e-6  # radians


def random_dirs(n, seed=0, below=0.0):
    """Uniform on the upper hemisphere; a fraction ``below`` flipped under the horizon."""
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(n, 3))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[:, 2] = np.abs(q[:, 2])
    flip = rng.random(n) < below
    q[flip, 2] *= -1
    return q


def rotate_small(q, delta, seed=1):
    """Rotate each unit vector by ``delta`` radians in a random tangent direction."""
    rng = np.random.default_rng(seed)
    r = rng.normal(size=q.shape)
    r -= np.sum(r * q, axis=1, keepdims=True) * q
    r /= np.linalg.norm(r, axis=1, keepdims=True)
    return np.cos(delta) * q + np.sin(delta) * r


def dense(tri, q, method="fast"):
    return tri.dense_weights(q, method)


# --------------------------------------------------------------------------
# weights
# --------------------------------------------------------------------------
@pytest.mark.parametrize("name", list(SETS))
def test_weights_nonnegative_and_sum_to_one(name):
    tri = triangulation(SETS[name])
    idx, w = tri.locate(random_dirs(4000, below=0.1))
    assert idx.shape == w.shape == (4000, 3)
    assert w.min() >= 0
    np.testing.assert_allclose(w.sum(axis=1), 1.0, atol=1e-14)
    assert idx.min() >= 0 and idx.max() < len(SETS[name])


@pytest.mark.parametrize("method", ["fast", "grid", "reference"])
@pytest.mark.parametrize("name", list(SETS))
def test_exact_at_measured_directions(name, method):
    d = SETS[name]
    tri = triangulation(d)
    if tri.dim < 2 and method == "grid":
        # a collinear set has no triangles to tabulate; "grid" falls back to the line
        assert tri.dim == 1
        with pytest.raises(ValueError, match="2-D"):
            tri.grid_table()
    np.testing.assert_array_equal(dense(tri, d.vectors, method), np.eye(len(d)))


@pytest.mark.parametrize("projection", PROJECTIONS)
def test_linear_precision_inside_hull(projection):
    d = ubo81()
    tri = DirectionTriangulation(d, projection)
    q = random_dirs(3000, seed=3)
    q = q[np.degrees(np.arccos(q[:, 2])) < 70]        # inside the 75° ring's polygon
    idx, w = tri.locate(q)
    np.testing.assert_allclose(np.einsum("nk,nkj->nj", w, tri.points[idx]),
                               tri.project(q), atol=1e-13)


def test_outside_hull_clamps_to_nearest_boundary_point():
    tri = triangulation(ubo81())
    q = random_dirs(1200, seed=4)
    q = q[np.degrees(np.arccos(q[:, 2])) > 76]
    idx, w = tri.locate(q)
    assert np.all(np.count_nonzero(w, axis=1) <= 2)
    p = np.einsum("nk,nkj->nj", w, tri.points[idx])
    xy = tri.project(q)
    # nearest point of the 24-gon by dense sampling of its edges
    P = tri.points
    E = tri.hull_edges
    f = np.linspace(0, 1, 501)
    samples = (P[E[:, 0], None, :] * (1 - f[:, None]) + P[E[:, 1], None, :] * f[:, None]).reshape(-1, 2)
    nearest = np.min(np.linalg.norm(xy[:, None, :] - samples[None], axis=-1), axis=1)
    got = np.linalg.norm(xy - p, axis=1)
    assert np.all(got <= nearest + 1e-12)
    assert np.all(got >= nearest - 2.5e-4)  # half the sampling step of the edges


def test_below_horizon_is_the_horizon():
    tri = triangulation(ubo81())
    q = random_dirs(500, seed=5)
    q[:, 2] = 0.0
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    under = q.copy()
    under[:, 2] = -0.3
    np.testing.assert_array_equal(dense(tri, under), dense(tri, q))


# --------------------------------------------------------------------------
# continuity
# --------------------------------------------------------------------------
def lipschitz_bound(tri):
    """A generous bound on |Δw|₁ per radian: barycentrics change by at most
    1/altitude per unit of disk distance, the projection stretches by ≤ 2/π·(π/2)."""
    P = tri.points
    S = tri.simplices
    A, B, C = P[S[:, 0]], P[S[:, 1]], P[S[:, 2]]
    area2 = np.abs((B - A)[:, 0] * (C - A)[:, 1] - (B - A)[:, 1] * (C - A)[:, 0])
    longest = np.max([np.linalg.norm(B - A, axis=1), np.linalg.norm(C - B, axis=1),
                      np.linalg.norm(A - C, axis=1)], axis=0)
    min_alt = np.min(area2 / longest)
    return 3 * 2.0 / min_alt * 1.5  # 3 weights, each ≤ 2/altitude per unit, slack


@pytest.mark.parametrize("name", ["ubo81", "ring3", "ring6"])
def test_continuity_random_perturbations(name):
    tri = triangulation(SETS[name])
    q = random_dirs(3000, seed=6)
    change = np.abs(dense(tri, rotate_small(q, DELTA)) - dense(tri, q)).sum(axis=1)
    assert change.max() < lipschitz_bound(tri) * DELTA


def test_continuity_across_every_interior_edge():
    tri = triangulation(ubo81())
    S = tri.simplices
    e = np.concatenate([S[:, [0, 1]], S[:, [1, 2]], S[:, [0, 2]]])
    key, cnt = np.unique(e[:, 0] * 1000 + e[:, 1], return_counts=True)
    interior = np.stack([key[cnt == 2] // 1000, key[cnt == 2] % 1000], axis=1)
    f = np.array([0.2, 0.5, 0.8])
    xy = (tri.points[interior[:, 0], None] * (1 - f[:, None])
          + tri.points[interior[:, 1], None] * f[:, None]).reshape(-1, 2)
    q = tri.unproject(xy)
    bound = lipschitz_bound(tri) * DELTA
    for seed in range(4):
        a, b = dense(tri, rotate_small(q, DELTA, seed)), dense(tri, rotate_small(q, -DELTA, seed))
        assert np.abs(a - b).sum(axis=1).max() < 2 * bound
        # the two sides really are different triangles for many points
    ia, _ = tri.locate(rotate_small(q, DELTA, 0))
    ib, _ = tri.locate(rotate_small(q, -DELTA, 0))
    assert np.mean(np.any(np.sort(ia, axis=1) != np.sort(ib, axis=1), axis=1)) > 0.3


@pytest.mark.parametrize("phi", [0.0, 7.5, 3.0, 200.0])
def test_continuity_across_outer_boundary(phi):
    """θ from 74.9° through 75° (the ring, or the 24-gon's chord between ring
    directions) to 89°: steps of 1e-6 rad up to 75.1°, then of 1e-4 rad."""
    tri = triangulation(ubo81())
    fine = np.arange(np.radians(74.9), np.radians(75.1), DELTA)
    coarse = np.arange(fine[-1], np.radians(89.0), 100 * DELTA)
    theta = np.degrees(np.concatenate([fine, coarse[1:]]))
    q = angles_to_vector(theta, np.full_like(theta, phi))
    w = dense(tri, q)
    step = np.abs(np.diff(w, axis=0)).sum(axis=1) / np.diff(np.radians(theta))
    assert step.max() < lipschitz_bound(tri)
    # beyond the polygon the clamp is in force: two weights at most; on a ring
    # direction (φ = 0) or a chord's midpoint (φ = 7.5°, the ray is normal to
    # the edge) the foot does not move, so the weights stay constant
    beyond = theta > 75.5
    assert np.all(np.count_nonzero(w[beyond], axis=1) <= 2)
    if phi in (0.0, 7.5):
        np.testing.assert_allclose(w[beyond], np.broadcast_to(w[-1], w[beyond].shape), atol=1e-12)


@pytest.mark.parametrize("theta", [80.0, 89.9])
@pytest.mark.parametrize("phi0", [0.0, 15.0])
def test_continuity_along_boundary_past_hull_vertices(theta, phi0):
    """Outside the hull the nearest edge switches at the hull vertices' azimuths."""
    tri = triangulation(ubo81())
    phi = np.degrees(np.arange(np.radians(phi0 - 0.3), np.radians(phi0 + 0.3), DELTA))
    w = dense(tri, angles_to_vector(np.full_like(phi, theta), phi))
    assert np.abs(np.diff(w, axis=0)).sum(axis=1).max() < lipschitz_bound(tri) * DELTA


def test_continuity_at_the_pole_and_the_horizon():
    tri = triangulation(ubo81())
    pole = np.array([[0.0, 0.0, 1.0]] * 200)
    change = np.abs(dense(tri, rotate_small(pole, DELTA)) - dense(tri, pole)).sum(axis=1)
    assert change.max() < lipschitz_bound(tri) * DELTA
    h = random_dirs(200, seed=8)
    h[:, 2] = 0.0
    h /= np.linalg.norm(h, axis=1, keepdims=True)
    change = np.abs(dense(tri, rotate_small(h, DELTA)) - dense(tri, h)).sum(axis=1)
    assert change.max() < lipschitz_bound(tri) * DELTA


def test_collinear_set_is_continuous_and_piecewise_linear():
    tri = triangulation(SETS["ring2"])
    assert tri.dim == 1
    q = random_dirs(3000, seed=9)
    change = np.abs(dense(tri, rotate_small(q, DELTA)) - dense(tri, q)).sum(axis=1)
    assert change.max() < 1e-4
    # on the line itself (φ = 0 / 180) it is linear interpolation in θ
    idx, w = tri.locate(angles_to_vector([22.5], [0.0]))
    th = SETS["ring2"].theta[idx[0]]
    assert np.isclose(np.dot(w[0], th), 22.5)


# --------------------------------------------------------------------------
# fast == reference
# --------------------------------------------------------------------------
@pytest.mark.parametrize("name", list(SETS))
def test_fast_and_grid_equal_reference(name):
    tri = triangulation(SETS[name])
    q = random_dirs(3000, seed=10, below=0.05)
    ref = dense(tri, q, "reference")
    np.testing.assert_allclose(dense(tri, q, "fast"), ref, atol=1e-12)
    if tri.dim == 2:
        np.testing.assert_allclose(dense(tri, q, "grid"), ref, atol=1e-12)


@pytest.mark.parametrize("projection", ["equal_area", "orthographic"])
def test_fast_equals_reference_other_projections(projection):
    tri = DirectionTriangulation(ubo81(), projection)
    q = random_dirs(2000, seed=11)
    ref = dense(tri, q, "reference")
    np.testing.assert_allclose(dense(tri, q, "fast"), ref, atol=1e-12)
    np.testing.assert_allclose(dense(tri, q, "grid"), ref, atol=1e-12)


def test_fast_equals_reference_on_edges_and_vertices():
    """Points exactly on shared edges and on the hull, where ties are broken."""
    tri = triangulation(ubo81())
    S = tri.simplices
    f = np.linspace(0, 1, 7)
    xy = (tri.points[S[:, 0], None] * (1 - f[:, None]) + tri.points[S[:, 1], None] * f[:, None])
    q = tri.unproject(xy.reshape(-1, 2))
    np.testing.assert_allclose(dense(tri, q, "fast"), dense(tri, q, "reference"), atol=1e-12)
    np.testing.assert_allclose(dense(tri, q, "grid"), dense(tri, q, "reference"), atol=1e-12)


def test_triangulation_is_deterministic_and_canonical():
    a, b = DirectionTriangulation(ubo81()), DirectionTriangulation(ubo81())
    np.testing.assert_array_equal(a.simplices, b.simplices)
    assert np.all(np.diff(a.simplices, axis=1) > 0)
    assert len(a.hull_edges) == 24
    np.testing.assert_allclose(unproject(project(ubo81().vectors)), ubo81().vectors, atol=1e-15)


def test_affine_maps_given_to_qhull_match_its_own():
    """The closed-form maps handed to scipy (its LAPACK path is slow here) are
    the ones it would compute, and find_simplex finds the same triangles."""
    from scipy.spatial import Delaunay

    tri = DirectionTriangulation(ring_subset(ubo81(), 6))
    own = Delaunay(tri._qhull.points)
    np.testing.assert_allclose(tri._qhull.transform, own.transform, atol=1e-12)
    xy = tri.project(random_dirs(2000, seed=24))
    np.testing.assert_array_equal(tri._qhull.find_simplex(xy), own.find_simplex(xy))


def test_degenerate_sets():
    one = Directions([30.0], [45.0])
    tri = DirectionTriangulation(one)
    idx, w = tri.locate(random_dirs(10))
    assert np.all(idx == 0) and np.all(w[:, 0] == 1)
    dup = Directions([0.0, 0.0, 30, 30, 30], [0.0, 90.0, 0, 120, 240])  # pole twice
    tri = DirectionTriangulation(dup)
    q = random_dirs(500, seed=12)
    np.testing.assert_allclose(dense(tri, q), dense(tri, q, "reference"), atol=1e-12)
    assert np.all(dense(tri, q)[:, 1] == 0)


# --------------------------------------------------------------------------
# bilinear texels
# --------------------------------------------------------------------------
def test_bilinear_texel_centres_and_wrap():
    H, W = 3, 4
    x, y = np.meshgrid(np.arange(W), np.arange(H))
    rows, cols, w = bilinear_weights((x.ravel() + 0.5) / W, (y.ravel() + 0.5) / H, H, W)
    np.testing.assert_array_equal(w[:, 0], 1.0)
    np.testing.assert_array_equal(rows[:, 0], y.ravel())
    np.testing.assert_array_equal(cols[:, 0], x.ravel())
    # u = 0.999: between the last column's centre (0.875) and the first's (1.125)
    rows, cols, w = bilinear_weights([0.999], [0.5 / H], H, W)
    assert set(cols[0]) == {W - 1, 0}
    np.testing.assert_allclose(w[0, cols[0] == W - 1].sum(), 1 - (0.999 * W - 3.5))
    np.testing.assert_allclose(w[0, cols[0] == 0].sum(), 0.999 * W - 3.5)
    # u = 0.001 blends the same two columns; v wraps the same way
    _, cols, w = bilinear_weights([0.001], [0.0], H, W)
    assert set(cols[0]) == {W - 1, 0}
    rows, _, w = bilinear_weights([0.5], [0.0], H, W)
    assert set(rows[0]) == {H - 1, 0}
    np.testing.assert_allclose(w.sum(axis=1), 1)


def test_bilinear_is_periodic_and_continuous():
    H, W = 5, 3
    rng = np.random.default_rng(13)
    img = rng.random((H, W))
    u, v = rng.random(1000), rng.random(1000)

    def f(u, v):
        r, c, w = bilinear_weights(u, v, H, W)
        return np.sum(w * img[r, c], axis=1)

    np.testing.assert_allclose(f(u, v), f(u + 1, v - 2), atol=1e-12)
    assert np.abs(f(u + 1e-7, v) - f(u, v)).max() < 1e-7 * 2 * W
    # across the seam
    assert abs(f(np.array([1 - 1e-9]), np.array([0.3]))[0] - f(np.array([0.0]), np.array([0.3]))[0]) < 1e-7


# --------------------------------------------------------------------------
# the full lookup
# --------------------------------------------------------------------------
@pytest.fixture(scope="module")
def btf():
    """ni ≠ nv and H ≠ W, so a transposed axis or coordinate shows."""
    rng = np.random.default_rng(14)
    lights = ring_subset(ubo81(), 3)      # 16
    views = ring_subset(ubo81(), 6)       # 31
    imgs = rng.random((len(views), len(lights), 5, 3, 3)).astype(np.float32)
    return BTF(imgs, lights, views)


def brute_lookup(btf, index, wi, wo, u, v):
    """Dense-weight formulation, independent of btf_lookup's gather code."""
    imgs = reconstruct_btf(btf, index).images if index is not None else btf.images
    wl = triangulation(btf.lights).dense_weights(wi, "reference")   # (N, ni)
    wv = triangulation(btf.views).dense_weights(wo, "reference")    # (N, nv)
    H, W = btf.shape_xy
    rows, cols, wt = bilinear_weights(u, v, H, W)
    out = np.zeros((len(u), 3))
    for k in range(4):
        texel = imgs[:, :, rows[:, k], cols[:, k]].astype(np.float64)  # (nv, ni, N, 3)
        out += wt[:, k, None] * np.einsum("vinc,nv,ni->nc", texel, wv, wl)
    return out


def test_lookup_at_measured_directions_and_texel_centres_is_exact(btf):
    H, W = btf.shape_xy
    rng = np.random.default_rng(15)
    n = 400
    i = rng.integers(btf.ni, size=n)
    v = rng.integers(btf.nv, size=n)
    y = rng.integers(H, size=n)
    x = rng.integers(W, size=n)
    got = btf_lookup(btf, None, btf.lights.vectors[i], btf.views.vectors[v],
                     (x + 0.5) / W, (y + 0.5) / H)
    np.testing.assert_array_equal(got.astype(np.float32), btf.images[v, i, y, x])


def substitution_like(btf, seed):
    """A valid index: a random preserved set, every other image → a preserved one."""
    rng = np.random.default_rng(seed)
    N = btf.n_images
    preserved = rng.random(N) < 0.3
    preserved[0] = True
    idx = np.full(N, -1, np.int32)
    pool = np.flatnonzero(preserved)
    sub = np.flatnonzero(~preserved)
    idx[sub] = rng.choice(pool, size=sub.size)
    return idx


def test_lookup_through_substitution_index(btf):
    index = substitution_like(btf, 16)
    H, W = btf.shape_xy
    # at measured directions and texel centres: the substitute's stored value
    m = np.flatnonzero(index >= 0)[:50]
    i, v = m % btf.ni, m // btf.ni
    got = btf_lookup(btf, index, btf.lights.vectors[i], btf.views.vectors[v],
                     np.full(len(m), 0.5 / W), np.full(len(m), 1.5 / H))
    s = index[m]
    np.testing.assert_array_equal(got.astype(np.float32), btf.images[s // btf.ni, s % btf.ni, 1, 0])
    # anywhere: the same as looking up the reconstructed BTF (eq. 2)
    rng = np.random.default_rng(17)
    wi, wo = random_dirs(300, seed=18), random_dirs(300, seed=19)
    u, v = rng.random(300), rng.random(300)
    np.testing.assert_allclose(btf_lookup(btf, index, wi, wo, u, v),
                               btf_lookup(reconstruct_btf(btf, index), None, wi, wo, u, v),
                               rtol=0, atol=1e-12)


@pytest.mark.parametrize("with_index", [False, True])
def test_lookup_equals_dense_brute_force(btf, with_index):
    index = substitution_like(btf, 20) if with_index else None
    rng = np.random.default_rng(21)
    n = 500
    wi, wo = random_dirs(n, seed=22, below=0.05), random_dirs(n, seed=23)
    u, v = rng.uniform(-1, 2, n), rng.uniform(-1, 2, n)
    want = brute_lookup(btf, index, wi, wo, u, v)
    for method in ("fast", "grid", "reference"):
        np.testing.assert_allclose(btf_lookup(btf, index, wi, wo, u, v, method=method, chunk=97),
                                   want, rtol=0, atol=1e-12)


def test_lookup_orientation_and_axes():
    """Values that encode their own (i, v, y, x) come back from the right slots."""
    lights, views = ring_subset(ubo81(), 3), ring_subset(ubo81(), 6)
    H, W = 4, 7
    v_, i_, y_, x_ = np.meshgrid(np.arange(len(views)), np.arange(len(lights)),
                                 np.arange(H), np.arange(W), indexing="ij")
    imgs = np.stack([i_ + 100.0 * v_, y_, x_], axis=-1).astype(np.float32)
    b = BTF(imgs, lights, views)
    # light 5, view 20, between columns 2 and 3 at row 1
    got = btf_lookup(b, None, lights.vectors[[5]], views.vectors[[20]],
                     [(2.5 + 0.5) / W], [(1 + 0.5) / H])
    np.testing.assert_allclose(got[0], [5 + 2000, 1, 2.5], atol=1e-5)


def test_lookup_float16_and_input_errors(btf):
    b16 = BTF(btf.images.astype(np.float16), btf.lights, btf.views)
    q = random_dirs(20)
    u = np.linspace(0, 1, 20)
    np.testing.assert_allclose(btf_lookup(b16, None, q, q, u, u),
                               btf_lookup(btf, None, q, q, u, u), atol=2e-3)
    with pytest.raises(ValueError, match="same number"):
        btf_lookup(btf, None, q, q[:5], u, u)
    with pytest.raises(ValueError, match="index"):
        btf_lookup(btf, np.zeros(3, np.int32), q, q, u, u)
    with pytest.raises(ValueError, match="unknown method"):
        triangulation(ubo81()).locate(q, "nearest")
