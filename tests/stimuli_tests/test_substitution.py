"""Substitution index I of Table 2: the numba version against the plain loop."""
import numpy as np
import pytest

from stimuli.reduction import similarity as S
from stimuli.reduction import substitution as U
from stimuli.materials.directions import hemi_dist_matrix, ring_subset, ubo81

from test_similarity import real_like_btf


def symmetric(A):
    A = np.triu(np.asarray(A, dtype=np.float32), 1)
    A = A + A.T
    np.fill_diagonal(A, 0)
    return A


def random_case(rng):
    ni = int(rng.integers(2, 9))
    nv = int(rng.choice([n for n in range(2, 8) if n != ni]))  # ni != nv: no hidden transpose
    views = ubo81().subset(rng.choice(81, nv, replace=False))
    N = ni * nv
    kind = int(rng.integers(4))
    if kind == 0:      # continuous
        A = rng.random((N, N)) * 20
    elif kind == 1:    # integer values: ties everywhere, also at eps
        A = rng.integers(0, 6, (N, N)).astype(float)
    elif kind == 2:    # skipped pairs (+inf) mixed in
        A = rng.random((N, N)) * 20
        A[rng.random((N, N)) < 0.3] = np.inf
    else:              # a metric: distances of points, as real images give
        x = rng.random((N, 3)) * 10
        A = np.abs(x[:, None, :] - x[None, :, :]).sum(-1)
    A = symmetric(A)
    fin = A[np.isfinite(A)]
    eps = float(rng.choice([0.0, rng.uniform(0, fin.max() + 1), float(rng.integers(0, 6)), 1e9]))
    eta = float(rng.choice([0.0, 2.0, 0.8, rng.uniform(0.2, 1.6)]))
    return A, ni, nv, views, eps, eta


