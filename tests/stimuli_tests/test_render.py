"""The renderers on tiny scenes: lookup ports, deferred vs reference vs plugin, scene facts."""
import math

import numpy as np
import pytest

pytest.importorskip("mitsuba")

from stimuli.variant import ALIGN, mitsuba, upload  # noqa: E402
from stimuli.scenes import lights as envlights
from stimuli.scenes import envmap  # noqa: E402
from stimuli.materials.btf import BTF  # noqa: E402
from stimuli.colour import linear_to_lab  # noqa: E402
from stimuli.materials.directions import angles_to_vector, ring_subset, ubo81  # noqa: E402
from stimuli.materials.interp import bilinear_weights, btf_lookup  # noqa: E402
from stimuli.materials.triangulation import triangulation  # noqa: E402
from stimuli.render import drlookup  # noqa: E402
from stimuli.render.geometry import trace  # noqa: E402
from stimuli.render.scene import Lights, SceneSpec, build, fov_degrees, lights_of  # noqa: E402
from stimuli.render.shade import shade, shade_reference  # noqa: E402
from stimuli.render.tonemap import clipped_share, exposure_of, scene_exposure, to_srgb8  # noqa: E402

mi, dr = mitsuba()

LIGHTS = ring_subset(ubo81(), 4)     # 21 directions
VIEWS = ring_subset(ubo81(), 3)      # 16: ni != nv everywhere


def _flt(a):
    """``mi.Float`` of ``a`` from aligned memory (:func:`stimuli.variant.upload`): one kernel
    per lookup, which the tests of one process share and drjit's kernel cache keeps."""
    return upload(mi.Float, a)


def _vec(a):
    a = np.asarray(a, np.float32)
    return mi.Vector3f(*[_flt(a[:, k]) for k in range(3)])


def _np3(v):
    dr.eval(v)                 # the three components in one kernel, not one kernel each
    return np.stack([np.array(v[k]) for k in range(3)], axis=-1)


