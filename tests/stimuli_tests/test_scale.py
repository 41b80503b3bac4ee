"""Real-scale BTFs on tiny data: any direction set (151 directions through every stage),
streaming reads in bounded memory, the float16 L* stack's bound, renders that upload
only the images a scene needs."""
import numpy as np
import pytest

from stimuli.materials import btf as btf_mod
from stimuli.materials.directions import DIRECTION_SETS, direction_set, hemi_dist_matrix, spiral
from stimuli.materials.triangulation import triangulation
from stimuli.reduction import similarity as S
from stimuli.reduction.figures import map_image
from stimuli.reduction.quantize import quantize_btf
from stimuli.reduction.statistics import btf_statistics, btf_statistics_reference
from stimuli.reduction.substitution import check_index


def test_spiral151_is_a_ring_free_hemisphere_set():
    d = direction_set("spiral151")
    assert len(d) == 151 and set(DIRECTION_SETS) >= {"ubo81", "spiral151"}
    assert d.theta[0] == 0 and d.theta[-1] == pytest.approx(75.0)
    assert len(np.unique(np.round(d.theta, 6))) == 151          # no two on one ring
    # equal solid angle per direction: equal steps in cos θ
    assert np.allclose(np.diff(np.cos(np.radians(d.theta))), np.diff(np.cos(np.radians(d.theta)))[0])
    tri = triangulation(d)
    assert tri.dim == 2
    # every direction is a vertex of the triangulation and returns itself exactly
    idx, w = tri.locate(d.vectors)
    assert np.array_equal(idx[np.arange(151), np.argmax(w, axis=1)], np.arange(151))
    assert np.allclose(w.max(axis=1), 1.0)
    # per_ring on a set without rings keeps every direction
    assert len(direction_set("spiral151", per_ring=2)) == 151
    # the recipe option: [materials] directions
    from stimuli.config import MaterialsConfig
    from stimuli.materials.resolve import config_directions
    m = MaterialsConfig(directions="spiral151")
    assert config_directions(m.per_ring, m.directions) == d
    assert config_directions(0) == DIRECTION_SETS["ubo81"]()
    with pytest.raises(KeyError, match="spiral151"):
        direction_set("nope")
    with pytest.raises(ValueError):
        spiral(0)


@pytest.fixture(scope="module")
def btf151(tmp_path_factory):
    """A synthetic recipe traced on all 151 spiral lights and 5 of its views, 4² texels,
    through the cache (saved and loaded memory-mapped, as the build does)."""
    pytest.importorskip("mitsuba")
    from stimuli.materials.synth import synthesize
    lights = spiral(151)
    views = lights.subset([0, 9, 40, 77, 120])
    b = synthesize("corduroy", size=4, lights=lights, views=views, supersample=1, seed=3)
    path = b.save(tmp_path_factory.mktemp("m151") / "corduroy151.btf")
    return btf_mod.load(path)


def test_151_directions_through_every_stage(btf151, tmp_path):
    """Statistics, similarity, substitution indices, maps and a small render on a
    151-direction material; each fast stage against its plain reference."""
    b = btf151
    assert (b.ni, b.nv) == (151, 5) and b.images.shape == (5, 151, 4, 4, 3)
    # statistics: streaming chunks = the reference
    st = btf_statistics(b.images, chunk_images=37)
    ref = btf_statistics_reference(np.asarray(b.images))
    assert np.allclose(list(st.as_row().values()), list(ref.as_row().values()), rtol=1e-9)
    # similarity: the fast kernel (view mask + bound skips) against float64 brute force
    eps = [3.0, 9.0]
    sim = S.similarity_from_btf(b, eta=0.8, eps_max=max(eps))
    brute = S.similarity_bruteforce(S.lstar_stack(b, np.float64))
    done = np.isfinite(sim.A)
    assert np.abs(sim.A[done] - brute[done]).max() < 1e-4
    near = hemi_dist_matrix(b.views) < 0.8
    m_view = np.arange(b.n_images) // b.ni
    skipped = ~done & near[m_view[:, None], m_view[None, :]]
    assert np.all(brute[skipped] >= max(eps))
    # indices: Table 2 on the 151 × 5 images, checked against A
    res = quantize_btf(b, eps, eta=0.8)
    for e, I in zip(eps, res.indices):
        check_index(I, brute, b.ni, b.nv, b.views, e, 0.8)
    assert res.k[0] >= res.k[1] and res.k[0] < b.n_images
    # the substitution map: one cell per (light, view)
    assert map_image(res.indices[1], b.ni, b.nv).shape[:2] == (b.ni, b.nv)
    # a small render: the deferred kernel against the numpy reference, full and reduced
    from stimuli.render.geometry import trace
    from stimuli.render.scene import SceneSpec
    from stimuli.render.shade import shade, shade_reference
    spec = SceneSpec("sphere", "point", None, width=16, height=16, supersample=1)
    g = trace(spec, b.lights, b.views, keep_raw=True)
    assert g.n > 50
    for I in (None, res.indices[1]):
        img, s = shade(g, b, I)
        ref_img, s_ref = shade_reference(g, b, I)
        assert np.abs(s - s_ref).max() < 1e-5 * max(1.0, np.abs(s_ref).max())


