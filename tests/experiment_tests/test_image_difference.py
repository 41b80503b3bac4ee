"""experiment.observers.difference: S-CIELAB at the display's pixels per degree, masks, pooling, FLIP beside it."""
import math

import numpy as np
import pytest

from experiment.observers import difference as D
from fixtures import pairs as F

PAPER_PPD = D.Display().ppd()          # 1600 px over 40.6 cm at 0.9 m


def _rand_pair(h=20, w=24, seed=0):
    rng = np.random.default_rng(seed)
    a = rng.random((h, w, 3))
    b = np.clip(a + 0.1 * rng.standard_normal(a.shape), 0, 1)
    return a, b


def test_pixels_per_degree_of_the_paper_display():
    assert PAPER_PPD == pytest.approx(61.90, abs=0.01)
    # the exact angle of one central pixel agrees with the small-angle formula
    px = 0.406 / 1600
    assert 1.0 / math.degrees(2 * math.atan(px / 2 / 0.9)) == pytest.approx(PAPER_PPD, rel=1e-6)


def test_pixels_per_degree_agrees_with_flip():
    fl = pytest.importorskip("flip_evaluator")
    img = np.full((8, 8, 3), 0.5, np.float32)
    _, _, par = fl.evaluate(img, img, "LDR", applyMagma=False, computeMeanError=False,
                            parameters={"vc": [0.9, 1600, 0.406]})
    assert par["ppd"] == pytest.approx(PAPER_PPD, rel=1e-5)


@pytest.mark.parametrize("plane", [0, 1, 2])
def test_kernels_have_unit_sum_and_leave_uniform_fields_alone(plane):
    K = D.kernel_2d(plane, 15.0)
    assert K.sum() == pytest.approx(1.0, abs=1e-12)
    assert np.allclose(K, K.T) and np.allclose(K, K[::-1])
    opp = np.full((1, 12, 10, 3), [0.3, -0.05, 0.1])
    assert np.allclose(D.filter_opponent(opp, 15.0, dtype=np.float64), opp, atol=1e-12)


def test_luminance_kernel_is_band_pass_and_chroma_blurs_more():
    # the wide negative lobe makes the luminance kernel negative away from its centre
    K0 = D.kernel_2d(0, 10.0)
    R = K0.shape[0] // 2
    assert K0[R, R] > 0 and K0[R, R + 10] < 0
    assert D.kernel_radius(1, 62.0) < D.kernel_radius(0, 62.0)
    # chromatic planes are blurred more at the centre than luminance
    assert D.kernel_2d(1, 62.0, 1.0).max() < D.kernel_2d(0, 62.0, 1.0).max()


@pytest.mark.parametrize("ppd,truncate", [(6.0, 2.0), (15.5, 1.0)])
def test_reference_equals_fast(ppd, truncate):
    a, b = _rand_pair()
    ref = D.scielab_map(a, b, ppd, truncate=truncate, implementation="reference")
    fast64 = D.scielab_map(a, b, ppd, truncate=truncate, dtype=np.float64)
    fast32 = D.scielab_map(a, b, ppd, truncate=truncate)
    assert ref.max() > 1.0                      # a real difference, not a trivial zero
    assert np.max(np.abs(fast64 - ref)) < 1e-9
    assert np.max(np.abs(fast32 - ref)) < 5e-3
    # and the filtered planes themselves, on one image
    opp = D.to_opponent(D.display_linear(a))
    assert np.max(np.abs(D.filter_opponent(opp, ppd, truncate, dtype=np.float64)
                         - D.filter_opponent_reference(opp, ppd, truncate))) < 1e-12


def test_identical_images_give_exactly_zero():
    a8 = F.to_png_array(F.render_disc(48))
    params = D.MetricParams(ppd=PAPER_PPD)
    dmap, mask, _ = D.compare_images(a8, a8.copy(), params)
    assert np.all(dmap == 0.0) and mask.any()
    s = D.summarise(dmap, mask, params.ppd)
    assert s.n_below == s.n_pixels and D.pool(s) == 0.0 and D.pool(s, "percentile") == 0.0
    assert D.pooled_difference(a8, a8, params) == 0.0


