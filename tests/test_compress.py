"""stimuli.compress: LPCA and LPCA+ of a BTF (Filip et al. 2008, Section 9.1, Table 4)."""
import numpy as np
import pytest

from stimuli.btf import BTF
from stimuli.compress import (compare, compress_btf, data_matrix, delta_e, index_dtype,
                              paper_storage, raw_bytes)
from stimuli.directions import ring_subset, ubo81
from stimuli.reconstruction import reconstruct_btf


def _btf(H=8, W=8, seed=0):
    """11 lights x 6 views (ni != nv), a few texel 'materials' with smooth BRDFs."""
    rng = np.random.default_rng(seed)
    lights, views = ring_subset(ubo81(), 2), ring_subset(ubo81(), 1)
    ni, nv = len(lights), len(views)
    lobes = rng.random((3, nv, ni, 1, 1, 3))
    which = rng.integers(3, size=(H, W))
    imgs = np.zeros((nv, ni, H, W, 3))
    for g in range(3):
        imgs += (which == g)[:, :, None] * lobes[g]
    imgs *= 0.5 + rng.random((1, 1, H, W, 1))
    imgs += 0.01 * rng.random(imgs.shape)
    return BTF(imgs.astype(np.float32), lights, views, {"source": "test"})


def _index(btf, seed=0):
    """A valid substitution index: every third image preserved, the rest point to one."""
    rng = np.random.default_rng(seed)
    N = btf.n_images
    keep = np.zeros(N, bool)
    keep[rng.permutation(N)[: N // 3]] = True
    I = np.full(N, -1, np.int32)
    src = np.flatnonzero(keep)
    I[~keep] = rng.choice(src, size=(~keep).sum())
    return I


def test_data_matrix_layout():
    b = _btf(H=3, W=2)
    X = data_matrix(b)
    assert X.shape == (6, 3 * b.n_images)
    v, i, y, x = 4, 7, 2, 1
    m = v * b.ni + i
    assert np.array_equal(X[y * 2 + x, 3 * m:3 * m + 3], b.images[v, i, y, x])
    X2 = data_matrix(b, [m, 0])
    assert np.array_equal(X2[:, :3], X[:, 3 * m:3 * m + 3])


def test_full_rank_lpca_is_exact():
    b = _btf(H=4, W=4)  # 16 texels < 198 dims: c = d, one cluster reconstructs exactly
    res = compress_btf(b, r=1, c=3 * b.n_images)
    for v in range(b.nv):
        assert np.allclose(res.reconstruct_view(v), b.images[v], atol=1e-5)
    assert np.allclose(res.reconstruct_image(3, 2), b.image(3, 2), atol=1e-5)
    assert delta_e(b, [res])[0]["mean"] < 1e-2


def test_lpca_plus_restores_through_index():
    b = _btf()
    I = _index(b)
    res = compress_btf(b, r=2, c=4, index=I)
    assert res.k == np.count_nonzero(I < 0) and res.method == "LPCA+"
    for m in range(b.n_images):
        v, i = divmod(m, b.ni)
        s = m if I[m] < 0 else int(I[m])
        sv, si = divmod(s, b.ni)
        assert np.array_equal(res.reconstruct_image(i, v), res.reconstruct_image(si, sv))
        assert np.array_equal(res.reconstruct_view(v)[i], res.reconstruct_image(si, sv))
    # with a lossless model LPCA+ is exactly eq. 2
    exact = compress_btf(b, r=1, c=3 * res.k, index=I)
    want = reconstruct_btf(b, I).images
    for v in range(b.nv):
        assert np.allclose(exact.reconstruct_view(v), want[v], atol=1e-5)


def test_ratio_arithmetic():
    # the paper's LPCA: 100x100 texels, 6561 images, r = 5, c = 10 -> 1:48
    raw = 3 * 100 * 100 * 6561
    assert raw / paper_storage(100 * 100, 5, 6561, 10) == pytest.approx(48.66, abs=0.01)
    # Table 4, LPCA+ of corduroy (k = 1562) only matches with 4-byte weights added
    f = paper_storage(100 * 100, 5, 1562, 10)
    assert raw / f == pytest.approx(202.8, abs=0.1)
    assert raw / (f + 4 * 10 * 100 * 100) == pytest.approx(143.6, abs=0.1)  # paper: 1:144
    assert index_dtype(6561) == np.int16 and index_dtype(100) == np.int8

    b = _btf()
    I = _index(b)
    full, plus = compress_btf(b, 2, 4), compress_btf(b, 2, 4, index=I)
    H, W = b.shape_xy
    assert full.raw_bytes == plus.raw_bytes == raw_bytes(b) == 3 * H * W * b.n_images
    d = 3 * b.n_images
    assert full.storage["total"] == H * W * (1 + 4 * 4) + 2 * d * 4 + 2 * 4 * d * 4
    dp = 3 * plus.k
    assert plus.storage["substitution_index"] == b.n_images * 1  # 66 images fit int8
    assert plus.storage["total"] == H * W * (1 + 4 * 4) + 2 * dp * 4 * 5 + b.n_images
    assert full.paper_bytes == H * W + 3 * 2 * b.n_images * (1 + 16)
    assert plus.paper_bytes == H * W + 3 * 2 * plus.k * (1 + 16)
    assert full.ratio_bytes == pytest.approx(full.raw_bytes / full.storage["total"])
    assert plus.ratio_paper_weights == pytest.approx(plus.raw_bytes / (plus.paper_bytes + 16 * H * W))


def test_compare_and_delta_e():
    b = _btf()
    I = _index(b)
    text, rows = compare(b, I, r=3, c=4)
    assert "LPCA+" in text and "dE76 mean" in text
    assert rows["LPCA+"]["k"] == np.count_nonzero(I < 0)
    assert rows["LPCA+"]["ratio_bytes"] > rows["LPCA"]["ratio_bytes"]
    for key in ("LPCA", "LPCA+"):
        assert rows[key]["dE_p95"] > 0 and rows[key]["peak_MB"] > 0
    # the streaming ΔE equals a direct computation (p95 within one histogram bin)
    from stimuli.colour import linear_to_lab
    res = compress_btf(b, 3, 4)
    rec = np.stack([res.reconstruct_view(v) for v in range(b.nv)])
    de = np.linalg.norm(linear_to_lab(np.maximum(rec, 0)) - linear_to_lab(b.images), axis=-1)
    got = delta_e(b, [res])[0]
    assert got["mean"] == pytest.approx(de.mean(), rel=1e-9)
    assert abs(got["p95"] - np.percentile(de, 95)) <= 2.0 / 256
