import numpy as np
import pytest

from stimuli import colour
from stimuli.reduction.statistics import btf_statistics, btf_statistics_reference


def grey_from_lstar(L):
    """Linear RGB grey images with exactly the given L* (a* = b* = 0)."""
    lab = np.stack([L, np.zeros_like(L), np.zeros_like(L)], axis=-1)
    return colour.lab_to_linear(lab)


def separable(nv=5, ni=7, H=6, W=4, a=3.0, b=8.0, mean=50.0):
    """L*(x, y, i, v) = mean + a·checker(x, y) + b·sign(i, v): closed-form variances."""
    chk = np.where((np.add.outer(np.arange(H), np.arange(W)) % 2) == 0, a, -a)
    sgn = np.where(np.arange(nv * ni) % 2 == 0, b, -b).reshape(nv, ni)
    if (nv * ni) % 2:  # make the image term zero-mean exactly
        sgn = sgn - sgn.mean()
    L = mean + chk[None, None] + sgn[:, :, None, None]
    return L, a ** 2, float(np.var(sgn))


@pytest.mark.parametrize("chunk", [1, 4, 1000])
def test_closed_form_variances(chunk):
    L, va, vb = separable()
    st = btf_statistics(grey_from_lstar(L).astype(np.float64), chunk_images=chunk)
    assert np.isclose(st.sigma3, va, rtol=1e-9)            # every image: variance a²
    assert np.isclose(st.sigma2, vb, rtol=1e-9)            # every texel: variance of b term
    assert np.isclose(st.sigma1, va + vb, rtol=1e-9)       # independent sum
    assert st.var_L == st.sigma1
    assert abs(st.var_a) < 1e-12 and abs(st.var_b) < 1e-12
    assert np.isclose(st.sd()["sigma3"], 3.0)


def test_matches_reference_on_random_float32(small_btf):
    st = btf_statistics(small_btf.images, chunk_images=7)
    ref = btf_statistics_reference(small_btf.images)
    for f in ("var_L", "var_a", "var_b", "sigma1", "sigma2", "sigma3"):
        assert np.isclose(getattr(st, f), getattr(ref, f), rtol=1e-10), f


def test_uint8_srgb_input_is_decoded_not_wrapped():
    rng = np.random.default_rng(1)
    u8 = rng.integers(0, 256, size=(3, 4, 5, 5, 3), dtype=np.uint8)
    st = btf_statistics(u8, chunk_images=5)
    ref = btf_statistics(colour.srgb_to_linear(u8), chunk_images=5)
    assert np.isclose(st.sigma1, ref.sigma1) and np.isclose(st.sigma3, ref.sigma3)
    # black and white alternating images: L* 0 and 100 -> variance 2500
    bw = np.zeros((1, 2, 2, 2, 3), np.uint8)
    bw[0, 1] = 255
    st = btf_statistics(bw)
    assert np.isclose(st.sigma1, 2500) and np.isclose(st.sigma2, 2500) and st.sigma3 == 0


def test_constant_and_large_offset_no_cancellation():
    L = np.full((3, 3, 8, 8), 99.0)
    L[..., 0, 0] += 1e-3  # tiny variance on top of a large mean
    rgb = grey_from_lstar(L).astype(np.float32)
    st = btf_statistics(rgb, chunk_images=2)
    ref = btf_statistics_reference(rgb)
    assert st.sigma1 >= 0 and st.sigma3 >= 0
    assert np.isclose(st.sigma1, ref.sigma1, rtol=1e-6, atol=1e-12)
    const = btf_statistics(np.full((2, 2, 4, 4, 3), 0.5, np.float32))
    assert const.sigma1 == pytest.approx(0, abs=1e-20)


def test_float16_and_extreme_float32():
    rng = np.random.default_rng(2)
    x = rng.random((2, 3, 4, 4, 3))
    st16 = btf_statistics(x.astype(np.float16))
    st64 = btf_statistics(x)
    assert np.isclose(st16.sigma1, st64.sigma1, rtol=1e-2)
    big = np.full((1, 2, 2, 2, 3), 3e38, np.float32)  # near float32 max: squares overflow in f32
    big[0, 1] = 1.0
    st = btf_statistics(big)
    assert np.isfinite(st.sigma1) and st.sigma1 > 0


def test_nan_names_the_image():
    x = np.ones((2, 3, 2, 2, 3), np.float32)
    x[1, 2, 0, 0, 1] = np.nan
    with pytest.raises(ValueError, match="m=5"):
        btf_statistics(x, chunk_images=2)