# --- the float16 L* stack ---------------------------------------------------------------

def test_float16_margin_is_the_stated_bound():
    assert S.float16_margin(100.0) == 0.0625 and S.float16_margin(127.9) == 0.0625
    assert S.float16_margin(64.0) == 0.0625 and S.float16_margin(63.9) == 0.03125
    assert S.float16_margin(130.0) == 0.125 and S.float16_margin(0.0) == 0.0
    # rounding to float16 errs by at most half the margin on every L* of its octave
    x = np.linspace(0.0, 127.99, 200001)
    assert np.abs(x.astype(np.float16).astype(np.float64) - x).max() <= S.float16_margin(127.99) / 2


def _lstar_like(rng, ni, nv, side):
    """A real-like L* stack near 100 (where float16 is coarsest): smooth images whose
    level and texture vary with the direction, plus texel noise."""
    y, x = np.mgrid[:side, :side] / side
    tex = np.sin(2 * np.pi * (2 * x + y)) + 0.5 * np.cos(2 * np.pi * 3 * y)
    m = np.arange(ni * nv)
    level = 70 + 28 * np.sin(0.37 * m)[:, None, None]
    amp = 4 + 3 * np.cos(0.11 * m)[:, None, None]
    L = level + amp * tex[None] + rng.normal(0, 0.3, (ni * nv, side, side))
    return np.clip(L, 0, 100).reshape(ni * nv, -1).astype(np.float32)


def test_float16_stack_equals_its_float32_decoding_and_stays_within_the_bound(tmp_path):
    """The float16 path (a memory map read where it lies) computes exactly what the
    float32 kernel computes on the decoded stack, and every entry of A is within
    float16_margin of the float32 stack's; a pair it skips is >= eps_max in the float32
    reading too (the margin holds the bound)."""
    rng = np.random.default_rng(5)
    ni, nv, side = 9, 6, 16
    views = spiral(nv, 40.0)
    L32 = _lstar_like(rng, ni, nv, side)
    L16 = np.lib.format.open_memmap(tmp_path / "L.npy", mode="w+", dtype=np.float16, shape=L32.shape)
    L16[:] = L32
    L16.flush()
    # opened for update, as the build's own stack (quantize_btf: open_memmap "w+") is: numba
    # types a read-only array apart, and a kernel compiled for it alone costs many seconds
    L16 = np.load(tmp_path / "L.npy", mmap_mode="r+")
    kw = dict(views=views, eta=1.2, eps_max=4.0, shape_xy=(side, side), tile=8, chunk=64)
    s16 = S.similarity_matrix(L16, ni, nv, **kw)
    dec = S.similarity_matrix(np.asarray(L16, np.float32), ni, nv, **dict(kw, eps_max=None))
    s32 = S.similarity_matrix(L32, ni, nv, **dict(kw, eps_max=None))
    assert s16.stats["lstar_dtype"] == "float16" and s16.stats["bound_margin"] == pytest.approx(1e-3 + 0.0625)
    done = np.isfinite(s16.A)
    assert np.array_equal(s16.A[done], dec.A[done])           # the decoded kernel, exactly
    brute32 = S.similarity_bruteforce(L32)
    both = done & np.isfinite(s32.A)
    assert np.abs(s16.A[both] - brute32[both]).max() <= S.float16_margin(100.0)
    assert np.abs(s16.A[both] - brute32[both]).max() > 1e-3   # float16 does move A
    skipped = ~done & np.isfinite(s32.A)
    assert skipped.sum() > 50 and np.all(brute32[skipped] >= 4.0)
    # the plain references agree with the fast kernels on the same float16 values
    assert np.abs(dec.A - S.similarity_bruteforce(np.asarray(L16, np.float64))).max() < 1e-4