def flat_order_reference(A, ni, nv, views, eps, eta):
    """Table 2 with m in flat order (view outer): NOT the canonical reading."""
    hd = hemi_dist_matrix(views)
    N = ni * nv
    I = [-1] * N
    for m in range(N):
        if I[m] != -1:
            continue
        for n in range(N):
            if n != m and A[m, n] < eps and hd[m // ni, n // ni] < eta:
                if I[n] == -1 or A[m, n] < A[I[n], n]:
                    I[n] = m
    return np.array(I)


def test_fast_equals_reference_on_random_cases():
    rng = np.random.default_rng(2008)
    differs_from_flat = 0
    n_cases = 400
    for case in range(n_cases):
        A, ni, nv, views, eps, eta = random_case(rng)
        ref = U.substitution_index_reference(A, ni, nv, views, eps, eta)
        fast = U.substitution_index(A, ni, nv, views, eps, eta)
        assert np.array_equal(fast, ref), f"case {case}: ni={ni} nv={nv} eps={eps} eta={eta}"
        U.check_index(fast, A, ni, nv, views, eps, eta, full=True)
        differs_from_flat += not np.array_equal(ref, flat_order_reference(A, ni, nv, views, eps, eta))
    # the loop order of Table 2 matters in a good share of cases (about a fifth of random cases)
    assert differs_from_flat > n_cases // 20


def test_many_eps_in_one_run_equal_single_runs():
    rng = np.random.default_rng(5)
    for _ in range(30):
        A, ni, nv, views, _, eta = random_case(rng)
        eps_list = [0.0, 1.0, 2.5, 3.0, 6.0, 1e9]
        many = U.substitution_indices(A, ni, nv, views, eps_list, eta)
        assert many.shape == (len(eps_list), ni * nv) and many.dtype == np.int32
        for e, I in zip(eps_list, many):
            assert np.array_equal(I, U.substitution_index_reference(A, ni, nv, views, e, eta))


def test_float64_A_and_hemi_matrix_accepted():
    rng = np.random.default_rng(9)
    A, ni, nv, views, eps, eta = random_case(rng)
    hd = hemi_dist_matrix(views)
    a = U.substitution_index(A.astype(np.float64), ni, nv, hd, eps, eta)
    assert np.array_equal(a, U.substitution_index_reference(A, ni, nv, views, eps, eta))


def test_eps_zero_substitutes_nothing():
    rng = np.random.default_rng(1)
    A, ni, nv, views, _, _ = random_case(rng)
    A = np.zeros_like(A)  # even identical images: A < 0 never holds
    for fn in (U.substitution_index, U.substitution_index_reference):
        I = fn(A, ni, nv, views, 0.0, 2.0)
        assert np.all(I == -1) and U.preserved_count(I) == ni * nv


def test_eta_zero_substitutes_nothing():
    A = np.zeros((12, 12), np.float32)
    views = ubo81().subset([0, 5, 9])
    for fn in (U.substitution_index, U.substitution_index_reference):
        assert np.all(fn(A, 4, 3, views, 100.0, 0.0) == -1)


def test_huge_eps_and_eta_two_keep_one_image():
    ni, nv = 5, 7
    rng = np.random.default_rng(3)
    A = symmetric(rng.random((35, 35)) * 50)
    views = ubo81().subset([0, 20, 30, 50, 60, 70, 80])  # hemiDist < 2 on the upper hemisphere
    for fn in (U.substitution_index, U.substitution_index_reference):
        I = fn(A, ni, nv, views, 1e9, 2.0)
        assert U.preserved_count(I) == 1 and I[0] == -1 and np.all(I[1:] == 0)


def test_eta_uses_view_of_flat_index():
    """Two views far apart: images of different views never substitute each other."""
    ni, nv = 3, 2
    views = ubo81().subset([0, 80])  # pole and θ=75°: hemiDist ≈ 1.2
    A = np.ones((6, 6), np.float32)
    np.fill_diagonal(A, 0)
    for fn in (U.substitution_index, U.substitution_index_reference):
        I = fn(A, ni, nv, views, 2.0, 0.8)
        # per view, the first light substitutes the others of the same view only
        assert list(I) == [-1, 0, 0, -1, 3, 3]


def test_targets_stay_preserved_and_ties_keep_the_earlier():
    # loop order of the sources: i outer, v inner: m = 0, 2, 1, 3 for ni=2, nv=2
    views = ubo81().subset([0, 1])
    A = symmetric(np.array([[0, 9, 9, 1],
                            [0, 0, 9, 1],
                            [0, 0, 0, 9],
                            [0, 0, 0, 0]]))
    for fn in (U.substitution_index, U.substitution_index_reference):
        I = fn(A, 2, 2, views, 2.0, 2.0)
        # m=0 takes 3 (A=1); m=2 preserved; m=1 preserved, ties with 0 on n=3: 0 stays
        assert list(I) == [-1, -1, -1, 0]


def test_real_like_fast_A_and_bruteforce_A():
    btf = real_like_btf(13, 9, 16, 12, seed=4)
    eps_list = [3.0, 6.0, 9.0, 12.0, 15.0, 18.0]
    eta = 0.8
    sim = S.similarity_from_btf(btf, eta=eta, eps_max=max(eps_list))
    brute = S.similarity_bruteforce(S.lstar_stack(btf, np.float64))
    fast = U.substitution_indices(sim.A, btf.ni, btf.nv, btf.views, eps_list, eta)
    ks = []
    for e, I in zip(eps_list, fast):
        ref = U.substitution_index_reference(sim.A, btf.ni, btf.nv, btf.views, e, eta)
        assert np.array_equal(I, ref)
        U.check_index(I, sim.A, btf.ni, btf.nv, btf.views, e, eta)
        Ib = U.substitution_index_reference(brute, btf.ni, btf.nv, btf.views, e, eta)
        if not np.array_equal(I, Ib):  # allowed only if some A lies within 1e-4 of eps
            assert np.any(np.abs(brute - e) < 1e-4), e
        ks.append(U.preserved_count(I))
    assert ks == sorted(ks, reverse=True) and ks[0] < btf.n_images and ks[-1] >= 1


def test_check_index_catches_wrong_indices():
    rng = np.random.default_rng(11)
    while True:
        A, ni, nv, views, _, _ = random_case(rng)
        eps, eta = float(np.nanmax(A[np.isfinite(A)])) / 2, 2.0
        I = U.substitution_index(A, ni, nv, views, eps, eta)
        if 2 <= U.preserved_count(I) < ni * nv - 1:
            break
    U.check_index(I, A, ni, nv, views, eps, eta)
    sub = np.flatnonzero(I >= 0)
    pres = np.flatnonzero(I < 0)
    bad = I.copy()
    bad[sub[0]] = sub[1]           # points to a substituted image
    with pytest.raises(AssertionError):
        U.check_index(bad, A, ni, nv, views, eps, eta, full=False)
    bad = I.copy()
    bad[pres[-1]] = pres[0]        # substitutes a preserved image: maybe legal locally, not globally
    with pytest.raises(AssertionError):
        U.check_index(bad, A, ni, nv, views, eps, eta)
    bad = I.copy()
    bad[sub[0]] = -1               # keeps an image Table 2 substitutes
    with pytest.raises(AssertionError):
        U.check_index(bad, A, ni, nv, views, eps, eta)
    with pytest.raises(AssertionError):
        U.check_index(I, A, ni, nv, views, eps / 4, eta)


def test_rejects_asymmetric_or_misshapen_A():
    views = ring_subset(ubo81(), 1)
    nv = len(views)
    A = np.zeros((2 * nv, 2 * nv), np.float32)
    A[0, 1] = 1.0
    for fn in (U.substitution_index, U.substitution_index_reference):
        with pytest.raises(ValueError, match="symmetric"):
            fn(A, 2, nv, views, 3.0, 0.8)
        with pytest.raises(ValueError, match="shape"):
            fn(A, 3, nv, views, 3.0, 0.8)
        with pytest.raises(ValueError, match="view directions"):
            fn(np.zeros((2 * (nv + 1),) * 2), 2, nv + 1, views, 3.0, 0.8)


# --- the nested option (issue 14: stimulus strength rising with eps) -----------------

def nested_case(rng):
    A, ni, nv, views, _, _ = random_case(rng)
    fin = A[np.isfinite(A) & (A > 0)]
    top = float(fin.max()) if fin.size else 1.0
    eps = np.sort(rng.uniform(0, top, int(rng.integers(2, 6))))
    return A, ni, nv, views, eps, float(rng.choice([2.0, 0.8, rng.uniform(0.2, 1.6)]))


def test_nested_index_invariants_and_table2_at_the_smallest_eps():
    """Nested: row 0 is Table 2's index; each larger eps keeps a subset of the images
    preserved at the next smaller one; every substitute is preserved, A < eps, hemiDist < eta;
    the numba steps equal the plain loop."""
    rng = np.random.default_rng(14)
    for case in range(200):
        A, ni, nv, views, eps, eta = nested_case(rng)
        nested = U.nested_indices(A, ni, nv, views, eps, eta)
        assert np.array_equal(nested[0], U.substitution_index_reference(A, ni, nv, views, eps[0], eta))
        hd = hemi_dist_matrix(views)
        for e in range(len(eps)):
            I = nested[e]
            U.check_index(I, A, ni, nv, views, eps[e], eta, full=(e == 0))
            sub = np.flatnonzero(I >= 0)
            assert np.all(I[I[sub]] == -1) and np.all(A[I[sub], sub] < eps[e])
            assert np.all(hd[I[sub] // ni, sub // ni] < eta)
            if e:
                assert set(np.flatnonzero(I < 0)) <= set(np.flatnonzero(nested[e - 1] < 0)), case
                ref = U.nested_step_reference(A, ni, nv, views, eps[e], eta, nested[e - 1])
                assert np.array_equal(I, ref), case
        U.check_nested(nested, A, ni, nv, views, eps, eta)
        k = [U.preserved_count(I) for I in nested]
        assert k == sorted(k, reverse=True)


def test_nested_differs_from_table2_where_table2_is_not_nested():
    """On a real-like BTF Table 2's preserved sets are not nested across eps; the nested
    option's are, and it still substitutes within eps."""
    btf = real_like_btf(13, 9, 16, 12, seed=4)
    eps_list = [3.0, 6.0, 9.0, 12.0, 15.0, 18.0]
    sim = S.similarity_from_btf(btf, eta=0.8, eps_max=max(eps_list))
    t2 = U.substitution_indices(sim.A, btf.ni, btf.nv, btf.views, eps_list, 0.8)
    nested = U.nested_indices(sim.A, btf.ni, btf.nv, btf.views, eps_list, 0.8)
    assert np.array_equal(nested[0], t2[0])
    not_nested = [e for e in range(1, len(eps_list)) if np.any((t2[e] < 0) & (t2[e - 1] >= 0))]
    assert not_nested                                    # Table 2 picks other images per eps
    U.check_nested(nested, sim.A, btf.ni, btf.nv, btf.views, eps_list, 0.8)
    with pytest.raises(AssertionError, match="preserves an image"):
        U.check_nested(t2, sim.A, btf.ni, btf.nv, btf.views, eps_list, 0.8)
    with pytest.raises(ValueError, match="ascending"):
        U.nested_indices(sim.A, btf.ni, btf.nv, btf.views, [6.0, 3.0], 0.8)
