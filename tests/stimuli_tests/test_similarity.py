"""Similarity matrix A (Section 5): the fast kernel against a float64 brute force."""
import numpy as np
import pytest

from stimuli.reduction import similarity as S
from stimuli.materials.btf import BTF
from stimuli.colour import linear_to_lstar
from stimuli.materials.directions import hemi_dist_matrix, ring_subset, ubo81

TOL = 1e-4  # L*, docs/architecture.md, "Similarity and substitution"


def real_like_btf(ni, nv, H, W, seed=0):
    """A small BTF with parallax, shading and a highlight: A spreads over 0–50 L*."""
    lights = ring_subset(ubo81(), 3).subset(np.arange(ni))
    views = ring_subset(ubo81(), 2).subset(np.arange(nv))
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:H, 0:W] * (2 * np.pi / np.array([H, W])[:, None, None])
    h = sum(rng.uniform(0.2, 1) * np.sin(kx * x + ky * y + rng.uniform(0, 6.3))
            for kx, ky in rng.integers(1, 4, (4, 2)))
    gy, gx = np.gradient(h, axis=(0, 1))
    nrm = np.stack([-3 * gx, -3 * gy, np.ones_like(h)], -1)
    nrm /= np.linalg.norm(nrm, axis=-1, keepdims=True)
    alb = 0.25 + 0.2 * (h - h.min()) / np.ptp(h)
    img = np.empty((nv, ni, H, W, 3), np.float32)
    for v, vd in enumerate(views.vectors):
        shift = int(round(np.tan(np.radians(views.theta[v])) * 2))
        a, n_ = np.roll(alb, shift, axis=1), np.roll(nrm, shift, axis=1)
        for i, ld in enumerate(lights.vectors):
            hv = (ld + vd) / np.linalg.norm(ld + vd)
            dif = 0.02 + np.clip(n_ @ ld, 0, None)
            spec = 0.6 * np.clip(n_ @ hv, 0, None) ** 40
            img[v, i] = (a * dif)[..., None] * np.array([1.0, 0.9, 0.75]) + spec[..., None]
    return BTF(img, lights, views, {"recipe": "test", "seed": seed})


@pytest.fixture(scope="module")
def btf():
    return real_like_btf(13, 9, 16, 12, seed=3)  # ni != nv, H != W


@pytest.fixture(scope="module")
def brute(btf):
    return S.similarity_bruteforce(S.lstar_stack(btf, np.float64))


def test_lstar_stack_layout(btf):
    L = S.lstar_stack(btf, chunk_images=5)
    assert L.shape == (btf.ni * btf.nv, 16 * 12) and L.dtype == np.float32
    for i, v in [(0, 0), (12, 0), (3, 8), (12, 8)]:
        ref = linear_to_lstar(btf.image(i, v)).reshape(-1)
        np.testing.assert_allclose(L[v * btf.ni + i], ref, atol=2e-5)


def test_plain_kernel_equals_bruteforce(btf, brute):
    L = S.lstar_stack(btf)
    sim = S.similarity_matrix(L, btf.ni, btf.nv)
    assert sim.A.dtype == np.float32 and np.all(np.isfinite(sim.A))
    assert np.abs(sim.A - brute).max() < TOL
    assert S.is_symmetric(sim.A) and np.all(np.diag(sim.A) == 0)
    assert sim.stats["evaluated"] == sim.stats["pairs"] and sim.skipped == 0


def test_naive_equals_bruteforce(btf, brute):
    A = S.similarity_naive(S.lstar_stack(btf), block=7)
    assert np.abs(A - brute).max() < TOL


