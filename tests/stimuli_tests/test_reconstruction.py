"""Reconstruction of the reduced BTF (eq. 2)."""
import numpy as np
import pytest

from stimuli.reduction import similarity as S
from stimuli.reduction import substitution as U
from stimuli.colour import linear_to_lstar
from stimuli.reduction.reconstruction import reconstruct_btf, reconstruct_image

from test_similarity import real_like_btf


@pytest.fixture(scope="module")
def case():
    btf = real_like_btf(11, 7, 12, 12, seed=5)  # ni != nv
    sim = S.similarity_from_btf(btf, eta=0.8, eps_max=9.0)
    I = U.substitution_index(sim.A, btf.ni, btf.nv, btf.views, 9.0, 0.8)
    assert 0 < U.preserved_count(I) < btf.n_images
    return btf, I


def test_preserved_images_are_the_originals(case):
    btf, I = case
    for m in np.flatnonzero(I < 0):
        i, v = m % btf.ni, m // btf.ni
        img = reconstruct_image(btf, I, i, v)
        assert np.shares_memory(img, btf.images) and np.array_equal(img, btf.images[v, i])


def test_substituted_images_come_from_eq2(case):
    btf, I = case
    for m in np.flatnonzero(I >= 0):
        i, v = m % btf.ni, m // btf.ni
        s = I[m]
        assert np.array_equal(reconstruct_image(btf, I, i, v), btf.images[s // btf.ni, s % btf.ni])


def test_whole_btf(case):
    btf, I = case
    red = reconstruct_btf(btf, I)
    assert red.images.shape == btf.images.shape and red.images.dtype == btf.images.dtype
    assert red.lights == btf.lights and red.views == btf.views
    assert red.provenance["reconstructed"] == {"preserved": U.preserved_count(I), "of": btf.n_images}
    for v in range(btf.nv):
        for i in range(btf.ni):
            assert np.array_equal(red.image(i, v), reconstruct_image(btf, I, i, v))
    # eq. 2 keeps every image within eps of the original in mean |ΔL*|
    Lo = linear_to_lstar(btf.images)
    Lr = linear_to_lstar(red.images)
    assert np.abs(Lo - Lr).mean(axis=(2, 3)).max() < 9.0
    out = np.zeros_like(btf.images)
    assert reconstruct_btf(btf, I, out=out).images is out and np.array_equal(out, red.images)


def test_nothing_substituted_is_identity(case):
    btf, _ = case
    I = np.full(btf.n_images, -1)
    assert np.array_equal(reconstruct_btf(btf, I).images, btf.images)


def test_bad_index(case):
    btf, I = case
    with pytest.raises(ValueError, match="shape"):
        reconstruct_btf(btf, I[:-1])
    bad = I.copy()
    sub = np.flatnonzero(I >= 0)
    bad[sub[0]] = sub[1]
    with pytest.raises(ValueError, match="substitut"):
        reconstruct_btf(btf, bad)
    with pytest.raises(IndexError):
        reconstruct_image(btf, I, btf.ni, 0)


def test_mean_lstar_error_from_the_stack_equals_the_reconstruction(case):
    """The realised difference of a reduction (issue 14): mean |L*| error of eq. 2's BTF."""
    from stimuli.reduction.reconstruction import lstar_error_reference, lstar_errors
    btf, I = case
    none = np.full_like(I, -1)
    got = lstar_errors(S.lstar_stack(btf), np.stack([I, none]), chunk=5)
    assert got[1] == 0.0 and got[0] > 0
    assert got[0] == pytest.approx(lstar_error_reference(btf, I), rel=1e-5)
    full = linear_to_lstar(np.asarray(btf.images, np.float64))
    red = linear_to_lstar(np.asarray(reconstruct_btf(btf, I).images, np.float64))
    assert got[0] == pytest.approx(np.abs(full - red).mean(), rel=1e-5)
