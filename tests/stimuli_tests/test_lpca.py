"""stimuli.compression.lpca: local PCA after Müller et al. 2003 (Filip et al. 2008, Section 9.1)."""
import numpy as np
import pytest

from stimuli.compression.lpca import lpca_fit, lpca_fit_reference


def _clustered(n=48, d=30, groups=4, seed=0, noise=1.0):
    rng = np.random.default_rng(seed)
    centres = 3.0 * rng.standard_normal((groups, d))
    basis = rng.standard_normal((groups, 3, d))
    g = rng.integers(groups, size=n)
    X = centres[g] + np.einsum("nk,nkd->nd", rng.standard_normal((n, 3)), basis[g])
    return (X + noise * rng.standard_normal((n, d))).astype(np.float32)


@pytest.mark.parametrize("path", ["cov", "gram"])
def test_full_rank_one_cluster_is_exact(path):
    X = _clustered(n=20, d=12) if path == "cov" else _clustered(n=12, d=40)
    m = lpca_fit(X, r=1, c=X.shape[1], path=path)
    assert np.allclose(m.reconstruct(), X, atol=2e-5 * np.abs(X).max())
    assert m.errors[-1] <= 1e-8 * float(np.sum(X.astype(np.float64) ** 2))


@pytest.mark.parametrize("path", ["cov", "gram"])
@pytest.mark.parametrize("seed", range(6))
def test_errors_never_rise(path, seed):
    X = _clustered(n=60, d=24 if path == "cov" else 90, seed=seed, noise=2.0)
    m = lpca_fit(X, r=4, c=2, seed=seed, path=path)
    e = np.asarray(m.errors)
    assert np.all(np.diff(e) <= 0.0), e
    # the recorded final error is the model's reconstruction error (before float32 storage)
    res = np.sum((m.reconstruct().astype(np.float64) - X) ** 2)
    assert res == pytest.approx(e[-1], rel=1e-3)


def test_clustering_lowers_error_on_unstructured_data():
    rng = np.random.default_rng(3)
    X = rng.random((80, 16)).astype(np.float32)
    m = lpca_fit(X, r=5, c=2, seed=1)
    assert m.n_iter >= 2 and m.errors[-1] < m.errors[0]
    assert np.all(np.diff(m.errors) <= 0)


@pytest.mark.parametrize("seed", range(4))
def test_fast_paths_equal_reference(seed):
    X = _clustered(n=40, d=18, seed=seed, noise=1.5)
    ref = lpca_fit_reference(X, r=3, c=3, seed=seed)
    for path in ("cov", "gram"):
        m = lpca_fit(X, r=3, c=3, seed=seed, path=path)
        assert np.array_equal(m.labels, ref.labels), path
        assert m.n_iter == ref.n_iter
        assert np.allclose(m.errors, ref.errors, rtol=1e-9), path
        assert np.allclose(m.reconstruct(), ref.reconstruct(), atol=1e-4), path


def test_gram_path_large_cluster_uses_lanczos():
    # more rows than DENSE_EIGH_MAX in one cluster exercises eigsh
    from stimuli.compression import lpca
    X = _clustered(n=lpca.DENSE_EIGH_MAX + 50, d=lpca.DENSE_EIGH_MAX + 100, groups=1, noise=0.5)
    g = lpca_fit(X, r=1, c=3, path="gram")
    v = lpca_fit(X, r=1, c=3, path="cov")
    assert g.errors[-1] == pytest.approx(v.errors[-1], rel=1e-8)


def test_storage_and_paper_formula():
    X = _clustered(n=50, d=30)
    m = lpca_fit(X, r=5, c=4)
    s = m.storage_bytes()
    assert s["labels"] == 50 and s["weights"] == 50 * 4 * 4
    assert s["means"] == 5 * 30 * 4 and s["eigvecs"] == 5 * 4 * 30 * 4
    assert s["total"] == sum(v for k, v in s.items() if k != "total")
    assert m.paper_storage_bytes() == 50 + 5 * 30 * (1 + 4 * 4)
    h = lpca_fit(X, r=5, c=4, weight_dtype=np.float16)
    assert h.storage_bytes()["weights"] == 50 * 4 * 2 and h.weights.dtype == np.float16


def test_reconstruct_image_is_columns():
    X = _clustered(n=30, d=21)
    m = lpca_fit(X, r=2, c=3)
    full = m.reconstruct()
    assert np.array_equal(m.reconstruct_image(4), full[:, 12:15])


def test_bad_arguments():
    X = _clustered(n=10, d=5)
    with pytest.raises(ValueError):
        lpca_fit(X, r=0)
    with pytest.raises(ValueError):
        lpca_fit(X, r=11)
    with pytest.raises(ValueError):
        lpca_fit(X[0], r=1)


def test_choose_path_follows_cost_model():
    from stimuli.compression.lpca import choose_path
    assert choose_path(4096, 19683, 5, 10) == "gram"   # LPCA of a 64x64, 81x81 BTF
    assert choose_path(4096, 198, 5, 10) == "cov"      # few images: d x d covariances
    assert choose_path(50, 30, 5, 4) == "cov"


@pytest.mark.parametrize("path", ["cov", "gram"])
def test_lanczos_and_dense_eigensolvers_give_the_same_fit(path, monkeypatch):
    # DENSE_EIGH_MAX only picks the solver of the c leading eigenpairs: the fit must not change
    from stimuli.compression import lpca
    X = _clustered(n=150, d=60 if path == "cov" else 200, groups=3, seed=5, noise=1.0)
    monkeypatch.setattr(lpca, "DENSE_EIGH_MAX", 10_000)
    dense = lpca_fit(X, r=3, c=4, seed=2, path=path)
    monkeypatch.setattr(lpca, "DENSE_EIGH_MAX", 8)
    lanczos = lpca_fit(X, r=3, c=4, seed=2, path=path)
    assert np.array_equal(dense.labels, lanczos.labels) and dense.n_iter == lanczos.n_iter
    assert np.allclose(dense.errors, lanczos.errors, rtol=1e-9)
    assert np.allclose(dense.reconstruct(), lanczos.reconstruct(), atol=1e-4)