@pytest.mark.parametrize("eta,eps_max", [(0.8, 18.0), (0.5, 6.0), (2.0, 9.0), (0.0, 3.0), (0.8, None)])
def test_skips_are_exact(btf, brute, eta, eps_max):
    L = S.lstar_stack(btf)
    sim = S.similarity_matrix(L, btf.ni, btf.nv, btf.views, eta=eta, eps_max=eps_max,
                              shape_xy=btf.shape_xy)
    A = sim.A
    assert S.is_symmetric(A)
    fin = np.isfinite(A)
    assert np.abs(A[fin] - brute[fin]).max() < TOL
    assert np.all(np.isposinf(A[~fin]))
    vi = np.arange(btf.ni * btf.nv) // btf.ni
    near = hemi_dist_matrix(btf.views)[vi][:, vi] < eta
    off = ~np.eye(A.shape[0], dtype=bool)
    assert np.all(~fin[~near & off]), "a pair beyond eta was computed"
    if eps_max is None:
        assert np.all(fin[near])
    else:
        # every pair the substitution can use is present ...
        assert np.all(fin[near & (brute < eps_max + 1e-3)])
        # ... and a bound-skipped pair really is >= eps_max
        assert np.all(brute[near & ~fin] >= eps_max)
    st = sim.stats
    assert st["masked_view"] + sum(st["skipped_bound"]) + st["evaluated"] == st["pairs"]
    assert st["masked_view"] == int((~near & off).sum() // 2)
    assert sim.covers(eps_max if eps_max is not None else 1e9, eta)
    assert not sim.covers(3.0, eta + 0.1)


def test_bound_skips_something_on_real_like_data(btf):
    sim = S.similarity_matrix(S.lstar_stack(btf), btf.ni, btf.nv, btf.views, eta=2.0,
                              eps_max=6.0, shape_xy=btf.shape_xy)
    assert sum(sim.stats["skipped_bound"]) > 0.2 * sim.stats["pairs"]


def test_pyramid_is_a_lower_bound_for_odd_sizes():
    rng = np.random.default_rng(0)
    H, W = 13, 10
    L = (rng.random((20, H * W)) * 60 + 20 * rng.random((20, 1))).astype(np.float32)
    C, off = S.pyramid(L, (H, W), grids=(2, 4, 5))  # 2 and 4 nest, 5 does not
    B = S.similarity_bruteforce(L)
    prev = np.zeros_like(B)
    for lev in range(off.size - 1):
        c = C[:, off[lev]:off[lev + 1]].astype(np.float64)
        bound = np.abs(c[:, None, :] - c[None, :, :]).sum(-1)
        assert np.all(bound <= B + 1e-5)
        if lev == 1:
            assert np.all(bound >= prev - 1e-5)  # a nested finer grid bounds tighter
        prev = bound


def test_accuracy_over_65536_texels():
    """float32 over 65 536 texels: chunked lanes keep the mean within 1e-4 L*."""
    rng = np.random.default_rng(1)
    L64 = 50 + 45 * np.sin(rng.random((6, 65536)) * 7) + rng.random((6, 1)) * 3
    L = L64.astype(np.float32)
    sim = S.similarity_matrix(L, 3, 2)
    ref = S.similarity_bruteforce(L.astype(np.float64))
    assert np.abs(sim.A - ref).max() < 2e-5
    sim2 = S.similarity_matrix(L, 3, 2, eps_max=100.0, shape_xy=(256, 256))
    assert np.abs(sim2.A - ref).max() < 2e-5


def test_tiles_and_chunks_do_not_matter(btf, brute):
    L = S.lstar_stack(btf)
    for tile, chunk in [(1, 1), (30, 7), (200, 2048)]:  # 1, 3 and all 9 views per tile
        A = S.similarity_matrix(L, btf.ni, btf.nv, tile=tile, chunk=chunk).A
        assert np.abs(A - brute).max() < TOL
        sim = S.similarity_matrix(L, btf.ni, btf.nv, btf.views, eta=0.8, eps_max=9.0,
                                  shape_xy=btf.shape_xy, tile=tile, chunk=chunk, grids=(2, 4))
        fin = np.isfinite(sim.A)
        assert np.abs(sim.A[fin] - brute[fin]).max() < TOL
        assert sum(sim.stats["skipped_bound"]) > 0


def test_bad_inputs():
    L = np.zeros((6, 16), np.float32)
    with pytest.raises(ValueError, match="ni\\*nv"):
        S.similarity_matrix(L, 4, 2)
    with pytest.raises(ValueError, match="view directions"):
        S.similarity_matrix(L, 3, 2, eta=0.8)
    with pytest.raises(ValueError, match="shape_xy"):
        S.similarity_matrix(np.zeros((6, 12), np.float32), 3, 2, eps_max=3.0)
    assert not S.is_symmetric(np.array([[0, 1], [2, 0]], np.float32))
    assert S.is_symmetric(np.array([[0, np.inf], [np.inf, 0]], np.float32))


def test_from_btf(btf, brute):
    sim = S.similarity_from_btf(btf, eta=0.8, eps_max=12.0)
    fin = np.isfinite(sim.A)
    assert np.abs(sim.A[fin] - brute[fin]).max() < TOL
    assert sim.covers([3, 12], 0.8) and not sim.covers([15], 0.8) and not sim.covers(3, 0.9)
