"""stimuli.compression.lpca_plus: LPCA and LPCA+ of a BTF (Filip et al. 2008, Section 9.1, Table 4)."""
import numpy as np
import pytest

from stimuli.materials.btf import BTF
from stimuli.compression.lpca_plus import (compare, compress_btf, data_matrix, delta_e, index_dtype,
                                           paper_storage, raw_bytes)
from stimuli.materials.directions import ring_subset, ubo81
from stimuli.reduction.reconstruction import reconstruct_btf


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


def test_clustering_never_does_worse_than_one_cluster():
    # each cluster's PCA is the best affine c-subspace for its rows, so any partition
    # reconstructs at least as well as the one global PCA: r clusters <= 1 cluster
    b = _btf(H=8, W=8, seed=3)
    X = data_matrix(b)
    from stimuli.compression.lpca import lpca_fit
    one = lpca_fit(X, r=1, c=3)
    for r in (2, 3, 5):
        m = lpca_fit(X, r=r, c=3, seed=r)
        assert m.errors[0] <= one.errors[-1] * (1 + 1e-9)
        assert m.errors[-1] <= m.errors[0] and np.all(np.diff(m.errors) <= 0)
    # on this data (3 BRDF groups x a per-texel albedo scale: rank 1 per group) three
    # clusters of one component leave only the noise, one cluster does not
    one_c1 = lpca_fit(X, r=1, c=1)
    three = min(lpca_fit(X, r=3, c=1, seed=s).errors[-1] for s in range(3))
    assert three < 0.1 * one_c1.errors[-1]


def test_assemble_recounts_storage_and_rejects_a_foreign_model():
    from stimuli.compression.lpca_plus import assemble
    b = _btf()
    I = _index(b)
    plus = compress_btf(b, 2, 4, index=I)
    again = assemble(b, plus.model, I, plus.seconds, plus.peak_bytes)
    assert again.storage == plus.storage and again.paper_bytes == plus.paper_bytes
    assert np.array_equal(again.kept, plus.kept) and again.method == "LPCA+"
    with pytest.raises(ValueError, match="does not fit"):
        assemble(b, plus.model, None)


def test_compression_cache_round_trip(tmp_path):
    from stimuli.compression.cache import cached_compress, compression_key
    b = _btf()
    I = _index(b)
    res, de, hit = cached_compress(b, I, r=2, c=4, cache_dir=tmp_path)
    assert not hit and list((tmp_path / "compress").glob("*.npz"))
    res2, de2, hit2 = cached_compress(b, I, r=2, c=4, cache_dir=tmp_path)
    assert hit2 and de2 == de and res2.seconds == res.seconds and res2.peak_bytes == res.peak_bytes
    assert res2.storage == res.storage and res2.ratio_paper == res.ratio_paper
    for v in range(b.nv):
        assert np.array_equal(res2.reconstruct_view(v), res.reconstruct_view(v))
    # every input is in the key: r, the index, LPCA vs LPCA+
    keys = {compression_key("h", I, 2, 4, 50, 0, np.float32), compression_key("h", I, 3, 4, 50, 0, np.float32),
            compression_key("h", None, 2, 4, 50, 0, np.float32),
            compression_key("h", np.where(I == I.max(), -1, I), 2, 4, 50, 0, np.float32),
            compression_key("h", I, 2, 4, 50, 0, np.float16)}
    assert len(keys) == 5
    # a damaged entry is recomputed, not trusted
    for f in (tmp_path / "compress").glob("*.npz"):
        f.write_bytes(b"junk")
    res3, _, hit3 = cached_compress(b, I, r=2, c=4, cache_dir=tmp_path)
    assert not hit3 and res3.k == res.k


def test_reconstructed_btf_restores_through_the_index():
    from stimuli.compression.renders import reconstructed_btf
    b = _btf()
    I = _index(b)
    plus = compress_btf(b, 2, 4, index=I)
    rb = reconstructed_btf(b, plus)
    assert rb.images.shape == b.images.shape and rb.images.dtype == np.float32
    assert rb.images.min() >= 0
    flat = rb.flat_images()
    for m in np.flatnonzero(I >= 0):
        assert np.array_equal(flat[m], flat[I[m]])