def test_result_does_not_depend_on_image_order():
    a8 = F.to_png_array(F.render_disc(48))
    b8 = F.to_png_array(F.add_noise(F.render_disc(48), 0.03))
    params = D.MetricParams(ppd=PAPER_PPD)
    m_ab, k_ab, _ = D.compare_images(a8, b8, params)
    m_ba, k_ba, _ = D.compare_images(b8, a8, params)
    assert np.array_equal(k_ab, k_ba)
    assert np.max(np.abs(m_ab - m_ba)) < 1e-12
    for pooling in D.POOLINGS:
        assert D.pooled_difference(a8, b8, params, pooling) == pytest.approx(
            D.pooled_difference(b8, a8, params, pooling), rel=1e-12)


def _pooled_series(images, ref, pooling):
    params = D.MetricParams(ppd=PAPER_PPD)
    a8 = F.to_png_array(ref)
    return [D.pooled_difference(a8, F.to_png_array(b), params, pooling) for b in images]


@pytest.mark.parametrize("pooling", D.POOLINGS)
def test_difference_grows_with_noise_blur_and_a_shifted_highlight(pooling):
    S = 64
    ref = F.render_disc(S)
    series = {
        "noise": [F.add_noise(ref, s) for s in (0.0, 0.01, 0.02, 0.04, 0.08)],
        "blur": [F.blur(ref, s) for s in (0.0, 0.5, 1.0, 2.0, 3.0)],
        "highlight": [F.render_disc(S, highlight=(-0.35 + s, -0.35)) for s in (0.0, 0.05, 0.1, 0.2, 0.3)],
    }
    for name, imgs in series.items():
        d = _pooled_series(imgs, ref, pooling)
        assert d[0] == 0.0, name
        assert np.all(np.diff(d) > 0), (name, d)