def test_quantize_with_a_float16_stack_on_disk(btf151, tmp_path):
    eps = [3.0, 9.0]
    r16 = quantize_btf(btf151, eps, 0.8, cache_dir=tmp_path, lstar="float16", work_dir=tmp_path)
    r32 = quantize_btf(btf151, eps, 0.8, cache_dir=tmp_path)
    assert r16.key != r32.key and not list(tmp_path.glob("lstar-*"))   # its own key; file removed
    A16 = S.similarity_bruteforce(np.asarray(S.lstar_stack(btf151, np.float16), np.float64))
    for e, I in zip(eps, r16.indices):
        check_index(I, A16, btf151.ni, btf151.nv, btf151.views, e, 0.8)
    assert np.allclose(r16.lstar_error, r32.lstar_error, atol=0.0625)


# --- render only what a scene needs --------------------------------------------------------

@pytest.fixture(scope="module")
def scene_btf():
    """A synthetic recipe at 32² texels on 21 × 16 directions (ni ≠ nv)."""
    pytest.importorskip("mitsuba")
    from stimuli.materials.directions import ring_subset, ubo81
    from stimuli.materials.synth import synthesize
    return synthesize("wool", size=32, lights=ring_subset(ubo81(), 4), views=ring_subset(ubo81(), 3),
                      supersample=1, seed=4)