@pytest.fixture(scope="module")
def btf():
    """A smooth analytic BTF (texture × light/view dependence), 8×6 texels."""
    yy, xx = np.mgrid[0:8, 0:6]
    base = (0.25 + 0.5 * ((xx // 2 + yy // 2) % 2))[..., None] * np.array([1.0, 0.8, 0.6])
    li = np.cos(np.radians(LIGHTS.theta))
    imgs = np.empty((len(VIEWS), len(LIGHTS), 8, 6, 3), np.float32)
    for v in range(len(VIEWS)):
        for i in range(len(LIGHTS)):
            lobe = 1 + 0.5 * math.cos(math.radians(LIGHTS.phi[i] - VIEWS.phi[v]))
            imgs[v, i] = base * li[i] * lobe * (1 + 0.2 * math.sin(math.radians(VIEWS.theta[v])))
    return BTF(imgs, LIGHTS, VIEWS, {"source": "test"})


def _random_dirs(n, seed=0):
    rng = np.random.default_rng(seed)
    v = rng.normal(size=(n, 3))
    v[:, 2] = np.abs(v[:, 2])
    v[: n // 10, 2] *= -0.1                      # a few below the horizon: clamped to it
    return v / np.linalg.norm(v, axis=1, keepdims=True)


# --- uploads from aligned memory --------------------------------------------------

def test_upload_gives_one_kernel_wherever_the_numpy_array_lies():
    """The same values from memory on and off a 64-byte boundary give the same array and
    the same kernel (one hash: found again in drjit's cache, not built again)."""
    values = np.linspace(0.0, 1.0, 1000, dtype=np.float32)

    def at(shift):                      # the values in memory ``shift`` floats past a boundary
        buf = np.empty(values.size + 32, np.float32)
        start = (-buf.ctypes.data % ALIGN) // 4 + shift
        out = buf[start:start + values.size]
        out[:] = values
        return out

    on, off = at(0), at(1)
    assert on.ctypes.data % ALIGN == 0 and off.ctypes.data % ALIGN != 0
    got = []
    with dr.scoped_set_flag(dr.JitFlag.KernelHistory):
        dr.kernel_history_clear()
        for src in (on, off, values[::-1].copy()[::-1]):
            y = dr.fma(upload(mi.Float, src), 3.0, 0.5)
            dr.eval(y)
            got.append(np.array(y))
        hist = [k for k in dr.kernel_history() if k["type"] == dr.KernelType.JIT]
    assert len({k["hash"] for k in hist}) == 1, "an upload off the boundary compiled another kernel"
    for g in got[1:]:
        np.testing.assert_array_equal(g, got[0])                  # bit for bit
    np.testing.assert_allclose(got[0], values * 3.0 + 0.5, rtol=1e-6)
    x = upload(mi.UInt32, np.arange(5, dtype=np.int64), np.uint32)
    assert isinstance(x, mi.UInt32) and np.array(x).tolist() == [0, 1, 2, 3, 4]


# --- the drjit lookup against the numpy reference ---------------------------------

@pytest.mark.parametrize("dirs", [ubo81(), LIGHTS, VIEWS])
def test_drjit_weights_equal_numpy_reference(dirs):
    v = _random_dirs(4000)
    tri = triangulation(dirs)
    idx, w = tri.locate(v)
    i2, w2 = drlookup.DrTriangulation(tri).locate(_vec(v))
    dr.eval(i2, w2)                                      # one kernel for the six outputs
    i2 = np.stack([np.array(x) for x in i2], 1)
    w2 = np.stack([np.array(x) for x in w2], 1)
    d1, d2 = np.zeros((len(v), tri.n)), np.zeros((len(v), tri.n))
    r = np.arange(len(v))
    for k in range(3):
        d1[r, idx[:, k]] += w[:, k]
        d2[r, i2[:, k]] += w2[:, k]
    err = np.abs(d1 - d2).max(axis=1)
    # float32 against float64: ~1e-6 inside the hull; outside it a point whose
    # nearest boundary point is within ~1e-4 of a hull corner may be put on
    # either edge of the corner (weight changes ~1e-4, value continuous).
    assert np.mean(err < 1e-5) > 0.995 and err.max() < 1e-3
    assert np.allclose(d2.sum(axis=1), 1.0, atol=1e-6)


def test_measured_direction_returns_its_image_exactly(btf):
    d = drlookup.DrBTF(btf)
    wi = angles_to_vector(LIGHTS.theta, LIGHTS.phi)
    wo = np.repeat(angles_to_vector(VIEWS.theta[5:6], VIEWS.phi[5:6]), len(wi), axis=0)
    # texel centre of (row 3, column 2)
    uv = mi.Point2f(_flt(np.full(len(wi), 2.5 / 6)), _flt(np.full(len(wi), 3.5 / 8)))
    got = _np3(d.eval(_vec(wi), _vec(wo), uv))
    assert np.allclose(got, btf.images[5, :, 3, 2], rtol=1e-5, atol=1e-6)


def test_drjit_btf_eval_equals_numpy_lookup(btf):
    rng = np.random.default_rng(3)
    n = 3000
    wi, wo = _random_dirs(n, 1), _random_dirs(n, 2)
    u, v = rng.uniform(-2, 3, n), rng.uniform(-2, 3, n)
    index = np.full(btf.ni * btf.nv, -1)
    index[rng.choice(len(index), 60, replace=False)] = rng.integers(0, len(index), 60)
    index[index >= 0] = np.where(index[index >= 0] == np.flatnonzero(index >= 0), -1, index[index >= 0])
    index = np.where(index >= 0, 0, index)       # every substitute points at image 0, kept
    for I in (None, index):
        ref = btf_lookup(btf, I, wi, wo, u, v)
        d = drlookup.DrBTF(btf, I)
        uv = mi.Point2f(_flt(u), _flt(v))
        got = _np3(d.eval(_vec(wi), _vec(wo), uv))
        assert np.abs(got - ref).max() < 2e-4 * np.abs(ref).max()


def test_texel_weights_match_bilinear_reference():
    rng = np.random.default_rng(5)
    u, v = rng.uniform(-3, 3, 500), rng.uniform(-3, 3, 500)
    rows, cols, w = bilinear_weights(u, v, 5, 7)
    tex, tw = drlookup.texel_weights(_flt(u), _flt(v), 5, 7)
    dr.eval(tex, tw)
    tex = np.stack([np.array(t) for t in tex], 1)
    tw = np.stack([np.array(t) for t in tw], 1)
    assert np.array_equal(tex, rows * 7 + cols)
    assert np.abs(tw - w).max() < 1e-4


def test_lookup_is_continuous_across_direction_cells(btf):
    """A fine sweep of the view direction from the pole to the horizon crosses
    many triangle edges; the interpolated value never jumps."""
    d = drlookup.DrBTF(btf)
    n = 2000
    theta = np.linspace(0, 90, n)
    wo = angles_to_vector(theta, np.full(n, 37.0))
    wi = np.repeat(angles_to_vector([30.0], [100.0]), n, axis=0)
    uv = mi.Point2f(_flt(np.full(n, 0.3)), _flt(np.full(n, 0.6)))
    val = _np3(d.eval(_vec(wi), _vec(wo), uv))[:, 0]
    steps = np.abs(np.diff(val))
    # Lipschitz: the largest step is of the order of the mean slope, not a jump
    assert steps.max() < 20 * (np.ptp(val) / n) + 1e-6
    # and the sweep really crosses cells (different vertex sets along the way)
    idx, _ = triangulation(VIEWS).locate(wo)
    assert len({tuple(r) for r in np.sort(idx, 1)}) >= 4


# --- scenes -------------------------------------------------------------------------

def _spec(ill="point", env=None, size=24, ss=2, n_lights=12, obj="sphere"):
    return SceneSpec(obj, ill, env, width=size, height=size, supersample=ss, n_lights=n_lights, env_height=16)


def test_sphere_covers_the_expected_disc():
    spec = _spec(size=64, ss=2)
    g = trace(spec, LIGHTS, VIEWS)
    cov = g.coverage()
    # radius of the silhouette on the film: object_fraction of the half width
    r = spec.object_fraction * spec.width / 2
    yy, xx = np.mgrid[0:64, 0:64] + 0.5
    disc = (xx - 32) ** 2 + (yy - 32) ** 2 <= r * r
    got = cov >= 0.5
    iou = (got & disc).sum() / (got | disc).sum()
    assert iou > 0.95
    assert g.misses.sum() + g.hits.sum() == 64 * 64 * 4
    assert 0 < fov_degrees(spec) < 90
    assert not g.background.any()                      # point light: nothing behind the object


def test_environment_is_visible_behind_the_object():
    """The misses see the map: a camera ray's background radiance is the map's
    value in that direction (Mitsuba's envmap convention, +y up)."""
    env = envmap.interior_windows(16)
    spec = _spec("grace", "interior_windows", size=16, ss=1)
    g = trace(spec, LIGHTS, VIEWS)
    corner = g.background[0, 0] / g.misses[0, 0]
    assert g.misses[0, 0] == 1 and np.all(corner > 0)
    assert env.min() <= corner.min() and corner.max() <= env.max()
    # the top of the image looks up (the ceiling), the bottom down (the floor)
    top = g.background[0].sum(0) / g.misses[0].sum()
    bottom = g.background[-1].sum(0) / g.misses[-1].sum()
    assert not np.allclose(top, bottom)


@pytest.mark.parametrize("ill, env", [("point", None), ("grace", "interior_windows")])
def test_deferred_equals_numpy_reference(btf, ill, env):
    g = trace(_spec(ill, env), LIGHTS, VIEWS, keep_raw=True)
    assert g.n > 100
    index = np.full(btf.ni * btf.nv, -1)
    index[1::7] = 0
    for I in (None, index):
        img, s = shade(g, btf, I)
        ref, s_ref = shade_reference(g, btf, I)
        assert np.abs(s - s_ref).max() < 1e-5 * max(1.0, np.abs(s_ref).max())
        assert np.allclose(img, ref, atol=1e-5)


def test_eps_zero_render_equals_reference_exactly_and_degradation_grows():
    from stimuli.materials.resolve import resolve_material  # noqa: F401  (synthesis covered elsewhere)
    from stimuli.reduction.quantize import quantize_btf
    rng = np.random.default_rng(11)
    # a BTF whose images differ by known amounts: image m = texture × (1 + m·δ)
    n = len(LIGHTS) * len(VIEWS)
    tex = rng.uniform(0.2, 0.8, (8, 8, 3))
    scale = np.linspace(0.5, 1.5, n).reshape(len(VIEWS), len(LIGHTS))
    imgs = (tex[None, None] * scale[..., None, None, None]).astype(np.float32)
    b = BTF(imgs, LIGHTS, VIEWS, {"source": "test"})
    res = quantize_btf(b, [0.0, 2.0, 6.0, 15.0], eta=2.0)
    g = trace(_spec(size=20), LIGHTS, VIEWS)
    full, _ = shade(g, b)
    diffs = []
    for e, I in zip(res.eps, res.indices):
        img, _ = shade(g, b, I)
        if e == 0:
            assert np.array_equal(img, full)
        lab = linear_to_lab(np.clip(img, 0, None)) - linear_to_lab(np.clip(full, 0, None))
        diffs.append(np.sqrt((lab ** 2).sum(-1)).mean())
    assert diffs[0] == 0
    assert all(b_ >= a_ for a_, b_ in zip(diffs, diffs[1:]))
    assert diffs[-1] > diffs[1] > 0


def test_plugin_matches_deferred_within_delta_e(btf, tmp_path):
    """The independent route: Mitsuba's own integrator with the 'btf' BSDF plugin."""
    from stimuli.render.plugin import register
    register()
    path = btf.save(tmp_path / "m.btf")
    spec = _spec(size=16, ss=6)
    g = trace(spec, LIGHTS, VIEWS)
    img, _ = shade(g, btf)
    scene = build(spec, bsdf={"type": "btf", "filename": str(path)},
                  emitters=lights_of(spec).mitsuba_emitters(), with_envmap=False)
    ref = np.array(mi.render(scene, spp=256, integrator=mi.load_dict(
        {"type": "direct", "emitter_samples": 1, "bsdf_samples": 0})))
    inner = g.hits == g.spp
    e = exposure_of(img, inner)
    de = np.sqrt(((linear_to_lab(img[inner] * e) - linear_to_lab(ref[inner] * e)) ** 2).sum(-1))
    assert de.mean() < 0.5 and de.max() < 3.0


def test_plugin_sample_weight_and_pdf(tmp_path):
    """``BTFBSDF.sample`` in Mitsuba (the project's JIT variant), on a BTF constant in
    every direction, c = (0.2, 0.5, 0.8): the BSDF Mitsuba wants (cosine included) is
    c / π, the sampled directions are cosine-weighted (pdf = cos θ / π, so E[cos θ] = 2/3
    and E[cos² θ] = 1/2), and the weight is value / pdf = c / cos θ, which with the pdf
    gives back ``eval`` of the sampled direction.  Called both on the plugin object and
    through a ``BSDFPtr`` (the virtual call Mitsuba's integrators make); a view below
    the surface gives weight 0 and pdf 0."""
    from stimuli.render.plugin import register
    register()
    c = np.array([0.2, 0.5, 0.8], np.float32)
    imgs = np.broadcast_to(c, (len(VIEWS), len(LIGHTS), 4, 4, 3)).copy()
    path = BTF(imgs, LIGHTS, VIEWS, {"source": "test"}).save(tmp_path / "c.btf")
    bsdf = mi.load_dict({"type": "btf", "filename": str(path)})
    n = 24                                                 # a stratified 24 × 24 grid of samples
    g = (np.arange(n) + 0.5) / n
    u1, u2 = (a.ravel().astype(np.float32) for a in np.meshgrid(g, g))
    N = len(u1)
    wi = np.array([0.3, -0.2, 0.9]) / np.linalg.norm([0.3, -0.2, 0.9])
    wi = np.where(np.arange(N)[:, None] < N - 8, wi, [0.3, 0.1, -0.5])   # the last 8 from below
    si = dr.zeros(mi.SurfaceInteraction3f, N)
    si.wi = _vec(wi / np.linalg.norm(wi, axis=1, keepdims=True))
    si.uv = mi.Point2f(_flt(u2), _flt(u1))
    si.sh_frame = mi.Frame3f(mi.Vector3f(0, 0, 1))
    ctx = mi.BSDFContext()
    sample2 = mi.Point2f(_flt(u1), _flt(u2))
    bs, weight = bsdf.sample(ctx, si, _flt(np.full(N, 0.5)), sample2)
    ptr = dr.gather(mi.BSDFPtr, mi.BSDFPtr(bsdf), mi.UInt32(np.zeros(N, np.uint32)))
    bs_v, weight_v = ptr.sample(ctx, si, _flt(np.full(N, 0.5)), sample2)
    value, pdf_of_wo = bsdf.eval(ctx, si, bs.wo), bsdf.pdf(ctx, si, bs.wo)
    # all of it in one launch: each kernel holds the BTF lookup, seconds of LLVM build apiece
    dr.eval(bs, weight, bs_v, weight_v, value, pdf_of_wo)
    wo, pdf, w = _np3(bs.wo), np.array(bs.pdf), _np3(weight)
    np.testing.assert_array_equal(_np3(weight_v), w)
    np.testing.assert_array_equal(np.array(bs_v.pdf), pdf)
    up, down = slice(0, N - 8), slice(N - 8, N)
    np.testing.assert_allclose(np.linalg.norm(wo, axis=1), 1.0, atol=1e-6)
    z_all = wo[:, 2]                                   # the whole grid: its moments are the pdf's
    assert z_all.min() > 0
    assert abs(z_all.mean() - 2 / 3) < 5e-3 and abs((z_all ** 2).mean() - 0.5) < 5e-3
    z = z_all[up]
    np.testing.assert_allclose(pdf[up], z / math.pi, rtol=1e-5)
    np.testing.assert_allclose(w[up], c / z[:, None], rtol=1e-4)
    value = _np3(value)
    np.testing.assert_allclose(value[up], np.broadcast_to(c / math.pi, (len(z), 3)), rtol=1e-5)
    np.testing.assert_allclose(w[up] * pdf[up, None], value[up], rtol=1e-4)
    np.testing.assert_allclose(np.array(pdf_of_wo), pdf, rtol=1e-6)
    assert (w[down] == 0).all() and (pdf[down] == 0).all()
    assert int(np.array(bs.sampled_type)[0]) == int(mi.BSDFFlags.DiffuseReflection)


def test_orientation_phi_zero_points_along_u():
    """Clarifications, orientation: φ from s (along u) towards t.  On the sphere's
    front u (east) runs to world +x, which the camera shows on the image's right.
    A light from +x (slightly towards the camera) then has local φ ≈ 0 at the
    front: a BTF bright only for φ ≈ 0 lights the front, its mirror image
    (bright for φ ≈ 180°) leaves it dark."""
    views = ring_subset(ubo81(), 3)
    lights = ubo81()
    spec = _spec(size=32, ss=1)
    d = np.array([[1.0, 0.0, 0.3]]) / np.linalg.norm([1.0, 0.0, 0.3])
    g = trace(spec, lights, views, lights=Lights("directional", d, np.ones((1, 3))))

    def btf_of(per_light):
        imgs = np.broadcast_to(per_light[None, :, None, None, None].astype(np.float32),
                               (len(views), len(lights), 4, 4, 3)).copy()
        return BTF(imgs, lights, views, {"source": "test"})
    lambert, _ = shade(g, btf_of(np.cos(np.radians(lights.theta))))
    assert lambert[6:26, 18:28, 1].mean() > 3 * lambert[6:26, 4:14, 1].mean()   # lit from the right

    near = lambda phi: (lights.theta >= 45) & (np.abs((lights.phi - phi + 180) % 360 - 180) < 30)
    front = (slice(12, 20), slice(13, 21))
    lit, _ = shade(g, btf_of(np.where(near(0), 1.0, 0.02)))
    mirrored, _ = shade(g, btf_of(np.where(near(180), 1.0, 0.02)))
    assert lit[front][..., 1].mean() > 0.2
    assert mirrored[front][..., 1].mean() < 0.05 * lit[front][..., 1].mean()


def test_more_lights_approach_the_full_environment():
    """Median-cut lights conserve the map's power, and the render with them
    converges to the render with one light per map pixel (the exact map)."""
    env = envmap.interior_windows(16)                        # 16 × 32 pixels
    spec = _spec("grace", "interior_windows", size=16, ss=1)
    views = ring_subset(ubo81(), 3)
    imgs = np.ones((len(views), len(LIGHTS), 2, 2, 3)) * np.cos(np.radians(LIGHTS.theta))[None, :, None, None, None]
    b = BTF(imgs.astype(np.float32), LIGHTS, views, {"source": "test"})
    exact_l = envlights.median_cut(env, env.shape[0] * env.shape[1])
    assert np.allclose(exact_l.power.sum(0), envmap.total_power(env), rtol=1e-9)

    def render(n):
        lights = envlights.median_cut(env, n)
        assert np.allclose(lights.power.sum(0), envmap.total_power(env), rtol=1e-9)
        g = trace(spec, LIGHTS, views, lights=Lights("directional", lights.directions, lights.power))
        return shade(g, b)[0], g
    exact, g = render(env.shape[0] * env.shape[1])
    inner = g.hits == g.spp
    errs = [np.abs(render(n)[0] - exact)[inner].mean() for n in (4, 16, 64)]
    assert errs[0] > errs[1] > errs[2]
    assert errs[2] < 0.1 * np.abs(exact[inner]).mean()


# --- tone mapping edge cases --------------------------------------------------------

def test_exposure_and_srgb8_edge_cases():
    cover = np.ones((2, 2), bool)
    assert exposure_of(np.zeros((2, 2, 3)), cover) == 1.0           # black object
    assert exposure_of(np.ones((2, 2, 3)), np.zeros((2, 2), bool)) == 1.0   # no object
    x = np.full((2, 2, 3), 0.5)
    x[0, 0] = np.nan
    e = exposure_of(x, cover, key=0.25)
    assert e == pytest.approx(0.5)
    img = to_srgb8(np.array([[[np.nan, -1.0, 0.0], [1.0, 2.0, 1e30]]]), 1.0)
    assert img.dtype == np.uint8
    assert img.tolist() == [[[0, 0, 0], [255, 255, 255]]]            # clipped, never wrapped


def test_scene_exposure_keys_on_every_material_and_clamps_a_highlight():
    """Issue 14, item 1: one exposure per scene from all its materials' full-data renders;
    where a highlight would clip, the clamp lowers the exposure and so changes the image."""
    cover = np.ones((10, 10), bool)
    matte, dark = np.full((10, 10, 3), 0.2), np.full((10, 10, 3), 0.05)
    assert scene_exposure([(matte, cover), (dark, cover)], key=0.3) == pytest.approx(0.3 / 0.125)
    glossy = matte.copy()
    glossy[0] = 10.0                                     # a highlight on 10 % of the object
    key = 0.3 / np.mean([glossy[..., 1].mean(), 0.05])   # grey: Y is any channel
    e = scene_exposure([(glossy, cover), (dark, cover)], key=0.3, percentile=97.0)
    assert e == pytest.approx(1 / 10.0) and e < key      # the 97th percentile maps to white
    assert clipped_share(glossy, key, cover) == pytest.approx(0.1)
    assert clipped_share(glossy, e, cover) == 0.0
    assert not np.array_equal(to_srgb8(glossy, key), to_srgb8(glossy, e))
    assert to_srgb8(glossy, e)[0].max() == 255 and to_srgb8(glossy, key)[5].max() > to_srgb8(glossy, e)[5].max()
    # a coloured highlight clips in its brightest channel first, not in Y
    red = matte.copy()
    red[0] = [10.0, 0.0, 0.0]
    assert scene_exposure([(red, cover)], key=0.3, percentile=97.0) == pytest.approx(0.1)
    assert scene_exposure([(dark, cover), (np.zeros((10, 10, 3)), cover)], key=0.3) == pytest.approx(6.0)


def test_compacted_light_weights_keep_every_nonzero_weight():
    from stimuli.render.geometry import compact_weights
    rng = np.random.default_rng(2)
    W = rng.random((50, 9, 3)) * (rng.random((50, 9, 1)) < 0.4)
    W[3] = 0                                               # a sample lit by nothing
    idx, w, K = compact_weights(W.astype(np.float32), chunk=7)
    assert K == (W > 0).any(-1).sum(1).max()
    dense = np.zeros_like(W)
    for k in range(K):
        np.add.at(dense, (np.arange(50), idx[:, k]), w[:, k])
    assert np.allclose(dense, W, atol=1e-7)
    assert compact_weights(np.zeros((4, 9, 3), np.float32))[2] == 1
    g = trace(_spec(size=12), LIGHTS, VIEWS)                # one point light: 3 directions
    assert g.K == 3


def test_variant_is_chosen_by_the_hardware():
    from stimuli.variant import auto_variant
    want = "cuda_ad_rgb" if dr.has_backend(dr.JitBackend.CUDA) else "llvm_ad_rgb"
    assert auto_variant(mi, dr) == want
    assert mi.variant() in ("llvm_ad_rgb", "cuda_ad_rgb")


def test_tablecloth_casts_a_shadow_on_the_ground_behind_it():
    """Issue 14, item 4: the tablecloth stands on a shadow-catching ground: with one light
    from the upper left, background pixels right of the cloth fall in its shadow (factor 0),
    the rest keep the environment's radiance; the sphere, which has no floor, casts none."""
    from stimuli.render.geometry import ground_shadow
    d = np.array([-1.0, 1.0, 0.3])
    one = Lights("directional", (d / np.linalg.norm(d))[None], np.ones((1, 3)))
    out = {}
    for obj in ("tablecloth", "sphere"):
        spec = SceneSpec(obj, "grassplain", "sky_grass", width=48, height=48, supersample=1, env_height=16)
        g = trace(spec, LIGHTS, LIGHTS, lights=one)
        miss = g.misses == g.spp
        out[obj] = (g.background.sum(-1)[miss] == 0).mean()
    assert 0.02 < out["tablecloth"] < 0.5 and out["sphere"] == 0.0
    # the factor itself: none under the cloth, full far away, a penumbra between
    from stimuli.render.scene import build, mesh_of
    spec = SceneSpec("tablecloth", "grassplain", "sky_grass", width=8, height=8, supersample=1)
    mi, dr = mitsuba()
    floor = mesh_of("tablecloth", spec.uv_scale).info["floor_y"]
    lights = lights_of(spec, 32)
    q = np.array([[0.0, 5.0, 0.0], [0.0, 5.0, 0.0], [60.0, 5.0, 0.0]])
    foot = 1.15 / (5.0 - floor)                       # lands just outside the hem
    f = ground_shadow(mi, dr, build(spec), q, np.array([[0, -1.0, 0], [foot, -1.0, 0], [0, -1.0, 0]]),
                      floor, lights)
    assert f[0].max() < 0.05 and f[2].min() > 0.97 and f[0].max() < f[1].min() < 1.0