def test_one_pixel_checkerboard_counts_far_less_than_low_frequency():
    """At 61.9 px/deg a one-pixel checkerboard is 31 cycles/deg, beyond what the eye resolves;
    the same contrast as a 1-cycle/deg square wave is plainly visible."""
    N = 128
    y, x = np.mgrid[0:N, 0:N]
    base = 0.2                                   # linear luminance; patterns keep its mean
    ref = np.full((N, N, 3), base ** (1 / 2.2))
    chk = (base * np.where((x + y) % 2 == 0, 1.3, 0.7))[..., None] * np.ones(3)
    period = int(round(PAPER_PPD))               # one cycle per degree
    low = (base * np.where((x // (period // 2)) % 2 == 0, 1.3, 0.7))[..., None] * np.ones(3)
    mask = np.ones((N, N), bool)
    d_chk = D.scielab_map(ref, chk ** (1 / 2.2), PAPER_PPD)
    d_low = D.scielab_map(ref, low ** (1 / 2.2), PAPER_PPD)
    for pooling in D.POOLINGS:
        assert D.pool_map(d_chk, mask, PAPER_PPD, pooling) < 0.1 * D.pool_map(d_low, mask, PAPER_PPD, pooling)
    assert d_chk.mean() < 0.02 * d_low.mean()
    # plain (unfiltered) CIELAB would call the checkerboard about as different as the square wave
    from stimuli.colour import linear_to_lab
    plain = lambda img: np.linalg.norm(linear_to_lab(img) - linear_to_lab(np.full_like(img, base)), axis=-1).mean()
    assert plain(chk) == pytest.approx(plain(low), rel=0.01)
    # and at a tenth of the distance (6.2 px/deg) the checkerboard is resolved again
    assert D.scielab_map(ref, chk ** (1 / 2.2), PAPER_PPD / 10).mean() > 20 * d_chk.mean()


def test_object_mask_finds_the_disc():
    a8 = F.to_png_array(F.render_disc(48))
    m = D.object_mask(a8, a8)
    assert m[24, 24] and not m[0, 0] and not m[47, 47]
    assert D.object_mask(a8, a8, 3).sum() > m.sum()
    assert np.array_equal(D.background_colour(a8), F.to_png_array(np.full(3, F.BACKGROUND)))
    noisy = np.random.default_rng(0).integers(0, 255, (16, 16, 3), dtype=np.uint8)
    assert D.background_colour(noisy) is None and D.object_mask(noisy, noisy).all()


def test_pooling_from_the_summary_matches_the_map():
    rng = np.random.default_rng(4)
    dmap = np.abs(rng.standard_normal((50, 40))) ** 3 * 2.0
    dmap[:5] = 0.0
    mask = np.ones_like(dmap, bool)
    mask[:, :3] = False
    s = D.summarise(dmap, mask, 20.0)
    assert s.n_pixels == mask.sum() and s.max == pytest.approx(dmap[mask].max())
    for p in (1.0, 2.0, 4.0, 8.0, 30.0):
        assert D.pool(s, "minkowski", p) == pytest.approx(D.pool_map(dmap, mask, 20.0, "minkowski", p), rel=3e-3)
    for q in (50.0, 90.0, 99.0):
        assert D.pool(s, "percentile", q=q) == pytest.approx(D.pool_map(dmap, mask, 20.0, "percentile", q=q),
                                                           rel=6e-3)
    assert D.DifferenceSummary.from_json(s.to_json()) == s
    # Minkowski summation over visual angle: the same map seen at twice the ppd covers a quarter
    # of the solid angle, so with p = 2 its pooled value halves
    s2 = D.summarise(dmap, mask, 40.0)
    assert D.pool(s2, p=2.0) == pytest.approx(D.pool(s, p=2.0) / 2, rel=1e-12)


def test_minkowski_is_probability_summation_over_area():
    # a uniform difference over four times the area counts 4^(1/p) times as much
    small = np.zeros((40, 40)); small[:10, :10] = 1.0
    big = np.zeros((40, 40)); big[:20, :20] = 1.0
    m = np.ones((40, 40), bool)
    for p in (2.0, 4.0):
        assert D.pool_map(big, m, 10.0, p=p) == pytest.approx(4 ** (1 / p) * D.pool_map(small, m, 10.0, p=p))
    assert D.pool_map(big, m, 10.0, "percentile", q=99) == D.pool_map(small, m, 10.0, "percentile", q=99)


def test_params_validate_and_key_changes_with_what_matters():
    with pytest.raises(ValueError):
        D.MetricParams(metric="psnr")
    with pytest.raises(ValueError):
        D.MetricParams(decode="linear")
    base = D.MetricParams()
    assert base.key() != D.MetricParams(ppd=30.0).key()
    assert base.key() != D.MetricParams(decode="srgb").key()
    assert "truncate" not in D.MetricParams(metric="flip").key()


def test_gamma_and_srgb_decoding_differ_little():
    v = np.linspace(0, 1, 256)[:, None, None] * np.ones((1, 1, 3))
    assert np.max(np.abs(D.display_linear(v, "gamma") - D.display_linear(v, "srgb"))) < 0.01


def test_flip_option_and_agreement_with_flip():
    """FLIP (NVIDIA) as the alternative metric; both rank a set of distortions alike."""
    pytest.importorskip("flip_evaluator")
    from scipy.stats import spearmanr
    S = 64
    ref = F.render_disc(S)
    dists = ([F.add_noise(ref, s) for s in (0.01, 0.03, 0.08)] + [F.blur(ref, s) for s in (0.5, 1.5, 3.0)]
             + [F.render_disc(S, highlight=(-0.35 + s, -0.35)) for s in (0.05, 0.15, 0.3)]
             + [F.render_disc(S, tint=(1.0, 0.85 + s, 0.7)) for s in (0.02, 0.1)]
             + [F.render_disc(S, texture_offset=s * F.band_noise(S, 1.5, 99)) for s in (0.1, 0.6)])
    a8 = F.to_png_array(ref)
    ours = D.MetricParams(ppd=PAPER_PPD)
    flip = D.MetricParams(metric="flip", ppd=PAPER_PPD)
    assert D.pooled_difference(a8, a8, flip) == 0.0
    d_ours = [D.pooled_difference(a8, F.to_png_array(b), ours) for b in dists]
    d_flip = [D.pooled_difference(a8, F.to_png_array(b), flip) for b in dists]
    assert all(v > 0 for v in d_flip)
    rho = spearmanr(d_ours, d_flip).statistic
    assert rho > 0.85, rho