def test_upload_of_only_the_needed_images_equals_the_full_upload(scene_btf):
    """Only the images the geometry pass says carry weight, after the substitution only
    the distinct ones, float16 exactly, and split into parts: the same render as
    uploading everything."""
    from stimuli.render.drlookup import DrBTF
    from stimuli.render.geometry import trace
    from stimuli.render.scene import SceneSpec
    from stimuli.render.shade import prepare, shade
    b = scene_btf
    res = quantize_btf(b, [6.0], eta=0.8)
    I = res.indices[0]
    for ill, env in (("point", None), ("grassplain", "sky_grass")):
        spec = SceneSpec("sphere", ill, env, width=20, height=20, supersample=1, n_lights=6, env_height=16)
        g = trace(spec, b.lights, b.views)
        need = g.needed_images(b.nv)
        everything = DrBTF(b, indices=[I])
        few = prepare(g, b, [I], level=0)
        assert few.uploaded < everything.uploaded == b.n_images
        # after the substitution index only its preserved images are read
        reduced = prepare(g, b, [], level=0)
        reduced_i = DrBTF(b, needed=need, indices=[I])
        assert set(reduced_i.stored) <= set(reduced.stored) | set(np.flatnonzero(I < 0))
        split = DrBTF(b, needed=need, indices=[I], max_entries=3 * few.uploaded * 100)  # 100 texels a part
        assert len(split.images) == -(-32 * 32 // 100)
        for index in (None, I):
            want, _ = shade(g, b, index, everything)
            for d in (few, split):
                got, _ = shade(g, b, index, d)
                assert np.array_equal(got, want), (ill, index is None, len(d.images))
        # only the k preserved images of the reduced BTF (and none the scene does not read)
        only = DrBTF(b, needed=need, indices=[I])
        only_reduced = np.unique(np.where(I < 0, np.arange(I.size), I)[need])
        with pytest.raises(ValueError, match="not uploaded"):
            reduced.set_index(I)           # an index it was not made for is refused
        assert set(only_reduced) <= set(only.stored)
    # a float16 cache is uploaded as float16, exactly its values
    b16 = btf_mod.BTF(b.images.astype(np.float16), b.lights, b.views, {})
    b16_32 = btf_mod.BTF(b16.images.astype(np.float32), b.lights, b.views, {})
    d16 = prepare(g, b16, [I], level=0)
    assert d16.dtype == np.float16
    assert np.array_equal(shade(g, b16, I, d16)[0], shade(g, b16_32, I)[0])


def _delta_e(a, b, cover, exposure):
    from stimuli.render.tonemap import displayed_lab, to_srgb8
    return np.linalg.norm(displayed_lab(to_srgb8(a, exposure)[cover])
                          - displayed_lab(to_srgb8(b, exposure)[cover]), axis=-1)


def test_scene_upload_stays_within_the_bar_of_todays_full_resolution_render(scene_btf):
    """The upload a scene gets (only what it reads, float16, the level its texel-to-pixel
    ratio asks for under the default prefilter: here 0, at 2.0 texels per pixel and 2 × 2
    samples) renders within mean ΔE 0.3 and 99th percentile 2 of today's
    full-resolution float32 deferred render, over the object."""
    from stimuli.render.geometry import trace
    from stimuli.render.scene import SceneSpec
    from stimuli.render.shade import object_mean, prepare, shade
    from stimuli.render.tonemap import exposure_of
    b = scene_btf
    spec = SceneSpec("sphere", "grassplain", "sky_grass", width=64, height=64, supersample=2,
                     n_lights=12, env_height=16)
    g = trace(spec, b.lights, b.views)
    full, s_full = shade(g, b)
    d = prepare(g, b, level="auto", dtype=np.float16)
    assert g.texels_per_pixel(b.shape_xy) > 1.5                # near the real scale's 1.2–2.8
    assert d.level == 0 and d.dtype == np.float16 and d.uploaded < b.n_images
    new, _ = shade(g, b, None, d)
    cover = g.hits == g.spp
    de = _delta_e(full, new, cover, exposure_of(object_mean(g, s_full), cover))
    assert de.mean() <= 0.3 and np.percentile(de, 99) <= 2.0, (de.mean(), np.percentile(de, 99))


@pytest.mark.parametrize("prefilter, want", [("sample", 1), ("pixel", 2)])
def test_mip_level_prefilters_small_texels(scene_btf, prefilter, want):
    """Where texels fall below half a pixel (or half a sample spacing) the chosen mip level
    is prefiltered (2^l box), and its render is closer to the converged pixel integral
    (8 × 8 samples, full resolution) than today's full-resolution render at the same
    samples, which aliases there."""
    from stimuli.render.drlookup import downsample, mip_level
    from stimuli.render.geometry import trace
    from stimuli.render.scene import SceneSpec
    from stimuli.render.shade import object_mean, prepare, shade
    from stimuli.render.tonemap import exposure_of
    assert mip_level(3.9, (32, 32), 2) == 0 and mip_level(4.0, (32, 32), 2) == 1
    assert mip_level(2.0, (32, 32)) == 1 and mip_level(64, (12, 12)) == 2 and mip_level(64, (7, 8)) == 0
    b = scene_btf
    img = np.asarray(b.images[3, 5], np.float64)
    assert np.allclose(downsample(img, 2)[1, 2], img[4:8, 8:12].mean(axis=(0, 1)))

    def spec(ss):
        return SceneSpec("sphere", "grassplain", "sky_grass", width=24, height=24, supersample=ss,
                         n_lights=12, env_height=16)
    g8 = trace(spec(8), b.lights, b.views)
    converged, s8 = shade(g8, b)
    g = trace(spec(2), b.lights, b.views)
    assert g.texels_per_pixel(b.shape_xy) > 4
    d = prepare(g, b, level="auto", prefilter=prefilter)
    assert d.level == want and (d.H, d.W) == (32 >> want, 32 >> want)
    cover = (g8.hits == g8.spp) & (g.hits == g.spp)
    exposure = exposure_of(object_mean(g8, s8), g8.hits == g8.spp)
    today = _delta_e(converged, shade(g, b)[0], cover, exposure)
    mip = _delta_e(converged, shade(g, b, None, d)[0], cover, exposure)
    assert mip.mean() < 0.8 * today.mean() and np.percentile(mip, 99) < np.percentile(today, 99)


def test_shading_in_light_groups_equals_one_pass(scene_btf):
    """Above a memory budget the lights are shaded in groups, each uploaded alone: the
    same image as one pass, to float32 rounding."""
    from stimuli.render.geometry import trace
    from stimuli.render.scene import SceneSpec
    from stimuli.render.shade import light_groups, prepare, shade, shade_in_groups, upload_bytes
    b = scene_btf
    I = quantize_btf(b, [6.0], eta=0.8).indices[0]
    spec = SceneSpec("sphere", "grace", "interior_windows", width=20, height=20, supersample=1,
                     n_lights=12, env_height=16)
    g = trace(spec, b.lights, b.views)
    per = upload_bytes(g, b, [I])
    # per light its distinct images: a substitute serving two lights counts for both
    assert per.sum() >= prepare(g, b, [I], level=0).uploaded * 32 * 32 * 3 * 4 > 0
    assert [list(x) for x in light_groups(np.array([3.0, 3, 5, 1, 9, 1]), 6.0)] == [[0, 1], [2, 3], [4], [5]]
    for index in (None, I):
        want, _ = shade(g, b, index)
        got, _, n = shade_in_groups(g, b, index, max_bytes=per.sum() / 4, level=0)
        assert n >= 4
        np.testing.assert_allclose(got, want, rtol=2e-6, atol=1e-7)
